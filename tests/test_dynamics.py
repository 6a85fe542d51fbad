"""Equations of motion (Eqs. VdotNormalized..HdotNormalized) against an independent Cartesian
form of Newton's law in a moving air mass, m dV_air/dt = F - m dW/dt (NOTES section 1)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    DTYPES,
    assert_close_scaled,
    loose_aircraft,
    random_linear_wind,
    rtol,
)

from uavwind import wind
from uavwind.model.dynamics import (
    Controls,
    FlightState,
    air_velocity,
    attitude,
    derivatives,
    ground_velocity,
    project_wind_rate,
    rk4_step,
    wind_rate,
    wind_rates,
)
from uavwind.simulation.problem import wind_key
from uavwind.wind import SinusoidalSpec

N = 24


def _random_state(rng, dtype):
    return FlightState(
        position=jnp.asarray(rng.uniform(-5, 5, 3), dtype),
        airspeed=jnp.asarray(rng.uniform(0.4, 1.0), dtype),
        heading=jnp.asarray(rng.uniform(-np.pi, np.pi), dtype),
        flight_path=jnp.asarray(rng.uniform(-0.6, 0.6), dtype),
    )


def _random_controls(rng, dtype):
    return Controls(
        power=jnp.asarray(rng.uniform(0, 0.1), dtype),
        lift_coefficient=jnp.asarray(rng.uniform(0, 1.4), dtype),
        bank=jnp.asarray(rng.uniform(-0.5, 0.5), dtype),
    )


def _newton_derivatives(state, controls, w_velocity, w_gradient, w_rate, rho_bar, cd0, k):
    """V', Psi', gamma' and r' from the Cartesian acceleration of the air-relative velocity.

    Normalized: thrust T/(mg) = P/V along e_V, drag rho_bar V^2 C_D against it, lift
    rho_bar V^2 C_L along the banked lift direction, weight -e_h, minus the wind's inertial
    acceleration W' = (dW/dr) r' + dW/dt.
    """
    v, psi, gam, mu = (float(x) for x in (state.airspeed, state.heading, state.flight_path, controls.bank))
    p, cl = float(controls.power), float(controls.lift_coefficient)
    sp, cp, sg, cg = np.sin(psi), np.cos(psi), np.sin(gam), np.cos(gam)
    e_v = np.array([cg * sp, cg * cp, sg])
    e_up = np.array([-sg * sp, -sg * cp, cg])  # normal to e_V in the vertical plane, upward
    e_right = np.array([cp, -sp, 0.0])  # horizontal, toward increasing Psi (clockwise from north)
    r_dot = v * e_v + w_velocity
    w_dot = w_gradient @ r_dot + w_rate
    lift = rho_bar * v**2 * cl
    accel = (p / v - rho_bar * v**2 * (cd0 + k * cl**2)) * e_v + lift * (np.cos(mu) * e_up + np.sin(mu) * e_right)
    accel = accel - np.array([0.0, 0.0, 1.0]) - w_dot
    # d(V e_V)/dt = V' e_V + V gamma' e_up + V cos(gamma) Psi' e_right
    return accel @ e_v, accel @ e_right / (v * cg), accel @ e_up / v, r_dot


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
@pytest.mark.parametrize("field", ["linear", "sinusoidal"])
def test_derivatives_equal_newtons_law(dtype, field):
    rng = np.random.default_rng(11)
    a = loose_aircraft(dtype=dtype)
    for i in range(N):
        state = _random_state(rng, dtype)
        controls = _random_controls(rng, dtype)
        if field == "linear":
            params, model = random_linear_wind(rng, dtype), wind.get("linear")
        else:
            spec = SinusoidalSpec(*(jnp.asarray(x, dtype) for x in (0.07, 0.2, 0.3, 0.35, 5.0, 0.5)))
            params, model = wind.get("sinusoidal").realize(spec, wind_key(2, i)), wind.get("sinusoidal")
        t = jnp.asarray(rng.uniform(0, 10), dtype)
        w = model.sample(params, state.position, t)
        d = derivatives(state, controls, w, wind_rates(state, w), a)
        for leaf in d:
            assert leaf.dtype == jnp.dtype(dtype)
        f64 = lambda x: np.asarray(x, np.float64)
        v_dot, psi_dot, gam_dot, r_dot = _newton_derivatives(
            state, controls, f64(w.velocity), f64(w.gradient), f64(w.rate), 2.7805, 0.02, 0.045
        )
        assert_close_scaled(d.airspeed, v_dot, dtype, factor=10)
        assert_close_scaled(d.heading, psi_dot, dtype, factor=10)
        assert_close_scaled(d.flight_path, gam_dot, dtype, factor=10)
        assert_close_scaled(d.position, r_dot, dtype, factor=10)


def test_wind_rate_is_total_derivative_along_path():
    """W' = (dW/dr) r' + dW/dt equals d/dt W(r0 + r' t, t) by autodiff (sinusoidal, drifting)."""
    sm = wind.get("sinusoidal")
    spec = SinusoidalSpec(*(jnp.asarray(x) for x in (0.07, 0.2, 0.3, 0.35, 8.0, 0.9)))
    rng = np.random.default_rng(2)
    for i in range(20):
        params = sm.realize(spec, wind_key(0, i))
        r0, vel, t0 = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.uniform(0, 5))
        along = jax.jacfwd(lambda s: sm.sample(params, r0 + vel * s, t0 + s).velocity)(0.0)
        got = wind_rate(sm.sample(params, r0, t0), vel)
        assert_close_scaled(got, along)


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_projected_wind_rates_are_components_on_air_axes(dtype):
    rng = np.random.default_rng(4)
    for _ in range(N):
        wd = rng.normal(size=3)
        psi, gam = rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2)
        r = project_wind_rate(jnp.asarray(wd, dtype), attitude(jnp.asarray(psi, dtype), jnp.asarray(gam, dtype)))
        sp, cp, sg, cg = np.sin(psi), np.cos(psi), np.sin(gam), np.cos(gam)
        e_v = np.array([cg * sp, cg * cp, sg])
        e_psi = np.array([cp, -sp, 0.0])
        e_gam = -np.array([-sg * sp, -sg * cp, cg])  # W_gamma' is minus the upward component
        expected = [wd @ e_v, wd @ e_psi, wd @ e_gam]
        assert_close_scaled(jnp.stack(list(r)), expected, dtype, factor=10)
        # an orthonormal triad: the projection preserves the norm
        assert float(jnp.linalg.norm(jnp.stack(list(r)))) == pytest.approx(np.linalg.norm(wd), rel=10 * rtol(dtype))


