"""uavwind: Monte Carlo evaluation of real-time second-order wind-energy guidance for UAVs.

Implements Turkoglu, "Real-Time Second-Order Optimal Guidance Strategies for Optimizing
Aircraft Performance in Stochastic Wind Conditions" (arXiv 1501.07576) in normalized units,
vectorized with JAX.
"""

__version__ = "0.1.0"

import os as _os

# XLA settings, effective only if JAX has not started yet; any explicitly set flag wins.
# * One host device per core, so sweeps shard their batch over every core (vmap alone keeps
#   XLA's CPU backend on one core for this work).
# * No instructions beyond AVX: XLA:CPU contracts a*b + c into FMAs differently in different
#   programs (one device or two, one chunking or another), which changed last bits that the
#   closed loop amplifies; without FMA the numbers are bit-identical (measured: no cost here).
_defaults = {
    "xla_force_host_platform_device_count": str(_os.cpu_count() or 1),
    "xla_cpu_max_isa": "AVX",
}
_flags = _os.environ.get("XLA_FLAGS", "")
for _name, _value in _defaults.items():
    if _name not in _flags:
        _flags += f" --{_name}={_value}"
_os.environ["XLA_FLAGS"] = _flags.strip()

import jax as _jax  # noqa: E402

# float64 must be available for the float64 runs and the autodiff checks; the dtype of a
# run is chosen per config ([simulation] dtype), float32 arrays stay float32.
_jax.config.update("jax_enable_x64", True)

# Persistent compilation cache, so a rerun of the same sweep does not recompile.  Directory:
# $UAVWIND_CACHE_DIR, else $XDG_CACHE_HOME/uavwind/jax, else ~/.cache/uavwind/jax; set
# UAVWIND_CACHE_DIR="" to turn it off.  An explicitly configured JAX cache directory wins.
_cache = _os.environ.get(
    "UAVWIND_CACHE_DIR",
    _os.path.join(_os.environ.get("XDG_CACHE_HOME") or _os.path.expanduser("~/.cache"), "uavwind", "jax"),
)
if _cache and not _jax.config.jax_compilation_cache_dir:
    _jax.config.update("jax_compilation_cache_dir", _cache)
    _jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

from .api import problem, simulate, sweep  # noqa: E402
from .config import Config, ConfigError, load  # noqa: E402
from .results import SimulationResult  # noqa: E402
from .store import open_sweep  # noqa: E402

__all__ = ["Config", "ConfigError", "SimulationResult", "load", "open_sweep", "problem", "simulate", "sweep", "__version__"]
