"""The boundary-layer and gust fields (issue #13 item 2): the profiles and shapes against their
formulas written here, the realization contract, bad input, sweep axes and
configs/shear_layer.toml.  Their closed-form gradients and rates against autodiff (at points
on both sides of the floor and of the 1-cosine's ends) are tests/test_components.py's."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS, G_FTS2, V_N_FTS, assert_close_scaled

from uavwind import cli, wind
from uavwind.config.schema import axis_values
from uavwind.config.validation import load
from uavwind.errors import ConfigError
from uavwind.model.normalization import Scales
from uavwind.simulation.problem import wind_key
from uavwind.montecarlo import grid

BASE = CONFIGS / "scaneagle.toml"
SCALES = Scales(speed_fts=V_N_FTS, weight_lb=44.0)
LENGTH_FT = V_N_FTS**2 / G_FTS2  # the normalized length unit


def _table(name, **settings):
    """The model's table: its defaults with ``settings`` replaced (dimensional)."""
    return {**{k: key.default for k, key in wind.get(name).keys.items()}, **settings}


def _params(name, dtype=jnp.float64, key=None, **settings):
    """Realized normalized parameters of model ``name`` with the given settings."""
    model = wind.get(name)
    spec = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), model.normalize(_table(name, **settings), SCALES))
    return model.realize(spec, wind_key(0, 1) if key is None else key)


def _sample_ft(name, params, position_ft, time_s=0.0):
    """The sample at a dimensional point, the wind in ft/s and its gradient in 1/s."""
    s = wind.get(name).sample(params, jnp.asarray(np.asarray(position_ft) / LENGTH_FT), jnp.asarray(time_s))
    return np.asarray(s.velocity) * V_N_FTS, np.asarray(s.gradient) * G_FTS2 / V_N_FTS, np.asarray(s.rate)


# ---------------------------------------------------------------- boundary layer


def test_linear_profile_is_beta_times_height_above_ground_everywhere():
    """W = beta (height + h) d for every h, below the ground too; dW/dh = beta d."""
    beta, height = 0.08, 50.0
    p = _params("boundary_layer", profile="linear", shear_per_s=beta, height_ft=height, direction_deg=90.0)
    for h in (-120.0, -50.0, 0.0, 0.05, 37.0, 900.0):
        w, g, rate = _sample_ft("boundary_layer", p, [123.0, -456.0, h])
        np.testing.assert_allclose(w, [beta * (height + h), 0.0, 0.0], rtol=0, atol=1e-12 * max(1.0, beta * abs(height + h)))
        np.testing.assert_allclose(g[:, 2], [beta, 0.0, 0.0], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(g[:, :2], 0.0)
        np.testing.assert_array_equal(rate, 0.0)


def test_power_profile_formula_reference_and_floor():
    """W_ref (z/z_ref)^p: W_ref at z_ref, the formula above the floor, held below it."""
    w_ref, z_ref, p_exp, z0, height = 25.3, 20.0, 0.142857, 0.1, 50.0
    p = _params("boundary_layer", profile="power", reference_speed_fts=w_ref, reference_height_ft=z_ref,
                exponent=p_exp, roughness_ft=z0, height_ft=height, direction_deg=90.0)
    w, _, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z_ref - height])
    assert w[0] == pytest.approx(w_ref, rel=1e-12)
    for z in (0.3, 5.0, 50.0, 333.0, 1500.0):
        w, g, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z - height])
        assert w[0] == pytest.approx(w_ref * (z / z_ref) ** p_exp, rel=1e-12)
        assert g[0, 2] == pytest.approx(p_exp * w_ref * (z / z_ref) ** p_exp / z, rel=1e-11)
    held = w_ref * (z0 / z_ref) ** p_exp
    for z in (z0, 0.5 * z0, 0.0, -10.0):
        w, g, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z - height])
        assert w[0] == pytest.approx(held, rel=1e-12)
        np.testing.assert_array_equal(g, 0.0)


def test_log_profile_is_zero_at_roughness_and_reference_at_reference_height():
    w_ref, z_ref, z0, height = 25.3, 20.0, 0.15, 50.0
    p = _params("boundary_layer", profile="log", reference_speed_fts=w_ref, reference_height_ft=z_ref,
                roughness_ft=z0, height_ft=height, direction_deg=90.0)
    w, _, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z_ref - height])
    assert w[0] == pytest.approx(w_ref, rel=1e-12)
    w, _, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z0 - height])
    assert abs(w[0]) <= 1e-12 * w_ref
    for z in (0.2, 3.0, 100.0, 1000.0):
        w, g, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z - height])
        assert w[0] == pytest.approx(w_ref * math.log(z / z0) / math.log(z_ref / z0), rel=1e-12)
        assert g[0, 2] == pytest.approx(w_ref / (z * math.log(z_ref / z0)), rel=1e-11)
    for z in (0.5 * z0, -3.0):  # below the floor: calm, no gradient
        w, g, _ = _sample_ft("boundary_layer", p, [0.0, 0.0, z - height])
        assert abs(w[0]) <= 1e-12 * w_ref
        np.testing.assert_array_equal(g, 0.0)


