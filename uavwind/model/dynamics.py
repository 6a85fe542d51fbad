"""Normalized 3-D point-mass equations of motion in a moving air mass.

Eqs. VdotNormalized..HdotNormalized of the paper with the wind-rate projections
WvdotNormalized..WgammadotNormalized.  The wind rate W' is the total derivative of the
wind along the inertial path, W' = (dW/dr) r' + dW/dt (paper, 'Expression for projected
wind rate').

Two flight models (``[simulation] flight``), one set of equations:

* ``"3d"``: the full point mass; gamma follows Eq. GammadotNormalized, so when the lift the
  tracking law asks for is not available (C_L at its bound near V_min) the aircraft descends.
* ``"level"``: the paper's own 2-D model of its level-flight section: gamma is held at 0
  (gamma' = 0), so the vertical force balance is assumed rather than flown; C_L then only
  sets the drag and the turn rate (``tracking.controls`` takes Eq. CL_control literally).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from uavwind.model.aircraft import Aircraft, drag
from uavwind.numerics import matvec
from uavwind.trig import sincos
from uavwind.wind.base import WindSample


class FlightState(NamedTuple):
    """Normalized point-mass state.

    Attributes:
        position: (3,) inertial position (x east, y north, h up) / (V_n^2/g).
        airspeed: V / V_n.
        heading: air-relative heading Psi [rad], clockwise from north.
        flight_path: air-relative flight-path angle gamma [rad].
    """

    position: jnp.ndarray
    airspeed: jnp.ndarray
    heading: jnp.ndarray
    flight_path: jnp.ndarray


class Controls(NamedTuple):
    """The point-mass controls z_U = (P, C_L, mu): normalized power, lift coefficient, bank [rad]."""

    power: jnp.ndarray
    lift_coefficient: jnp.ndarray
    bank: jnp.ndarray


class WindRates(NamedTuple):
    """The wind rate projected on the air-relative axes (W_V', W_Psi', W_gamma')."""

    along: jnp.ndarray
    heading: jnp.ndarray
    flight_path: jnp.ndarray


class Attitude(NamedTuple):
    """Sines and cosines of the air-relative heading Psi and flight-path angle gamma."""

    sin_heading: jnp.ndarray
    cos_heading: jnp.ndarray
    sin_flight_path: jnp.ndarray
    cos_flight_path: jnp.ndarray


def attitude(heading, flight_path) -> Attitude:
    """The sines and cosines of ``heading`` and ``flight_path`` [rad].

    An RK stage reads them in a dozen places; the closed loop evaluates them once per stage
    and passes them on (each ``attitude=None`` below evaluates them here instead).
    """
    sin_heading, cos_heading = sincos(heading)
    sin_flight_path, cos_flight_path = sincos(flight_path)
    return Attitude(sin_heading, cos_heading, sin_flight_path, cos_flight_path)


def _attitude_of(state: FlightState, given: Attitude | None) -> Attitude:
    return attitude(state.heading, state.flight_path) if given is None else given


def air_velocity(state: FlightState, attitude: Attitude | None = None):
    """Air-relative velocity V (cos g sin Psi, cos g cos Psi, sin g), Eqs. X/Y/HdotNormalized."""
    a = _attitude_of(state, attitude)
    return state.airspeed * jnp.stack([a.cos_flight_path * a.sin_heading, a.cos_flight_path * a.cos_heading,
                                       a.sin_flight_path])


def ground_velocity(state: FlightState, wind: WindSample, attitude: Attitude | None = None):
    """Inertial velocity r' = air velocity + W."""
    return air_velocity(state, attitude) + wind.velocity


def wind_rate(wind: WindSample, velocity):
    """Total derivative of the wind along a path moving at ``velocity``: (dW/dr) r' + dW/dt."""
    return matvec(wind.gradient, velocity) + wind.rate


def project_wind_rate(wind_rate_vector, attitude: Attitude) -> WindRates:
    """W_V', W_Psi', W_gamma' of Eqs. WvdotNormalized, WpsidotNormalized, WgammadotNormalized."""
    wx, wy, wh = wind_rate_vector[0], wind_rate_vector[1], wind_rate_vector[2]
    sp, cp, sg, cg = attitude
    return WindRates(
        along=wx * cg * sp + wy * cg * cp + wh * sg,
        heading=wx * cp - wy * sp,
        flight_path=wx * sg * sp + wy * sg * cp - wh * cg,
    )


def wind_rates(state: FlightState, wind: WindSample, attitude: Attitude | None = None) -> WindRates:
    """The wind rates felt by the aircraft in ``state``."""
    a = _attitude_of(state, attitude)
    return project_wind_rate(wind_rate(wind, ground_velocity(state, wind, a)), a)


FLIGHT_MODELS = ("3d", "level")


def derivatives(
    state: FlightState, controls: Controls, wind: WindSample, rates: WindRates, aircraft: Aircraft, level: bool = False,
    attitude: Attitude | None = None,
):
    """Time derivative of ``state`` (Eqs. VdotNormalized..HdotNormalized).

    ``level`` (static): the paper's level-flight model, gamma' = 0 (module docstring).
    ``attitude``: ``attitude(state.heading, state.flight_path)``, evaluated here when None.
    """
    v, g = state.airspeed, state.flight_path
    a = _attitude_of(state, attitude)
    lift = aircraft.rho_bar * v * controls.lift_coefficient  # rho_bar V C_L = (L/mg)/V
    sg, cg = a.sin_flight_path, a.cos_flight_path
    sb, cb = sincos(controls.bank)
    v_dot = controls.power / v - drag(aircraft, v, controls.lift_coefficient) - sg - rates.along
    psi_dot = lift * sb / cg - rates.heading / (v * cg)
    gamma_dot = jnp.zeros_like(g) if level else lift * cb - cg / v + rates.flight_path / v
    return FlightState(ground_velocity(state, wind, a), v_dot, psi_dot, gamma_dot)


_RK4_NODES = (0.0, 0.5, 0.5, 1.0)
_RK4_WEIGHTS = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


def rk4_step(vector_field, y, t, dt, aux_template):
    """One classical Runge-Kutta step of ``y' = f(y, t)`` on any pytree ``y``.

    ``vector_field(y, t, stage, first_aux) -> (dy, aux)`` is called for stages 0..3;
    ``first_aux`` is the ``aux`` that stage 0 returned (``aux_template`` during stage 0), so
    later stages can depend on what the first decided (the controls of the step, here).

    The stages run as a ``lax.scan``: the loop boundary makes XLA keep each stage's
    derivative in memory, where one unrolled expression would let its CPU fusion recompute
    the earlier stages inside every consumer of the later ones.

    Returns:
        ``(y_next, aux of stage 0)``.
    """
    tree = jax.tree_util.tree_map
    nodes = jnp.asarray(_RK4_NODES)
    weights = jnp.asarray(_RK4_WEIGHTS)

    def stage(carry, inputs):
        acc, k_prev, first_aux = carry
        i, node, weight = inputs
        y_i = tree(lambda b, k: b + ((node * dt) * k).astype(b.dtype), y, k_prev)
        k, aux = vector_field(y_i, t + node * dt, i, first_aux)
        # Keep the carry's dtypes (a float32 state stays float32 whatever the time's dtype).
        k = tree(lambda kk, b: kk.astype(b.dtype), k, y)
        first_aux = tree(lambda a, b: jnp.where(i == 0, a, b).astype(b.dtype), aux, first_aux)
        # Sum the weighted slopes and add them to y once: adding each stage's increment to y
        # would round it to y's precision four times per step (ruinous in float32).
        acc = tree(lambda a, kk: a + (weight * kk).astype(a.dtype), acc, k)
        return (acc, k, first_aux), None

    zeros = tree(jnp.zeros_like, y)
    (slope, _, first_aux), _ = jax.lax.scan(stage, (zeros, zeros, aux_template), (jnp.arange(4), nodes, weights))
    return tree(lambda b, m: b + (dt * m).astype(b.dtype), y, slope), first_aux
