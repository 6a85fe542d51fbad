"""Sine, cosine and arctangent that a vmapped flight evaluates once per element.

XLA:CPU's loop fusion recomputes a producer inside every fusion that reads it (and the
elemental emitter once per output element that needs it).  An RK4 stage reads each angle's
sine and cosine in a dozen places, so the compiled bench program evaluated 529 sines and 519
cosines (counted in the optimized HLO), and float64 sin/cos, scalar calls into libm, took
62 % of the time.  Here the batched evaluation runs inside a ``lax.cond`` whose outputs XLA
must keep in memory, so each is computed once per element and read by its consumers: 167
sines and 180 cosines, and 4.7x the throughput (benchmarks/README.md).  Both branches are
the same function (the runtime predicate only keeps XLA from removing the conditional), so
the values are exactly ``jnp.sin`` &c. of the same inputs, bit for bit (tested, and on 19
chunks of paper.toml); derivatives are those of the plain functions.  Without vmap (a single
flight) the plain functions run.  Only the outermost vmap holds: under a nested vmap the
inner predicate is batched, the conditional becomes a select, and the values are computed
as plainly (exactly, not faster); tangents are computed by the plain functions too.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def _held(fn):
    """``fn`` (elementwise; returns an array or a tuple of arrays) held in memory under vmap."""

    @jax.custom_batching.custom_vmap
    def batched(*args):
        return fn(*args)

    @batched.def_vmap
    def _rule(axis_size, in_batched, *args):
        if not any(in_batched):
            return fn(*args), jax.tree_util.tree_map(lambda _: False, jax.eval_shape(fn, *args))
        per_element = jax.vmap(fn, in_axes=tuple(0 if b else None for b in in_batched), axis_size=axis_size)
        # The predicate reads a batched argument: one XLA cannot fold (x == x), and either
        # branch is the same function.
        first = jnp.ravel(next(a for a, b in zip(args, in_batched) if b))
        if first.size == 0:
            out = per_element(*args)
        else:
            out = jax.lax.cond(first[0] == first[0], per_element, per_element, *args)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    @jax.custom_jvp
    def held(*args):
        return batched(*args)

    @held.defjvp
    def _jvp(primals, tangents):
        return held(*primals), jax.jvp(fn, primals, tangents)[1]

    return held


sincos = _held(lambda x: (jnp.sin(x), jnp.cos(x)))
sincos.__doc__ = """``(sin x, cos x)``, evaluated once per element under vmap (module docstring)."""

arctan2 = _held(jnp.arctan2)
arctan2.__doc__ = """``arctan2(y, x)``, evaluated once per element under vmap (module docstring)."""


# ------------------------------------------------------------------ polynomial sine and cosine

# Cody-Waite reduction by pi/2 in three parts (fdlibm's pio2_1, pio2_2 and the rest): the
# first two have 33 significant bits, so n * part is exact for |n| < 2^20.
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624879595063154e-21
_TWO_OVER_PI = 6.36619772367581382433e-01
# fdlibm's minimax kernels on [-pi/4, pi/4] (k_sin.c, k_cos.c).
_S = (-1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04,
      2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10)
_C = (4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05,
      -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11)
# Largest |x| reduced accurately: n = round(x 2/pi) below 2^20 keeps n * _PIO2_1 exact.
POLY_SINCOS_MAX = 2.0**19 * math.pi


def _poly(z, coefficients):
    out = coefficients[-1]
    for c in coefficients[-2::-1]:
        out = out * z + c
    return out


def _sincos_poly(x):
    """(sin x, cos x) of float64 ``x`` with |x| <= POLY_SINCOS_MAX: Cody-Waite reduction to
    r in [-pi/4, pi/4], fdlibm's kernels, the quadrant chosen with float arithmetic (AVX
    without AVX2 does not vectorize 64-bit integer operations)."""
    # Nearest integer as floor(. + 1/2) (vectorizes; jnp.round does not; ties either way keep |r| <= pi/4).
    n = jnp.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    z = r * r
    sin_r = r + r * z * _poly(z, _S)
    hz = 0.5 * z
    w = 1.0 - hz
    # fdlibm k_cos: 1 - hz rounded, and its rounding error added back, for |r| up to pi/4.
    cos_r = w + (((1.0 - w) - hz) + z * z * _poly(z, _C))
    quadrant = n - 4.0 * jnp.floor(n * 0.25)  # n mod 4, in floats
    swap = (quadrant == 1.0) | (quadrant == 3.0)
    s = jnp.where(swap, cos_r, sin_r)
    c = jnp.where(swap, sin_r, cos_r)
    s = jnp.where(quadrant >= 2.0, -s, s)
    c = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -c, c)
    # Beyond the reduction's range: NaN, which the flight's health counts (non-finite state).
    outside = ~(jnp.abs(x) <= POLY_SINCOS_MAX)
    return jnp.where(outside, jnp.nan, s), jnp.where(outside, jnp.nan, c)


def _sincos_vector(x):
    return _sincos_poly(x) if jnp.result_type(x) == jnp.float64 else (jnp.sin(x), jnp.cos(x))


_sincos_vector_held = _held(_sincos_vector)


@jax.custom_jvp
def sincos_vector(x):
    """``(sin x, cos x)`` as polynomials in jnp arithmetic (vectorized by XLA, unlike libm's
    scalar calls), held once per element under vmap like ``sincos``.

    float64: within 1 ulp of libm's for |x| up to 1e3 and 2 ulp (absolute error 1.1e-16)
    up to 2^19 pi (tested); beyond that the three-part Cody-Waite reduction loses bits and
    the values are NaN (a flight's health counts them), far beyond any phase a flight meets
    (|k . r| for 10 ft waves at 300 miles).  Other dtypes: ``jnp.sin`` and ``jnp.cos``.  Not bit-identical to ``sincos``:
    used where a model is new (the turbulence's modes), so no earlier number changes.
    """
    return _sincos_vector_held(x)


@sincos_vector.defjvp
def _sincos_vector_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos_vector(x)
    return (s, c), (c * dx, -s * dx)
