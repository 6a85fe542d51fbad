"""Shared fixtures and helpers of the uavwind test suite.

``uavwind.setup()`` runs here, before any test (it enables float64).  Compiles are the expensive
part of this suite: ``uavwind.flight.run_compiled`` is one jitted function keyed by (wind model,
strategy, schedule, record), so every flight here uses one of a few schedules (40, 100, 200
and 1200 s at update_s = 4, dt_s = 0.02) and each distinct simulation is computed once per
session through ``simulate_cached``.

Expected numbers come from NOTES.md (sections 1, 2, 5, 6) or from closed forms written in
the tests, never from the package's own output.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uavwind
from uavwind import api
from uavwind.simulation import flight
from uavwind.guidance.base import GuidanceEvents, Stateless, Strategy
from uavwind.model.aircraft import Aircraft
from uavwind.model.tracking import Command

uavwind.setup()  # float64 and the XLA flags, before any test makes an array

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "configs"
DOCS = REPO / "docs"


def extending_example() -> str:
    """The complete example of docs/extending.md (its first Python block), as source."""
    import re

    text = (DOCS / "extending.md").read_text()
    return re.search(r"```python\n(.*?)```", text, re.S).group(1)

# NOTES section 1 / 2 constants (dimensional), used for independent expectations.
V_N_FTS = 134.5
G_FTS2 = 32.174
WEIGHT_LB = 44.0
WING_AREA_FT2 = 9.04
CD0 = 0.02
K_INDUCED = 0.045
CL_MAX = 1.4

DTYPES = [jnp.float64, jnp.float32]


def rtol(dtype) -> float:
    """Relative tolerance of round-off-level agreement for a floating dtype."""
    return 1e-12 if jnp.dtype(dtype) == jnp.float64 else 1e-5


def assert_close_scaled(actual, expected, dtype=jnp.float64, factor=1.0, scale=None):
    """|actual - expected| <= factor * rtol(dtype) * max(1, |expected|max) (or ``scale``)."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    if scale is None:
        scale = max(1.0, float(np.max(np.abs(expected))) if expected.size else 1.0)
    atol = factor * rtol(dtype) * scale
    err = float(np.max(np.abs(actual - expected))) if expected.size else 0.0
    assert err <= atol, f"max abs error {err:.3e} > {atol:.3e} (scale {scale:.3e})"


def _freeze(value):
    return json.dumps(value, sort_keys=True, default=str)


_SIM_CACHE: dict = {}


def simulate_cached(config: str, overrides: dict | None = None, record: bool = False, seed_index: int = 0):
    """``uavwind.simulate(CONFIGS/config, overrides, record=record)``, computed once per session."""
    key = (config, _freeze(overrides or {}), record, seed_index)
    if key not in _SIM_CACHE:
        path = CONFIGS / config if not Path(config).is_absolute() else Path(config)
        _SIM_CACHE[key] = uavwind.simulate(str(path), dict(overrides or {}), record=record, seed_index=seed_index)
    return _SIM_CACHE[key]


_RUN_CACHE: dict = {}


def run_cached(strategy, config: str, overrides: dict | None = None, record: bool = False):
    """Fly ``config`` with a custom strategy callable through the shared ``flight.run_compiled``.

    Returns ``(problem, summary)`` or ``(problem, summary, records)`` (normalized, raw).
    """
    key = (strategy, config, _freeze(overrides or {}), record)
    if key not in _RUN_CACHE:
        prob = api.problem(str(CONFIGS / config), dict(overrides or {}))
        components = prob.components._replace(strategy=strategy if isinstance(strategy, Strategy) else Stateless(strategy))
        out = flight.run_compiled(prob.model, jax.random.key(0), components, prob.schedule, record)
        out = jax.device_get(out)
        _RUN_CACHE[key] = (prob,) + (tuple(out) if record else (out,))
    return _RUN_CACHE[key]


# pytest-xdist hands whole modules to its workers in collection order: the longest first
# (measured, benchmarks/README.md), so that the two workers finish together.
LONGEST_FIRST = ("test_optimal", "test_tuning", "test_sweep", "test_horizon", "test_store", "test_turbulence", "test_dask",
                 "test_strategies", "test_runtime", "test_estimation", "test_three_d", "test_extending",
                 "test_numpy_baseline")


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.module.__name__, len(rank)))  # stable: a module's order is kept


