"""uavwind: Monte Carlo evaluation of real-time second-order wind-energy guidance for UAVs.

Implements Turkoglu, "Real-Time Second-Order Optimal Guidance Strategies for Optimizing
Aircraft Performance in Stochastic Wind Conditions" (arXiv 1501.07576) in normalized units,
vectorized with JAX.

Importing it changes nothing in the process (no XLA flags, no JAX config, no backend);
``uavwind.setup()`` makes the runtime the numbers need (see ``uavwind.runtime``) and every
entry point calls it.
"""

__version__ = "0.1.0"

from .api import estimate, problem, simulate, sweep
from .config import Config, ConfigError, load
from .dataset import SweepAccessor, sweep_config, sweep_versions
from .results import SimulationResult
from .store import open_sweep
from .runtime import RuntimeSettings, SetupError, setup

__all__ = ["Config", "ConfigError", "RuntimeSettings", "SetupError", "SimulationResult", "SweepAccessor", "estimate", "load",
           "open_sweep", "problem", "setup", "simulate", "sweep", "sweep_config", "sweep_versions", "__version__"]
