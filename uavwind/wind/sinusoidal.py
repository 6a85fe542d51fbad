"""The frequency-parameterized sinusoidal field (NOTES section 5).

    W = W_m(r, t) [sin Psi_w(r, t), cos Psi_w(r, t), 0]
    W_m   = Wbar_m (1 + eps_m   sin(omega n_m . r   + phi_m   + nu t))
    Psi_w = Psibar_w +  eps_psi sin(omega n_psi . r + phi_psi + nu t)

Per realization the mean direction Psibar_w, the phases phi and the horizontal unit
vectors n are uniform random and Wbar_m is uniform in the configured range; the spatial
frequency omega is *not* drawn, so one key gives the same realization at every frequency
(common random numbers across the frequency axis).  nu is an optional phase drift rate.
Psi is measured clockwise from north (y), as the aircraft heading is.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from uavwind.numerics import dot
from uavwind.settings import number, vector
from uavwind.trig import sincos
from uavwind.wind.base import PHASE_READS, WindModel, WindSample, horizontal_unit, phase_limit, register


class SinusoidalSpec(NamedTuple):
    """Normalized settings of the family (one per sweep point).

    Attributes:
        mean_speed_low, mean_speed_high: range of Wbar_m / V_n.
        eps_m: relative amplitude of the magnitude modulation.
        eps_psi: amplitude of the direction modulation [rad].
        frequency: spatial frequency omega, per normalized length (omega V_n^2 / g).
        phase_rate: phase drift nu per normalized time (0: a frozen field).
    """

    mean_speed_low: jnp.ndarray
    mean_speed_high: jnp.ndarray
    eps_m: jnp.ndarray
    eps_psi: jnp.ndarray
    frequency: jnp.ndarray
    phase_rate: jnp.ndarray


class SinusoidalWind(NamedTuple):
    """One realization: the spec's constants plus the drawn parameters."""

    mean_speed: jnp.ndarray
    mean_direction: jnp.ndarray
    eps_m: jnp.ndarray
    eps_psi: jnp.ndarray
    frequency: jnp.ndarray
    phase_rate: jnp.ndarray
    direction_m: jnp.ndarray  # (3,) unit vector n_m, horizontal
    direction_psi: jnp.ndarray  # (3,) unit vector n_psi, horizontal
    phase_m: jnp.ndarray
    phase_psi: jnp.ndarray


def realize(spec: SinusoidalSpec, key) -> SinusoidalWind:
    """Draw one realization from ``key``; the draws do not depend on ``spec.frequency``."""
    dtype = jnp.result_type(spec.frequency)
    # Drawn in float64 whatever the run dtype, so float32 and float64 fly the same realization.
    u = jax.random.uniform(key, (6,), dtype=jnp.float64).astype(dtype)
    two_pi = 2.0 * jnp.pi
    mean_speed = spec.mean_speed_low + (spec.mean_speed_high - spec.mean_speed_low) * u[0]
    return SinusoidalWind(
        mean_speed=mean_speed,
        mean_direction=two_pi * u[1],
        eps_m=spec.eps_m,
        eps_psi=spec.eps_psi,
        frequency=spec.frequency,
        phase_rate=spec.phase_rate,
        direction_m=horizontal_unit(two_pi * u[2]),
        direction_psi=horizontal_unit(two_pi * u[3]),
        phase_m=two_pi * u[4],
        phase_psi=two_pi * u[5],
    )


