"""Sine, cosine and arctangent of the flight: float64 polynomials that XLA vectorizes, each
evaluated once per element under vmap.

Two costs make these the flight's hot spot (benchmarks/README.md):

* XLA:CPU's loop fusion recomputes a producer inside every fusion that reads it, and an RK4
  stage reads each angle's sine and cosine in a dozen places, so unheld the optimized HLO
  would hold many times the sines and cosines the source writes.  Under vmap the batch's
  evaluation here runs inside a ``lax.cond`` whose outputs XLA must keep in memory
  (``held``), so each is computed once per element and read by its consumers.  The
  predicate (x == x on one element) only keeps XLA from removing the conditional; both
  branches are the same function, so holding changes no bit.  Only the outermost vmap
  holds: under a nested vmap the inner predicate is batched, the conditional becomes a
  select, and the values are computed as plainly (the same bits, not faster).
* float64 ``jnp.sin``, ``jnp.cos`` and ``jnp.arctan2`` are scalar calls into libm, one per
  element.  In float64 the functions below are polynomials in jnp arithmetic, which XLA
  vectorizes:

  - ``sincos``: Cody-Waite reduction by pi/2 in three parts, fdlibm's minimax kernels
    (k_sin.c, k_cos.c), the quadrant chosen with float arithmetic (AVX without AVX2 does
    not vectorize 64-bit integer operations).  Within 1 ulp of libm's for |x| <= 1e3 and
    2 ulp (absolute error 1.2e-16) up to ``POLY_SINCOS_MAX`` = 2^19 pi (tested); beyond,
    the reduction loses bits and the values are NaN, which a flight's health counts (the
    wind models refuse configs whose phases could get there).
  - ``arctan2``: fdlibm's atan (s_atan.c: five argument ranges, its 11-term kernel, the
    atan of each range's centre in two parts) applied to |y|/|x| folded into the range's
    transform, so one division; the quadrant as in e_atan2.c.  Within 1 ulp of libm's for
    finite arguments (tested over 12 decades of |y/x| and every quadrant); signed zeros as
    libm; both arguments infinite: NaN (libm: odd multiples of pi/4).

  Other dtypes run jnp's functions.  Derivatives are closed forms (``custom_jvp``): cos and
  -sin of the same evaluation; (x dy - y dx) / (x^2 + y^2).

Not bit-identical to libm: results computed with libm's sine, cosine and arctangent differ
from these in the last bits, and the closed loop amplifies that in chaotic flights.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def _hold(fn):
    """``fn`` (elementwise; returns an array or a tuple of arrays), its outputs held in memory
    under vmap: the batch's evaluation runs inside a ``lax.cond`` (module docstring)."""

    @jax.custom_batching.custom_vmap
    def batched(*args):
        return fn(*args)

    @batched.def_vmap
    def _rule(axis_size, in_batched, *args):
        if not any(in_batched):
            return fn(*args), jax.tree_util.tree_map(lambda _: False, jax.eval_shape(fn, *args))
        per_element = jax.vmap(fn, in_axes=tuple(0 if b else None for b in in_batched), axis_size=axis_size)
        if jax.default_backend() != "cpu":
            # The hold works around XLA:CPU's fusion; a GPU's conditional would read its
            # predicate back to the host at every evaluation.  The same values either way.
            return per_element(*args), jax.tree_util.tree_map(lambda _: True, jax.eval_shape(per_element, *args))
        # The predicate reads a batched argument: one XLA cannot fold (x == x), and either
        # branch is the same function.
        first = jnp.ravel(next(a for a, b in zip(args, in_batched) if b))
        if first.size == 0:
            out = per_element(*args)
        else:
            out = jax.lax.cond(first[0] == first[0], per_element, per_element, *args)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return batched


def held(fn, jvp):
    """``fn`` held in memory under vmap (``_hold``), with tangents
    ``jvp(primals, primal_outputs, tangents)``."""
    batched = _hold(fn)

    @jax.custom_jvp
    def function(*args):
        return batched(*args)

    @function.defjvp
    def _jvp(primals, tangents):
        out = function(*primals)
        return out, jvp(primals, out, tangents)

    return function


# ------------------------------------------------------------------ sine and cosine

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


def _sincos_kernels(x):
    """(sin r, cos r, n mod 4) of float64 ``x`` = r + n pi/2, |r| <= pi/4 (module docstring);
    NaN kernels beyond the reduction's range."""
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
    # Beyond the reduction's range: NaN, which the flight's health counts (non-finite state).
    outside = ~(jnp.abs(x) <= POLY_SINCOS_MAX)
    return jnp.where(outside, jnp.nan, sin_r), jnp.where(outside, jnp.nan, cos_r), quadrant


