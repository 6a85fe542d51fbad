"""Gust soaring: lift and airspeed fed back from the measured gust, at the gust's timescale.

Patel & Kroo (ICAS 2008; Patel, Lee & Kroo, OSTIV 2008) harvest turbulence with a linear
feedback of the measured vertical gust to the lift, gains fitted in simulated turbulence.
``gust_soaring`` is that law on this project's point mass, with the longitudinal gust fed
to the airspeed command as well, updated ``update_hz`` times a second (``[guidance]
update_s`` is the paper's interval; this strategy divides it).  With all four gains zero
it commands the reference flight, bit for bit.

The gust is the measured wind less its low-pass-filtered mean (first order, time constant
``mean_s``, started at the first sample), so a steady wind is no gust:

    w = W_h - mean(W_h),      w' = d W_h / dt along the path  (G r' + dW/dt)
    u = W . e_V - mean(W) . e_V,  u' = W_V'  (the tailwind along the air velocity e_V, and
                                              its rate, Eq. WvdotNormalized's projection)

and the law, in lift coefficient and airspeed (V the measured airspeed):

    Delta C_L = lift_gain w / V + lift_rate_gain w' / V
    V_c = V_ref - airspeed_gain u - airspeed_rate_gain u'

and ``flight_path_gain`` g keeps a fraction of the flight path's departure from the
reference's in the command, gamma_c = gamma_ref + g (gamma - gamma_ref) + (the lift term
below), so the tracking law returns the flight path at K_gamma (1 - g) instead of K_gamma.

Why these terms (small amplitude, straight flight, NOTES 1 units).  The total energy
e = V^2/2 + h changes at e' = P - V D - V W_V' + W_h, so a vertical gust gives the aircraft
the power W_h - V sin(gamma) W_h'; its mean along a straight path is -V <gamma w'>, zero
unless the flight path leads the gust's rate.  With the law's Delta C_L the flight path obeys
gamma' = -K_gamma (1 - g) (gamma - gamma_ref) + rho_bar V Delta C_L, so lift in phase with the
updraft (``lift_gain`` > 0) makes gamma lag w by less than a quarter period and the mean
-V <gamma w'> positive: the harvest is first order in the gain while the induced drag of
Delta C_L is second order (``tests/test_gust_soaring.py`` checks the closed form).  The
airspeed channel is the same argument for the tailwind term -V W_V'.

How the lift is commanded.  A strategy commands (V_c, Psi_c, gamma_c) and the tracking law
turns gamma_c into C_L (Eq. CL_control): gamma_c = gamma_ref + rho_bar V Delta C_L / K_gamma
makes the law ask for Delta C_L more than the C_L that holds gamma_ref (wings level; in a
turn the increment is in the vertical plane).  Departure from that law: the gust's own rate
W_gamma' is still cancelled by the tracking law, as in every flight here, so ``lift_rate_gain``
= -V_n/g (in seconds) gives back the passive response of a fixed-C_L wing.  For an unpowered
aircraft (``tracking``: the flight-path channel also tracks the airspeed) the same gamma_c
offset gives the increment to first order.  The rate limits act on the result (the paper's
0.3 C_L per s, ``configs/gust_soaring.toml``'s 5.5 per s).

The commands are clipped to the speed range [V_min, V_max] and |gamma_c| <= 80 deg
(counted as clipped); a non-finite measurement holds the reference command (a fallback).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import jax.numpy as jnp

import uavwind.guidance.rate as rate
from uavwind.guidance.base import GuidanceEvents, register
from uavwind.model.aircraft import v_min
from uavwind.model.dynamics import air_velocity, attitude, ground_velocity, wind_rate
from uavwind.model.tracking import GAMMA_MAX
from uavwind.numerics import dot
from uavwind.settings import integer, number


UPDATE_HZ = rate.update_hz("gust_soaring", 10.0)
GAINS = {
    "lift_gain": number("gust_soaring: Delta C_L per radian of gust angle w / V (w the vertical gust)",
                        example="0.0", default=0.0),
    "lift_rate_gain": number("gust_soaring: Delta C_L per (w' / V) [s] (w' the vertical gust's rate along the path)",
                             example="0.0", default=0.0),
    "airspeed_gain": number("gust_soaring: airspeed command decrease per unit tailwind gust u [ft/s per ft/s]",
                            example="0.0", default=0.0),
    "airspeed_rate_gain": number("gust_soaring: airspeed command decrease per tailwind rate u' [s]",
                                 example="0.0", default=0.0),
    "flight_path_gain": number("gust_soaring: fraction of the flight path's departure from the reference's that the "
                               "command keeps (1: no return to it; 0: the tracking law's return at K_gamma)",
                               example="0.0", default=0.0),
}
MEAN_S = number("gust_soaring: time constant of the mean wind the gust is measured from [s]", 0, lo_open=True,
                example="20.0", default=20.0)
# Tuned gains carry the seeds they were fitted on (``montecarlo.tuning``): a result on them is
# not a held-out score, and a config that flies them on those seeds is refused.
FITTED_SEED = integer("gust_soaring: base seed ([wind] seed) the gains were fitted on (-1: not fitted)", -1,
                      example="-1", default=-1)
FITTED_SEEDS = integer("gust_soaring: seed indices 0 .. fitted_seeds - 1 of fitted_seed the gains were fitted on",
                       0, example="0", default=0)


class GustSoaringOptions(NamedTuple):
    """Normalized options (sweep axes).

    Attributes:
        lift_gain: Delta C_L per radian of w / V.
        lift_rate_gain: Delta C_L per (w' / V), per normalized time.
        airspeed_gain: Delta V_c per u (dimensionless).
        airspeed_rate_gain: Delta V_c per u', normalized time.
        flight_path_gain: the fraction g of gamma - gamma_ref kept in gamma_c.
        mean_weight: the mean filter's weight per update, 1 - exp(-1 / (update_hz mean_s)).
    """

    lift_gain: jnp.ndarray
    lift_rate_gain: jnp.ndarray
    airspeed_gain: jnp.ndarray
    airspeed_rate_gain: jnp.ndarray
    flight_path_gain: jnp.ndarray
    mean_weight: jnp.ndarray


class GustSoaringState(NamedTuple):
    """The mean wind (3,) / V_n and whether it has been started."""

    mean_wind: jnp.ndarray
    started: jnp.ndarray


@dataclass(frozen=True)
class GustSoaring(rate.Fast):
    """The gust-soaring feedback (module docstring).

    Attributes:
        per_interval: updates per guidance interval (``[guidance] update_s * update_hz``).
    """

    per_interval: int = 40
    STATIC: ClassVar = {"update_hz": ("per_interval", UPDATE_HZ)}
    OPTIONS: ClassVar = {**GAINS, "mean_s": MEAN_S}
    reads: ClassVar = (*rate.READS, "wind.seed")

    @property
    def keys(self):
        # The fitted seeds are a record for ``check``, neither static nor a parameter.
        return {**super().keys, "fitted_seed": FITTED_SEED, "fitted_seeds": FITTED_SEEDS}

    @property
    def commands_flight_path(self) -> bool:
        return True

    def normalize(self, table, scales):
        weight = -math.expm1(-1.0 / (table["update_hz"] * table["mean_s"]))
        return GustSoaringOptions(table["lift_gain"], scales.time(table["lift_rate_gain"]), table["airspeed_gain"],
                                  scales.time(table["airspeed_rate_gain"]), table["flight_path_gain"], weight)

    def check(self, table):
        out = super().check(table)
        if table["fitted_seed"] >= 0 and table["fitted_seeds"] > 0 and table["fitted_seed"] == table["wind.seed"]:
            out.append(("fitted_seed", table["fitted_seed"],
                        f"a base seed other than [wind] seed = {table['wind.seed']}: these gains were fitted on its "
                        f"seeds 0 .. {table['fitted_seeds'] - 1}, so a result on them is not a held-out score "
                        "(set [wind] seed to another value)"))
        return out

    def init(self, context):
        dtype = context.reference.airspeed.dtype
        return GustSoaringState(jnp.zeros(3, dtype), jnp.asarray(False))

    def update(self, measurement, state, context):
        o, ref, ac = context.options, context.reference, context.aircraft
        flight, sample = measurement.state, measurement.wind
        angles = attitude(flight.heading, flight.flight_path)
        mean = jnp.where(state.started, state.mean_wind + o.mean_weight * (sample.velocity - state.mean_wind),
                         sample.velocity)
        gust = sample.velocity - mean
        rate = wind_rate(sample, ground_velocity(flight, sample, angles))
        e_v = air_velocity(flight, angles) / flight.airspeed
        v = flight.airspeed
        delta_cl = (o.lift_gain * gust[2] + o.lift_rate_gain * rate[2]) / v
        airspeed = ref.airspeed - o.airspeed_gain * dot(gust, e_v) - o.airspeed_rate_gain * dot(rate, e_v)
        flight_path = (ref.flight_path + o.flight_path_gain * (flight.flight_path - ref.flight_path)
                       + ac.rho_bar * v * delta_cl / context.loop.gains.k_gamma)
        lo, hi = v_min(ac), ac.v_max
        clipped_v = jnp.clip(airspeed, lo, hi)
        clipped_g = jnp.clip(flight_path, -GAMMA_MAX, GAMMA_MAX)
        ok = jnp.isfinite(clipped_v) & jnp.isfinite(clipped_g)
        command = ref._replace(airspeed=jnp.where(ok, clipped_v, ref.airspeed),
                               flight_path=jnp.where(ok, clipped_g, ref.flight_path))
        clipped = ok & ((clipped_v != airspeed) | (clipped_g != flight_path))
        events = GuidanceEvents.none()._replace(clipped=clipped, fallback=~ok)
        new_state = GustSoaringState(jnp.where(jnp.isfinite(mean), mean, state.mean_wind), jnp.asarray(True))
        return command, new_state, events


register("gust_soaring", GustSoaring())
