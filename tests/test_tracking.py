"""Feedback-linearization tracking: the first-order laws, angle wrapping, bounds and rate limits."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    DTYPES,
    CONFIGS,
    G_FTS2,
    GAMMA_STEP,
    HEADING_STEP,
    V_N_FTS,
    assert_close_scaled,
    bang_strategy,
    closed_form_v_ref,
    loose_aircraft,
    random_linear_wind,
    rtol,
    run_cached,
    simulate_cached,
    step_strategy,
)

from uavwind import wind
from uavwind.model.aircraft import Aircraft
from uavwind.model.dynamics import (
    Controls,
    FlightState,
    derivatives,
    rk4_step,
    wind_rates,
)
from uavwind.model.tracking import Command, TrackingGains, controls, wrap_angle

T_SCALE_S = V_N_FTS / G_FTS2  # NOTES 1: V_n / g
K = 2.0  # NOTES 2: K_V = K_Psi = K_gamma = 2 per normalized time


def _wrap_ref(x):
    """Reference wrap to (-pi, pi] in numpy."""
    y = np.mod(x + np.pi, 2 * np.pi) - np.pi
    return np.where(y == -np.pi, np.pi, y)


# ---------------------------------------------------------------- the laws, evaluated directly


def _random_case(rng, dtype):
    state = FlightState(
        position=jnp.asarray(rng.uniform(-5, 5, 3), dtype),
        airspeed=jnp.asarray(rng.uniform(0.4, 1.0), dtype),
        heading=jnp.asarray(rng.uniform(-3 * np.pi, 3 * np.pi), dtype),
        flight_path=jnp.asarray(rng.uniform(-0.6, 0.6), dtype),
    )
    command = Command(
        jnp.asarray(rng.uniform(0.45, 0.9), dtype),
        jnp.asarray(rng.uniform(-3 * np.pi, 3 * np.pi), dtype),
        jnp.asarray(rng.uniform(-0.3, 0.3), dtype),
    )
    gains = TrackingGains(*(jnp.asarray(g, dtype) for g in rng.uniform(0.5, 4.0, 3)))
    return state, command, gains


def _law_cases(seed, n, dtype):
    """n random (state, command, gains, linear field, time) within the loose aircraft's limits."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        state, command, gains = _random_case(rng, dtype)
        params = random_linear_wind(rng, dtype, scale=0.2)
        field = lambda r, t, params=params: wind.get("linear").sample(params, r, t)
        yield state, command, gains, field, jnp.asarray(rng.uniform(0, 10), dtype)


