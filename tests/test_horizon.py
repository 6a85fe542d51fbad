"""The receding-horizon planner and the clairvoyant bound (issue #15).

Expected values come from central differences of the rollout, from the simulated flight of
the same commands, from the closed form of the linear shear (NOTES 6: the steady power
P_0 + a V^2 sin(Psi) cos(Psi) is least at 135 and 315 deg) and from calm air's optimum
(V_ref), never from the planner's own output.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uavwind
from uavwind import api, cli, flight
from uavwind.guidance import GuidanceEvents, Strategy
from uavwind.tracking import Command
from uavwind.config import ConfigError
from uavwind.guidance.horizon import HorizonState
from uavwind.normalization import wind_key
from uavwind.sensors import Measurement
from uavwind.wind import WindSample

from conftest import CONFIGS

PAPER = CONFIGS / "paper.toml"
SHEAR = CONFIGS / "shear.toml"
NOWIND = CONFIGS / "nowind.toml"


def at_start(config, overrides):
    """(problem, realized model, state, measurement, context) at the first update."""
    prob = uavwind.problem(str(config), overrides)
    comps = prob.components
    model, state, sensor_key = flight.start(prob.model, wind_key(prob.base_seed, 0), comps, prob.schedule.dt)
    measurement, context = flight.update_inputs(state, model, comps, prob.schedule.dt, sensor_key)
    return prob, model, state, measurement, context


@pytest.mark.parametrize("name, config, overrides", [
    ("clairvoyant", PAPER, {"wind.sinusoidal.frequency_rad_per_ft": 1e-3, "guidance.horizon_weight": "taper"}),
    ("clairvoyant", PAPER, {"wind.sinusoidal.frequency_rad_per_ft": 1e-3, "guidance.horizon_weight": "uniform"}),
    ("horizon", SHEAR, {"guidance.prediction": "taylor", "simulation.heading_deg": 30.0}),
    ("horizon_3d", CONFIGS / "vertical_gust.toml", {"guidance.prediction": "taylor"}),
], ids=["sinusoid-taper", "sinusoid-uniform", "shear-taylor", "gust-3d"])
def test_the_planner_gradient_equals_finite_differences_of_the_rollout(name, config, overrides):
    prob, _, state, measurement, context = at_start(config, {"guidance.strategy": name, **overrides})
    strategy = prob.components.strategy
    objective, lo, hi, _ = strategy.planning_problem(measurement, strategy.init(context), context)
    value_and_grad = jax.jit(jax.value_and_grad(objective))
    f = jax.jit(objective)
    rng = np.random.default_rng(15)
    for _ in range(3):
        # Inside the box, away from its faces (the clip there has one-sided derivatives).
        u = jnp.asarray(rng.uniform(0.6 * np.asarray(lo), 0.6 * np.asarray(hi)))
        value, g = value_and_grad(u)
        assert np.isfinite(float(value)) and np.all(np.isfinite(g)) and np.max(np.abs(g)) > 0
        # Central differences: O(h^2) truncation and O(eps J / h) round-off, both below 1e-9 of |g|.
        h = 1e-6
        fd = np.zeros(u.shape)
        for idx in np.ndindex(u.shape):
            e = jnp.zeros(u.shape).at[idx].set(h)
            fd[idx] = (float(f(u + e)) - float(f(u - e))) / (2 * h)
        np.testing.assert_allclose(np.asarray(g), fd, rtol=0, atol=1e-6 * np.max(np.abs(fd)))


@dataclasses.dataclass(frozen=True)
class Playback(Strategy):
    """Commands a fixed sequence, one per update (a test strategy)."""

    commands: tuple = ()

    def init(self, context):
        return jnp.int32(0)

    def update(self, measurement, state, context):
        table = jnp.asarray(self.commands)
        c = table[jnp.minimum(state, table.shape[0] - 1)]
        return Command(c[0], c[1], c[2]), state + 1, GuidanceEvents.none()


def test_the_rollout_in_the_true_field_reproduces_the_simulated_flight():
    """With the flight's step and one segment per update, the clairvoyant rollout of a plan is
    the simulated flight of that plan (the same closed_loop.advance, step for step); at the
    default 0.5 s rollout step its J differs by the measured rollout error stated here."""
    segments = 3
    over = {"wind.sinusoidal.frequency_rad_per_ft": 2e-3, "guidance.strategy": "clairvoyant",
            "guidance.segments": segments, "guidance.horizon_s": 4.0 * segments, "guidance.rollout_dt_s": 0.02,
            "guidance.horizon_weight": "uniform"}
    prob, model, state, measurement, context = at_start(PAPER, over)
    strategy = prob.components.strategy
    assert strategy.rollout_steps == 200
    rng = np.random.default_rng(3)
    _, lo, hi, _ = strategy.planning_problem(measurement, strategy.init(context), context)
    u = jnp.asarray(rng.uniform(np.asarray(lo), np.asarray(hi)))
    anchor = strategy._anchor(strategy.init(context), measurement.state)
    commands = strategy._commands(u, anchor, context)
    value, final, work = jax.jit(lambda c: strategy.rollout(c, measurement.state, context, context.loop))(commands)

    played = prob.components._replace(strategy=Playback(tuple(map(tuple, np.asarray(commands).tolist()))))
    schedule = prob.schedule._replace(updates=segments)
    summary = jax.jit(flight.run, static_argnums=(2, 3))(prob.model, wind_key(prob.base_seed, 0), played, schedule)
    for a, b in zip(jax.tree_util.tree_leaves(final), jax.tree_util.tree_leaves(summary.final)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
    assert float(work.power) == pytest.approx(float(summary.work.power), rel=1e-12)
    duration = schedule.duration
    flown = (float(summary.work.power) - 0.5 * (float(summary.final.airspeed) ** 2 - float(model.initial.airspeed) ** 2)
             - float(summary.final.position[2])) / duration
    assert float(value) == pytest.approx(flown, rel=1e-12)

    coarse = dataclasses.replace(strategy, rollout_steps=8)  # the default 0.5 s step
    value_coarse = float(jax.jit(lambda c: coarse.rollout(c, measurement.state, context, context.loop)[0])(commands))
    # Measured: 3e-5 relative here (RK4 at 0.5 s against the flight's 0.02 s).
    assert abs(value_coarse - float(value)) <= 1e-3 * abs(float(value))


@pytest.fixture(scope="module")
def sim():
    return lambda config, overrides: api.simulate(str(config), overrides)


def test_in_calm_air_the_planner_flies_the_no_wind_optimum_and_gains_nothing(sim):
    base = {"simulation.duration_s": 80.0}
    ref = sim(NOWIND, {**base, "guidance.strategy": "reference"})
    for name in ("horizon", "clairvoyant"):
        r = sim(NOWIND, {**base, "guidance.strategy": name})
        assert r.mean_power == pytest.approx(ref.mean_power, rel=1e-9)
        assert r.final_command["airspeed_fts"] == pytest.approx(ref.final_command["airspeed_fts"], abs=1e-6)
    # Started 5 ft/s fast, it returns to V_ref (the minimum-power speed) and spends no more
    # energy than the reference does on the same return.
    fast = {**base, "simulation.initial_airspeed_offset_fts": 5.0}
    ref = sim(NOWIND, {**fast, "guidance.strategy": "reference"})
    r = sim(NOWIND, {**fast, "guidance.strategy": "horizon"})
    assert r.final_state["airspeed_fts"] == pytest.approx(ref.final_state["airspeed_fts"], abs=0.05)
    assert r.energy_corrected_power <= ref.energy_corrected_power * (1 + 1e-6)


@pytest.mark.parametrize("name", ["horizon", "clairvoyant"])
def test_in_linear_shear_the_planner_turns_to_the_closed_form_heading(sim, name):
    """W_x = a y: the steady power P_0 + a V^2 sin(Psi) cos(Psi) is least at 135 and 315 deg;
    started at 45 deg (the most expensive heading) the planner ends within 1 deg of one."""
    r = sim(SHEAR, {"guidance.strategy": name, "simulation.heading_deg": 45.0, "simulation.duration_s": 400.0})
    heading = r.final_state["heading_deg"] % 360.0
    assert min(abs(heading - 135.0), abs(heading - 315.0)) < 1.0
    ref = sim(SHEAR, {"guidance.strategy": "reference", "simulation.heading_deg": 315.0, "simulation.duration_s": 400.0})
    assert r.final_state["airspeed_fts"] == pytest.approx(ref.final_state["airspeed_fts"], abs=2.0)


def test_the_plan_carried_between_updates_is_the_shifted_previous_plan():
    """Calm air, 5 ft/s fast, the previous plan [hold, V_ref]: with no iterations the update
    flies its shifted plan [V_ref, V_ref] (lower J than holding: the known optimum), and
    carries it."""
    over = {"guidance.strategy": "horizon", "guidance.iterations": 0, "simulation.initial_airspeed_offset_fts": 5.0}
    prob, _, state, measurement, context = at_start(NOWIND, over)
    strategy = prob.components.strategy
    v_ref, v0 = float(context.reference.airspeed), float(measurement.state.airspeed)
    psi, gamma = float(context.reference.heading), float(context.reference.flight_path)
    previous = HorizonState(jnp.asarray([[v0, psi, gamma], [v_ref, psi, gamma]]), strategy.init(context).track)
    command, carried, events = jax.jit(strategy.update)(measurement, previous, context)
    assert float(command.airspeed) == pytest.approx(v_ref, abs=1e-14)
    np.testing.assert_allclose(np.asarray(carried.plan), [[v_ref, psi, gamma]] * 2, rtol=0, atol=1e-14)
    # The same previous plan without the optimum in it ([hold, hold]) is carried as it is.
    hold = HorizonState(jnp.asarray([[v0, psi, gamma]] * 2), previous.track)
    command, carried, _ = jax.jit(strategy.update)(measurement, hold, context)
    assert float(command.airspeed) == pytest.approx(v0, abs=1e-14)
    # Segments of two updates: the next update is still inside the first segment, no shift.
    long = dataclasses.replace(strategy, segment_updates=2.0)
    lo, hi = long._box(long._anchor(previous, None), context)
    np.testing.assert_allclose(np.asarray(long._warm(previous.plan, long._anchor(previous, None), context, lo, hi)),
                               np.asarray((previous.plan[:, :2] - previous.plan[0, :2]) / jnp.stack(
                                   [context.params.dv_max, context.params.dpsi_max])), atol=1e-14)


@pytest.mark.parametrize("prediction", ["taylor", "track"])
def test_a_non_finite_prediction_holds_the_command_and_is_counted(prediction):
    prob, _, state, measurement, context = at_start(SHEAR, {"guidance.strategy": "horizon", "guidance.prediction": prediction})
    strategy = prob.components.strategy
    bad = measurement._replace(wind=WindSample(measurement.wind.velocity, jnp.full((3, 3), jnp.nan), measurement.wind.rate))
    init = strategy.init(context)
    if prediction == "track":  # an earlier sample, so the trust is computed (from the NaN gradient)
        init = init._replace(track=init.track._replace(valid=init.track.valid.at[0].set(True)))
    command, _, events = jax.jit(strategy.update)(bad, init, context)
    assert all(math.isfinite(float(c)) for c in command)
    if prediction == "taylor":
        assert bool(events.fallback)
        assert float(command.airspeed) == float(context.reference.airspeed)


@pytest.mark.parametrize("override, key", [
    ({"guidance.horizon_s": 6.0}, "horizon_s"),  # 2 segments of 3 s < update_s
    ({"guidance.rollout_dt_s": 5.0}, "rollout_dt_s"),
    ({"guidance.segments": 0}, "segments"),
    ({"guidance.iterations": -1}, "iterations"),
    ({"guidance.prediction": "oracle"}, "prediction"),
    ({"guidance.horizon_weight": "exponential"}, "horizon_weight"),
    ({"guidance.track_samples": 0}, "track_samples"),
    ({"guidance.strategy": "horizon_3d", "simulation.flight": "level"}, "flight"),
])
def test_bad_horizon_settings_exit_2(override, key, capsys):
    override = {"guidance.strategy": "horizon", **override}
    with pytest.raises(ConfigError, match=key):
        uavwind.load(str(CONFIGS / "scaneagle.toml"), override)
    args = ["simulate", str(CONFIGS / "scaneagle.toml")]
    for k, v in override.items():
        args += ["--set", f"{k}={v if not isinstance(v, (list, str)) else repr(v).replace(chr(39), chr(34))}"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err


SMALL = {"simulation.duration_s": 40.0, "sweep.strategies": ["reference", "horizon", "clairvoyant"], "sweep.headings_deg": [0.0, 120.0],
         "sweep.seeds": 2, "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": [1e-3]}}


def test_a_planner_sweep_equals_its_single_flights_and_is_invariant_to_the_device_count():
    ds = api.sweep(PAPER, SMALL, progress="quiet")
    assert np.all(ds["nonfinite_steps"].values == 0)
    for strategy in ("horizon", "clairvoyant"):
        for seed, heading in ((0, 0.0), (1, 120.0)):
            r = api.simulate(PAPER, {"simulation.duration_s": 40.0, "wind.sinusoidal.frequency_rad_per_ft": 1e-3,
                                     "guidance.strategy": strategy, "simulation.heading_deg": heading}, seed_index=seed)
            point = dict(strategy=strategy, seed=seed, heading=heading, frequency=1e-3)
            assert float(ds["mean_power"].sel(point)) == r.mean_power
    other = api.sweep(PAPER, SMALL, progress="quiet", devices=1)
    for name in ("mean_power", "energy_corrected_power", "final_heading_deg", "guidance_events"):
        np.testing.assert_array_equal(other[name].values, ds[name].values)
