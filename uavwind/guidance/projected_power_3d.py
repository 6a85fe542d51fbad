"""The projected power I(dV, dPsi, dgamma) of 3-D flight, with its closed-form T1 and T2.

The paper derives its single shot in (dV, dPsi, dgamma) (the 3 x 3 T2 of its Taylor
expansion) and then evaluates only level flight, where Eq. minPbar3 drops the vertical wind,
the vertical gradients and W_gamma'.  Here they are kept (NOTES section 3, last line).  With
V = V0 + dV, psi = Psi0 + dPsi, gamma = gamma0 + dgamma (V0, Psi0, gamma0 measured),
c = 2 / Delta t and the gradient G = dW/d(x, y, h) held at its t0 value:

 1. Air-velocity direction and its normal in the vertical plane (Eqs. X/Y/HdotNormalized,
    WvdotNormalized, WgammadotNormalized):
        e_V = (cos g sin psi, cos g cos psi, sin g),   e_g = (sin g sin psi, sin g cos psi, -cos g)
 2. Position over Delta t by the trapezoid rule on r' = V e_V + W (the 3-D Eq. DxDyComplete):
        (c I - G) dr = B,   B = V0 e_V(Psi0, gamma0) + V e_V + 2 W0 + W_t Delta t
    so dr = adj(c I - G) B / Q, Q = det(c I - G) (void, and counted, where |Q| < 1e-6 c^3).
 3. Projected wind W1 = W0 + G dr + W_t Delta t; ground velocity u = V e_V + W1.
 4. Wind rate R = G u + W_t (total derivative, held gradient); W_V' = R . e_V, W_g' = R . e_g.
 5. Steady flight at t0 + Delta t (V' = gamma' = 0, mu = 0: Eqs. VdotNormalized and
    CL_level), so rho_bar V^2 C_L = cos g - W_g' and
        I = rho_bar C_D0 V^3 + K (cos g - W_g')^2 / (rho_bar V) + V sin g + V W_V'.

With ``energy`` the objective is the energy-corrected projected power

        J = I - d/dt(V^2/2 + h) = I - V sin g - W1_h,

the power that leaves the aircraft's total energy (drag and wind work, less the updraft):
for an unpowered aircraft -J is the projected energy-state rate, and no adjustment can win
by spending altitude.  This objective is not the paper's (whose I rewards a descent at the
rate V sin g); it is offered because the paper's I prefers a dive wherever one is allowed.

T1 and T2 come from the same expression evaluated on second-order jets (``jet.Jet``: the
product and chain rules written out), so there is one copy of the equations.  In horizontal
wind without vertical gradients, at gamma0 = dgamma = 0, I equals the level-flight
``projected_power`` (B_h = 0, so dh = 0, W_g' = 0 and cos g = 1).
"""

from __future__ import annotations

import jax.numpy as jnp

from uavwind.guidance.jet import Jet, sincos, value
from uavwind.guidance.linalg import determinant_adjugate
from uavwind.guidance.second_order import SecondOrder
from uavwind.model.aircraft import Aircraft
from uavwind.model.dynamics import FlightState
from uavwind.numerics import ordered_sum
from uavwind.wind.base import WindSample

# |Q| below this fraction of c^3 makes the position projection void (as SINGULAR_Q in 2-D).
SINGULAR_Q3 = 1e-6


def _system(wind: WindSample, dt):
    """(Q, adj(c I - G)) of step 2."""
    c = 2.0 / dt
    eye = jnp.eye(3, dtype=jnp.result_type(wind.gradient))
    return determinant_adjugate(c * eye - wind.gradient)


def projection_is_singular_3d(wind: WindSample, dt):
    """True where |Q| < SINGULAR_Q3 c^3 or Q is not finite: the projected position is void."""
    q, _ = _system(wind, dt)
    return ~((jnp.abs(q) >= SINGULAR_Q3 * (2.0 / dt) ** 3) & jnp.isfinite(q))


def _matvec(m, x):
    """m @ x for a plain 3 x 3 m and three plain numbers or jets, added in a fixed order."""
    return [ordered_sum([m[i, j] * x[j] for j in range(3)]) for i in range(3)]


def _dot(x, y):
    return ordered_sum([x[i] * y[i] for i in range(3)])


def _power(delta, state: FlightState, wind: WindSample, aircraft: Aircraft, dt, energy: bool):
    """Steps 1-5 on three plain numbers or three jets ``delta``."""
    v = state.airspeed + delta[0]
    sp, cp = sincos(state.heading + delta[1])
    sg, cg = sincos(state.flight_path + delta[2])
    e_v = [cg * sp, cg * cp, sg]
    e_g = [sg * sp, sg * cp, -cg]
    s0, c0 = sincos(state.heading)
    sg0, cg0 = sincos(state.flight_path)
    a0 = [state.airspeed * cg0 * s0, state.airspeed * cg0 * c0, state.airspeed * sg0]
    air = [v * e for e in e_v]
    w0, g, wt = wind.velocity, wind.gradient, wind.rate
    q, adj = _system(wind, dt)
    q = jnp.where(projection_is_singular_3d(wind, dt), 1.0, q)  # guarded; callers count the event
    b = [a0[i] + air[i] + 2.0 * w0[i] + wt[i] * dt for i in range(3)]
    dr = [x / q for x in _matvec(adj, b)]
    gdr = _matvec(g, dr)
    w1 = [w0[i] + gdr[i] + wt[i] * dt for i in range(3)]
    gu = _matvec(g, [air[i] + w1[i] for i in range(3)])
    rate = [gu[i] + wt[i] for i in range(3)]
    wv, wg = _dot(rate, e_v), _dot(rate, e_g)
    lift = cg - wg  # rho_bar V^2 C_L of steady flight (Eq. CL_level with mu = 0)
    rho, cd0, k = aircraft.rho_bar, aircraft.cd0, aircraft.k
    drag_power = rho * cd0 * v**3 + k * lift**2 / (rho * v)
    if energy:
        return drag_power + v * wv - w1[2]
    return drag_power + v * sg + v * wv


def projected_power_3d(delta, state: FlightState, wind: WindSample, aircraft: Aircraft, dt, energy: bool = False):
    """I (or, with ``energy``, J) at the adjustment ``delta`` (module docstring).

    Args:
        delta: (3,) adjustment (dV normalized, dPsi rad, dgamma rad).
        state: the measured flight state (V0, Psi0, gamma0; the position is not used).
        wind: the in-situ wind sample (vector, 3 x 3 gradient, rate), all three components.
        aircraft: the aircraft.
        dt: the update interval Delta t (normalized).
        energy: (static) the energy-corrected objective J instead of the paper's I.

    Returns:
        The projected normalized power.
    """
    return _power([delta[0], delta[1], delta[2]], state, wind, aircraft, dt, energy)


def derivatives_3d(delta, state: FlightState, wind: WindSample, aircraft: Aircraft, dt, energy: bool = False) -> SecondOrder:
    """I, T1 (3,) and T2 (3, 3) at ``delta`` in closed form (the expression on jets)."""
    jets = [Jet.variable(delta[i], i, 3) for i in range(3)]
    out = _power(jets, state, wind, aircraft, dt, energy)
    return SecondOrder(value(out), out.gradient, out.hessian)
