"""Sums in a fixed order: what every equation with a short sum uses, so that the association,
and with it the last bits of a flight, does not depend on the program XLA builds."""

from __future__ import annotations


def ordered_sum(terms):
    """t0 + t1 + ... added left to right.

    Reductions (``jnp.sum``) over tiny axes let XLA's CPU backend pick the association, and
    it picks differently for different programs (one device or two), which changes last bits
    that a chaotic closed loop then amplifies.  Written-out additions fix the order.
    """
    total = terms[0]
    for term in terms[1:]:
        total = total + term
    return total


def dot(a, b):
    """Sum over the last axis of ``a * b`` in a fixed order."""
    return ordered_sum([a[..., j] * b[..., j] for j in range(a.shape[-1])])


def matvec(matrix, vector):
    """``matrix @ vector`` in a fixed order (and as broadcasts: under vmap XLA's CPU backend
    runs tiny batched dot products far slower than elementwise arithmetic)."""
    return ordered_sum([matrix[..., :, j] * vector[..., None, j] for j in range(vector.shape[-1])])
