"""uavwind.trig: float64 sine, cosine and arctangent within an ulp or two of libm's (NumPy's
np.sin, np.cos and np.arctan2 are the reference), float32 exactly jnp's; the same bits with
and without vmap and jit (holding is a storage choice); closed-form derivatives under
every transformation the package uses; XLA's conditional kept under vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DTYPES

from uavwind.trig import POLY_SINCOS_MAX, arctan2, sincos


def _ulps(got, want):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.finfo(np.float64).tiny))


def _held(x, y):
    s, c = sincos(x)
    return s * c + arctan2(y, x) + s


def _libm(x, y):
    s, c = np.sin(x), np.cos(x)
    return s * c + np.arctan2(y, x) + s


# Small and large arguments (the wind phases reach hundreds of radians), a zero, and every
# quadrant of (x, y); a NaN first: the predicate reads the first element, so the other branch runs too.
X = [np.nan, -3.0, -0.1, 0.0, 0.7, 2.5, 350.0, 1e4]
Y = [1.0, 1.0, -2.0, 0.0, 0.3, -0.5, 4.0, -1e3]


@pytest.mark.parametrize("dtype", DTYPES)
def test_values_with_and_without_vmap_and_jit(dtype):
    x, y = jnp.asarray(X, dtype), jnp.asarray(Y, dtype)
    got = [np.asarray(t(_held)(x, y)) for t in (jax.vmap, lambda f: jax.jit(jax.vmap(f)))]
    single = np.asarray([float(jax.jit(_held)(a, b)) for a, b in zip(x, y)], np.asarray(got[0]).dtype)
    unbatched = np.asarray(_held(x, y))
    for g in got[1:] + [single, unbatched]:
        np.testing.assert_array_equal(g, got[0])  # bit for bit: holding changes nothing
    if jnp.dtype(dtype) == jnp.float32:
        want = jax.vmap(lambda a, b: jnp.sin(a) * jnp.cos(a) + jnp.arctan2(b, a) + jnp.sin(a))(x, y)
        np.testing.assert_array_equal(got[0], np.asarray(want))  # float32: jnp's functions
    else:
        s, c = jax.vmap(sincos)(x)
        a = jax.vmap(arctan2)(y, x)
        finite = ~np.isnan(np.asarray(X))
        assert np.all(np.isnan(np.asarray(s)[~finite]))
        assert _ulps(np.asarray(s)[finite], np.sin(X)[finite]).max() <= 1
        assert _ulps(np.asarray(c)[finite], np.cos(X)[finite]).max() <= 1
        assert _ulps(np.asarray(a)[finite], np.arctan2(Y, X)[finite]).max() <= 1


@pytest.mark.parametrize("dtype", DTYPES)
def test_derivatives_are_the_closed_forms_under_every_transformation(dtype):
    """d sin = cos, d cos = -sin, d arctan2(y, x) = (x dy - y dx) / (x^2 + y^2), and their
    second derivatives, against NumPy's closed forms at the same points."""
    x, y = jnp.asarray(X[1:], dtype), jnp.asarray(Y[1:], dtype)
    xs, ys = np.asarray(x, np.float64), np.asarray(y, np.float64)
    r2 = np.where(xs**2 + ys**2 > 0, xs**2 + ys**2, np.nan)  # (0, 0): the arctangent has no derivative there
    # f = s c + atan2(y, x) + s: df/dx = cos 2x - y / r2 + cos x; df/dy = x / r2.
    want_grad = (np.cos(2 * xs) - ys / r2 + np.cos(xs), xs / r2)
    # d2f/dx2 = -2 sin 2x + 2 x y / r2^2 - sin x; d2f/dxdy = (y^2 - x^2) / r2^2; d2f/dy2 = -2 x y / r2^2.
    want_hess = ((-2 * np.sin(2 * xs) + 2 * xs * ys / r2**2 - np.sin(xs), (ys**2 - xs**2) / r2**2),
                 ((ys**2 - xs**2) / r2**2, -2 * xs * ys / r2**2))
    tol = 8 * float(jnp.finfo(dtype).eps)
    safe = ~np.isnan(r2)
    for transform in (lambda f: jax.vmap(jax.grad(f, argnums=(0, 1))), lambda f: jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1)))),
                      lambda f: jax.vmap(jax.jacfwd(f, argnums=(0, 1)))):
        for g, w in zip(transform(_held)(x, y), want_grad):
            scale = np.maximum(1.0, np.abs(w))
            assert np.all(np.abs(np.asarray(g, np.float64) - w)[safe] <= tol * 4 * scale[safe])
    hess = jax.jit(jax.vmap(jax.hessian(_held, argnums=(0, 1))))(x, y)
    for row, want_row in zip(hess, want_hess):
        for g, w in zip(row, want_row):
            scale = np.maximum(1.0, np.abs(w))
            assert np.all(np.abs(np.asarray(g, np.float64) - w)[safe] <= tol * 16 * scale[safe])
    # The gradient of a sum over a vmapped batch (how a planner differentiates a rollout).
    gx, gy = jax.grad(lambda a, b: jnp.sum(jax.vmap(_held)(a, b)), argnums=(0, 1))(x, y)
    np.testing.assert_array_equal(np.asarray(gx), np.asarray(jax.vmap(jax.grad(_held))(x, y)))