def _first_order_laws(state, command, gains):
    """-K_V (V - V_c), -K_Psi wrap(Psi - Psi_c), -K_gamma (gamma - gamma_c), in float64."""
    f = float
    return np.array([-f(gains.k_v) * (f(state.airspeed) - f(command.airspeed)),
                     -f(gains.k_psi) * _wrap_ref(f(state.heading) - f(command.heading)),
                     -f(gains.k_gamma) * (f(state.flight_path) - f(command.flight_path))])


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_tracking_laws_are_exact_without_limits(dtype):
    """V' = -K_V (V - V_c), Psi' = -K_Psi wrap(Psi - Psi_c), gamma' = -K_gamma (gamma - gamma_c)."""
    a = loose_aircraft(dtype=dtype)
    anchor = Controls(*(jnp.zeros((), dtype) for _ in range(3)))
    for state, command, gains, field, t in _law_cases(21, 32, dtype):
        w = field(state.position, t)
        rates = wind_rates(state, w)
        applied, flags = controls(state, command, rates, a, gains, anchor, jnp.asarray(1.0, dtype))
        assert not bool(jnp.any(flags.bound)) and not bool(jnp.any(flags.rate))
        d = derivatives(state, applied, w, rates, a)
        # the laws cancel O(1) terms (drag, gravity, wind rates): compare at their scale
        assert_close_scaled(jnp.stack([d.airspeed, d.heading, d.flight_path]), _first_order_laws(state, command, gains),
                            dtype, factor=100)


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_without_wind_rate_cancellation_the_gust_rates_remain_in_the_response(dtype):
    """``[tracking] cancel_wind_rates = false``: the law is given no wind rate, so the closed
    loop's derivatives are the first-order laws plus what Eqs. VdotNormalized, PsidotNormalized
    and gammadotNormalized make of the wind rate: V' = -K_V (V - V_c) - W_V',
    Psi' = -K_Psi wrap(Psi - Psi_c) - W_Psi' / (V cos gamma), gamma' = -K_gamma (gamma - gamma_c)
    + W_gamma' / V.  With it (the default), the laws alone."""
    from uavwind.model.closed_loop import Loop, vector_field

    a = loose_aircraft(dtype=dtype)
    anchor = Controls(*(jnp.zeros((), dtype) for _ in range(3)))
    for state, command, gains, field, t in _law_cases(22, 16, dtype):
        rates = wind_rates(state, field(state.position, t))
        f = float
        laws = _first_order_laws(state, command, gains)
        felt = np.array([-f(rates.along), -f(rates.heading) / (f(state.airspeed) * math.cos(f(state.flight_path))),
                         f(rates.flight_path) / f(state.airspeed)])
        assert np.abs(felt).max() > 1e-3  # the field's rates are felt
        for cancel, expected in ((True, laws), (False, laws + felt)):
            loop = Loop(a, gains, field, "3d", False, cancel_wind_rates=cancel)
            (d, _), (_, flags, _) = vector_field(loop, command, (state, None), t, anchor, jnp.asarray(1.0, dtype))
            assert not bool(jnp.any(flags.bound)) and not bool(jnp.any(flags.rate))
            assert_close_scaled(jnp.stack([d.airspeed, d.heading, d.flight_path]), expected, dtype, factor=100)


def test_wind_rate_cancellation_is_a_static_choice_and_changes_nothing_in_steady_uniform_wind():
    """In a steady uniform wind every rate is zero: both laws fly the same flight, bit for bit;
    the default is the paper's cancellation; an axis over the key is refused (static)."""
    base = {"wind.model": "uniform", "simulation.duration_s": 40.0, "guidance.strategy": "airspeed+heading"}
    on = simulate_cached("scaneagle.toml", base)
    off = simulate_cached("scaneagle.toml", {**base, "tracking.cancel_wind_rates": False})
    assert on.to_dict()["final_state"] == off.to_dict()["final_state"] and on.mean_power == off.mean_power
    assert on.config["tracking"]["cancel_wind_rates"] is True
    from uavwind import config
    from uavwind.errors import ConfigError
    from uavwind.montecarlo import grid

    axis = {"sweep.axes": {"tracking.cancel_wind_rates": [True, False]}}
    with pytest.raises(ConfigError, match="run one sweep per value"):
        grid.plan(config.load(str(CONFIGS / "quick.toml"), axis))


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_bounds_and_rate_limits_of_the_laws(dtype):
    """Tight limits: every applied control stays in its bound and within rate * elapsed of the
    anchor; the flags say which limit acted."""
    rng = np.random.default_rng(5)
    base = loose_aircraft(dtype=dtype)
    a = base._replace(
        cl_min=jnp.asarray(0.0, dtype), cl_max=jnp.asarray(1.4, dtype), bank_max=jnp.asarray(math.radians(30), dtype),
        power_min=jnp.asarray(0.0, dtype), power_max=jnp.asarray(0.1, dtype),
        power_rate=jnp.asarray(0.418, dtype), cl_rate=jnp.asarray(1.254, dtype), bank_rate=jnp.asarray(0.7296, dtype),
    )
    elapsed = jnp.asarray(0.01, dtype)
    seen_bound, seen_rate = np.zeros(3, bool), np.zeros(3, bool)
    for _ in range(200):
        state, command, gains = _random_case(rng, dtype)
        anchor = Controls(
            jnp.asarray(rng.uniform(0, 0.1), dtype), jnp.asarray(rng.uniform(0, 1.4), dtype), jnp.asarray(rng.uniform(-0.5, 0.5), dtype)
        )
        w = wind.get("linear").sample(random_linear_wind(rng, dtype, 0.2), state.position, jnp.asarray(0.0, dtype))
        rates = wind_rates(state, w)
        applied, flags = controls(state, command, rates, a, gains, anchor, elapsed)
        lower = np.array([0.0, 0.0, -math.radians(30)])
        upper = np.array([0.1, 1.4, math.radians(30)])
        rate = np.array([0.418, 1.254, 0.7296]) * 0.01
        got = np.array([float(x) for x in applied])
        anc = np.array([float(x) for x in anchor])
        slack = 4 * rtol(dtype)
        assert np.all(got >= lower - slack) and np.all(got <= upper + slack)
        assert np.all(np.abs(got - anc) <= rate * (1 + slack) + slack)
        # a rate flag means the control sits exactly on its rate boundary
        fr = np.asarray(flags.rate)
        np.testing.assert_allclose(np.abs(got - anc)[fr], rate[fr], rtol=10 * rtol(dtype))
        seen_bound |= np.asarray(flags.bound)
        seen_rate |= fr
    assert seen_bound.all() and seen_rate.all()  # every limit was exercised


