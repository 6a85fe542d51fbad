"""The seams: a wind model, a stateful strategy and a sensor model defined outside the package.

The components are the "Extending uavwind" example, executed from docs/extending.md
itself, plus two test-only ones defined here (a recorder strategy and a noise sensor); none
edits a file of the package.  Each test asserts what the component must do in the closed
loop, with expectations derived here from the component's definition:

* the rotating wind blows at its configured speed, in the direction its own ``realize``
  drew for the seed, so the upwind strategy ends flying into it;
* the strategy's state rides in the scan carry (its update count equals the number of
  guidance updates, where a lost carry would give 1);
* a biased sensor changes what the strategy sees, exactly by the bias, and nothing of the
  true flight; a random sensor's errors depend on (base seed, seed index, step) alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS, extending_example

import uavwind
from uavwind import config, guidance, settings, wind
from uavwind.guidance import GuidanceEvents, Strategy
from uavwind.model import sensors
from uavwind.simulation import flight
from uavwind.simulation.problem import wind_key

BASE = {"extends": str(CONFIGS / "scaneagle.toml"), "simulation": {"duration_s": 100.0}}
SPEED_FTS = 15.0


class RecorderState(NamedTuple):
    wind: jnp.ndarray  # (3,) last measured wind vector


@dataclass(frozen=True)
class Recorder(Strategy):
    """Flies the reference command and keeps the last measured wind vector."""

    turn_deg: float = 0.0

    def init(self, context):
        return RecorderState(jnp.zeros(3, context.reference.airspeed.dtype))

    def update(self, measurement, state, context):
        ref = context.reference
        return ref._replace(heading=ref.heading + math.radians(self.turn_deg)), RecorderState(measurement.wind.velocity), GuidanceEvents.none()


def _noise(key, state, sample, sigma):
    """A test sensor: Gaussian error of the measured wind, sigma per component."""
    error = sigma * jax.random.normal(key, (3,), sample.velocity.dtype)
    return sensors.Measurement(state, sample._replace(velocity=sample.velocity + error))


@pytest.fixture(scope="module", autouse=True)
def components():
    """Register the docs example's components and the test ones; unregister after."""
    namespace: dict = {"__name__": "docs_extending_example"}
    # dont_inherit: the block runs as its own module would, without this file's __future__ imports.
    exec(compile(extending_example(), "docs/extending.md", "exec", dont_inherit=True), namespace)
    guidance.register("test-recorder", Recorder())
    guidance.register("test-recorder-turning", Recorder(turn_deg=20.0))
    sensors.register(sensors.SensorModel(
        "test-noise", _noise, lambda table, scales: scales.speed(table["sigma_fts"]),
        keys={"sigma_fts": settings.number("test: wind error [ft/s]", 0, default=3.0)},
    ))
    yield namespace
    for registry, names in ((wind.WIND_MODELS, ["rotating"]), (sensors.SENSORS, ["wind_bias", "test-noise"]),
                            (guidance.STRATEGIES, ["upwind", "test-recorder", "test-recorder-turning"])):
        for name in names:
            registry.unregister(name)


def _config(**tables):
    cfg = {k: dict(v) for k, v in BASE.items() if isinstance(v, dict)}
    cfg["extends"] = BASE["extends"]
    for section, table in tables.items():
        cfg.setdefault(section.replace("__", "."), {}).update(table)
    return cfg


def _upwind_heading_deg(components, seed_index, dtype=jnp.float64):
    """Where the rotating wind of ``seed_index`` comes from (turn rate 0), by its own realize."""
    spec = components["RotatingWind"](jnp.asarray(1.0, dtype), jnp.asarray(0.0, dtype), jnp.asarray(0.0, dtype))
    phase = float(components["rotating_realize"](spec, wind_key(0, seed_index)).phase)
    return math.degrees(phase + math.pi) % 360.0


def _flight(cfg, seed_index=0):
    """(problem, raw Summary) of one flight through the shared compiled ``flight.run_compiled``."""
    prob = uavwind.problem(cfg)
    return prob, jax.device_get(flight.run_compiled(prob.model, wind_key(prob.base_seed, seed_index), prob.components, prob.schedule, False))