def test_unbatched_arguments_and_nested_vmap():
    x = jnp.linspace(-2.0, 2.0, 6)
    # y unbatched while x is batched, and per-element shapes that differ.
    got = jax.vmap(lambda a: arctan2(0.5, a))(x)
    np.testing.assert_array_equal(got, arctan2(jnp.full(6, 0.5), x))
    assert _ulps(got, np.arctan2(0.5, np.asarray(x))).max() <= 1
    rows = jnp.arange(18.0).reshape(6, 3) - 8.0
    np.testing.assert_array_equal(jax.vmap(arctan2)(rows, x), arctan2(rows, x[:, None]))
    one = jnp.ones(1)
    np.testing.assert_array_equal(jax.vmap(lambda r: arctan2(r, one))(rows), arctan2(rows, 1.0))
    grid = jnp.stack([x, 2 * x])
    s, c = jax.vmap(jax.vmap(sincos))(grid)
    np.testing.assert_array_equal(s, sincos(grid)[0])
    np.testing.assert_array_equal(c, sincos(grid)[1])


def test_vmapped_evaluation_is_a_conditional():
    """The mechanism: under vmap the batch's sines run inside one lax.cond (XLA keeps its
    outputs in memory instead of recomputing them in every consumer fusion)."""
    for f in (lambda a: sincos(a)[0] * sincos(a)[1], lambda a: arctan2(0.5, a)):
        optimized = jax.jit(jax.vmap(f)).lower(jnp.ones(8)).compile().as_text()
        assert "conditional(" in optimized


def test_off_the_cpu_the_evaluation_is_not_held(monkeypatch):
    """On a GPU a conditional reads its predicate back to the host: no hold there, and the
    same values (traced as if the default backend were a GPU; run here on the CPU)."""
    grid = jnp.linspace(-40.0, 40.0, 33)
    held_s, held_c = jax.jit(jax.vmap(sincos))(grid)
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    plain = jax.jit(jax.vmap(lambda a: sincos(a)))  # a new function: traced again, as if on a GPU
    assert "conditional(" not in plain.lower(grid).compile().as_text()
    s, c = plain(grid)
    np.testing.assert_array_equal(s, held_s)
    np.testing.assert_array_equal(c, held_c)