def test_unlimited_elapsed_gives_bounded_law():
    """elapsed = inf removes the rate limit (used to start the actuators on the law)."""
    a = Aircraft(*(jnp.asarray(x) for x in (2.7805, 0.02, 0.045, 0.0, 1.4, math.radians(30), 0.0, 0.1, 1.0, 0.418, 1.254, 0.7296)))
    state = FlightState(jnp.zeros(3), jnp.asarray(0.5581), jnp.asarray(0.0), jnp.asarray(0.0))
    cmd = Command(jnp.asarray(0.5581), jnp.asarray(math.radians(90)), jnp.asarray(0.0))
    zero = Controls(jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(0.0))
    rates = wind_rates(state, wind.get("none").sample(wind.LinearWind(jnp.zeros(3), jnp.zeros((3, 3)), jnp.zeros(3)), state.position, 0.0))
    applied, flags = controls(state, cmd, rates, a, TrackingGains(*(jnp.asarray(2.0),) * 3), zero, jnp.inf)
    # a 90 deg heading error: tan(mu) = V K (pi/2) = 1.75 -> mu = 60 deg, clipped to 30 deg
    assert float(applied.bank) == pytest.approx(math.radians(30), rel=1e-15)
    assert bool(flags.bound[2]) and not bool(jnp.any(flags.rate))
    # C_L holds the vertical channel at the clipped bank: rho V^2 C_L cos(mu) = 1
    assert float(applied.lift_coefficient) == pytest.approx(1 / (2.7805 * 0.5581**2 * math.cos(math.radians(30))), rel=1e-14)


def test_level_flight_lift_coefficient_is_eq_cl_control_literally():
    """flight = "level": C_L = sqrt(lateral^2 + vertical^2) / (rho V^2) (Eq. CL_control), also
    where the bank saturates; the 3-D law instead holds the vertical channel at the clipped bank."""
    rho, v, k = 2.7805, 0.5581, 2.0
    a = loose_aircraft()._replace(bank_max=jnp.asarray(math.radians(30)))
    state = FlightState(jnp.zeros(3), jnp.asarray(v), jnp.asarray(0.0), jnp.asarray(0.0))
    cmd = Command(jnp.asarray(v), jnp.asarray(math.radians(90)), jnp.asarray(0.0))
    zero = Controls(jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(0.0))
    rates = wind_rates(state, wind.get("none").sample(wind.LinearWind(jnp.zeros(3), jnp.zeros((3, 3)), jnp.zeros(3)), state.position, 0.0))
    gains = TrackingGains(*(jnp.asarray(k),) * 3)
    lateral, vertical = v * k * math.pi / 2, 1.0  # the numerator and denominator of tan(mu)
    level, flags = controls(state, cmd, rates, a, gains, zero, jnp.inf, level=True)
    full, _ = controls(state, cmd, rates, a, gains, zero, jnp.inf)
    assert bool(flags.bound[2])  # the bank saturated at 30 deg
    assert float(level.bank) == float(full.bank) == pytest.approx(math.radians(30), rel=1e-15)
    assert float(level.lift_coefficient) == pytest.approx(math.hypot(lateral, vertical) / (rho * v**2), rel=1e-14)
    assert float(full.lift_coefficient) == pytest.approx(1 / (rho * v**2 * math.cos(math.radians(30))), rel=1e-14)