@pytest.mark.parametrize("direction_deg, unit", [(90.0, [1, 0]), (0.0, [0, 1]), (180.0, [0, -1]), (270.0, [-1, 0]),
                                                 (45.0, [math.sqrt(0.5), math.sqrt(0.5)])])
def test_direction_is_clockwise_from_north_the_wind_blows_toward(direction_deg, unit):
    """direction 90 blows along +x (east), 0 along +y (north); horizontal, any profile."""
    for profile in ("linear", "power", "log"):
        p = _params("boundary_layer", profile=profile, direction_deg=direction_deg)
        w, g, _ = _sample_ft("boundary_layer", p, [10.0, 20.0, 30.0])
        speed = math.hypot(w[0], w[1])
        assert speed > 1.0
        np.testing.assert_allclose(w, [unit[0] * speed, unit[1] * speed, 0.0], rtol=0, atol=1e-12 * speed)
        np.testing.assert_allclose(g[:2, 2], np.asarray(unit) * math.hypot(*g[:2, 2]), rtol=0, atol=1e-14)


def test_default_boundary_layer_is_the_shear_layer_along_x():
    """Defaults: the linear profile toward +x, beta = 0.05 1/s, 50 ft above ground."""
    w, g, _ = _sample_ft("boundary_layer", _params("boundary_layer"), [0.0, 0.0, 10.0])
    np.testing.assert_allclose(w, [0.05 * 60.0, 0.0, 0.0], rtol=0, atol=1e-12 * 3.0)
    assert g[0, 2] == pytest.approx(0.05, rel=1e-13)


def test_boundary_layer_realization_ignores_the_key():
    model = wind.get("boundary_layer")
    spec = model.normalize(_table("boundary_layer", profile="power"), SCALES)
    for key in (wind_key(0, 0), wind_key(0, 1), wind_key(9, 3)):
        assert model.realize(spec, key) is spec


# ---------------------------------------------------------------- gust


def _along(settings, s_ft):
    """The dimensional point at distance s_ft past the gust start along the front."""
    a = math.radians(settings.get("front_direction_deg", 0.0))
    return (settings.get("start_ft", 300.0) + s_ft) * np.array([math.sin(a), math.cos(a), 0.0])


@pytest.mark.parametrize("shape", ["one_minus_cosine", "pulse"])
def test_one_minus_cosine_shapes_match_the_standard_formula(shape):
    """MIL-F-8785C 1-cosine: (1 - cos(pi s/d))/2 rising over d; the pulse falls back over the next d."""
    d, amp = 400.0, np.array([2.0, -1.0, 8.0])
    settings = {"shape": shape, "length_ft": d, "amplitude_fts": list(amp), "front_direction_deg": 60.0, "start_ft": 150.0}
    p = _params("gust", **settings)
    for s in (-300.0, -1.0, 0.0, 50.0, 200.0, 399.0, 400.0, 401.0, 650.0, 799.0, 800.0, 801.0, 3000.0):
        rising = 0.5 * (1.0 - math.cos(math.pi * s / d))
        if shape == "one_minus_cosine":
            f = 0.0 if s < 0 else (rising if s <= d else 1.0)
        else:
            f = rising if 0 <= s <= 2 * d else 0.0
        w, _, rate = _sample_ft("gust", p, _along(settings, s) + np.array([0.0, 0.0, 77.0]))
        np.testing.assert_allclose(w, amp * f, rtol=0, atol=1e-12 * 8.0)
        np.testing.assert_array_equal(rate, 0.0)
    # half way up: half the amplitude, slope pi/(2 d) along n
    w, g, _ = _sample_ft("gust", p, _along(settings, d / 2))
    n = np.array([math.sin(math.radians(60.0)), math.cos(math.radians(60.0)), 0.0])
    np.testing.assert_allclose(w, amp / 2, rtol=1e-12)
    np.testing.assert_allclose(g, np.outer(amp, n) * math.pi / (2 * d), rtol=0, atol=1e-14)


