"""uavwind: Monte Carlo evaluation of real-time second-order wind-energy guidance for UAVs.

Implements Turkoglu, "Real-Time Second-Order Optimal Guidance Strategies for Optimizing
Aircraft Performance in Stochastic Wind Conditions" (arXiv 1501.07576) in normalized units,
vectorized with JAX.

Importing it changes nothing in the process (no XLA flags, no JAX config, no backend);
``uavwind.setup()`` makes the runtime the numbers need (see ``uavwind.runtime``) and every
entry point calls it.
"""

__version__ = "0.1.0"

from uavwind.api import estimate, optimize, problem, simulate, sweep, tune
from uavwind.config.validation import Config, load
from uavwind.errors import ConfigError, SetupError
from uavwind.results.dataset import SweepAccessor, sweep_config, sweep_versions
from uavwind.results.simulation import SimulationResult
from uavwind.results.store import open_sweep
from uavwind.runtime import RuntimeSettings, setup

__all__ = ["Config", "ConfigError", "RuntimeSettings", "SetupError", "SimulationResult", "SweepAccessor", "estimate", "load",
           "open_sweep", "optimize", "problem", "setup", "simulate", "sweep", "sweep_config", "sweep_versions", "tune", "__version__"]
