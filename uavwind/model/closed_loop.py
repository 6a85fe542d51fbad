"""The closed loop: the point mass flown by the tracking law in a wind field, one RK4 step.

What ``flight`` integrates over a whole flight and what a planning strategy rolls out over
its horizon (``guidance.horizon``) is this one function, so a plan is evaluated with the
dynamics and tracking laws the simulation flies, not a copy of them.  The wind is any
function ``(position, time) -> WindSample``: the true field in a flight (and for the
clairvoyant bound), a prediction of it in a planner.

Controls and rate limits.  The feedback laws are evaluated at every RK4 stage, so while
no limit is active the integrated system is exactly the feedback-linearized one.  The
control applied at the start of a step may differ from that of the previous step by at most
rate * dt; within the step, each stage's control may differ from the step's start value
by at most rate * (stage time - step start).  The step-start control is the actuator state.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from uavwind.model import tracking
from uavwind.model.aircraft import Aircraft, drag
from uavwind.model.dynamics import Controls, FlightState, attitude, derivatives, rk4_step, wind_rates
from uavwind.model.tracking import Command, TrackingGains
from uavwind.wind.base import WindSample


class Work(NamedTuple):
    """Integrals over the flight: int P dt, int V D dt, int V W_V' dt, int V sin(gamma) dt, int W_h dt.

    Along the path P = d(V^2/2)/dt + V D + V sin(gamma) + V W_V' (V times Eq. VdotNormalized),
    so the first four close the energy balance; with h' = V sin(gamma) + W_h the total
    energy e = V^2/2 + h changes at e' = P - V D - V W_V' + W_h (``flight.Summary.energy_rate``).
    """

    power: Any
    drag: Any
    wind: Any
    climb: Any
    updraft: Any


class Loop(NamedTuple):
    """One closed loop (a Python container built inside a traced function, not a pytree
    argument: ``wind`` is a function and the last two fields are static).

    Attributes:
        aircraft: the aircraft model.
        gains: the tracking gains.
        wind: ``(position, time) -> WindSample``, the field the loop flies in.
        flight: the flight model, ``"3d"`` or ``"level"`` (``dynamics``).
        unpowered: the aircraft has no power authority (``tracking``).
        cancel_wind_rates: the tracking law is given the true wind rates W_V', W_Psi', W_gamma'
            and cancels them (the paper's feedback linearization, Eqs. P_control to
            CL_control); False: it is given zero, an autopilot without wind feedforward whose
            only defence against a gust is its feedback on the tracking errors.  The
            dynamics always feel the true rates.
    """

    aircraft: Aircraft
    gains: TrackingGains
    wind: Callable[[Any, Any], WindSample]
    flight: str = "3d"
    unpowered: bool = False
    cancel_wind_rates: bool = True


def vector_field(loop: Loop, command: Command, y, t, anchor: Controls, elapsed):
    """``((FlightState', Work'), (applied controls, limit flags, wind sample))`` at ``y = (state, work)``."""
    flight, _ = y
    level = loop.flight == "level"
    wind = loop.wind(flight.position, t)
    angles = attitude(flight.heading, flight.flight_path)  # evaluated once per stage
    rates = wind_rates(flight, wind, angles)
    known = rates if loop.cancel_wind_rates else jax.tree_util.tree_map(jnp.zeros_like, rates)
    applied, flags = tracking.controls(flight, command, known, loop.aircraft, loop.gains, anchor, elapsed, level,
                                       loop.unpowered, angles)
    v = flight.airspeed
    work_rate = Work(
        applied.power,
        v * drag(loop.aircraft, v, applied.lift_coefficient),
        v * rates.along,
        v * angles.sin_flight_path,
        wind.velocity[2],
    )
    return (derivatives(flight, applied, wind, rates, loop.aircraft, level, angles), work_rate), (applied, flags, wind)


def _no_flags():
    false3 = jnp.zeros(3, bool)
    return tracking.LimitFlags(false3, false3)


def _no_wind(position):
    z = jnp.zeros_like(position)
    return WindSample(z, jnp.zeros((3, 3), position.dtype), z)


def advance(loop: Loop, command: Command, flight: FlightState, work: Work, actuators: Controls, t, dt):
    """One RK4 step of the closed loop tracking ``command`` from the actuator state ``actuators``.

    Returns:
        ``((flight, work) after the step, (controls applied at the step start, their limit
        flags, the wind sample there))``.
    """

    def field(y_, t_, stage, first):
        # Stage 0 fixes the controls applied at the step start (rate-limited from the last
        # step); later stages are rate-limited from those.
        anchor = jax.tree_util.tree_map(lambda prev, now: jnp.where(stage == 0, prev, now), actuators, first[0])
        elapsed = jnp.where(stage == 0, dt, t_ - t)
        return vector_field(loop, command, y_, t_, anchor, elapsed)

    template = (actuators, _no_flags(), _no_wind(flight.position))
    return rk4_step(field, (flight, work), t, dt, template)
