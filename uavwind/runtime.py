"""The JAX/XLA runtime a simulation runs under: ``setup()`` makes it and records it.

Importing uavwind changes nothing in the process.  ``setup()`` (called by every entry
point: ``simulate``, ``sweep``, ``problem``, ``bench``, a Dask worker's chunk) makes the
settings the numbers depend on, starts JAX under them and returns what is in force:

* one XLA host device per core (``--xla_force_host_platform_device_count``), so a sweep
  shards its batch over every core (vmap alone keeps XLA's CPU backend on one core);
* ``--xla_cpu_max_isa=AVX``: no FMA instructions.  XLA:CPU contracts a*b + c into FMAs
  differently in different programs (one device or two, one chunking or another), which
  changes last bits that the closed loop amplifies; without FMA the numbers are
  bit-identical across them;
* ``jax_enable_x64`` (float64 runs and the autodiff checks; a run's dtype is chosen per
  config, float32 arrays stay float32);
* the persistent compilation cache: ``$UAVWIND_CACHE_DIR``, else
  ``$XDG_CACHE_HOME/uavwind/jax``, else ``~/.cache/uavwind/jax``; ``UAVWIND_CACHE_DIR=""``
  turns it off; a JAX cache directory configured beforehand wins.

A flag that ``XLA_FLAGS`` already names wins over these defaults.  XLA reads ``XLA_FLAGS``
once, when JAX starts: if JAX started before ``setup()`` with other settings,
``setup()`` raises ``SetupError`` naming what differs instead of running other numbers.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from typing import Mapping

import jax
import jaxlib
import numpy as np
from jax._src import xla_bridge

from uavwind import __version__
from uavwind.errors import SetupError

DEVICE_COUNT_FLAG = "xla_force_host_platform_device_count"
ISA_FLAG = "xla_cpu_max_isa"
ISA = "AVX"

# XLA flags that set threads or devices, not a trajectory's numbers (each device runs the
# same single-device program); every other flag can change numbers.
LAYOUT_FLAGS = (DEVICE_COUNT_FLAG, "xla_cpu_multi_thread_eigen", "intra_op_parallelism_threads")


@dataclasses.dataclass(frozen=True)
class RuntimeSettings:
    """The runtime in force after ``setup()``.

    Attributes:
        xla_flags: ``XLA_FLAGS`` as JAX started with it.
        host_devices: number of XLA CPU devices.
        x64: whether ``jax_enable_x64`` is on.
        platform: JAX's default backend ("cpu").
        jax, jaxlib: package versions.
        cache_dir: the persistent compilation cache directory ("" when off).
    """

    xla_flags: str
    host_devices: int
    x64: bool
    platform: str
    jax: str
    jaxlib: str
    cache_dir: str

    def to_dict(self) -> dict:
        """The settings as a JSON-able dict (the manifest's ``runtime`` entry)."""
        return dataclasses.asdict(self)

    def numerics(self) -> dict:
        """The settings that can change a trajectory's numbers (``numerics``)."""
        return numerics(self.to_dict())


def numerics(settings: Mapping) -> dict:
    """The entries of a settings record (``RuntimeSettings.to_dict()``) that can change a
    trajectory's numbers: the XLA flags other than ``LAYOUT_FLAGS`` (sorted), x64 and the
    platform.  Package versions are compared on their own (``runtime.versions``).

    Args:
        settings: a ``RuntimeSettings.to_dict()``, e.g. read back from a manifest.

    Returns:
        ``{"xla_flags": str, "x64": bool, "platform": str}`` (``None`` where not recorded).
    """
    flags = str(settings.get("xla_flags", "")).split()
    return {
        "xla_flags": " ".join(sorted(f for f in flags if _flag_name(f) not in LAYOUT_FLAGS)),
        "x64": settings.get("x64"),
        "platform": settings.get("platform"),
    }


def numerics_changes(then: Mapping, now: Mapping) -> list[str]:
    """The settings that can change numbers (``numerics``) and differ between two settings
    records, one phrase each: "xla_flags '--xla_cpu_max_isa=AVX' -> ''" ("not recorded" for
    an entry ``then`` lacks)."""
    a, b = numerics(then), numerics(now)
    return [f"{k} {repr(a[k]) if k in then else 'not recorded'} -> {b[k]!r}" for k in a if a[k] != b[k]]


def _flag_name(flag: str) -> str:
    return flag.lstrip("-").split("=")[0]


def parse_flags(flags: str) -> dict[str, str]:
    """``{name: value}`` of an ``XLA_FLAGS`` string (a flag without ``=`` has value "")."""
    return {_flag_name(f): f.partition("=")[2] for f in flags.split()}


def wanted_flags(env_flags: str, devices: int | None, cores: int) -> tuple[str, int]:
    """The ``XLA_FLAGS`` setup runs JAX under, and the CPU device count they give.

    Args:
        env_flags: ``XLA_FLAGS`` before setup; a flag it names wins over the defaults.
        devices: the host device count asked for, or ``None`` for one per core.
        cores: this machine's core count.

    Returns:
        ``(flags, device count)``.  Raises ``SetupError`` if ``devices`` contradicts a
        device count that ``env_flags`` names, or that count is not a positive integer.
    """
    named = parse_flags(env_flags)
    if devices is not None and devices < 1:
        raise SetupError(f"uavwind.setup(devices={devices}): must be an integer >= 1")
    defaults = {DEVICE_COUNT_FLAG: str(devices or cores), ISA_FLAG: ISA}
    if DEVICE_COUNT_FLAG in named and devices is not None and named[DEVICE_COUNT_FLAG] != str(devices):
        raise SetupError(f"uavwind.setup(devices={devices}), but XLA_FLAGS sets "
                         f"--{DEVICE_COUNT_FLAG}={named[DEVICE_COUNT_FLAG]}; drop one of them")
    flags = " ".join([env_flags.strip()] + [f"--{k}={v}" for k, v in defaults.items() if k not in named]).strip()
    count = parse_flags(flags)[DEVICE_COUNT_FLAG]
    if not count.isdigit() or int(count) < 1:
        raise SetupError(f"XLA_FLAGS: --{DEVICE_COUNT_FLAG}={count}: must be an integer >= 1")
    return flags, int(count)


def cache_dir(environ: Mapping[str, str]) -> str:
    """The persistent compilation cache directory of an environment ("" turns it off)."""
    default = os.path.join(environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "uavwind", "jax")
    return environ.get("UAVWIND_CACHE_DIR", default)


def jax_started() -> bool:
    """Whether a JAX backend exists already (so XLA has read its flags), without starting one."""
    # Private: jax 0.10 has no public query that does not itself initialize the backends.

    return xla_bridge.backends_are_initialized()


def mismatch(env_flags: str, devices_in_force: int, flags: str, count: int, why_count: str) -> list[str]:
    """What differs between a JAX that started under ``env_flags`` with
    ``devices_in_force`` CPU devices and the ``flags``/``count`` setup would make.

    Returns:
        One phrase per difference ("with 1 CPU device, not 2 (one per core)", "without
        --xla_cpu_max_isa=AVX"); empty if they agree.  The device count is compared as in
        force (how it was reached does not matter), every other flag by name.
    """
    out = []
    if devices_in_force != count:
        plural = "s" if devices_in_force != 1 else ""
        out.append(f"with {devices_in_force} CPU device{plural}, not {count} ({why_count})")
    have = parse_flags(env_flags)
    for name, value in parse_flags(flags).items():
        if name != DEVICE_COUNT_FLAG and have.get(name) != value:
            out.append(f"without --{name}" + (f"={value}" if value else ""))
    return out


_lock = threading.Lock()
_settings: RuntimeSettings | None = None


def setup(devices: int | None = None) -> RuntimeSettings:
    """Make the runtime uavwind's numbers need, start JAX under it, and return it.

    Idempotent: later calls check that nothing changed and return the same settings.

    Args:
        devices: XLA host devices; ``None``: one per core, or the count ``XLA_FLAGS``
            names (later calls: whatever is in force).

    Returns:
        ``RuntimeSettings`` in force.

    Raises:
        SetupError: JAX started before the first call with another device count or without
            a flag setup would set, ``jax_enable_x64`` was turned off since, or a later call
            asks for another device count.
    """
    global _settings
    with _lock:
        if _settings is None:
            _settings = _first_setup(devices)
        return _unchanged(_settings, devices)


def _first_setup(devices: int | None) -> RuntimeSettings:
    env_flags = os.environ.get("XLA_FLAGS", "")
    flags, count = wanted_flags(env_flags, devices, os.cpu_count() or 1)
    why_count = f"setup(devices={devices})" if devices is not None else (
        "as XLA_FLAGS sets" if DEVICE_COUNT_FLAG in parse_flags(env_flags) else "one per core")
    if jax_started():
        problems = mismatch(env_flags, len(jax.devices("cpu")), flags, count, why_count)
        if problems:
            raise SetupError(
                f"JAX started before uavwind.setup() {', and '.join(problems)}; call uavwind.setup() before "
                f"using JAX, or set XLA_FLAGS='{flags}' before starting Python"
            )
        flags = env_flags.strip()  # taken as what XLA read at the start: it cannot be read back
    else:
        os.environ["XLA_FLAGS"] = flags
        try:
            started = len(jax.devices("cpu"))  # XLA reads XLA_FLAGS here
        except (RuntimeError, AssertionError) as e:  # e.g. JAX_PLATFORMS names a platform this machine lacks
            platforms = os.environ.get("JAX_PLATFORMS", "")
            raise SetupError(f"JAX could not start its CPU backend (JAX_PLATFORMS={platforms!r}: {str(e).strip() or type(e).__name__}); "
                             "uavwind needs the CPU platform: unset JAX_PLATFORMS, or include cpu in it") from None
        if started != count:  # e.g. jax_num_cpu_devices set beforehand
            raise SetupError(f"JAX started with {started} CPU devices under XLA_FLAGS='{flags}', not {count}; "
                             "is jax_num_cpu_devices set?")
    jax.config.update("jax_enable_x64", True)
    cache = cache_dir(os.environ)
    if cache and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

    v = versions()
    return RuntimeSettings(xla_flags=flags, host_devices=count, x64=bool(jax.config.jax_enable_x64),
                           platform=jax.default_backend(),
                           jax=v["jax"], jaxlib=v["jaxlib"], cache_dir=jax.config.jax_compilation_cache_dir or "")


def _unchanged(settings: RuntimeSettings, devices: int | None) -> RuntimeSettings:
    """``settings`` after checking that a later ``setup(devices)`` call agrees with them."""

    if devices is not None and devices != settings.host_devices:
        raise SetupError(f"uavwind.setup(devices={devices}): JAX already runs with {settings.host_devices} CPU devices "
                         "(set up earlier in this process); XLA reads its device count once")
    if not jax.config.jax_enable_x64:
        raise SetupError("jax_enable_x64 was turned off after uavwind.setup(); uavwind needs it on")
    return settings


def memory_bytes() -> int:
    """The memory a flight or a chunk may take [bytes]: what the kernel counts as available
    now (``MemAvailable``: free memory and what it can reclaim), else the physical memory."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def versions() -> dict[str, str]:
    """Versions of the packages a result depends on."""


    return {"uavwind": __version__, "jax": jax.__version__, "jaxlib": jaxlib.__version__, "numpy": np.__version__}