def test_an_attitude_passed_in_is_the_one_evaluated_here():
    """The closed loop evaluates the attitude once per stage and passes it on: every
    function gives the same bits with it as when it evaluates its own."""
    rng = np.random.default_rng(3)
    a = loose_aircraft(dtype=jnp.float64)
    for _ in range(3):
        state = _random_state(rng, jnp.float64)
        controls = _random_controls(rng, jnp.float64)
        w = wind.get("linear").sample(random_linear_wind(rng, jnp.float64), state.position, 0.5)
        att = attitude(state.heading, state.flight_path)
        np.testing.assert_array_equal(air_velocity(state, att), air_velocity(state))
        for x, y in zip(wind_rates(state, w, att), wind_rates(state, w)):
            np.testing.assert_array_equal(x, y)
        rates = wind_rates(state, w)
        for x, y in zip(derivatives(state, controls, w, rates, a, attitude=att), derivatives(state, controls, w, rates, a)):
            np.testing.assert_array_equal(x, y)


def test_air_and_ground_velocity():
    s = FlightState(jnp.zeros(3), jnp.asarray(0.5), jnp.asarray(np.pi / 2), jnp.asarray(0.0))
    np.testing.assert_allclose(np.asarray(air_velocity(s)), [0.5, 0.0, 0.0], atol=1e-16)  # due east
    s = s._replace(heading=jnp.asarray(0.0), flight_path=jnp.asarray(np.pi / 6))
    np.testing.assert_allclose(np.asarray(air_velocity(s)), [0.0, 0.5 * np.cos(np.pi / 6), 0.25], atol=1e-16)
    w = wind.get("uniform").sample(wind.LinearWind(jnp.asarray([0.1, 0.2, 0.3]), jnp.zeros((3, 3)), jnp.zeros(3)), s.position, 0.0)
    np.testing.assert_allclose(np.asarray(ground_velocity(s, w)), [0.1, 0.2 + 0.5 * np.cos(np.pi / 6), 0.55], atol=1e-16)


def test_rk4_step_is_fourth_order_on_a_pytree():
    """A linear pytree ODE against its exact solution: global error ratio ~ 2^4 per halving."""
    lam = jnp.asarray([-1.3, 0.7])

    def field(y, t):
        a, b = y
        return (lam[0] * a + jnp.cos(t), lam[1] * b)

    def exact(t):
        # a' = l a + cos t, a(0) = 1 ; b' = m b, b(0) = 2
        l0 = float(lam[0])
        part = (l0 * -np.cos(t) + np.sin(t)) / (l0**2 + 1)  # particular solution of a' = l a + cos t
        c = 1.0 - (-l0 / (l0**2 + 1))
        return c * np.exp(l0 * t) + part, 2.0 * np.exp(float(lam[1]) * t)

    errors = []
    for dt in (0.1, 0.05):
        y, t = (jnp.asarray(1.0), jnp.asarray(2.0)), 0.0
        for _ in range(round(1.0 / dt)):
            # rk4_step passes (stage, first stage's aux) too; this field needs neither.
            y, _ = rk4_step(lambda y_, t_, stage, first: (field(y_, t_), ()), y, t, dt, ())
            t += dt
        ea, eb = exact(1.0)
        errors.append(max(abs(float(y[0]) - ea), abs(float(y[1]) - eb)))
    assert errors[0] < 1e-5
    assert 13 < errors[0] / errors[1] < 19  # fourth order: 2^4 = 16
