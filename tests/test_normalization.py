"""Normalization (NOTES section 1) and the normalized problem built from the default config."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import G_FTS2, V_N_FTS, WEIGHT_LB, WING_AREA_FT2, isa_density_si

from uavwind.model.normalization import Scales, isa_density

SC = Scales(speed_fts=V_N_FTS, weight_lb=WEIGHT_LB)


def test_isa_density_at_15000_ft():
    # NOTES 2: 1.4962e-3 slug/ft^3 at 15,000 ft (ISA, geopotential altitude).
    rho = isa_density(15000.0)
    assert rho == pytest.approx(1.4962e-3, abs=5e-8)
    assert rho == pytest.approx(isa_density_si(15000.0), rel=1e-5)


@pytest.mark.parametrize("altitude_ft", [0.0, 5000.0, 20000.0, 36000.0])
def test_isa_density_other_altitudes(altitude_ft):
    assert isa_density(altitude_ft) == pytest.approx(isa_density_si(altitude_ft), rel=1e-5)


def test_isa_density_sea_level():
    assert isa_density(0.0) == pytest.approx(0.0023769, rel=1e-4)


def test_rho_bar_from_isa():
    rho_bar = SC.density(isa_density(15000.0), WING_AREA_FT2)
    independent = isa_density_si(15000.0) * WING_AREA_FT2 * V_N_FTS**2 / (2 * WEIGHT_LB)
    assert rho_bar == pytest.approx(independent, rel=1e-5)
    # NOTES 2 (derived from the rounded density): 2.7805, one unit of the last digit
    assert rho_bar == pytest.approx(2.7805, abs=1e-4)


def test_time_and_length_scales():
    # NOTES 1: V_n/g = 4.1804 s, V_n^2/g = 562.26 ft.
    assert SC.time_s == pytest.approx(4.1804, abs=5e-5)
    assert SC.length_ft == pytest.approx(562.26, abs=5e-3)
    assert SC.time_s == pytest.approx(V_N_FTS / G_FTS2, rel=1e-15)
    assert SC.length_ft == pytest.approx(V_N_FTS**2 / G_FTS2, rel=1e-15)
    assert SC.power_ft_lbf_s == pytest.approx(WEIGHT_LB * V_N_FTS, rel=1e-15)


def test_gradient_normalization_notes_example():
    # NOTES 6: a = 0.02 normalized is 4.784e-3 1/s.
    assert 0.02 / SC.time_s == pytest.approx(4.784e-3, abs=5e-7)
    assert SC.per_time(4.784e-3) == pytest.approx(0.02, rel=1e-4)  # 4.784e-3 has 4 digits


def test_rates_and_frequency():
    # per normalized time: multiply 1/s by V_n/g; W' / g; omega V_n^2 / g.
    assert SC.per_time(0.3) == pytest.approx(0.3 * V_N_FTS / G_FTS2, rel=1e-15)
    assert SC.acceleration(G_FTS2) == pytest.approx(1.0, rel=1e-15)
    assert SC.frequency(0.05) == pytest.approx(0.05 * V_N_FTS**2 / G_FTS2, rel=1e-15)
    assert SC.frequency(0.05) == pytest.approx(28.113, abs=1e-3)


def test_power_to_hp():
    # NOTES 2: P_max = 0.10 is about 1.1 hp of thrust power.
    assert SC.to_hp(0.10) == pytest.approx(0.10 * WEIGHT_LB * V_N_FTS / 550.0, rel=1e-15)
    assert SC.to_hp(0.10) == pytest.approx(1.1, abs=0.05)


@pytest.mark.parametrize(
    "forward, back",
    [("time", "to_seconds"), ("length", "to_feet"), ("speed", "to_fts")],
)
def test_round_trips(forward, back):
    rng = np.random.default_rng(0)
    x = rng.uniform(-1e4, 1e4, 100)
    there = getattr(SC, forward)(x)
    np.testing.assert_allclose(getattr(SC, back)(there), x, rtol=1e-14, atol=0)
    # and the other way round
    np.testing.assert_allclose(getattr(SC, forward)(getattr(SC, back)(x)), x, rtol=1e-14, atol=0)


def test_known_conversions():
    assert SC.time(4.1804) == pytest.approx(1.0, abs=2e-5)
    assert SC.length(562.26) == pytest.approx(1.0, abs=2e-5)
    assert SC.speed(134.5) == 1.0
    assert SC.speed(75.1) == pytest.approx(0.5584, abs=1e-4)


def test_normalized_problem_parameters(default_problem):
    """The normalized aircraft/guidance/schedule of the default config (NOTES 2, 4.i)."""
    p = default_problem
    a = p.model.aircraft
    t_s = V_N_FTS / G_FTS2
    assert float(a.v_max) == 1.0
    assert float(a.power_max) == pytest.approx(0.10)
    assert float(a.bank_max) == pytest.approx(math.radians(30.0), rel=1e-15)
    # NOTES 4.i: rates from the dimensional figures (not the paper's 6.216 s unit)
    assert float(a.power_rate) == pytest.approx(1.0 * 0.10 * t_s, rel=1e-14)
    assert float(a.cl_rate) == pytest.approx(0.3 * t_s, rel=1e-14)
    assert float(a.bank_rate) == pytest.approx(math.radians(10.0) * t_s, rel=1e-14)
    g = p.model.guidance
    assert float(g.update_interval) == pytest.approx(4.0 / t_s, rel=1e-14)
    assert float(g.dv_max) == pytest.approx(5.0 / V_N_FTS, rel=1e-14)
    assert float(g.dpsi_max) == pytest.approx(math.radians(30.0), rel=1e-14)
    assert tuple(float(x) for x in p.model.gains) == (2.0, 2.0, 2.0)
    s = p.schedule
    assert s.dt == pytest.approx(0.02 / t_s, rel=1e-14)
    assert s.steps_per_update == 200
    assert s.updates == 300
    assert s.duration == pytest.approx(1200.0 / t_s, rel=1e-12)


def test_normalized_shear_wind(CONFIGS):
    from uavwind import api

    w = api.problem(str(CONFIGS / "shear.toml")).model.wind
    grad = np.array(w.gradient)
    assert grad[0, 1] == pytest.approx(0.02, rel=1e-4)
    grad[0, 1] = 0.0
    assert np.all(grad == 0.0)
    assert np.all(np.asarray(w.velocity) == 0.0) and np.all(np.asarray(w.rate) == 0.0)


def test_normalized_linear_wind_units(CONFIGS):
    from uavwind import api

    w = api.problem(
        str(CONFIGS / "shear.toml"),
        wind__linear={"velocity_fts": [13.45, -26.9, 0.0], "rate_fts2": [32.174, 0.0, -16.087]},
    ).model.wind
    np.testing.assert_allclose(np.asarray(w.velocity), [0.1, -0.2, 0.0], rtol=1e-14)
    np.testing.assert_allclose(np.asarray(w.rate), [1.0, 0.0, -0.5], rtol=1e-14)


def test_normalized_sinusoidal_spec(CONFIGS):
    from uavwind import api

    spec = api.problem(str(CONFIGS / "scaneagle.toml"), {"wind.sinusoidal.phase_rate_rad_per_s": 0.5}).model.wind
    assert float(spec.frequency) == pytest.approx(0.05 * V_N_FTS**2 / G_FTS2, rel=1e-14)
    assert float(spec.mean_speed_low) == pytest.approx(10.0 / V_N_FTS, rel=1e-14)
    assert float(spec.mean_speed_high) == pytest.approx(30.0 / V_N_FTS, rel=1e-14)
    assert float(spec.eps_psi) == pytest.approx(math.radians(20.0), rel=1e-14)
    assert float(spec.eps_m) == pytest.approx(0.3)
    assert float(spec.phase_rate) == pytest.approx(0.5 * V_N_FTS / G_FTS2, rel=1e-14)


def test_initial_state(CONFIGS):
    from uavwind import api
    from uavwind.model.aircraft import v_ref

    p = api.problem(str(CONFIGS / "nowind.toml"), simulation={"heading_deg": 135.0, "initial_airspeed_offset_fts": 3.0})
    s = p.model.initial
    assert float(s.heading) == pytest.approx(math.radians(135.0), rel=1e-15)
    assert float(s.airspeed) == pytest.approx(float(v_ref(p.model.aircraft)) + 3.0 / V_N_FTS, rel=1e-15)
    assert np.all(np.asarray(s.position) == 0.0) and float(s.flight_path) == 0.0
