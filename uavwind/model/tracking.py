"""Feedback-linearization tracking of velocity commands (V_c, Psi_c, gamma_c).

Section 'Control commands for velocity guidance strategy' of the paper: the power law,
the bank-angle law and the lift-coefficient law (Eq. CL_control) make

    V' = -K_V (V - V_c),   Psi' = -K_Psi (Psi - Psi_c),   gamma' = -K_gamma (gamma - gamma_c)

exactly while no bound or rate limit is active.  The controls are then saturated by the
aircraft bounds and by the rate limits (NOTES 2 and 4.i).

Departures from the paper, both reducing to it while no limit is active:

* When the bank angle saturates, C_L is chosen to keep the vertical channel
  (rho_bar V C_L cos mu = the paper's denominator / V), so altitude is held before heading.
  Unsaturated this equals Eq. CL_control.
* The power law uses the applied (bounded, rate-limited) C_L, so the airspeed channel
  cancels the drag that is really there.

An aircraft without power authority (``unpowered``: power_min = power_max, a glider) cannot
follow V_c with the power law, and a glide at a fixed gamma below the minimum-drag speed is
speed-unstable (there dD/dV < 0).  Its flight-path channel therefore tracks

    sin(gamma_t) = sin(gamma_c) + K_V (V - V_c)

instead of gamma_c: in still air at gamma_c = the steady glide angle of V_c this gives
V' = -(dD/dV + K_V)(V - V_c), stable for K_V > -dD/dV, and a commanded climb (gamma_c above
that angle) is flown as a climb that trades airspeed.  Where V = V_c it is the paper's law.

In the paper's level-flight model (``level``, gamma held at 0: ``dynamics``) C_L is Eq.
CL_control taken literally, sqrt(lateral^2 + vertical^2) / (rho_bar V^2), the total lift
the two laws ask for, then bounded and rate-limited like the 3-D one.  Unsaturated both
give the same C_L; they differ where the bank angle saturates.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from uavwind.model.aircraft import Aircraft, drag
from uavwind.model.dynamics import Attitude, Controls, FlightState, WindRates
from uavwind.trig import arctan2, sincos


class TrackingGains(NamedTuple):
    """Normalized first-order tracking gains (per normalized time)."""

    k_v: jnp.ndarray
    k_psi: jnp.ndarray
    k_gamma: jnp.ndarray


class Command(NamedTuple):
    """A velocity-strategy command z_V = (V_c, Psi_c, gamma_c), normalized airspeed and radians."""

    airspeed: jnp.ndarray
    heading: jnp.ndarray
    flight_path: jnp.ndarray


class LimitFlags(NamedTuple):
    """Which limits acted on each control: ``bound[i]`` and ``rate[i]`` for (P, C_L, mu)."""

    bound: jnp.ndarray
    rate: jnp.ndarray


def wrap_angle(angle):
    """Wrap an angle to (-pi, pi]."""
    two_pi = 2.0 * jnp.pi
    # angle - 2 pi round(angle / 2 pi) is exact where pi - mod(pi - angle, 2 pi) can round to -pi.
    wrapped = angle - two_pi * jnp.round(angle / two_pi)
    wrapped = jnp.where(wrapped <= -jnp.pi, wrapped + two_pi, wrapped)
    return jnp.where(wrapped > jnp.pi, wrapped - two_pi, wrapped)


def _limit(desired, anchor, elapsed, lower, upper, rate):
    bounded = jnp.clip(desired, lower, upper)
    # A zero rate holds the control at its anchor (0 * elapsed = inf at the start would be NaN).
    span = jnp.where(rate > 0, rate * elapsed, 0.0)
    applied = jnp.clip(bounded, anchor - span, anchor + span)
    return applied, desired != bounded, applied != bounded


# |gamma_c| bound of the strategies that command the flight path: the bank law divides by cos(gamma).
GAMMA_MAX = math.radians(80.0)


def demands(state: FlightState, command: Command, rates: WindRates, gains: TrackingGains, cos_flight_path,
            unpowered: bool = False):
    """``(lateral, vertical, gamma_t)``: the numerator and denominator of the paper's tan(mu)
    law, the lift (in weights) the law asks for across and in the vertical plane, and the
    flight path it tracks (gamma_c, or for an unpowered aircraft the module docstring's
    gamma_t).  The load factor asked for is sqrt(lateral^2 + vertical^2)."""
    v, g = state.airspeed, state.flight_path
    lateral = rates.heading - v * cos_flight_path * gains.k_psi * wrap_angle(state.heading - command.heading)
    target = command.flight_path
    if unpowered:
        target = jnp.arcsin(jnp.clip(sincos(target)[0] + gains.k_v * (v - command.airspeed), -1.0, 1.0))
    vertical = cos_flight_path - rates.flight_path - v * gains.k_gamma * (g - target)
    return lateral, vertical, target


def controls(
    state: FlightState,
    command: Command,
    rates: WindRates,
    aircraft: Aircraft,
    gains: TrackingGains,
    anchor: Controls,
    elapsed,
    level: bool = False,
    unpowered: bool = False,
    attitude: Attitude | None = None,
):
    """The applied controls and which limits were active.

    Args:
        state: current state.
        command: the command to track.
        rates: wind rates felt at ``state`` (``dynamics.wind_rates``).
        aircraft: the aircraft model.
        gains: the tracking gains.
        anchor: the controls applied at the anchor time.
        elapsed: normalized time since the anchor; each control may differ from the
            anchor by at most its rate limit times ``elapsed``.
        level: (static) the paper's level-flight model: C_L from Eq. CL_control literally.
        unpowered: (static) the aircraft has no power authority: the flight-path channel
            also tracks the airspeed (module docstring).
        attitude: ``dynamics.attitude`` of the state's angles (evaluated here when None).

    Returns:
        ``(Controls, LimitFlags)``.
    """
    v = state.airspeed
    sg, cg = sincos(state.flight_path) if attitude is None else (attitude.sin_flight_path, attitude.cos_flight_path)
    lateral, vertical, _ = demands(state, command, rates, gains, cg, unpowered)
    bank, bank_bound, bank_rate = _limit(
        arctan2(lateral, vertical), anchor.bank, elapsed, -aircraft.bank_max, aircraft.bank_max, aircraft.bank_rate
    )
    if level:
        cl_desired = jnp.sqrt(lateral**2 + vertical**2) / (aircraft.rho_bar * v**2)  # Eq. CL_control
    else:
        cl_desired = vertical / (aircraft.rho_bar * v**2 * sincos(bank)[1])
    cl, cl_bound, cl_rate = _limit(cl_desired, anchor.lift_coefficient, elapsed, aircraft.cl_min, aircraft.cl_max, aircraft.cl_rate)
    power_desired = v * (-gains.k_v * (v - command.airspeed) + drag(aircraft, v, cl) + sg + rates.along)
    power, p_bound, p_rate = _limit(
        power_desired, anchor.power, elapsed, aircraft.power_min, aircraft.power_max, aircraft.power_rate
    )
    flags = LimitFlags(jnp.stack([p_bound, cl_bound, bank_bound]), jnp.stack([p_rate, cl_rate, bank_rate]))
    return Controls(power, cl, bank), flags