def test_level_flight_laws_agree_with_3d_while_unsaturated():
    """Without active limits the literal C_L equals the 3-D law's, and gamma' = 0 in level flight."""
    rng = np.random.default_rng(8)
    a = loose_aircraft()
    anchor = Controls(*(jnp.zeros(()) for _ in range(3)))
    for _ in range(16):
        state, command, gains = _random_case(rng, jnp.float64)
        state = state._replace(flight_path=jnp.asarray(0.0))
        w = wind.get("linear").sample(random_linear_wind(rng, scale=0.2), state.position, jnp.asarray(0.0))
        rates = wind_rates(state, w)
        full, _ = controls(state, command, rates, a, gains, anchor, jnp.inf)
        level, _ = controls(state, command, rates, a, gains, anchor, jnp.inf, level=True)
        for x, y in zip(level, full):
            assert float(x) == pytest.approx(float(y), rel=1e-12, abs=1e-14)
        d3, dl = derivatives(state, full, w, rates, a), derivatives(state, level, w, rates, a, level=True)
        assert float(dl.flight_path) == 0.0 and abs(float(d3.flight_path)) > 1e-6
        np.testing.assert_allclose(np.stack([dl.airspeed, dl.heading]), np.stack([d3.airspeed, d3.heading]), rtol=1e-12)


# ---------------------------------------------------------------- wrap_angle


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_wrap_angle_range_and_congruence(dtype):
    rng = np.random.default_rng(0)
    x = rng.uniform(-40, 40, 200_000).astype(dtype)
    y = np.asarray(wrap_angle(jnp.asarray(x)), np.float64)
    pi = float(np.asarray(jnp.pi, dtype))
    assert np.all(y > -pi) and np.all(y <= pi)
    np.testing.assert_allclose(np.sin(y), np.sin(x.astype(np.float64)), atol=50 * rtol(dtype))
    np.testing.assert_allclose(np.cos(y), np.cos(x.astype(np.float64)), atol=50 * rtol(dtype))
    inside = np.abs(x) < 3.0
    # identity inside, up to the absolute round-off of pi - (pi - x): one ulp of pi
    ulp_pi = float(np.finfo(dtype).eps) * np.pi
    np.testing.assert_allclose(y[inside], x[inside].astype(np.float64), rtol=0, atol=ulp_pi)


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_wrap_angle_endpoints(dtype):
    pi = jnp.asarray(np.pi, dtype)
    assert float(wrap_angle(pi)) == float(pi)  # pi stays pi
    assert float(wrap_angle(-pi)) == float(pi)  # -pi becomes pi
    assert float(wrap_angle(3 * pi)) == pytest.approx(float(pi), rel=rtol(dtype))
    assert float(wrap_angle(jnp.asarray(0.0, dtype))) == 0.0
    assert float(wrap_angle(jnp.asarray(np.pi / 2 + 2 * np.pi, dtype))) == pytest.approx(np.pi / 2, rel=10 * rtol(dtype))
    assert float(wrap_angle(jnp.asarray(-np.pi / 2 - 4 * np.pi, dtype))) == pytest.approx(-np.pi / 2, rel=10 * rtol(dtype))


