"""Closed-form gradient T1 and Hessian T2 of the projected power (the paper's single shot).

No automatic differentiation: every intermediate of ``projected_power`` carries its value,
gradient and Hessian with respect to delta = (dV, dPsi), written out by the chain rule.
The tests and ``uavwind check-hessian`` compare the result with jax.grad / jax.hessian.

Derivation (any delta; the paper evaluates at delta = 0).  Write V = V0 + dV, psi = Psi0 +
dPsi, s = sin psi, k = cos psi, D = d/d(dV, dPsi), and sym(p, q) = p q^T + q p^T.

 1. D V = (1, 0), D^2 V = 0;  D s = (0, k), D^2 s = diag(0, -s);  D k = (0, -s), D^2 k = diag(0, -k).
 2. Air velocity at t1: a = V s, b = V k (the dPsi-dependent parts of B1, B2):
        D a = (s, V k),  D^2 a = [[0, k], [k, -V s]]
        D b = (k, -V s), D^2 b = [[0, -s], [-s, -V k]]
    so D B1 = D a, D B2 = D b (the rest of B1, B2 is constant).
 3. (dx, dy) = M (B1, B2) with M = (c I - G)^-1 = [[c - W_yy, W_xy], [W_yx, c - W_xx]] / Q_level
    (Eq. DxDyComplete), linear in B.
 4. Projected wind W1 = W0 + W_t Delta t + G (dx, dy) = const + E (B1, B2), E = G M, so
        D W1_i = E_i0 D a + E_i1 D b,   D^2 W1_i = E_i0 D^2 a + E_i1 D^2 b.
 5. Ground velocity at t1: u = a + W1_x, w = b + W1_y (derivatives add).
 6. Wind rate (total derivative, held gradient): R_x = W_xx u + W_xy w + W_xt,
    R_y = W_yx u + W_yy w + W_yt, linear in (u, w).
 7. W_V' = R_x s + R_y k (Eq. WvBar2):
        D W_V'   = s D R_x + R_x D s + k D R_y + R_y D k
        D^2 W_V' = s D^2 R_x + R_x D^2 s + k D^2 R_y + R_y D^2 k + sym(D s, D R_x) + sym(D k, D R_y)
 8. I = rho_bar C_D0 V^3 + K / (rho_bar V) + V W_V' (Eq. minPbar3):
        D I   = (3 rho_bar C_D0 V^2 - K / (rho_bar V^2) + W_V') D V + V D W_V'
        D^2 I = (6 rho_bar C_D0 V + 2 K / (rho_bar V^3)) D V D V^T + sym(D V, D W_V') + V D^2 W_V'
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from uavwind.guidance.projected_power import LevelWind, projected_position, projection_is_singular, q_level
from uavwind.model.aircraft import Aircraft
from uavwind.numerics import matvec


class SecondOrder(NamedTuple):
    """Value, gradient T1 (2,) and Hessian T2 (2, 2) of I at one delta."""

    value: jnp.ndarray
    gradient: jnp.ndarray
    hessian: jnp.ndarray


def _sym(p, q):
    return jnp.outer(p, q) + jnp.outer(q, p)


def derivatives(delta, airspeed, heading, wind: LevelWind, aircraft: Aircraft, dt) -> SecondOrder:
    """I, T1 = dI/d(delta) and T2 = d^2 I/d(delta)^2 in closed form (steps 1-8 above)."""
    dtype = jnp.result_type(airspeed)
    v, psi = airspeed + delta[0], heading + delta[1]
    s, k = jnp.sin(psi), jnp.cos(psi)
    zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
    # 1.
    dv_ = jnp.stack([one, zero])
    ds, d2s = jnp.stack([zero, k]), jnp.diag(jnp.stack([zero, -s]))
    dk, d2k = jnp.stack([zero, -s]), jnp.diag(jnp.stack([zero, -k]))
    # 2.
    a, b = v * s, v * k
    da, d2a = jnp.stack([s, v * k]), jnp.array([[zero, k], [k, -v * s]])
    db, d2b = jnp.stack([k, -v * s]), jnp.array([[zero, -s], [-s, -v * k]])
    # 3.-4.
    g = wind.gradient
    c = 2.0 / dt
    q = jnp.where(projection_is_singular(wind, dt), one, q_level(wind, dt))
    m = jnp.array([[c - g[1, 1], g[0, 1]], [g[1, 0], c - g[0, 0]]]) / q
    e = g[:, 0:1] * m[0:1, :] + g[:, 1:2] * m[1:2, :]  # G M, in a fixed order
    dr = projected_position(delta, airspeed, heading, wind, dt)
    w1 = wind.velocity + matvec(g, dr) + wind.rate * dt
    dw1x, d2w1x = e[0, 0] * da + e[0, 1] * db, e[0, 0] * d2a + e[0, 1] * d2b
    dw1y, d2w1y = e[1, 0] * da + e[1, 1] * db, e[1, 0] * d2a + e[1, 1] * d2b
    # 5.
    u, du, d2u = a + w1[0], da + dw1x, d2a + d2w1x
    w, dw, d2w = b + w1[1], db + dw1y, d2b + d2w1y
    # 6.
    rx = g[0, 0] * u + g[0, 1] * w + wind.rate[0]
    ry = g[1, 0] * u + g[1, 1] * w + wind.rate[1]
    drx, d2rx = g[0, 0] * du + g[0, 1] * dw, g[0, 0] * d2u + g[0, 1] * d2w
    dry, d2ry = g[1, 0] * du + g[1, 1] * dw, g[1, 0] * d2u + g[1, 1] * d2w
    # 7.
    wv = rx * s + ry * k
    dwv = s * drx + rx * ds + k * dry + ry * dk
    d2wv = s * d2rx + rx * d2s + k * d2ry + ry * d2k + _sym(ds, drx) + _sym(dk, dry)
    # 8.
    rho, cd0, kk = aircraft.rho_bar, aircraft.cd0, aircraft.k
    value = rho * cd0 * v**3 + kk / (rho * v) + v * wv
    grad = (3.0 * rho * cd0 * v**2 - kk / (rho * v**2) + wv) * dv_ + v * dwv
    hess = (6.0 * rho * cd0 * v + 2.0 * kk / (rho * v**3)) * jnp.outer(dv_, dv_) + _sym(dv_, dwv) + v * d2wv
    return SecondOrder(value, grad, hess)