@pytest.fixture(scope="session", autouse=True)
def throughput_record(tmp_path_factory):
    """The sweeps of the suite record their throughput here, not in the user's cache
    (``cost.record_path``): a test's tiny grid would mislead the next real estimate."""
    from uavwind.montecarlo import cost

    path = tmp_path_factory.mktemp("cache") / cost.RECORD
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cost, "record_path", lambda: path)
        yield path


@pytest.fixture(scope="session", name="CONFIGS")
def configs_fixture() -> Path:
    """repo/configs."""
    return CONFIGS


@pytest.fixture(scope="session")
def sim():
    """The session cache of simulations: ``sim("nowind.toml", {...}, record=False)``."""
    return simulate_cached


@pytest.fixture(scope="session")
def default_problem():
    """The normalized problem of configs/nowind.toml (the default aircraft, calm air)."""
    return api.problem(str(CONFIGS / "nowind.toml"))


def isa_density_si(altitude_ft: float) -> float:
    """Independent ISA troposphere density [slug/ft^3] from the SI definition.

    T0 = 288.15 K, lapse 6.5 K/km, rho0 = 1.225 kg/m^3, g0 = 9.80665, R = 287.05287,
    geometric -> geopotential altitude with r0 = 6356.766 km (US Standard Atmosphere 1976).
    """
    h = altitude_ft * 0.3048
    r0 = 6_356_766.0
    hg = r0 * h / (r0 + h)
    t0, lapse, g0, r = 288.15, 0.0065, 9.80665, 287.05287
    rho = 1.225 * (1.0 - lapse * hg / t0) ** (g0 / (lapse * r) - 1.0)
    return rho / 515.378818  # kg/m^3 -> slug/ft^3


def closed_form_v_ref(rho_bar, cd0=CD0, k=K_INDUCED):
    return (k / (3.0 * rho_bar**2 * cd0)) ** 0.25


def closed_form_level_power(rho_bar, v, cd0=CD0, k=K_INDUCED):
    return rho_bar * v**3 * cd0 + k / (rho_bar * v)


def loose_aircraft(rho_bar=2.7805, dtype=jnp.float64) -> Aircraft:
    """An aircraft whose bounds and rate limits are so far away that no limit can act."""
    big = 1e9
    a = Aircraft(
        rho_bar=rho_bar,
        cd0=CD0,
        k=K_INDUCED,
        cl_min=-big,
        cl_max=big,
        bank_max=10.0,  # rad, beyond any arctan2 value
        power_min=-big,
        power_max=big,
        v_max=1.0,
        power_rate=big,
        cl_rate=big,
        bank_rate=big,
    )
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), a)


def random_linear_wind(rng: np.random.Generator, dtype=jnp.float64, scale=0.1):
    from uavwind.wind import LinearWind

    return LinearWind(
        jnp.asarray(rng.normal(0, scale, 3), dtype),
        jnp.asarray(rng.normal(0, scale, (3, 3)), dtype),
        jnp.asarray(rng.normal(0, scale, 3), dtype),
    )


# ---------------------------------------------------------------- custom strategies
# Stateless strategies (``fn(measurement, context)``) flown through ``flight.run_compiled``; module-level
# objects so that the compiled flight is shared by every test that uses them.

HEADING_STEP = math.radians(10.0)
GAMMA_STEP = math.radians(2.0)


def step_strategy(measurement, context):
    """A heading step of +10 deg and a flight-path step of +2 deg from the reference command."""
    ref = context.reference
    return Command(ref.airspeed, ref.heading + HEADING_STEP, ref.flight_path + GAMMA_STEP), GuidanceEvents.none()


def bang_strategy(measurement, context):
    """Alternating +-12 ft/s airspeed and +-60 deg heading commands: drives every limit."""
    ref = context.reference
    measured = measurement.state
    dv = 12.0 / V_N_FTS
    v = jnp.where(measured.airspeed < ref.airspeed, ref.airspeed + dv, ref.airspeed - dv)
    psi = jnp.where(measured.heading > ref.heading, ref.heading - math.radians(60), ref.heading + math.radians(60))
    return Command(v, psi, jnp.zeros_like(psi)), GuidanceEvents.none()
