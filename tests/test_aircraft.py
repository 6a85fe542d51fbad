"""Derived aircraft quantities of the default ("ScanEagle-like") aircraft, NOTES section 2."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    CD0,
    CL_MAX,
    DTYPES,
    K_INDUCED,
    closed_form_level_power,
    closed_form_v_ref,
    loose_aircraft,
    rtol,
)

from uavwind.model import aircraft as ac


def _cast(a, dtype):
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), a)


@pytest.fixture(scope="module")
def default_aircraft(default_problem):
    return default_problem.model.aircraft


def test_rho_bar_notes_value(default_aircraft):
    # NOTES 2: rho_bar = 2.7805 (4 decimals).  NOTES derives it from the rounded density
    # 1.4962e-3; the exact ISA value gives 2.78040, so allow one unit of the last digit.
    assert float(default_aircraft.rho_bar) == pytest.approx(2.7805, abs=1e-4)


def test_v_min_notes_value(default_aircraft):
    # NOTES 2: V_min = 1/sqrt(rho_bar C_Lmax) = 0.5068 (68.2 ft/s).
    vmin = float(ac.v_min(default_aircraft))
    assert vmin == pytest.approx(0.5068, abs=1e-4)
    assert vmin * 134.5 == pytest.approx(68.2, abs=0.05)
    rho_bar = float(default_aircraft.rho_bar)
    assert vmin == pytest.approx(1.0 / np.sqrt(rho_bar * CL_MAX), rel=1e-14)


def test_v_ref_notes_value(default_aircraft):
    # NOTES 2: V_ref = (K / (3 rho_bar^2 C_D0))^(1/4) = 0.5581 (75.1 ft/s).
    vref = float(ac.v_ref(default_aircraft))
    assert vref == pytest.approx(0.5581, abs=5e-5)
    assert vref * 134.5 == pytest.approx(75.1, abs=0.05)
    assert vref == pytest.approx(closed_form_v_ref(float(default_aircraft.rho_bar)), rel=1e-14)


def test_trim_power_notes_value(default_aircraft):
    # NOTES 2: P_0 = rho_bar V^3 C_D0 + K/(rho_bar V) = 0.038666 at V_ref (printed digits).
    p0 = float(ac.trim_power(default_aircraft))
    assert abs(p0 - 0.038666) <= 5e-7
    rho_bar = float(default_aircraft.rho_bar)
    v = closed_form_v_ref(rho_bar)
    assert p0 == pytest.approx(closed_form_level_power(rho_bar, v), rel=1e-14)


def test_v_ref_is_grid_argmin_of_level_power(default_aircraft):
    a = default_aircraft
    lo, hi = float(ac.v_min(a)), float(a.v_max)
    grid = np.linspace(lo, hi, 2_000_001)
    power = np.asarray(ac.level_power(a, jnp.asarray(grid)))
    spacing = grid[1] - grid[0]
    v_star = grid[np.argmin(power)]
    assert abs(v_star - float(ac.v_ref(a))) <= 2 * spacing
    # and it is an interior minimum: the end points cost more
    assert power.min() < power[0] and power.min() < power[-1]
    # the grid minimum value equals the trim power to the flatness of the minimum
    assert power.min() == pytest.approx(float(ac.trim_power(a)), rel=1e-12)
    # and the same with NOTES' power formula written here (independent of level_power)
    independent = closed_form_level_power(float(a.rho_bar), grid)
    assert abs(grid[np.argmin(independent)] - float(ac.v_ref(a))) <= 2 * spacing


def test_v_ref_is_stationary_point(default_aircraft):
    a = default_aircraft
    dp = jax.grad(lambda v: ac.level_power(a, v))(ac.v_ref(a))
    d2p = jax.grad(jax.grad(lambda v: ac.level_power(a, v)))(ac.v_ref(a))
    assert abs(float(dp)) < 1e-14
    assert float(d2p) > 0


@pytest.mark.parametrize(
    "cd0, k, expect",
    [
        (1e-6, K_INDUCED, "v_max"),  # almost no parasite drag: the unconstrained optimum is above V_max
        (CD0, 1e-5, "v_min"),  # almost no induced drag: optimum below V_min
    ],
)
def test_v_ref_clipped_to_speed_bounds(default_aircraft, cd0, k, expect):
    a = default_aircraft._replace(cd0=jnp.asarray(cd0), k=jnp.asarray(k))
    rho_bar = float(a.rho_bar)
    unconstrained = closed_form_v_ref(rho_bar, cd0, k)
    bound = float(a.v_max) if expect == "v_max" else 1.0 / np.sqrt(rho_bar * CL_MAX)
    assert (unconstrained > bound) if expect == "v_max" else (unconstrained < bound)
    assert float(ac.v_ref(a)) == pytest.approx(bound, rel=1e-14)
    # the clipped value is still the minimizer on [V_min, V_max]
    grid = np.linspace(1.0 / np.sqrt(rho_bar * CL_MAX), float(a.v_max), 10001)
    p = np.asarray(ac.level_power(a, jnp.asarray(grid)))
    assert abs(grid[np.argmin(p)] - bound) < 1e-12


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_drag_and_level_lift_closed_form(dtype):
    rng = np.random.default_rng(1)
    a = loose_aircraft(rho_bar=2.7805, dtype=dtype)
    v = rng.uniform(0.4, 1.0, 50)
    cl = rng.uniform(-0.5, 1.5, 50)
    d = np.asarray(ac.drag(a, jnp.asarray(v, dtype), jnp.asarray(cl, dtype)))
    assert d.dtype == jnp.dtype(dtype)
    np.testing.assert_allclose(d, 2.7805 * v**2 * (CD0 + K_INDUCED * cl**2), rtol=10 * rtol(dtype))
    cl_level = np.asarray(ac.level_lift_coefficient(a, jnp.asarray(v, dtype)))
    np.testing.assert_allclose(cl_level, 1.0 / (2.7805 * v**2), rtol=10 * rtol(dtype))
    # steady level flight: lift equals weight, rho_bar V^2 C_L = 1
    np.testing.assert_allclose(2.7805 * v**2 * cl_level, 1.0, rtol=10 * rtol(dtype))


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_derived_quantities_keep_dtype(default_aircraft, dtype):
    a = _cast(default_aircraft, dtype)
    for value in (ac.v_min(a), ac.v_ref(a), ac.trim_power(a)):
        assert jnp.result_type(value) == jnp.dtype(dtype)
    assert float(ac.trim_power(a)) == pytest.approx(0.038666, abs=5e-7)
    assert float(ac.v_ref(a)) == pytest.approx(0.5581, abs=5e-5)
