"""Wind fields (NOTES section 5): the sinusoid and the linear field against their formulas, and
the realization contract (vmap = loop, dtype independence, common random numbers over
frequency).  The closed-form gradients and rates of every registered model against autodiff
are tests/test_components.py's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import DTYPES, rtol

from uavwind import wind
from uavwind.simulation.problem import wind_key
from uavwind.wind import LinearWind, SinusoidalSpec

N_POINTS = 24
FREQUENCIES_RAD_PER_FT = [1e-4, 2e-3, 0.05, 0.1]  # NOTES 5: sweeps span 1e-4 .. 1e-1 rad/ft
LENGTH_FT = 134.5**2 / 32.174


def _spec(frequency_rad_per_ft=0.05, phase_rate=0.7, dtype=jnp.float64):
    return SinusoidalSpec(
        mean_speed_low=jnp.asarray(10.0 / 134.5, dtype),
        mean_speed_high=jnp.asarray(30.0 / 134.5, dtype),
        eps_m=jnp.asarray(0.3, dtype),
        eps_psi=jnp.asarray(np.radians(20.0), dtype),
        frequency=jnp.asarray(frequency_rad_per_ft * LENGTH_FT, dtype),
        phase_rate=jnp.asarray(phase_rate, dtype),
    )


def _points(seed, n=N_POINTS, extent=20.0):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-extent, extent, (n, 3))
    t = rng.uniform(0.0, 300.0, n)
    return jnp.asarray(pos), jnp.asarray(t)


def test_sinusoidal_rate_is_nontrivial():
    """With a phase drift the time derivative and the gradient are both nonzero (so the
    autodiff comparison of tests/test_components.py is not 0 == 0)."""
    sm = wind.get("sinusoidal")
    params = sm.realize(_spec(0.05, phase_rate=0.7), wind_key(0, 1))
    pos, t = _points(8)
    s = jax.vmap(lambda r, tt: sm.sample(params, r, tt))(pos, t)
    assert np.abs(np.asarray(s.rate)[:, :2]).max() > 1e-3
    assert np.abs(np.asarray(s.gradient)[:, :2, :2]).max() > 1e-2
    # horizontal field: no vertical wind and no vertical derivative
    assert np.all(np.asarray(s.velocity)[:, 2] == 0) and np.all(np.asarray(s.gradient)[:, :, 2] == 0)


def test_sinusoidal_matches_notes_formula():
    """W = W_m [sin Psi_w, cos Psi_w, 0] with W_m, Psi_w of NOTES section 5, written here."""
    sm = wind.get("sinusoidal")
    p = sm.realize(_spec(2e-3, phase_rate=0.3), wind_key(5, 2))
    pos, t = _points(9)
    for r, tt in zip(np.asarray(pos), np.asarray(t)):
        nm, npsi = np.asarray(p.direction_m), np.asarray(p.direction_psi)
        assert abs(np.linalg.norm(nm) - 1) < 1e-15 and nm[2] == 0
        assert abs(np.linalg.norm(npsi) - 1) < 1e-15 and npsi[2] == 0
        om, nu = float(p.frequency), float(p.phase_rate)
        wm = float(p.mean_speed) * (1 + float(p.eps_m) * np.sin(om * nm @ r + float(p.phase_m) + nu * tt))
        psi = float(p.mean_direction) + float(p.eps_psi) * np.sin(om * npsi @ r + float(p.phase_psi) + nu * tt)
        expected = [wm * np.sin(psi), wm * np.cos(psi), 0.0]
        np.testing.assert_allclose(np.asarray(sm.sample(p, jnp.asarray(r), jnp.asarray(tt)).velocity), expected, rtol=0, atol=1e-13)
    # parameters lie in the configured ranges
    assert 10.0 / 134.5 <= float(p.mean_speed) <= 30.0 / 134.5
    for angle in (p.mean_direction, p.phase_m, p.phase_psi):
        assert 0.0 <= float(angle) < 2 * np.pi


def test_linear_field_closed_form():
    rng = np.random.default_rng(3)
    w0, g, wd = rng.normal(size=3), rng.normal(size=(3, 3)), rng.normal(size=3)
    params = LinearWind(jnp.asarray(w0), jnp.asarray(g), jnp.asarray(wd))
    model = wind.get("linear")
    assert model.realize(params, jax.random.key(0)) is params  # deterministic: the spec itself
    for _ in range(20):
        r, t = rng.normal(size=3) * 10, rng.uniform(0, 100)
        s = model.sample(params, jnp.asarray(r), jnp.asarray(t))
        np.testing.assert_allclose(np.asarray(s.velocity), w0 + g @ r + wd * t, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(np.asarray(s.gradient), g)
        np.testing.assert_array_equal(np.asarray(s.rate), wd)


def test_registry():
    assert {"none", "uniform", "linear", "sinusoidal"} <= set(wind.WIND_MODELS)
    with pytest.raises(KeyError, match="unknown wind model 'tornado'; allowed: .*sinusoidal"):
        wind.get("tornado")
    with pytest.raises(ValueError, match="registered already"):
        wind.register(wind.WindModel("linear", *[getattr(wind.get("sinusoidal"), f) for f in ("realize", "sample", "normalize")]))
    # Each model owns its config table; every key has a default, so a config needs only the model's name.
    assert set(wind.get("sinusoidal").keys) >= {"frequency_rad_per_ft", "eps_m", "mean_speed_fts"}
    assert all(not k.required for m in wind.WIND_MODELS.names() for k in wind.get(m).keys.values())


def test_vmap_over_keys_and_frequencies_equals_loop():
    sm = wind.get("sinusoidal")
    seeds = jnp.arange(6)
    freqs = jnp.asarray(FREQUENCIES_RAD_PER_FT) * LENGTH_FT
    r = jnp.asarray([3.0, -7.0, 0.5])
    t = jnp.asarray(12.5)
    base = _spec(phase_rate=0.4)

    def one(seed, freq):
        params = sm.realize(base._replace(frequency=freq), wind_key(11, seed))
        return params, sm.sample(params, r, t)

    grid_params, grid = jax.jit(jax.vmap(lambda s: jax.vmap(lambda f: one(s, f))(freqs)))(seeds)
    one_jit = jax.jit(one)
    for i, s in enumerate(np.asarray(seeds)):
        for j, f in enumerate(np.asarray(freqs)):
            p_loop, s_loop = one_jit(jnp.asarray(s), jnp.asarray(f))
            for leaf_grid, leaf_loop in zip(jax.tree_util.tree_leaves((grid_params, grid)), jax.tree_util.tree_leaves((p_loop, s_loop))):
                np.testing.assert_allclose(np.asarray(leaf_grid[i, j]), np.asarray(leaf_loop), rtol=1e-15, atol=1e-15)


def test_vmap_over_realizations_of_linear_spec_equals_loop():
    rng = np.random.default_rng(5)
    specs = LinearWind(jnp.asarray(rng.normal(size=(5, 3))), jnp.asarray(rng.normal(size=(5, 3, 3))), jnp.asarray(rng.normal(size=(5, 3))))
    model = wind.get("linear")
    r, t = jnp.asarray([1.0, 2.0, 3.0]), jnp.asarray(4.0)
    batched = jax.vmap(lambda sp: model.sample(sp, r, t))(specs)
    for i in range(5):
        sp = jax.tree_util.tree_map(lambda x: x[i], specs)
        one = model.sample(sp, r, t)
        np.testing.assert_allclose(np.asarray(batched.velocity[i]), np.asarray(one.velocity), rtol=1e-15, atol=1e-15)


def test_different_keys_give_different_realizations():
    sm = wind.get("sinusoidal")
    a = sm.realize(_spec(), wind_key(0, 0))
    b = sm.realize(_spec(), wind_key(0, 1))
    c = sm.realize(_spec(), wind_key(1, 0))
    assert float(a.phase_m) != float(b.phase_m) and float(a.phase_m) != float(c.phase_m)
    # the key depends on (base seed, index) alone
    d = sm.realize(_spec(), wind_key(0, 1))
    assert float(b.phase_m) == float(d.phase_m)


def test_same_key_same_realization_at_every_frequency():
    sm = wind.get("sinusoidal")
    key = wind_key(3, 4)
    ref = sm.realize(_spec(FREQUENCIES_RAD_PER_FT[0]), key)
    for f in FREQUENCIES_RAD_PER_FT[1:]:
        other = sm.realize(_spec(f), key)
        for name in ref._fields:
            if name == "frequency":
                assert float(getattr(other, name)) == pytest.approx(f * LENGTH_FT, rel=1e-15)
                continue
            np.testing.assert_array_equal(np.asarray(getattr(other, name)), np.asarray(getattr(ref, name)), err_msg=name)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_float32_and_float64_realizations_agree(seed):
    sm = wind.get("sinusoidal")
    key = wind_key(seed, 2)
    p64 = sm.realize(_spec(dtype=jnp.float64), key)
    p32 = sm.realize(_spec(dtype=jnp.float32), key)
    for name in p64._fields:
        a64, a32 = np.asarray(getattr(p64, name)), np.asarray(getattr(p32, name))
        assert a32.dtype == np.float32, name
        assert a64.dtype == np.float64, name
        np.testing.assert_allclose(a32, a64, rtol=1e-6, atol=1e-6, err_msg=name)
    # and the fields they give agree to float32 precision
    pos, t = _points(4, n=8, extent=2.0)
    for r, tt in zip(np.asarray(pos), np.asarray(t)):
        w64 = sm.sample(p64, jnp.asarray(r), jnp.asarray(tt)).velocity
        w32 = sm.sample(p32, jnp.asarray(r, jnp.float32), jnp.asarray(tt, jnp.float32)).velocity
        assert w32.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(w32), np.asarray(w64), rtol=0, atol=1e-5)


@pytest.mark.parametrize("dtype", DTYPES, ids=["float64", "float32"])
def test_sample_keeps_dtype(dtype):
    sm = wind.get("sinusoidal")
    p = sm.realize(_spec(dtype=dtype), wind_key(0, 0))
    s = sm.sample(p, jnp.ones(3, dtype), jnp.asarray(1.0, dtype))
    for leaf in s:
        assert leaf.dtype == jnp.dtype(dtype)
    lw = LinearWind(jnp.ones(3, dtype), jnp.eye(3, dtype=dtype), jnp.ones(3, dtype))
    s = wind.get("linear").sample(lw, jnp.ones(3, dtype), jnp.asarray(2.0, dtype))
    np.testing.assert_allclose(np.asarray(s.velocity), [4.0, 4.0, 4.0], rtol=rtol(dtype))
    assert s.velocity.dtype == jnp.dtype(dtype)