@pytest.mark.parametrize("extent, ulps", [(1.0, 1), (1e3, 1), (2.0**19 * np.pi, 2)])
def test_polynomial_sincos_is_within_an_ulp_or_two_of_libm(extent, ulps):
    """Random arguments of both signs (every quadrant), plus the multiples of pi/2 near the
    range's end, where the reduction is hardest; 1 ulp up to 1e3, 2 beyond (libm's sin and
    cos are within half an ulp of the true values)."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-extent, extent, 200_000)
    n = np.floor(extent / (np.pi / 2))
    x = np.concatenate([x, np.array([n, n - 1, n - 2, -n]) * (np.pi / 2), [0.0, -0.0, np.pi / 4, -np.pi / 4]])
    s, c = jax.jit(jax.vmap(sincos))(jnp.asarray(x))
    assert _ulps(s, np.sin(x)).max() <= ulps and _ulps(c, np.cos(x)).max() <= ulps
    assert np.abs(np.asarray(s) - np.sin(x)).max() <= 1.2e-16 and np.abs(np.asarray(c) - np.cos(x)).max() <= 1.2e-16
    # The same values without vmap (the held evaluation is only a storage choice).
    one = jax.jit(sincos)
    for i in (0, 1, len(x) - 5):
        assert [float(v) for v in one(jnp.asarray(x[i]))] == [float(s[i]), float(c[i])]


def test_polynomial_sincos_is_nan_beyond_its_range():
    x = jnp.asarray([POLY_SINCOS_MAX * 1.01, -POLY_SINCOS_MAX * 2, jnp.inf, -jnp.inf, jnp.nan])
    s, c = jax.vmap(sincos)(x)
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))  # NaN, which a flight's health counts


def test_polynomial_arctan2_is_within_an_ulp_of_libm_in_every_quadrant():
    """|y/x| over 12 decades about 1 (the five ranges of the reduction and their edges),
    both signs of each; magnitudes up to the largest float; the special values of e_atan2.c
    (signed zeros, infinities)."""
    rng = np.random.default_rng(1)
    n = 400_000
    ratio = 10.0 ** rng.uniform(-6.0, 6.0, n)
    edges = np.array([0.4375, 0.6875, 1.1875, 2.4375])
    ratio[:400] = np.repeat(edges, 100) * (1.0 + rng.uniform(-1e-15, 1e-15, 400))
    x = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-3.0, 3.0, n)
    y = rng.choice([-1.0, 1.0], n) * ratio * np.abs(x)
    a = np.asarray(jax.jit(jax.vmap(arctan2))(jnp.asarray(y), jnp.asarray(x)))
    assert _ulps(a, np.arctan2(y, x)).max() <= 1
    # The whole finite range: magnitudes from 1e-300 to the largest float (where the
    # reduction's 2|x| + |y| would overflow without the scaling).
    big = np.array([np.finfo(float).max, 1e308, 9e307, 1e300, 1e-300])
    ys, xs = (v.ravel() for v in np.meshgrid(np.concatenate([big, -big, big * 0.6]), np.concatenate([big, -big])))
    a = np.asarray(jax.jit(jax.vmap(arctan2))(jnp.asarray(ys), jnp.asarray(xs)))
    assert _ulps(a, np.arctan2(ys, xs)).max() <= 1
    special = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf])
    ys, xs = (v.ravel() for v in np.meshgrid(special, special))
    both_infinite = np.isinf(ys) & np.isinf(xs)
    a = np.asarray(jax.vmap(arctan2)(jnp.asarray(ys), jnp.asarray(xs)))
    want = np.arctan2(ys, xs)
    assert np.all(np.isnan(a[both_infinite]))  # the stated exception
    ok = ~both_infinite
    assert _ulps(a[ok], want[ok]).max() <= 1 and np.array_equal(np.signbit(a[ok]), np.signbit(want[ok]))
    # Zero and x = -0 exactly as libm: 0, pi, +-pi/2.
    exact = ok & ((ys == 0) | (xs == 0)) & ~np.isinf(ys)
    np.testing.assert_array_equal(a[exact], want[exact])


def test_float32_runs_jnp():
    x = jnp.asarray([0.3, 2.0], jnp.float32)
    s, c = jax.vmap(sincos)(x)
    assert s.dtype == jnp.float32
    np.testing.assert_array_equal(s, jnp.sin(x))
    np.testing.assert_array_equal(jax.vmap(arctan2)(x, x[::-1]), jnp.arctan2(x, x[::-1]))