def test_wrap_angle_just_above_pi_stays_in_half_open_range():
    x = np.nextafter(np.pi, np.inf)
    y = float(wrap_angle(jnp.asarray(x)))
    assert -np.pi < y <= np.pi
    assert y == pytest.approx(x - 2 * np.pi, abs=1e-15)


# ---------------------------------------------------------------- closed loop: airspeed


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_closed_loop_airspeed_follows_first_order_response(dtype, default_problem):
    """nowind, V_ref + 3 ft/s: V(t) = V_ref + 3 ft/s exp(-K_V t g/V_n) while no limit acts."""
    r = simulate_cached(
        "nowind.toml",
        {"simulation.duration_s": 100.0, "simulation.initial_airspeed_offset_fts": 3.0, "simulation.dtype": dtype},
        record=True,
    )
    h = r.health
    assert all(v == 0.0 for v in h["bound_fraction"].values())
    assert all(v == 0.0 for v in h["rate_fraction"].values())
    assert h["nonfinite_steps"] == 0
    tr = r.trajectory
    t = tr["time_s"].astype(np.float64)
    assert t[0] == 0.0 and t[-1] == pytest.approx(100.0 - 0.02, rel=1e-6)
    v_ref = closed_form_v_ref(float(default_problem.model.aircraft.rho_bar)) * V_N_FTS
    expected = v_ref + 3.0 * np.exp(-K * t / T_SCALE_S)
    v = tr["airspeed_fts"].astype(np.float64)
    tol = 1e-9 if dtype == "float64" else rtol(dtype)
    np.testing.assert_allclose(v, expected, rtol=tol)
    if dtype == "float64":
        # the deviation itself, not only V, decays at the commanded rate (first 20 s)
        early = t < 20.0
        np.testing.assert_allclose(v[early] - v_ref, 3.0 * np.exp(-K * t[early] / T_SCALE_S), rtol=1e-8)
    # heading and altitude untouched
    assert np.all(tr["heading_deg"] == 0.0)
    assert np.max(np.abs(tr["h_ft"])) < (1e-9 if dtype == "float64" else 1e-2)


# ---------------------------------------------------------------- closed loop: heading and flight path

def test_closed_loop_heading_and_flight_path_steps(default_problem):
    prob, summary, rec = run_cached(step_strategy, "nowind.toml", {"simulation.duration_s": 40.0, "simulation.heading_deg": 30.0}, record=True)
    h = summary.health
    assert int(h.nonfinite_steps) == 0
    assert np.all(np.asarray(h.bound_steps) == 0) and np.all(np.asarray(h.rate_steps) == 0)
    t = np.asarray(rec.time)  # normalized
    psi0 = math.radians(30.0)
    np.testing.assert_allclose(np.asarray(rec.flight.heading), psi0 + HEADING_STEP * (1 - np.exp(-K * t)), rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(rec.flight.flight_path), GAMMA_STEP * (1 - np.exp(-K * t)), rtol=0, atol=1e-10)
    v_ref = closed_form_v_ref(float(prob.model.aircraft.rho_bar))
    np.testing.assert_allclose(np.asarray(rec.flight.airspeed), v_ref, rtol=1e-12)
    # the commanded values are what was tracked
    np.testing.assert_allclose(np.asarray(rec.command.heading), psi0 + HEADING_STEP, rtol=1e-15)
    # the climb is real: altitude = int V sin(gamma) dt
    dt = prob.schedule.dt
    gam = np.asarray(rec.flight.flight_path)
    h_quad = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(gam[1:]) + np.sin(gam[:-1])) * v_ref * dt)])
    np.testing.assert_allclose(np.asarray(rec.flight.position[:, 2]), h_quad, rtol=0, atol=1e-6)