def test_sinusoidal_gust_matches_formula_with_its_phase():
    d, amp = 600.0, np.array([0.0, 0.0, 10.0])
    settings = {"shape": "sinusoidal", "length_ft": d, "amplitude_fts": list(amp), "front_direction_deg": 0.0, "start_ft": 0.0}
    p = _params("gust", key=wind_key(4, 2), **settings)
    phi = float(p.phase)
    assert 0.0 <= phi < 2 * math.pi
    for s in (-900.0, 0.0, 123.0, 450.0, 5000.0):
        w, g, _ = _sample_ft("gust", p, [321.0, s, -20.0])  # front along +y: only y matters
        np.testing.assert_allclose(w, amp * math.sin(2 * math.pi * s / d + phi), rtol=0, atol=1e-11)
        np.testing.assert_allclose(g[2], [0.0, 10.0 * 2 * math.pi / d * math.cos(2 * math.pi * s / d + phi), 0.0],
                                   rtol=0, atol=1e-13)


def test_sinusoidal_gust_vmap_over_keys_equals_loop_and_keys_differ():
    model = wind.get("gust")
    spec = model.normalize(_table("gust", shape="sinusoidal"), SCALES)
    r, t = jnp.asarray([0.3, -1.2, 0.1]), jnp.asarray(5.0)
    keys = jax.vmap(lambda i: wind_key(3, i))(jnp.arange(6))

    def one(key):
        params = model.realize(spec, key)
        return params, model.sample(params, r, t)

    batched = jax.jit(jax.vmap(one))(keys)
    for i in range(6):
        looped = one(wind_key(3, i))
        for a, b in zip(jax.tree_util.tree_leaves(batched), jax.tree_util.tree_leaves(looped)):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-15, atol=1e-15)
    phases = np.asarray(batched[0].phase)
    assert len(set(phases.tolist())) == 6 and np.all((0 <= phases) & (phases < 2 * np.pi))
    # the draw is the model's own stream of the key, not the key's first uniform
    assert float(phases[0]) != pytest.approx(2 * np.pi * float(jax.random.uniform(keys[0], (), jnp.float64)))


def test_gust_phase_is_the_same_realization_in_float32_and_float64():
    key = wind_key(1, 5)
    p64, p32 = _params("gust", jnp.float64, key), _params("gust", jnp.float32, key)
    assert p32.phase.dtype == jnp.float32 and p64.phase.dtype == jnp.float64
    assert float(p32.phase) == pytest.approx(float(p64.phase), abs=1e-6)
    s32 = wind.get("gust").sample(p32, jnp.ones(3, jnp.float32), jnp.asarray(0.0, jnp.float32))
    assert all(leaf.dtype == jnp.float32 for leaf in s32)
    w64, _, _ = _sample_ft("gust", p64, np.ones(3) * LENGTH_FT)
    assert_close_scaled(np.asarray(s32.velocity) * V_N_FTS, w64, jnp.float32, factor=10.0)


# ---------------------------------------------------------------- config and CLI


def _config(section, **settings):
    model = section.rpartition(".")[2]
    return {"extends": str(BASE), "wind": {"model": model, model: settings}}


BAD = [
    ("gust-negative-length", "wind.gust", {"length_ft": -100.0}, ["[wind.gust]", "length_ft", "-100.0", "a number > 0"]),
    ("gust-zero-length", "wind.gust", {"length_ft": 0.0}, ["length_ft", "a number > 0"]),
    ("gust-unknown-shape", "wind.gust", {"shape": "square"},
     ["[wind.gust]", "shape", "'square'", "one of 'one_minus_cosine', 'pulse', 'sinusoidal'"]),
    ("gust-amplitude-length", "wind.gust", {"amplitude_fts": [1.0, 2.0]}, ["amplitude_fts", "a list of 3 numbers"]),
    ("profile-unknown", "wind.boundary_layer", {"profile": "cubic"},
     ["[wind.boundary_layer]", "profile", "'cubic'", "one of 'linear', 'power', 'log'"]),
    ("shear-negative", "wind.boundary_layer", {"shear_per_s": -0.01}, ["shear_per_s", "-0.01", "a number >= 0"]),
    ("height-negative", "wind.boundary_layer", {"height_ft": -5.0}, ["height_ft", "a number >= 0"]),
    ("roughness-at-reference-log", "wind.boundary_layer", {"profile": "log", "roughness_ft": 20.0},
     ["[wind.boundary_layer]", "roughness_ft", "20.0", "less than reference_height_ft = 20.0"]),
    ("roughness-above-reference-power", "wind.boundary_layer",
     {"profile": "power", "roughness_ft": 30.0, "reference_height_ft": 10.0}, ["roughness_ft", "less than reference_height_ft = 10.0"]),
]