def _angle_error_deg(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_registered_components_are_configurable_and_documented_by_the_schema():
    sch = config.schema()
    assert set(sch["wind.rotating"]) == {"speed_fts", "turn_rate_deg_per_s"}
    assert "bias_fts" in sch["sensors.wind_bias"]
    assert sch["guidance.upwind"]["gain"].default == 0.5 and "gain" not in sch["guidance"]
    table = config.markdown_reference()
    assert "`[wind.rotating]` | `speed_fts`" in table and "`[guidance.upwind]` | `gain`" in table
    with pytest.raises(config.ConfigError, match=r"\[guidance.upwind\] gain = 2.*must be a number > 0, <= 1"):
        config.load(_config(wind={"model": "rotating"}, guidance={"strategy": "upwind"}, guidance__upwind={"gain": 2.0}))
    with pytest.raises(config.ConfigError, match=r"unknown key 'speed'.*speed_fts"):
        config.load(_config(wind={"model": "rotating"}, wind__rotating={"speed": 1.0}))


def test_simulate_a_new_wind_model_with_a_stateful_strategy(components):
    cfg = _config(wind={"model": "rotating"}, wind__rotating={"speed_fts": SPEED_FTS, "turn_rate_deg_per_s": 0.0},
                  guidance={"strategy": "upwind"})
    r = uavwind.simulate(cfg, record=True)
    tr = r.trajectory
    # The configured speed reaches the flight (through the model's own normalization).
    np.testing.assert_allclose(np.hypot(tr["wind_x_fts"], tr["wind_y_fts"]), SPEED_FTS, rtol=1e-12)
    # The strategy turned into the wind of this seed (tracking lag ~2 s, 100 s of flight).
    assert _angle_error_deg(r.final_state["heading_deg"], _upwind_heading_deg(components, 0)) < 0.5
    # Its state was carried: one count per guidance update (a lost carry gives 1) and the
    # filter converged to the true wind (gain 0.5, 25 updates).
    prob, summary = _flight(cfg)
    assert int(summary.strategy_state.updates) == prob.schedule.updates == 25
    np.testing.assert_allclose(np.hypot(*summary.strategy_state.wind) * prob.scales.speed_fts, SPEED_FTS, rtol=1e-6)


def test_strategy_options_come_from_the_strategys_own_table():
    cfg = _config(wind={"model": "rotating"}, guidance={"strategy": "upwind"}, guidance__upwind={"gain": 0.25})
    prob = uavwind.problem(cfg)
    assert float(prob.model.strategies["upwind"].gain) == 0.25 and prob.strategy == guidance.get("upwind")
    # gain 0.25 over 25 updates: the filtered wind is 1 - 0.75^25 of the true one (turn rate 0).
    cfg["wind.rotating"] = {"turn_rate_deg_per_s": 0.0}
    _, summary = _flight(cfg)
    filtered = np.hypot(*summary.strategy_state.wind) * prob.scales.speed_fts
    np.testing.assert_allclose(filtered, 20.0 * (1.0 - 0.75**25), rtol=1e-9)


def test_biased_sensor_changes_what_the_strategy_sees_and_nothing_else():
    bias_fts = [1.5, -2.0, 0.5]
    exact = _config(wind={"model": "rotating"}, guidance={"strategy": "test-recorder"})
    biased = _config(wind={"model": "rotating"}, guidance={"strategy": "test-recorder"},
                     sensors={"model": "wind_bias"}, sensors__wind_bias={"bias_fts": bias_fts})
    prob, s0 = _flight(exact)
    _, s1 = _flight(biased)
    seen = (np.asarray(s1.strategy_state.wind) - np.asarray(s0.strategy_state.wind)) * prob.scales.speed_fts
    np.testing.assert_allclose(seen, bias_fts, rtol=0, atol=1e-12)
    # The recorder's command ignores the measurement, so the true flight is bit for bit the same.
    for a, b in zip(jax.tree_util.tree_leaves((s0.final, s0.work, s0.mean_power)), jax.tree_util.tree_leaves((s1.final, s1.work, s1.mean_power))):
        np.testing.assert_array_equal(a, b)
    # A zero bias is the exact sensor, bit for bit.
    _, s2 = _flight({**biased, "sensors.wind_bias": {"bias_fts": [0.0, 0.0, 0.0]}})
    for a, b in zip(jax.tree_util.tree_leaves(s0), jax.tree_util.tree_leaves(s2)):
        np.testing.assert_array_equal(a, b)


def test_sensor_errors_are_common_to_the_strategies_of_a_seed():
    # Uniform wind: every flight meets the same true wind, so the recorded measurements
    # differ only by their sensor errors.
    def recorded(strategy, seed_index):
        cfg = _config(wind={"model": "uniform"}, guidance={"strategy": strategy}, sensors={"model": "test-noise"})
        prob, s = _flight(cfg, seed_index)
        return np.asarray(s.strategy_state.wind) * prob.scales.speed_fts - np.asarray([0.0, 20.0, 0.0])

    straight, turning = recorded("test-recorder", 0), recorded("test-recorder-turning", 0)
    np.testing.assert_allclose(straight, turning, rtol=0, atol=1e-12)  # same errors, other flight
    assert np.all(np.abs(straight) > 0) and np.max(np.abs(straight)) < 6 * 3.0
    assert np.all(np.abs(recorded("test-recorder", 1) - straight) > 1e-9)  # another seed, other errors


def test_sweep_over_a_new_models_key_with_the_new_strategy(components, tmp_path):
    """A new wind model's key and the new strategy's option as the sweep's axes; the
    strategy's declared output is a variable of the dataset."""
    rates, gains = [0.0, 0.5], [0.25, 0.5]
    cfg = _config(wind={"model": "rotating"})
    cfg["sweep"] = {"strategies": ["reference", "upwind"], "headings_deg": [0.0, 180.0], "seeds": 2,
                    "axes": {"wind.rotating.turn_rate_deg_per_s": rates, "guidance.upwind.gain": gains}}
    ds = uavwind.sweep(cfg, out=tmp_path / "out", progress="quiet", devices=1)  # one compile
    dim, gain = "wind.rotating.turn_rate_deg_per_s", "guidance.upwind.gain"
    assert ds["mean_power"].dims == ("strategy", dim, gain, "seed", "heading")
    assert list(ds[dim].values) == rates and list(ds[gain].values) == gains
    # The declared output: the filtered wind after 25 updates of gain g in the steady wind
    # (turn rate 0) is 1 - (1 - g)^25 of the true one; the reference declares none.
    out = ds["upwind_filtered_wind"]
    for g in gains:
        np.testing.assert_allclose(out.sel({"strategy": "upwind", dim: 0.0, gain: g}).values * 134.5,
                                   20.0 * (1.0 - (1.0 - g) ** 25), rtol=1e-9)
    assert np.all(np.isnan(out.sel(strategy="reference").values))
    # A flight of the sweep is the single flight with that option, bit for bit.
    one = uavwind.simulate({**cfg, "guidance.upwind": {"gain": 0.25}, "wind.rotating": {"turn_rate_deg_per_s": 0.5},
                            "guidance": {"strategy": "upwind"}, "simulation": {**cfg["simulation"], "heading_deg": 180.0}},
                           seed_index=1)
    assert one.mean_power == float(ds["mean_power"].sel({"strategy": "upwind", dim: 0.5, gain: 0.25, "seed": 1,
                                                          "heading": 180.0}))
    ds = ds.sel({gain: 0.5})
    # In the steady wind (turn rate 0) the upwind strategy ends into each seed's wind; the
    # reference holds its initial heading.
    final = ds["final_heading_deg"].sel({dim: 0.0})
    for seed in range(2):
        expected = _upwind_heading_deg(components, seed)
        for h in final["heading"].values:
            assert _angle_error_deg(float(final.sel(strategy="upwind", seed=seed, heading=h)), expected) < 0.5
            assert _angle_error_deg(float(final.sel(strategy="reference", seed=seed, heading=h)), h) < 1e-6
    # Uniform wind: the reference's power does not depend on the heading (Galilean invariance).
    ref = ds["mean_power"].sel({"strategy": "reference", dim: 0.0}).values
    np.testing.assert_allclose(ref, ref[0, 0], rtol=1e-9)
    figures = {p.name for p in (tmp_path / "out" / "figures").iterdir()}
    assert "benefit_vs_turn_rate_deg_per_s.png" in figures
