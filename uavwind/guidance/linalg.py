"""Determinants and adjugates of the small (1 x 1 to 3 x 3) matrices of the one-step problems,
written out so that their rounding is fixed by the code (see ``wind.base.ordered_sum``)."""

from __future__ import annotations

import jax.numpy as jnp

from uavwind.numerics import ordered_sum


def frobenius2(h):
    """Squared Frobenius norm, added in a fixed order (see wind.base.ordered_sum)."""
    n = h.shape[0]
    return ordered_sum([h[i, j] ** 2 for i in range(n) for j in range(n)])


def determinant_adjugate(h):
    """(det h, adj h) with adj h @ h = det h I, written out for n = 1, 2, 3."""
    n = h.shape[0]
    if n == 1:
        return h[0, 0], jnp.ones((1, 1), h.dtype)
    if n == 2:
        det = h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]
        return det, jnp.stack([jnp.stack([h[1, 1], -h[0, 1]]), jnp.stack([-h[1, 0], h[0, 0]])])
    if n == 3:
        c = lambda i, j: h[(i + 1) % 3, (j + 1) % 3] * h[(i + 2) % 3, (j + 2) % 3] - h[(i + 1) % 3, (j + 2) % 3] * h[(i + 2) % 3, (j + 1) % 3]
        cof = [[c(i, j) for j in range(3)] for i in range(3)]  # cyclic cofactors carry their signs
        det = ordered_sum([h[0, j] * cof[0][j] for j in range(3)])
        return det, jnp.stack([jnp.stack([cof[j][i] for j in range(3)]) for i in range(3)])
    raise ValueError(f"one-step problems have 1 to 3 decision coordinates, not {n}")
