"""Closed-loop flights: the checks of NOTES section 6, the energy balance, dtype agreement and
the handling of non-finite flights."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    CD0,
    G_FTS2,
    K_INDUCED,
    V_N_FTS,
    bang_strategy,
    closed_form_level_power,
    closed_form_v_ref,
    run_cached,
    simulate_cached,
)

from uavwind import api
from uavwind.model.aircraft import trim_power
from uavwind.results import simulation as simulation_result
from uavwind.simulation import flight
from uavwind.wind import LinearWind

T_SCALE_S = V_N_FTS / G_FTS2
SHORT = {"simulation.duration_s": 100.0}


@pytest.fixture(scope="module")
def rho_bar(default_problem):
    return float(default_problem.model.aircraft.rho_bar)


@pytest.fixture(scope="module")
def p0(rho_bar):
    """Trim power from the closed form of NOTES 2 (not the package's function)."""
    return closed_form_level_power(rho_bar, closed_form_v_ref(rho_bar))


def _no_limits(result):
    h = result.health
    return (
        h["nonfinite_steps"] == 0
        and all(v == 0.0 for v in h["bound_fraction"].values())
        and all(v == 0.0 for v in h["rate_fraction"].values())
    )


# ---------------------------------------------------------------- NOTES 6: trim, uniform, shear


def test_no_wind_mean_power_is_trim_power(default_problem, p0):
    r = simulate_cached("nowind.toml", SHORT)
    assert _no_limits(r)
    trim = float(trim_power(default_problem.model.aircraft))
    assert r.mean_power == pytest.approx(trim, rel=1e-9)
    assert r.mean_power == pytest.approx(p0, rel=1e-9)
    assert abs(r.mean_power - 0.038666) <= 5e-7  # NOTES 2, printed digits
    assert r.trim_power == pytest.approx(p0, rel=1e-12)
    # reported in hp: P m g V_n / 550
    assert r.mean_power_hp == pytest.approx(r.mean_power * 44.0 * V_N_FTS / 550.0, rel=1e-12)
    # straight and level at V_ref due north for 100 s
    fs = r.final_state
    v_ref_fts = closed_form_v_ref(float(default_problem.model.aircraft.rho_bar)) * V_N_FTS
    assert fs["airspeed_fts"] == pytest.approx(v_ref_fts, rel=1e-12)
    assert fs["y_ft"] == pytest.approx(v_ref_fts * 100.0, rel=1e-10)
    assert abs(fs["x_ft"]) < 1e-9 and abs(fs["h_ft"]) < 1e-9


UNIFORM_WINDS = [[0.0, 20.0, 0.0], [-15.0, 10.0, 0.0], [12.0, -9.0, 4.0]]
HEADINGS = [0.0, 90.0, 200.0, 315.0]


@pytest.mark.parametrize("velocity", UNIFORM_WINDS, ids=["north20", "northwest", "southeast-up"])
def test_uniform_wind_changes_nothing(velocity, p0, rho_bar):
    """NOTES 6: power is the no-wind trim power at every heading; the ground track is the air
    track plus W t."""
    v_ref_fts = closed_form_v_ref(rho_bar) * V_N_FTS
    powers = []
    for heading in HEADINGS:
        r = simulate_cached(
            "scaneagle.toml",
            {**SHORT, "wind.model": "uniform", "wind.uniform.velocity_fts": velocity, "simulation.heading_deg": heading},
        )
        assert _no_limits(r)
        assert r.mean_power == pytest.approx(p0, rel=1e-9)
        powers.append(r.mean_power)
        psi = math.radians(heading)
        fs = r.final_state
        expected = np.array([v_ref_fts * math.sin(psi) + velocity[0], v_ref_fts * math.cos(psi) + velocity[1], velocity[2]]) * 100.0
        np.testing.assert_allclose([fs["x_ft"], fs["y_ft"], fs["h_ft"]], expected, rtol=1e-10, atol=1e-7)
        assert fs["airspeed_fts"] == pytest.approx(v_ref_fts, rel=1e-12)
        assert fs["heading_deg"] == pytest.approx(heading, abs=1e-10)
    assert max(powers) - min(powers) <= 1e-9 * p0  # heading-independent


def _shear_steady_power(rho_bar, a, psi):
    """Exact steady state of the reference flight in W_x = a y.

    Along the path W_x' = a y' = a V cos(Psi), so W_V' = a V sin cos and the heading channel
    must cancel W_Psi' = a V cos^2(Psi) with a bank: rho_bar V C_L sin(mu) = W_Psi'/V while
    rho_bar V C_L cos(mu) = 1/V, hence C_L = sqrt(1 + W_Psi'^2) / (rho_bar V^2).
    """
    v = closed_form_v_ref(rho_bar)
    w_psi = a * v * math.cos(psi) ** 2
    cl = math.sqrt(1.0 + w_psi**2) / (rho_bar * v**2)
    return v * (rho_bar * v**2 * (CD0 + K_INDUCED * cl**2) + a * v * math.sin(psi) * math.cos(psi))


@pytest.mark.parametrize("heading, notes_value", [(135.0, 0.035552), (45.0, 0.041781)])
def test_linear_shear_power(heading, notes_value, p0, rho_bar):
    """NOTES 6: P = P_0 + a V_ref^2 sin(Psi) cos(Psi), a = 0.02: 0.035552 at 135, 0.041781 at 45."""
    r = simulate_cached("shear.toml", {"simulation.heading_deg": heading})  # 1200 s, as the CLI test
    assert _no_limits(r)
    psi = math.radians(heading)
    v_ref = closed_form_v_ref(rho_bar)
    notes_formula = p0 + 0.02 * v_ref**2 * math.sin(psi) * math.cos(psi)
    # NOTES' first-order formula omits the small bank that holds the heading (see below)
    assert r.mean_power == pytest.approx(notes_formula, abs=1e-5)
    assert r.mean_power == pytest.approx(notes_value, abs=1e-5)
    # the exact steady state, with a = 4.784e-3 1/s * V_n/g as configured
    a = 4.784e-3 * T_SCALE_S
    assert r.mean_power == pytest.approx(_shear_steady_power(rho_bar, a, psi), rel=1e-9)


def test_shear_favours_135_over_45(p0):
    low = simulate_cached("shear.toml", {"simulation.heading_deg": 135.0}).mean_power
    high = simulate_cached("shear.toml", {"simulation.heading_deg": 45.0}).mean_power
    assert low < p0 < high
    # symmetric about P_0 up to the (equal) heading-hold bank cost at both headings
    assert (high - p0) == pytest.approx(p0 - low, rel=1e-3)


# ---------------------------------------------------------------- the paper's level-flight model

LEVEL = {"simulation.flight": "level"}


def test_level_flight_shear_power(rho_bar):
    """NOTES 6 holds in the level-flight model too: the exact steady state in W_x = a y."""
    r = simulate_cached("shear.toml", {**LEVEL, "simulation.heading_deg": 135.0})
    assert _no_limits(r)
    a = 4.784e-3 * T_SCALE_S
    assert r.mean_power == pytest.approx(_shear_steady_power(rho_bar, a, math.radians(135.0)), rel=1e-9)


def test_level_flight_holds_altitude_while_limits_act(rho_bar):
    """With every limit acting (where the 3-D model climbs and sinks), the level model keeps
    gamma = 0 and h = 0 exactly, and the energy balance closes without a climb term."""
    prob, summary, rec = run_cached(bang_strategy, "nowind.toml", {**LEVEL, "simulation.duration_s": 100.0}, record=True)
    assert prob.components.flight == "level"
    assert np.all(np.asarray(summary.health.bound_steps) > 0)
    assert np.all(np.asarray(rec.flight.flight_path) == 0.0)
    assert np.all(np.asarray(rec.flight.position[:, 2]) == 0.0) and float(summary.final.position[2]) == 0.0
    w = summary.work
    assert float(w.climb) == 0.0
    v_f = float(summary.final.airspeed)
    rhs = float(w.drag) + float(w.wind) + 0.5 * (v_f**2 - closed_form_v_ref(rho_bar) ** 2)
    assert (float(w.power) - rhs) / float(w.power) == pytest.approx(0.0, abs=1e-8)
    # the same commands in the 3-D model do change the altitude (so the check above means something)
    _, summary_3d = run_cached(bang_strategy, "nowind.toml", {"simulation.duration_s": 100.0})
    assert abs(float(summary_3d.final.position[2])) > 1e-3


# ---------------------------------------------------------------- the flight envelope


def test_envelope_counters_count_the_recorded_steps():
    """Each envelope counter equals the count recomputed from the recorded trajectory (state
    and applied controls at each step's start), with limits tight enough that all three act."""
    tight = {"simulation.duration_s": 100.0, "aircraft.load_factor_max": 1.02, "simulation.envelope_altitude_ft": 2.0,
             "aircraft.v_max_fts": 134.5}
    prob, summary, rec = run_cached(bang_strategy, "nowind.toml", tight, record=True)
    rho_bar = float(prob.model.aircraft.rho_bar)
    v = np.asarray(rec.flight.airspeed)
    h_ft = np.asarray(rec.flight.position[:, 2]) * V_N_FTS**2 / G_FTS2
    n = rho_bar * v**2 * np.abs(np.asarray(rec.controls.lift_coefficient))
    health = summary.health
    expected = {"load_factor_steps": int((n > 1.02).sum()), "altitude_band_steps": int((np.abs(h_ft) > 2.0).sum()),
                "above_vmax_steps": int((v > 1.0).sum())}
    assert expected["load_factor_steps"] > 0 and expected["altitude_band_steps"] > 0
    for name, count in expected.items():
        assert int(getattr(health, name)) == count, name
    assert bool(health.outside_envelope) == any(expected.values())


def test_trim_flight_is_inside_the_envelope():
    r = simulate_cached("nowind.toml", SHORT)
    h = r.health
    assert not h["outside_envelope"]
    assert h["above_vmax_fraction"] == h["altitude_band_fraction"] == h["load_factor_fraction"] == 0.0
    assert "WARNING" not in r.summary()



def test_a_huge_final_state_prints_in_exponent_form_not_hundreds_of_digits():
    """A uniform wind of 1e300 ft/s carried the aircraft 4e301 ft: printed as such."""
    r = simulate_cached("nowind.toml", SHORT)
    far = dataclasses.replace(r, final_state={**r.final_state, "x_ft": 4e301, "y_ft": -1e12, "airspeed_fts": 3e200})
    line = next(l for l in far.summary().splitlines() if l.startswith("final airspeed"))
    assert "position (4.000e+301, -1.000e+12, " in line and "3.000e+200 ft/s" in line and len(line) < 120, line
    line = next(l for l in r.summary().splitlines() if l.startswith("final airspeed"))
    assert re.search(r"position \(-?\d+, -?\d+, -?\d+\) ft", line), line  # ordinary ones as before, in whole feet

def test_absurd_gradient_is_flagged_not_reported_as_a_saving():
    """A 50 1/s linear gradient drives the aircraft far beyond V_max and the altitude band:
    the summary says so instead of presenting the power as a saving."""
    gradient = [[0.0, 50.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    r = simulate_cached("shear.toml", {"simulation.duration_s": 40.0, "wind.linear.gradient_per_s": gradient})
    h = r.health
    assert h["outside_envelope"]
    assert h["above_vmax_fraction"] > 0 or h["altitude_band_fraction"] > 0
    text = r.summary()
    assert "WARNING: outside the flight envelope" in text
    assert ("above V_max" in text) == (h["above_vmax_fraction"] > 0)


# ---------------------------------------------------------------- energy balance


def _energy_residual(result, v0):
    w = result.work
    v_f = result.final_state["airspeed_fts"] / V_N_FTS
    rhs = w["drag"] + w["wind"] + w["climb"] + 0.5 * (v_f**2 - v0**2)
    return (w["power"] - rhs) / w["power"]


GUSTY = {
    "simulation.duration_s": 200.0,
    "wind.model": "sinusoidal",
    "wind.sinusoidal.frequency_rad_per_ft": 0.002,
}


def test_energy_balance_in_gusty_sinusoidal_wind(rho_bar):
    """int P dt = int V D + int V W_V' + int V sin(gamma) + (V_f^2 - V_0^2)/2 (normalized)."""
    r = simulate_cached("scaneagle.toml", GUSTY)
    assert r.valid
    w = r.work
    # the wind term is not negligible, so the balance tests the wind accounting
    assert abs(w["wind"]) > 1e-3 * w["power"]
    assert abs(_energy_residual(r, closed_form_v_ref(rho_bar))) <= 1e-8


def test_energy_balance_with_limits_active(rho_bar):
    """The same identity while bounds and rate limits act (custom bang-bang strategy)."""
    prob, summary, _ = run_cached(bang_strategy, "nowind.toml", {"simulation.duration_s": 100.0}, record=True)
    assert np.all(np.asarray(summary.health.rate_steps) > 0)
    w = summary.work
    v_f = float(summary.final.airspeed)
    rhs = float(w.drag) + float(w.wind) + float(w.climb) + 0.5 * (v_f**2 - closed_form_v_ref(rho_bar) ** 2)
    assert float(w.climb) != 0.0
    assert (float(w.power) - rhs) / float(w.power) == pytest.approx(0.0, abs=1e-8)


def test_mean_power_is_work_over_duration():
    r = simulate_cached("scaneagle.toml", GUSTY)
    assert r.mean_power == pytest.approx(r.work["power"] / (200.0 / T_SCALE_S), rel=1e-14)


def test_seeds_are_distinct_and_reproducible():
    a = simulate_cached("scaneagle.toml", GUSTY, seed_index=0)
    b = simulate_cached("scaneagle.toml", GUSTY, seed_index=1)
    again = api.simulate(str(_cfg("scaneagle.toml")), GUSTY, seed_index=1)  # not from the cache
    assert a.mean_power != b.mean_power
    assert again.mean_power == b.mean_power  # deterministic


# ---------------------------------------------------------------- float32 against float64

FLOAT32_STALL = (
    "known float32 limitation: the float32 airspeed stalls ~3e-6 (4e-4 ft/s) short of the "
    "command, where the RK4 increment dt*K_V*(V - V_c) is below half an ulp of V; the "
    "work integrals are float64, so the mean power still agrees with float64 to 1e-4"
)


@pytest.mark.parametrize("duration", [100.0, 1200.0])
def test_float32_matches_float64_mean_power_calm(duration):
    ov = {"simulation.duration_s": duration, "simulation.initial_airspeed_offset_fts": 3.0}
    r64 = simulate_cached("nowind.toml", {**ov, "simulation.dtype": "float64"})
    r32 = simulate_cached("nowind.toml", {**ov, "simulation.dtype": "float32"})
    assert r32.valid and r64.valid
    assert r32.config["simulation"]["dtype"] == "float32"
    assert r32.mean_power == pytest.approx(r64.mean_power, rel=1e-4)


def test_float32_mean_of_constant_trim_power():
    """Trim flight: the applied power is the constant trim power every step, so its mean must
    equal it to float32 round-off (1e-5), whatever the duration."""
    r32 = simulate_cached("nowind.toml", {"simulation.duration_s": 1200.0, "simulation.dtype": "float32"})
    p32 = api.problem(str(_cfg("nowind.toml")), {"simulation.dtype": "float32"}).model.aircraft
    assert r32.mean_power == pytest.approx(float(trim_power(p32)), rel=1e-5)


@pytest.mark.xfail(strict=True, raises=AssertionError, reason=FLOAT32_STALL)
def test_float32_airspeed_settles_on_command(rho_bar):
    """After 100 s (48 time constants) the airspeed must equal V_ref to float32 round-off of V."""
    r32 = simulate_cached(
        "nowind.toml", {"simulation.duration_s": 100.0, "simulation.initial_airspeed_offset_fts": 3.0, "simulation.dtype": "float32"}
    )
    v = r32.final_state["airspeed_fts"] / V_N_FTS
    assert v == pytest.approx(closed_form_v_ref(rho_bar), rel=1e-6)


def test_float32_run_is_float32():
    r32 = simulate_cached(
        "nowind.toml", {"simulation.duration_s": 100.0, "simulation.initial_airspeed_offset_fts": 3.0, "simulation.dtype": "float32"}
    )
    prob = api.problem(str(_cfg("nowind.toml")), {"simulation.dtype": "float32"})
    floating = [leaf for leaf in jax.tree_util.tree_leaves(prob.model) if jnp.issubdtype(jnp.result_type(leaf), jnp.floating)]
    assert len(floating) > 20
    for leaf in floating:
        assert jnp.result_type(leaf) == jnp.float32
    # and it still is a sensible flight: a 3 ft/s excess costs less power than trim early on
    assert r32.valid and r32.mean_power < r32.trim_power


def _cfg(name):
    from conftest import CONFIGS

    return CONFIGS / name


# ---------------------------------------------------------------- non-finite flights

ABSURD_RATE = {**SHORT, "wind.linear.rate_fts2": [1e6, 0.0, 0.0]}


def test_nonfinite_flight_reports_no_mean_power():
    """A validated config whose wind accelerates at 1e6 ft/s^2: the flight blows up."""
    r = simulate_cached("shear.toml", ABSURD_RATE)
    assert r.health["nonfinite_steps"] > 0
    assert r.mean_power is None and r.mean_power_hp is None
    assert not r.valid
    assert "NON-FINITE" in r.summary()
    assert json.loads(r.to_json())["mean_power"] is None


def test_nonfinite_flight_is_counted_and_has_no_mean():
    prob = api.problem(str(_cfg("shear.toml")), ABSURD_RATE)
    s = flight.run_compiled(prob.model, jax.random.key(0), prob.components, prob.schedule, False)
    assert 0 < int(s.health.nonfinite_steps) < prob.schedule.steps  # finite at first, then not
    assert np.isnan(float(s.mean_power)) and np.isnan(float(s.energy_corrected_power))


def test_nan_wind_gives_nan_mean_power():
    """A hand-built model with a NaN in the wind: every step is non-finite, no mean power."""
    prob = api.problem(str(_cfg("shear.toml")), SHORT)
    nan_wind = LinearWind(jnp.asarray([jnp.nan, 0.0, 0.0]), prob.model.wind.gradient, prob.model.wind.rate)
    model = prob.model._replace(wind=nan_wind)
    s = flight.run_compiled(model, jax.random.key(0), prob.components, prob.schedule, False)
    # the initial state is finite; every step after the first starts non-finite
    assert int(s.health.nonfinite_steps) == prob.schedule.steps - 1
    assert np.isnan(float(s.mean_power))
    res = simulation_result.flight_result(prob, s, None)
    assert res.mean_power is None and not res.valid


def test_reference_command_is_v_ref_initial_heading_level(default_problem, rho_bar):
    model = default_problem.model._replace(initial=default_problem.model.initial._replace(heading=jnp.asarray(1.25)))
    cmd = flight.reference_command(model)
    assert float(cmd.airspeed) == pytest.approx(closed_form_v_ref(rho_bar), rel=1e-14)
    assert float(cmd.heading) == 1.25 and float(cmd.flight_path) == 0.0
