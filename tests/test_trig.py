"""uavwind.trig: the held sine, cosine and arctangent equal jnp's bit for bit, under every
transformation the package uses, and keep XLA's conditional under vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavwind.trig import arctan2, sincos

from conftest import DTYPES


def _held(x, y):
    s, c = sincos(x)
    return s * c + arctan2(y, x) + s


def _plain(x, y):
    s, c = jnp.sin(x), jnp.cos(x)
    return s * c + jnp.arctan2(y, x) + s


@pytest.mark.parametrize("dtype", DTYPES)
def test_values_and_derivatives_equal_jnp(dtype):
    # Small and large arguments (the wind phases reach hundreds of radians), a zero, a NaN.
    # A NaN first: the predicate reads the first element, so the other branch runs too.
    x = jnp.asarray([jnp.nan, -3.0, -0.1, 0.0, 0.7, 2.5, 350.0, 1e4], dtype)
    y = jnp.asarray([1.0, 1.0, -2.0, 0.0, 0.3, -0.5, 4.0, -1e3], dtype)
    for transform in (
        lambda f: jax.vmap(f),
        lambda f: jax.jit(jax.vmap(f)),
        lambda f: jax.vmap(jax.grad(f, argnums=(0, 1))),
        lambda f: jax.jit(jax.vmap(jax.hessian(f))),
        lambda f: jax.vmap(jax.jacfwd(f)),
        lambda f: jax.grad(lambda a, b: jnp.sum(jax.vmap(f)(a, b))),
    ):
        got = jax.tree_util.tree_leaves(transform(_held)(x, y))
        want = jax.tree_util.tree_leaves(transform(_plain)(x, y))
        for g, w in zip(got, want):
            assert g.dtype == w.dtype
            np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


def test_unbatched_arguments_and_nested_vmap():
    x = jnp.linspace(-2.0, 2.0, 6)
    # y unbatched while x is batched, and per-element shapes that differ.
    got = jax.vmap(lambda a: arctan2(0.5, a))(x)
    np.testing.assert_array_equal(got, jnp.arctan2(0.5, x))
    rows = jnp.arange(18.0).reshape(6, 3) - 8.0
    np.testing.assert_array_equal(jax.vmap(arctan2)(rows, x), jax.vmap(jnp.arctan2)(rows, x))
    one = jnp.ones(1)
    np.testing.assert_array_equal(jax.vmap(lambda r: arctan2(r, one))(rows), jax.vmap(lambda r: jnp.arctan2(r, one))(rows))
    np.testing.assert_array_equal(jax.vmap(lambda r: arctan2(r, 1.5))(rows), jnp.arctan2(rows, 1.5))
    grid = jnp.stack([x, 2 * x])
    s, c = jax.vmap(jax.vmap(sincos))(grid)
    np.testing.assert_array_equal(s, jnp.sin(grid))
    np.testing.assert_array_equal(c, jnp.cos(grid))
    # No vmap at all: the plain functions.
    np.testing.assert_array_equal(sincos(x)[0], jnp.sin(x))


def test_vmapped_evaluation_is_a_conditional():
    """The mechanism: under vmap the batch's sines run inside one lax.cond (XLA keeps its
    outputs in memory instead of recomputing them in every consumer fusion)."""
    for f in (lambda a: sincos(a)[0] * sincos(a)[1], lambda a: arctan2(0.5, a)):
        optimized = jax.jit(jax.vmap(f)).lower(jnp.ones(8)).compile().as_text()
        assert "conditional(" in optimized


# ------------------------------------------------------------------ polynomial sine and cosine


def _ulps(got, want):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), np.finfo(np.float64).tiny))


@pytest.mark.parametrize("extent, ulps", [(1.0, 1), (1e3, 1), (2.0**19 * np.pi, 2)])
def test_polynomial_sincos_is_within_an_ulp_or_two_of_libm(extent, ulps):
    """Random arguments of both signs (every quadrant), plus the multiples of pi/2 near the
    range's end, where the reduction is hardest; 1 ulp up to 1e3, 2 beyond (libm's sin and
    cos, through NumPy, are the reference; both are within half an ulp of the true values)."""
    from uavwind.trig import sincos_vector

    rng = np.random.default_rng(0)
    x = rng.uniform(-extent, extent, 200_000)
    n = np.floor(extent / (np.pi / 2))
    x = np.concatenate([x, np.array([n, n - 1, n - 2, -n]) * (np.pi / 2), [0.0, -0.0, np.pi / 4, -np.pi / 4]])
    s, c = jax.jit(jax.vmap(sincos_vector))(jnp.asarray(x))
    assert _ulps(s, np.sin(x)).max() <= ulps and _ulps(c, np.cos(x)).max() <= ulps
    assert np.abs(np.asarray(s) - np.sin(x)).max() <= 1.2e-16 and np.abs(np.asarray(c) - np.cos(x)).max() <= 1.2e-16
    # The same values without vmap (the held evaluation is only a storage choice).
    one = jax.jit(sincos_vector)
    for i in (0, 1, len(x) - 5):
        assert [float(v) for v in one(jnp.asarray(x[i]))] == [float(s[i]), float(c[i])]


def test_polynomial_sincos_refuses_beyond_its_range_and_derives_like_sine():
    from uavwind.trig import POLY_SINCOS_MAX, sincos_vector

    x = jnp.asarray([POLY_SINCOS_MAX * 1.01, -POLY_SINCOS_MAX * 2, jnp.inf, -jnp.inf, jnp.nan])
    s, c = jax.vmap(sincos_vector)(x)
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))  # NaN, which a flight's health counts
    grid = jnp.linspace(-7.0, 7.0, 29)
    ds = jax.vmap(jax.grad(lambda v: sincos_vector(v)[0]))(grid)
    dc = jax.vmap(jax.grad(lambda v: sincos_vector(v)[1]))(grid)
    np.testing.assert_allclose(ds, np.cos(np.asarray(grid)), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(dc, -np.sin(np.asarray(grid)), rtol=0, atol=2.3e-16)
    # float32 runs libm's (the polynomials are float64's).
    s32, c32 = jax.vmap(sincos_vector)(jnp.asarray([0.3, 2.0], jnp.float32))
    assert s32.dtype == jnp.float32
    np.testing.assert_array_equal(s32, jnp.sin(jnp.asarray([0.3, 2.0], jnp.float32)))