def sample(params: SinusoidalWind, position, time) -> WindSample:
    """Wind, gradient and time rate of the field at ``position`` (3,) and ``time``."""
    p = params
    theta_m = p.frequency * dot(p.direction_m, position) + p.phase_m + p.phase_rate * time
    theta_psi = p.frequency * dot(p.direction_psi, position) + p.phase_psi + p.phase_rate * time
    sin_m, cos_m = sincos(theta_m)
    sin_psi, cos_psi = sincos(theta_psi)
    magnitude = p.mean_speed * (1.0 + p.eps_m * sin_m)
    direction = p.mean_direction + p.eps_psi * sin_psi
    # Chain rule through (magnitude, direction); d(theta)/dr = omega n, d(theta)/dt = nu.
    dmag_dtheta = p.mean_speed * p.eps_m * cos_m
    ddir_dtheta = p.eps_psi * cos_psi
    dmag_dr = dmag_dtheta * p.frequency * p.direction_m
    ddir_dr = ddir_dtheta * p.frequency * p.direction_psi
    dmag_dt = dmag_dtheta * p.phase_rate
    ddir_dt = ddir_dtheta * p.phase_rate

    s, c = sincos(direction)
    zero = jnp.zeros_like(magnitude)
    velocity = jnp.stack([magnitude * s, magnitude * c, zero])
    # d(W_m sin)/d. = dW_m sin + W_m cos dPsi ; d(W_m cos)/d. = dW_m cos - W_m sin dPsi
    gradient = jnp.stack(
        [s * dmag_dr + magnitude * c * ddir_dr, c * dmag_dr - magnitude * s * ddir_dr, jnp.zeros_like(dmag_dr)]
    )
    rate = jnp.stack([s * dmag_dt + magnitude * c * ddir_dt, c * dmag_dt - magnitude * s * ddir_dt, zero])
    return WindSample(velocity, gradient, rate)


KEYS = {
    "mean_speed_fts": vector("range [low, high] of the mean wind speed W_m, drawn uniformly per seed [ft/s]", 2,
                             example="[10.0, 30.0]", default=[10.0, 30.0]),
    "eps_m": number("relative amplitude of the speed modulation", 0, example="0.3", default=0.3),
    "eps_psi_deg": number("amplitude of the direction modulation [deg]", 0, example="20.0", default=20.0),
    "frequency_rad_per_ft": number("spatial frequency omega [rad/ft]", 0, lo_open=True, example="0.05", default=0.05,
                                   dim="frequency"),
    "phase_rate_rad_per_s": number("drift rate of the phases in time (0: frozen field) [rad/s]", example="0.0", default=0.0),
}


def check(table) -> list:
    """The mean-speed range is [low, high] with 0 <= low <= high; the phases omega n . r +
    phi + nu t stay inside ``trig.sincos``'s range for the whole flight."""
    lo, hi = table["mean_speed_fts"]
    if not 0 <= lo <= hi:
        return [("mean_speed_fts", [lo, hi], "[low, high] with 0 <= low <= high")]
    reach_ft, room = phase_limit(table, hi * (1.0 + table["eps_m"]))
    drift = abs(table["phase_rate_rad_per_s"]) * table["simulation.duration_s"]
    if drift >= room:
        return [("phase_rate_rad_per_s", table["phase_rate_rad_per_s"], f"at most {room / table['simulation.duration_s']:.3g} "
                 f"rad/s in magnitude for a {table['simulation.duration_s']:g} s flight (the phase nu t leaves the range of "
                 "the polynomial sine, |phase| < 2^19 pi)")]
    room -= drift
    omega = table["frequency_rad_per_ft"]
    if omega * reach_ft >= room:
        return [("frequency_rad_per_ft", omega, f"at most {max(room, 0.0) / reach_ft:.3g} rad/ft for a "
                 f"{table['simulation.duration_s']:g} s flight (the phases of higher frequencies leave the range of "
                 "the polynomial sine, |phase| < 2^19 pi)")]
    return []


def normalize(table, scales) -> SinusoidalSpec:
    """The normalized spec of the ``[wind.sinusoidal]`` table (NOTES section 1)."""
    lo, hi = table["mean_speed_fts"]
    return SinusoidalSpec(
        mean_speed_low=jnp.asarray(scales.speed(lo)),
        mean_speed_high=jnp.asarray(scales.speed(hi)),
        eps_m=jnp.asarray(table["eps_m"]),
        eps_psi=jnp.asarray(scales.angle(table["eps_psi_deg"])),
        frequency=jnp.asarray(scales.frequency(table["frequency_rad_per_ft"])),
        phase_rate=jnp.asarray(scales.per_time(table["phase_rate_rad_per_s"])),
    )


SINUSOIDAL = register(WindModel("sinusoidal", realize, sample, normalize, KEYS, check, reads=PHASE_READS))
