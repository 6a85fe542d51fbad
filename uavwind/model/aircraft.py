"""Aircraft parameters in normalized units and the quantities derived from them.

All quantities are normalized as in NOTES section 1 (speed by V_n, time by V_n/g,
power by m g V_n, density by rho_bar = rho S V_n^2 / (2 m g)).  The aircraft is an
immutable pytree, so a sweep can ``vmap`` over it and ``jax.grad`` can differentiate
through it.  Derived quantities (V_min, V_ref, trim power) are computed here, never typed in.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class Aircraft(NamedTuple):
    """Normalized point-mass aircraft.

    Attributes:
        rho_bar: normalized density rho S V_n^2 / (2 m g).
        cd0: zero-lift drag coefficient C_D0.
        k: induced-drag factor K in C_D = C_D0 + K C_L^2.
        cl_min, cl_max: lift-coefficient bounds.
        bank_max: bank-angle bound |mu| <= bank_max [rad].
        power_min, power_max: bounds on normalized thrust power P = T V / (m g V_n).
        v_max: maximum normalized airspeed (1 when V_n = V_max).
        power_rate, cl_rate, bank_rate: actuator rate limits per unit normalized time.
    """

    rho_bar: jnp.ndarray
    cd0: jnp.ndarray
    k: jnp.ndarray
    cl_min: jnp.ndarray
    cl_max: jnp.ndarray
    bank_max: jnp.ndarray
    power_min: jnp.ndarray
    power_max: jnp.ndarray
    v_max: jnp.ndarray
    power_rate: jnp.ndarray
    cl_rate: jnp.ndarray
    bank_rate: jnp.ndarray


def v_min(aircraft: Aircraft):
    """Minimum airspeed 1/sqrt(rho_bar C_Lmax) (paper, 'Simulation parameters')."""
    return 1.0 / jnp.sqrt(aircraft.rho_bar * aircraft.cl_max)


def drag(aircraft: Aircraft, airspeed, lift_coefficient):
    """Normalized drag D/(m g) = rho_bar V^2 (C_D0 + K C_L^2) (Eq. VdotNormalized)."""
    cd = aircraft.cd0 + aircraft.k * lift_coefficient**2
    return aircraft.rho_bar * airspeed**2 * cd


def load_factor(aircraft: Aircraft, airspeed, lift_coefficient):
    """Load factor n = L/(m g) = rho_bar V^2 C_L (normalized lift, NOTES section 1)."""
    return aircraft.rho_bar * airspeed**2 * lift_coefficient


def level_lift_coefficient(aircraft: Aircraft, airspeed):
    """C_L of steady, wings-level, level flight: 1/(rho_bar V^2) (Eq. CL_level, mu = 0)."""
    return 1.0 / (aircraft.rho_bar * airspeed**2)


def level_power(aircraft: Aircraft, airspeed):
    """No-wind steady level power rho_bar V^3 C_D0 + K/(rho_bar V) (Eq. minPbar3 without wind)."""
    return airspeed * drag(aircraft, airspeed, level_lift_coefficient(aircraft, airspeed))


def min_power_speed(rho_bar, cd0, k):
    """The unconstrained minimizer (K / (3 rho_bar^2 C_D0))^(1/4) of ``level_power`` (normalized)."""
    return (k / (3.0 * rho_bar**2 * cd0)) ** 0.25


def unpowered(table) -> bool:
    """Whether an ``[aircraft]`` table has no power authority (power_min = power_max, a glider)."""
    return table["power_max"] == table["power_min"]


def v_ref(aircraft: Aircraft):
    """The no-wind minimum-power airspeed on [V_min, V_max] (NOTES section 2).

    The unconstrained minimizer of ``level_power`` is (K / (3 rho_bar^2 C_D0))^(1/4);
    clipping it to the speed bounds gives the constrained minimizer, since the power is
    convex in V for V > 0.
    """
    unconstrained = min_power_speed(aircraft.rho_bar, aircraft.cd0, aircraft.k)
    return jnp.clip(unconstrained, v_min(aircraft), aircraft.v_max)


def reference_flight_path(aircraft: Aircraft):
    """The flight-path angle of steady, wings-level flight at V_ref with at most P_max: 0 when
    P_max holds level flight there, else the steady descent at full power (for a glider,
    P_max = 0, the minimum-sink glide).

    Steady flight (V' = gamma' = 0, mu = 0, no wind) in Eqs. VdotNormalized and
    GammadotNormalized: P/V = rho_bar V^2 C_D0 + K cos^2(gamma) / (rho_bar V^2) + sin(gamma).
    With a = rho_bar V^2 C_D0 - P_max/V and b = K/(rho_bar V^2) this is the quadratic
    b s^2 - s - (a + b) = 0 in s = sin(gamma), whose root in [-1, 0] is
    s = -2 (a + b) / (1 + sqrt(1 + 4 b (a + b))) (the form without cancellation).
    """
    v = v_ref(aircraft)
    a = aircraft.rho_bar * v**2 * aircraft.cd0 - aircraft.power_max / v
    b = aircraft.k / (aircraft.rho_bar * v**2)
    excess = a + b  # > 0: P_max is below the level power at V_ref
    s = -2.0 * excess / (1.0 + jnp.sqrt(1.0 + 4.0 * b * jnp.maximum(excess, 0.0)))
    return jnp.where(excess > 0, jnp.arcsin(jnp.clip(s, -1.0, 0.0)), jnp.zeros_like(v))


def trim_power(aircraft: Aircraft):
    """No-wind trim power P_0 at V_ref (NOTES section 2: 0.038666 for the default aircraft)."""
    return level_power(aircraft, v_ref(aircraft))
