"""3-D guidance (issue #14): the 3-D projected power and its closed-form T1/T2, the 3-D
strategies, the glider, the energy-height rate and the settings' bad input.

Expected values come from closed forms derived here (the sign of dI/dgamma in a linear
vertical shear, the steady glide, the energy balance), from autodiff and finite differences
of the same expression, or from the level-flight problem, never from the code's own output.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS
from helpers import assert_refused

import uavwind
from uavwind.guidance import OneStepProblem, get
from uavwind.guidance.base import GuidanceContext
from uavwind.guidance.projected_power import LevelWind, projected_power
from uavwind.guidance.projected_power_3d import derivatives_3d, projected_power_3d
from uavwind.guidance.second_order import derivatives
from uavwind.model.aircraft import drag, reference_flight_path, v_ref
from uavwind.model.dynamics import FlightState
from uavwind.model.sensors import Measurement
from uavwind.simulation.flight import reference_command
from uavwind.wind import WindSample

GLIDER = str(CONFIGS / "glider.toml")


@pytest.fixture(scope="module")
def scaneagle():
    prob = uavwind.problem(str(CONFIGS / "scaneagle.toml"))
    m = prob.model
    return m.aircraft, m.guidance, GuidanceContext(m.aircraft, m.guidance, reference_command(m))


def _random_3d(rng, vertical=True):
    """A measured state and a wind sample with vertical wind, vertical gradients and rates."""
    g = rng.normal(0, 0.4, (3, 3))
    v, r = rng.normal(0, 0.1, 3), rng.normal(0, 0.05, 3)
    if not vertical:
        g[2, :], g[:, 2], v[2], r[2] = 0.0, 0.0, 0.0, 0.0
    state = FlightState(jnp.zeros(3), jnp.asarray(rng.uniform(0.52, 0.95)), jnp.asarray(rng.uniform(-3, 3)),
                        jnp.asarray(rng.uniform(-0.3, 0.3) if vertical else 0.0))
    return state, WindSample(jnp.asarray(v), jnp.asarray(g), jnp.asarray(r))


@pytest.mark.parametrize("energy", [False, True], ids=["power", "energy"])
def test_closed_form_3d_equals_autodiff_and_finite_differences(scaneagle, energy):
    aircraft, params, _ = scaneagle
    dt = params.update_interval
    rng = np.random.default_rng(14 + energy)

    @jax.jit
    def both(d, st, w):
        f = lambda x: projected_power_3d(x, st, w, aircraft, dt, energy)
        so = derivatives_3d(d, st, w, aircraft, dt, energy)
        return so.value, so.gradient, so.hessian, f(d), jax.grad(f)(d), jax.hessian(f)(d)

    for _ in range(8):
        st, w = _random_3d(rng)
        d = jnp.asarray(rng.uniform(-1, 1, 3)) * jnp.stack([params.dv_max, params.dpsi_max, 0.2])
        i, g, h, i_ad, g_ad, h_ad = both(d, st, w)
        assert float(i) == pytest.approx(float(i_ad), rel=1e-14)
        assert np.max(np.abs(g - g_ad)) <= 1e-10 * np.max(np.abs(g_ad))
        assert np.max(np.abs(h - h_ad)) <= 1e-10 * np.max(np.abs(h_ad))
        # Central differences of the plain expression: O(eps^2) truncation, so 1e-6 relative.
        eps = 1e-5
        f = lambda x: float(projected_power_3d(x, st, w, aircraft, dt, energy))
        fd = np.array([(f(d + eps * e) - f(d - eps * e)) / (2 * eps) for e in np.eye(3)])
        np.testing.assert_allclose(g, fd, rtol=0, atol=1e-6 * np.max(np.abs(g)))
        fd2 = np.array([(np.asarray(both(d + eps * e, st, w)[1]) - np.asarray(both(d - eps * e, st, w)[1])) / (2 * eps)
                        for e in np.eye(3)])
        np.testing.assert_allclose(h, fd2, rtol=0, atol=1e-6 * np.max(np.abs(h)))


def test_3d_problem_at_zero_dgamma_is_the_level_problem(scaneagle):
    """Horizontal wind without vertical gradients, gamma0 = dgamma = 0: I, T1 and T2 of the
    3-D problem restricted to (dV, dPsi) are those of the level-flight problem."""
    aircraft, params, _ = scaneagle
    dt = params.update_interval
    rng = np.random.default_rng(7)
    for energy in (False, True):
        for _ in range(6):
            st, w = _random_3d(rng, vertical=False)
            d2 = jnp.asarray(rng.uniform(-1, 1, 2)) * jnp.stack([params.dv_max, params.dpsi_max])
            d3 = jnp.append(d2, 0.0)
            level = LevelWind.of(w)
            so2 = derivatives(d2, st.airspeed, st.heading, level, aircraft, dt)
            so3 = derivatives_3d(d3, st, w, aircraft, dt, energy)
            i2 = projected_power(d2, st.airspeed, st.heading, level, aircraft, dt)
            assert float(so3.value) == pytest.approx(float(i2), rel=1e-13)
            assert float(projected_power_3d(d3, st, w, aircraft, dt, energy)) == pytest.approx(float(i2), rel=1e-13)
            np.testing.assert_allclose(so3.gradient[:2], so2.gradient, rtol=0, atol=1e-12 * np.max(np.abs(so2.gradient)))
            np.testing.assert_allclose(so3.hessian[:2, :2], so2.hessian, rtol=0, atol=1e-12 * np.max(np.abs(so2.hessian)))


def _shear_measurement(beta, heading):
    """Level flight at V = 0.6 in the linear vertical shear W_x = beta h (normalized), at h = 0."""
    g = jnp.zeros((3, 3)).at[0, 2].set(beta)
    state = FlightState(jnp.zeros(3), jnp.asarray(0.6), jnp.asarray(heading), jnp.asarray(0.0))
    return Measurement(state, WindSample(jnp.zeros(3), g, jnp.zeros(3)))


@pytest.mark.parametrize("objective, beta, heading, climbs", [
    ("energy", 0.2, -np.pi / 2, True),    # into the wind (the wind blows toward +x): climb
    ("energy", 0.2, np.pi / 2, False),    # out of it: dive
    ("power", 0.2, -np.pi / 2, False),    # the paper's I: its V sin(gamma) wins while beta V < 1
    ("power", 3.0, -np.pi / 2, True),     # ... and loses where beta V > 1
])
def test_optimal_dgamma_in_linear_vertical_shear_has_the_closed_form_sign(scaneagle, objective, beta, heading, climbs):
    """In W_x = beta h, level, at delta = 0: the wind rate is R = (beta V sin g, 0, 0), so
    W_V' = beta V sin g cos g sin psi and W_h1 = 0, and dI/dgamma = V + beta V^2 sin psi
    (the paper's I), dJ/dgamma = beta V^2 sin psi (energy-corrected).  The closed-form T1 has
    that value, and exact_3d's step has the sign of -dI/dgamma."""
    aircraft, params, context = scaneagle
    meas = _shear_measurement(beta, heading)
    v, s = 0.6, np.sin(heading)
    expected = beta * v**2 * s + (v if objective == "power" else 0.0)
    so = derivatives_3d(jnp.zeros(3), meas.state, meas.wind, aircraft, params.update_interval, objective == "energy")
    assert float(so.gradient[2]) == pytest.approx(expected, rel=1e-12)
    assert (expected < 0) == climbs
    strategy = dataclasses.replace(get("exact_3d"), objective=objective)
    command, _, _ = jax.jit(lambda m: strategy.update(m, (), context))(meas)
    assert (float(command.flight_path) > 0) == climbs and abs(float(command.flight_path)) > 0.5 * float(params.dgamma_max)


def test_altitude_band_bounds_the_flight_path_step(scaneagle):
    """At the band's top (h = band high, level, calm air) no 3-D problem allows a climb, and at
    its bottom none a descent: the band is a bound of the problem, not a clip afterwards."""
    aircraft, params, context = scaneagle
    lo, hi = (float(x) for x in params.altitude_band)
    calm = WindSample(jnp.zeros(3), jnp.zeros((3, 3)), jnp.zeros(3))
    for h, allowed_sign in ((hi, -1), (lo, +1)):
        state = FlightState(jnp.zeros(3).at[2].set(h), jnp.asarray(0.6), jnp.asarray(0.3), jnp.asarray(0.0))
        prob = OneStepProblem(Measurement(state, calm), context, (0, 1, 2))
        bound = prob.upper[2] if allowed_sign < 0 else prob.lower[2]
        assert abs(float(bound)) < 1e-12
    state = FlightState(jnp.zeros(3), jnp.asarray(0.6), jnp.asarray(0.3), jnp.asarray(0.0))
    prob = OneStepProblem(Measurement(state, calm), context, (0, 1, 2))
    assert float(prob.upper[2]) == pytest.approx(float(params.dgamma_max)) and float(prob.lower[2]) == pytest.approx(-float(params.dgamma_max))


def test_reference_glide_is_the_steady_glide():
    """P_max = 0: sin gamma_ref solves V' = 0 with C_L = cos(gamma)/(rho_bar V^2) at V_ref; a
    powered aircraft that can hold level flight keeps gamma_ref = 0 exactly."""
    ac = uavwind.problem(GLIDER).model.aircraft
    v, gamma = v_ref(ac), reference_flight_path(ac)
    cl = jnp.cos(gamma) / (ac.rho_bar * v**2)
    assert float(gamma) < 0
    assert float(-drag(ac, v, cl) - jnp.sin(gamma)) == pytest.approx(0.0, abs=1e-15)
    assert float(reference_flight_path(uavwind.problem(str(CONFIGS / "scaneagle.toml")).model.aircraft)) == 0.0


def test_glider_energy_rate_closes_the_balance_and_is_the_drag_work_in_calm_air(sim):
    """No wind, no power: e' = -V D, so the energy-height rate is the drag work's; in the
    shear the integral of the rate equals the change of V^2/2 + h (RK4 of the same stages)."""
    calm = sim(GLIDER, {"simulation.duration_s": 40.0, "wind.boundary_layer.shear_per_s": 0.0,
                        "simulation.initial_airspeed_offset_fts": 5.0})
    t_f = 40.0 / calm.config["aircraft"]["v_max_fts"] * 32.174  # normalized duration
    scale = calm.config["aircraft"]["v_max_fts"]
    assert calm.energy_rate_fts == pytest.approx(-calm.work["drag"] / t_f * scale, rel=1e-12)
    for result in (calm, sim(GLIDER, {"simulation.duration_s": 40.0, "guidance.strategy": "exact_3d"})):
        fs, v0 = result.final_state, v_ref(uavwind.problem(GLIDER).model.aircraft) * scale
        v0 = v0 + result.config["simulation"]["initial_airspeed_offset_fts"]
        change = (fs["h_ft"] + (fs["airspeed_fts"] ** 2 - float(v0) ** 2) / (2 * 32.174)) / 40.0  # ft/s of energy height
        assert result.energy_rate_fts == pytest.approx(change, rel=1e-6)


def test_glider_reference_sinks_at_the_closed_form_minimum_sink(sim):
    """Started on its steady glide in still air, the reference's energy-height rate is
    -V D(V_ref, C_L = cos(gamma_ref)/(rho_bar V_ref^2)) (normalized x V_n), the closed form of
    the minimum-sink glide, and its altitude falls at V_ref sin(gamma_ref)."""
    r = sim(GLIDER, {"simulation.duration_s": 40.0, "wind.boundary_layer.shear_per_s": 0.0})
    ac = uavwind.problem(GLIDER).model.aircraft
    v, gamma = float(v_ref(ac)), float(reference_flight_path(ac))
    cl = np.cos(gamma) / (float(ac.rho_bar) * v**2)
    v_n = r.config["aircraft"]["v_max_fts"]
    assert r.energy_rate_fts == pytest.approx(-v * float(drag(ac, v, cl)) * v_n, rel=1e-9)
    assert r.final_state["h_ft"] / 40.0 == pytest.approx(v * np.sin(gamma) * v_n, rel=1e-9)


def test_unpowered_aircraft_holds_its_airspeed_command(sim):
    """Started 5 ft/s above V_ref in calm air, the glider's reference returns to V_ref (the
    flight-path channel tracks the airspeed); at a fixed gamma it would not (below the
    minimum-drag speed the glide is speed-unstable)."""
    r = sim(GLIDER, {"simulation.duration_s": 40.0, "wind.boundary_layer.shear_per_s": 0.0,
                     "simulation.initial_airspeed_offset_fts": 5.0})
    target = float(v_ref(uavwind.problem(GLIDER).model.aircraft)) * r.config["aircraft"]["v_max_fts"]
    assert abs(r.final_state["airspeed_fts"] - target) < 0.05


def test_level_strategies_ignore_the_3d_settings(sim):
    """The 2-D strategies pose the level-flight problem: dgamma_max, the altitude band and the
    objective change nothing of their flights, bit for bit."""
    base = {"simulation.duration_s": 40.0, "guidance.strategy": "airspeed+heading"}
    a = sim(str(CONFIGS / "quick.toml"), base)
    b = sim(str(CONFIGS / "quick.toml"), {**base, "guidance.dgamma_max_deg": 1.0, "guidance.altitude_band_ft": [-5.0, 5.0],
                                          "guidance.airspeed+heading.objective": "energy"})
    assert a.mean_power == b.mean_power and a.final_state == b.final_state


@pytest.mark.parametrize("override, key", [
    ({"guidance.dgamma_max_deg": -1.0}, "dgamma_max_deg"),
    ({"guidance.altitude_band_ft": [10.0, 100.0]}, "altitude_band_ft"),
    ({"guidance.strategy": "exact_3d", "simulation.flight": "level"}, "flight"),
    ({"guidance.safeguarded_3d.objective": "thrust", "guidance.strategy": "safeguarded_3d"}, "objective"),
])
def test_bad_3d_settings_exit_2(override, key, capsys):
    assert_refused(CONFIGS / "scaneagle.toml", override, key, capsys)


def test_a_glider_flight_reports_its_energy_height_rate_not_a_power_comparison(sim):
    r = sim(GLIDER, {"simulation.duration_s": 40.0, "wind.boundary_layer.shear_per_s": 0.0})
    assert r.unpowered and r.mean_power == 0.0
    text = r.summary()
    assert "unpowered" in text and "against the no-wind trim power" not in text and "energy-height rate" in text
    assert "energy_rate_fts=" in repr(r) and "mean_power=" not in repr(r)
    powered = sim("nowind.toml", {"simulation.duration_s": 40.0})
    assert not powered.unpowered and "against the no-wind trim power" in powered.summary()


def test_a_glider_sweeps_mean_power_benefits_are_empty_and_its_figure_says_why():
    """Whatever the flights' numbers (a fake flight source: nothing is flown), the mean-power
    benefit of an unpowered aircraft is missing against both references, the energy-corrected
    one is not, and the figure's mean-power panel says why."""
    from helpers import fake_dataset
    from uavwind.results import metrics, plots

    ds = fake_dataset(GLIDER, {"sweep.seeds": 2, "sweep.headings_deg": [0.0, 90.0],
                               "sweep.axes.wind.boundary_layer.shear_per_s": [0.02, 0.06]})
    assert ds.attrs["unpowered"] == 1
    table = metrics.summary_table(ds)
    power, corrected = table[table.measure == "mean_power"], table[table.measure == "energy_corrected_power"]
    assert set(power.reference) == {"in_wind", "no_wind"} and power.benefit_pct.isna().all()
    assert corrected.benefit_pct.notna().all()
    fig = plots.benefit_plot(ds)
    notes = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("unpowered" in n and "energy-height rate" in n for n in notes)