@pytest.mark.parametrize("section, settings, needles", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_settings_are_one_config_error_naming_key_and_allowed(section, settings, needles):
    with pytest.raises(ConfigError) as e:
        load(_config(section, **settings))
    for needle in needles:
        assert needle in str(e.value), f"{needle!r} not in {e.value}"


def test_roughness_above_reference_height_is_fine_for_the_linear_profile():
    cfg = load(_config("wind.boundary_layer", profile="linear", roughness_ft=30.0))
    assert cfg["wind.boundary_layer"]["roughness_ft"] == 30.0


def test_bad_gust_length_on_the_command_line_exits_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(f'extends = "{BASE}"\n[wind]\nmodel = "gust"\n[wind.gust]\nlength_ft = -1.0\n')
    rc = cli.main(["simulate", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert str(path) in err and "[wind.gust] length_ft = -1.0: must be a number > 0" in err
    assert err.count("\n") == 1
    rc = cli.main(["simulate", str(CONFIGS / "shear_layer.toml"), "--set", "wind.boundary_layer.profile=cubic"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and "profile = 'cubic': must be one of 'linear', 'power', 'log'" in err


# ---------------------------------------------------------------- sweeps and configs/shear_layer.toml


@pytest.mark.parametrize("model, key, values, dim", [
    ("boundary_layer", "wind.boundary_layer.shear_per_s", [0.0, 0.05], "shear"),
    ("gust", "wind.gust.length_ft", [200.0, 800.0], "gust_length"),
])
def test_sweep_axes_change_a_normalized_leaf_and_name_their_dimension(model, key, values, dim):
    cfg = load({"extends": str(BASE), "wind": {"model": model},
                "sweep": {"strategies": ["reference"], "headings_deg": [0.0], "seeds": 1, "axes": {key: values}}})
    plan = grid.plan(cfg)
    axis = plan.axes[0]
    assert axis.key == key and axis.name == dim and dim in plan.dims
    assert len(axis.leaves) == 1
    (stacked,) = axis.leaves.values()
    unit = SCALES.time_s if dim == "shear" else 1.0 / LENGTH_FT
    np.testing.assert_allclose(np.asarray(stacked), np.asarray(values) * unit, rtol=1e-14)


def test_shear_layer_config_sweeps_beta_from_0_to_0_1_over_every_strategy():
    cfg = load(CONFIGS / "shear_layer.toml")
    assert cfg["wind"]["model"] == "boundary_layer" and cfg["wind.boundary_layer"]["profile"] == "linear"
    values = axis_values(cfg["sweep"]["axes"]["wind.boundary_layer.shear_per_s"])
    np.testing.assert_allclose(values, np.arange(11) * 0.01, rtol=0, atol=1e-15)
    assert cfg["sweep"]["seeds"] == 1
    assert cfg["sweep"]["strategies"] == load(CONFIGS / "paper.toml")["sweep"]["strategies"]
    plan = grid.plan(cfg)
    assert plan.dims == ("strategy", "shear", "seed", "heading")
    assert plan.shape == (6, 11, 1, 24)


@pytest.mark.parametrize("section, key, refused, accepted", [
    ("wind.sinusoidal", "frequency_rad_per_ft", 5.0, 0.5),
    ("wind.gust", "length_ft", 1.0, 10.0),
    ("wind.turbulence", "min_wavelength_ft", 1.0, 10.0),
])
def test_phases_beyond_the_polynomial_sines_range_are_refused(section, key, refused, accepted):
    """1200 s flights get up to ~5e5 ft from their start: waves of 1 ft or 5 rad/ft have
    phases beyond 2^19 pi (1.6e6 rad), where trig.sincos is NaN; a tenth of that is fine."""
    with pytest.raises(ConfigError) as e:
        load(_config(section, **{key: refused}))
    assert f"[{section}] {key}" in str(e.value) and "2^19 pi" in str(e.value) and "1200 s flight" in str(e.value)
    assert load(_config(section, **{key: accepted}))[section][key] == accepted
    # A table the config does not fly (inherited, or left beside another model) bounds nothing.
    model = section.rpartition(".")[2]
    unflown = {"extends": str(BASE), "wind": {"model": "uniform", model: {key: refused}}}
    assert load(unflown)[section][key] == refused


def test_a_phase_rate_beyond_the_range_is_refused_by_its_own_name():
    # nu t alone: 2^19 pi rad in 1200 s is 1.4e3 rad/s.
    with pytest.raises(ConfigError) as e:
        load(_config("wind.sinusoidal", phase_rate_rad_per_s=2e3))
    assert "[wind.sinusoidal] phase_rate_rad_per_s" in str(e.value) and "2^19 pi" in str(e.value)
    assert load(_config("wind.sinusoidal", phase_rate_rad_per_s=1e2))["wind.sinusoidal"]["phase_rate_rad_per_s"] == 1e2