# The kernels are held on their own: XLA's loop fusion computes each output of a held
# evaluation in its own fusion, so holding sin x and cos x (each of which needs both
# kernels) as one evaluation would double the kernels' code and work; held on their own,
# each kernel is computed once and the quadrant's selections read them.
_held_kernels = _hold(_sincos_kernels)


def _sincos_poly(x):
    """(sin x, cos x) of float64 ``x`` (module docstring)."""
    sin_r, cos_r, quadrant = _held_kernels(x)
    swap = (quadrant == 1.0) | (quadrant == 3.0)
    s = jnp.where(swap, cos_r, sin_r)
    c = jnp.where(swap, sin_r, cos_r)
    s = jnp.where(quadrant >= 2.0, -s, s)
    c = jnp.where((quadrant == 1.0) | (quadrant == 2.0), -c, c)
    return s, c


_held_libm = _hold(lambda x: (jnp.sin(x), jnp.cos(x)))


@jax.custom_jvp
def sincos(x):
    """``(sin x, cos x)``: float64 polynomials with their kernels held once per element under
    vmap; other dtypes jnp's, held (module docstring)."""
    return _sincos_poly(x) if jnp.result_type(x) == jnp.float64 else _held_libm(x)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


# ------------------------------------------------------------------ arctangent

# fdlibm s_atan.c: atan(1/2), atan(1), atan(3/2), atan(inf) in two parts, and the kernel's
# coefficients (odd terms on z = t^2, evaluated as two polynomials in z^2).
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
            1.57079632679489655800e+00)
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
            6.12323399573676603587e-17)
_AT = (3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01,
       -1.11111104054623557880e-01, 9.09088713343650656196e-02, -7.69187620504482999495e-02,
       6.66107313738753120669e-02, -5.83357013379057348645e-02, 4.97687799461593236017e-02,
       -3.65315727442169155270e-02, 1.62858201153657823623e-02)
# e_atan2.c: pi and the rest of pi.
_PI = 3.1415926535897931160e+00
_PI_LO = 1.2246467991473531772e-16


def _arctan2_poly(y, x):
    """arctan2(y, x) of float64 arguments (module docstring)."""
    ax, ay = jnp.abs(x), jnp.abs(y)
    # Near the top of the float range the reductions' 2|x| + |y| etc. would overflow: scale
    # both by a power of two (exact; a ratio below 2^-1000 stays one that rounds atan to t).
    big = jnp.maximum(ax, ay) > 2.0**1000
    ax, ay = jnp.where(big, ax * 2.0**-8, ax), jnp.where(big, ay * 2.0**-8, ay)
    # s_atan.c's ranges of t = |y| / |x|: [0, 7/16), [7/16, 11/16), [11/16, 19/16),
    # [19/16, 39/16), beyond; each reduced to |t'| <= 7/16 about its centre c (0, 1/2, 1,
    # 3/2, inf) by t' = (t - c) / (1 + c t), written in |y| and |x| (one division).
    r1, r2, r3, r4 = (ay >= k * ax for k in (0.4375, 0.6875, 1.1875, 2.4375))
    pick = lambda options: jnp.where(r4, options[4], jnp.where(r3, options[3], jnp.where(
        r2, options[2], jnp.where(r1, options[1], options[0]))))
    num = pick((ay, 2.0 * ay - ax, ay - ax, ay - 1.5 * ax, -ax))
    den = pick((ax, 2.0 * ax + ay, ay + ax, ax + 1.5 * ay, ay))
    zero = (ax == 0.0) & (ay == 0.0)
    t = jnp.where(zero, 0.0, num / jnp.where(zero, 1.0, den))
    hi = jnp.where(zero, 0.0, pick((0.0,) + _ATAN_HI))
    lo = jnp.where(zero, 0.0, pick((0.0,) + _ATAN_LO))
    z = t * t
    w = z * z
    s1 = z * _poly(w, _AT[0::2])
    s2 = w * _poly(w, _AT[1::2])
    a = hi - ((t * (s1 + s2) - lo) - t)  # atan(|y| / |x|)
    # Quadrants (e_atan2.c); x = -0 with y != 0 is pi/2 exactly, as libm's.
    a = jnp.where(jnp.signbit(x) & ~((ax == 0.0) & (ay != 0.0)), _PI - (a - _PI_LO), a)
    return jnp.where(jnp.signbit(y), -a, a)


def _arctan2(y, x):
    return _arctan2_poly(y, x) if jnp.result_type(y, x) == jnp.float64 else jnp.arctan2(y, x)


def _arctan2_jvp(primals, out, tangents):
    (y, x), (dy, dx) = primals, tangents
    return (x * dy - y * dx) / (x * x + y * y)


arctan2 = held(_arctan2, _arctan2_jvp)
arctan2.__doc__ = """``arctan2(y, x)``: a float64 polynomial, once per element under vmap (module docstring)."""