def test_heading_response_by_direct_integration():
    """Psi(t) - Psi_c = e0 exp(-K_Psi t) through tracking.controls + derivatives + rk4_step,
    with the error starting near 180 deg so that the wrap matters."""
    a = loose_aircraft()
    gains = TrackingGains(jnp.asarray(1.5), jnp.asarray(0.8), jnp.asarray(1.2))
    cmd = Command(jnp.asarray(0.6), jnp.asarray(-3.0), jnp.asarray(0.05))
    params = wind.LinearWind(jnp.asarray([0.05, -0.1, 0.0]), jnp.asarray([[0.0, 0.01, 0], [0.02, 0, 0], [0, 0, 0]]), jnp.asarray([0.01, 0.0, 0.0]))
    model = wind.get("linear")
    anchor = Controls(jnp.asarray(0.0), jnp.asarray(0.0), jnp.asarray(0.0))

    def field(y, t):
        w = model.sample(params, y.position, t)
        rates = wind_rates(y, w)
        u, _ = controls(y, cmd, rates, a, gains, anchor, jnp.inf)
        return derivatives(y, u, w, rates, a)

    y = FlightState(jnp.zeros(3), jnp.asarray(0.55), jnp.asarray(3.0), jnp.asarray(0.0))
    e0 = _wrap_ref(3.0 - (-3.0))  # = 6 - 2 pi, a 16 deg error across the +-pi seam
    step = jax.jit(lambda y, t: rk4_step(lambda y_, t_, stage, first: (field(y_, t_), ()), y, t, 0.01, ())[0])
    t = 0.0
    for _ in range(300):
        y = step(y, t)
        t += 0.01
    assert float(_wrap_ref(float(y.heading) - (-3.0))) == pytest.approx(e0 * math.exp(-0.8 * t), abs=1e-9)
    assert float(y.airspeed) == pytest.approx(0.6 + (0.55 - 0.6) * math.exp(-1.5 * t), abs=1e-9)
    assert float(y.flight_path) == pytest.approx(0.05 * (1 - math.exp(-1.2 * t)), abs=1e-9)


# ---------------------------------------------------------------- rate limits and bounds in flight


@pytest.fixture(scope="module")
def bang_run():
    return run_cached(bang_strategy, "nowind.toml", {"simulation.duration_s": 100.0}, record=True)


def test_limits_are_active_in_the_bang_run(bang_run):
    _, summary, _ = bang_run
    h = summary.health
    assert np.all(np.asarray(h.rate_steps) > 0), "every rate limit must act for the test to mean anything"
    assert np.all(np.asarray(h.bound_steps) > 0)
    assert int(h.nonfinite_steps) == 0


def test_applied_controls_respect_rate_limits(bang_run):
    """NOTES 2: P 100 % of P_max (0.10) per s, C_L 0.3 per s, bank 10 deg per s; dt = 0.02 s."""
    _, _, rec = bang_run
    dt_s = 0.02
    p = np.asarray(rec.controls.power)
    cl = np.asarray(rec.controls.lift_coefficient)
    mu = np.degrees(np.asarray(rec.controls.bank))
    for name, series, rate in (("power", p, 0.10), ("C_L", cl, 0.3), ("bank", mu, 10.0)):
        step = np.abs(np.diff(series))
        limit = rate * dt_s
        assert step.max() <= limit * (1 + 1e-12), name
        # the limit is reached (the rate limit acted), so the check above is not vacuous
        assert step.max() >= limit * (1 - 1e-9), name


def test_applied_controls_respect_bounds(bang_run):
    """NOTES 2: P in [0, 0.10], C_L in [0, 1.4], |mu| <= 30 deg; each bound is reached."""
    _, _, rec = bang_run
    p = np.asarray(rec.controls.power)
    cl = np.asarray(rec.controls.lift_coefficient)
    mu = np.degrees(np.asarray(rec.controls.bank))
    assert p.min() >= 0.0 and p.max() <= 0.10
    assert cl.min() >= 0.0 and cl.max() <= 1.4
    assert np.abs(mu).max() <= 30.0 * (1 + 1e-12)
    assert p.max() == pytest.approx(0.10, rel=1e-12) and cl.max() == pytest.approx(1.4, rel=1e-12)
    assert np.abs(mu).max() == pytest.approx(30.0, rel=1e-12)
