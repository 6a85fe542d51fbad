"""The projected power I(dV, dPsi) of level flight (NOTES section 3).

Eqs. minPbar3, WvBar2, windspeeds, DxDyComplete and Q_2D of the paper, with the dW/dt terms:

    V* = V0 + dV,  Psi* = Psi0 + dPsi,  c = 2 / Delta t
    B1 = V0 sin Psi0 + V* sin Psi* + 2 W_x0 + W_xt Delta t      (trapezoid rule for x')
    B2 = V0 cos Psi0 + V* cos Psi* + 2 W_y0 + W_yt Delta t      (and y')
    (c - W_xx) dx - W_xy dy = B1,   -W_yx dx + (c - W_yy) dy = B2
    Q_level = (c - W_xx)(c - W_yy) - W_xy W_yx
    W(t0 + Delta t) = W_0 + G (dx, dy) + W_t Delta t             (held gradients)
    I = rho_bar V*^3 C_D0 + K / (rho_bar V*) + V* W_V'(t0 + Delta t)

W_V' is the same wind-rate equation the dynamics use (``dynamics.wind_rates``), here at
V*, Psi*, gamma = 0 with the projected wind; level flight uses only the horizontal
components (W_h = 0 and no vertical gradients, paper 'Level flight strategies').
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from uavwind.model.aircraft import Aircraft, level_power
from uavwind.model.dynamics import FlightState, wind_rates
from uavwind.numerics import matvec
from uavwind.wind.base import WindSample

# |Q_level| below this fraction of c^2 makes the position projection void (NOTES 3, Eq. Q_2D).
SINGULAR_Q = 1e-6


class LevelWind(NamedTuple):
    """The horizontal part of an in-situ wind sample used by level-flight guidance.

    Attributes:
        velocity: (2,) W_x0, W_y0.
        gradient: (2, 2) [[W_xx, W_xy], [W_yx, W_yy]].
        rate: (2,) W_xt, W_yt.
    """

    velocity: jnp.ndarray
    gradient: jnp.ndarray
    rate: jnp.ndarray

    @classmethod
    def of(cls, sample: WindSample) -> "LevelWind":
        return cls(sample.velocity[:2], sample.gradient[:2, :2], sample.rate[:2])


def q_level(wind: LevelWind, dt):
    """Q_level = det(c I - G), c = 2 / Delta t (Eq. Q_2D)."""
    c = 2.0 / dt
    g = wind.gradient
    return (c - g[0, 0]) * (c - g[1, 1]) - g[0, 1] * g[1, 0]


def projection_is_singular(wind: LevelWind, dt):
    """True where |Q_level| < SINGULAR_Q c^2 or Q_level is not finite: the projected position is void."""
    q = q_level(wind, dt)
    return ~((jnp.abs(q) >= SINGULAR_Q * (2.0 / dt) ** 2) & jnp.isfinite(q))


def projected_position(delta, airspeed, heading, wind: LevelWind, dt):
    """(dx, dy) over Delta t for the adjustment ``delta`` (Eq. DxDyComplete)."""
    c = 2.0 / dt
    v, psi = airspeed + delta[0], heading + delta[1]
    b = (
        airspeed * jnp.stack([jnp.sin(heading), jnp.cos(heading)])
        + v * jnp.stack([jnp.sin(psi), jnp.cos(psi)])
        + 2.0 * wind.velocity
        + wind.rate * dt
    )
    g = wind.gradient
    q = q_level(wind, dt)
    q = jnp.where(projection_is_singular(wind, dt), 1.0, q)  # guarded; callers count the event
    dx = ((c - g[1, 1]) * b[0] + g[0, 1] * b[1]) / q
    dy = (g[1, 0] * b[0] + (c - g[0, 0]) * b[1]) / q
    return jnp.stack([dx, dy])


def projected_power(delta, airspeed, heading, wind: LevelWind, aircraft: Aircraft, dt):
    """I(delta): the steady level power at t0 + Delta t after the adjustment ``delta``.

    Args:
        delta: (2,) adjustment (dV normalized, dPsi rad).
        airspeed: measured V0 (normalized).
        heading: measured Psi0 [rad].
        wind: the in-situ sample (``LevelWind.of(WindSample)``).
        aircraft: the aircraft.
        dt: the update interval Delta t (normalized).

    Returns:
        The projected normalized power I.
    """
    v, psi = airspeed + delta[0], heading + delta[1]
    dr = projected_position(delta, airspeed, heading, wind, dt)
    w1 = wind.velocity + matvec(wind.gradient, dr) + wind.rate * dt
    zero = jnp.zeros_like(v)
    sample = WindSample(
        velocity=jnp.stack([w1[0], w1[1], zero]),
        gradient=jnp.zeros((3, 3), jnp.result_type(v)).at[:2, :2].set(wind.gradient),
        rate=jnp.stack([wind.rate[0], wind.rate[1], zero]),
    )
    state = FlightState(jnp.zeros(3, jnp.result_type(v)), v, psi, zero)
    return level_power(aircraft, v) + v * wind_rates(state, sample).along
