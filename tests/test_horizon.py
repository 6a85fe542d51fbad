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
from conftest import CONFIGS
from helpers import assert_refused

import uavwind
from uavwind import api, guidance
from uavwind.guidance import GuidanceEvents, Strategy
from uavwind.guidance.horizon import HorizonState
from uavwind.model.tracking import Command
from uavwind.simulation import flight
from uavwind.simulation.problem import wind_key
from uavwind.wind import WindSample

PAPER = CONFIGS / "paper.toml"
SHEAR = CONFIGS / "shear.toml"
NOWIND = CONFIGS / "nowind.toml"


def at_start(config, overrides):
    """(problem, realized model, state, measurement, context) at the first update, the state
    started by the reference strategy (its actuators at the law's value for V_ref, Psi_ref):
    the planner's own start costs a compile of the planner (4 s), or 12 s run op by op."""
    prob = uavwind.problem(str(config), overrides)
    comps = prob.components
    reference = comps._replace(strategy=guidance.get("reference"))
    start = jax.jit(flight.start, static_argnums=(2, 3))
    model, state, sensor_key = start(prob.model, wind_key(prob.base_seed, 0), reference, prob.schedule.dt)
    measurement, context = flight.update_inputs(state, model, comps, prob.schedule.dt, sensor_key)
    return prob, model, state, measurement, context


def test_the_planner_gradient_equals_finite_differences_of_the_rollout():
    """3-D (V_c, Psi_c, gamma_c in two segments, the altitude band's penalty) in the vertical
    gust, the tapered objective, the Taylor prediction."""
    prob, _, state, measurement, context = at_start(CONFIGS / "vertical_gust.toml",
                                                    {"guidance.strategy": "horizon_3d", "guidance.horizon_3d.prediction": "taylor"})
    strategy = prob.components.strategy
    objective, lo, hi, _ = strategy.planning_problem(measurement, strategy.init(context), context)
    value_and_grad = jax.jit(jax.value_and_grad(objective))
    f = lambda x: value_and_grad(x)[0]
    rng = np.random.default_rng(15)
    for _ in range(2):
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
            "guidance.clairvoyant.segments": segments, "guidance.clairvoyant.horizon_s": 4.0 * segments,
            "guidance.clairvoyant.rollout_dt_s": 0.02, "guidance.clairvoyant.weight": "uniform"}
    prob, _, _, measurement, context = at_start(PAPER, over)
    strategy = prob.components.strategy
    assert strategy.rollout_steps == 200
    _, lo, hi, _ = strategy.planning_problem(measurement, strategy.init(context), context)
    u = jnp.asarray(np.random.default_rng(3).uniform(np.asarray(lo), np.asarray(hi)))
    commands = strategy._commands(u, strategy._anchor(strategy.init(context)), context)

    # The flight of those commands, one per update, and the rollout from its first update.
    played = prob.components._replace(strategy=Playback(tuple(map(tuple, np.asarray(commands).tolist()))))
    schedule = prob.schedule._replace(updates=segments)
    key = wind_key(prob.base_seed, 0)
    summary = jax.jit(flight.run, static_argnums=(2, 3))(prob.model, key, played, schedule)

    @jax.jit
    def rollout(model):
        model, state, sensor_key = flight.start(model, key, played, schedule.dt)
        m, ctx = flight.update_inputs(state, model, played, schedule.dt, sensor_key)
        ctx = ctx._replace(options=context.options)  # the planner's options, not the playback's
        return [dataclasses.replace(strategy, rollout_steps=n).rollout(commands, m.state, ctx, ctx.loop)
                for n in (200, 8)]  # 8: the default 0.5 s step

    (value, final, work), (coarse, _, _) = rollout(prob.model)
    for a, b in zip(jax.tree_util.tree_leaves(final), jax.tree_util.tree_leaves(summary.final)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
    assert float(work.power) == pytest.approx(float(summary.work.power), rel=1e-12)
    flown = (float(summary.work.power) - 0.5 * (float(summary.final.airspeed) ** 2 - float(prob.model.initial.airspeed) ** 2)
             - float(summary.final.position[2])) / schedule.duration
    assert float(value) == pytest.approx(flown, rel=1e-12)
    # The rollout-step error of the default 0.5 s step against the flight's 0.02 s: measured
    # 2.1e-3 of J for this plan (1e-4 to 2e-2 across plans at 1e-2 rad/ft; horizon.py).
    assert abs(float(coarse) - float(value)) <= 5e-3 * abs(float(value))


# One program for the flights below: the shear config, its field set by value (calm air is a
# zero gradient), one duration.
FLY = {"simulation.duration_s": 120.0}


def fly(strategy, **overrides):
    return api.simulate(str(SHEAR), {**FLY, "guidance.strategy": strategy, **overrides})


CALM = {"wind.linear.gradient_per_s": [[0.0] * 3] * 3}


def test_in_calm_air_the_planner_flies_the_no_wind_optimum_and_gains_nothing():
    ref = fly("reference", **CALM)
    r = fly("horizon", **CALM)
    # The rollout's 0.5 s step puts its optimum 1e-6 ft/s off V_ref (measured), and the
    # planner's first updates move the command by 0.01 ft/s while it settles there.
    assert r.final_state["airspeed_fts"] == pytest.approx(ref.final_state["airspeed_fts"], abs=1e-4)
    assert r.final_state["heading_deg"] == pytest.approx(0.0, abs=1e-9)
    assert ref.mean_power * (1 - 1e-12) <= r.mean_power <= ref.mean_power * (1 + 1e-6)
    # Started 5 ft/s fast, it returns to V_ref (the minimum-power speed) and spends no more
    # energy than the reference does on the same return.
    ref = fly("reference", **CALM, **{"simulation.initial_airspeed_offset_fts": 5.0})
    r = fly("horizon", **CALM, **{"simulation.initial_airspeed_offset_fts": 5.0})
    assert r.final_state["airspeed_fts"] == pytest.approx(ref.final_state["airspeed_fts"], abs=0.05)
    assert r.energy_corrected_power <= ref.energy_corrected_power * (1 + 1e-6)


def test_in_linear_shear_the_planner_turns_to_the_closed_form_heading():
    """W_x = a y: the steady power rho C_D0 V^3 + K / (rho V) + a V^2 sin(Psi) cos(Psi) (NOTES 6
    at V_ref) is least at 135 and 315 deg, and there at the V minimizing it with
    sin cos = -1/2 (above V_ref: the shear pays a V^2 / 2).  Started at 45 deg, the most
    expensive heading, the planner ends within 1 deg and 0.5 ft/s of that optimum."""
    r = fly("horizon", **{"simulation.heading_deg": 45.0})
    heading = r.final_state["heading_deg"] % 360.0
    assert min(abs(heading - 135.0), abs(heading - 315.0)) < 1.0
    prob = uavwind.problem(str(SHEAR))
    ac, sc = prob.model.aircraft, prob.scales
    a = float(prob.model.wind.gradient[0, 1])
    v = np.linspace(0.4, 1.0, 600_001)
    power = float(ac.rho_bar) * float(ac.cd0) * v**3 + float(ac.k) / (float(ac.rho_bar) * v) - 0.5 * a * v**2
    assert r.final_state["airspeed_fts"] == pytest.approx(sc.speed_fts * v[np.argmin(power)], abs=0.5)


@pytest.fixture(scope="module")
def calm_update():
    """One compiled update of ``horizon`` (track prediction, no iterations) at the first update
    in calm air, 5 ft/s fast: ``(update(measurement, state), measurement, context, strategy)``.
    The context holds the closed loop (a function), so the program closes over it."""
    over = {**CALM, "guidance.strategy": "horizon", "guidance.horizon.iterations": 0, "simulation.initial_airspeed_offset_fts": 5.0}
    prob, _, _, measurement, context = at_start(SHEAR, over)
    strategy = prob.components.strategy
    return jax.jit(lambda m, s: strategy.update(m, s, context)), measurement, context, strategy


def test_the_plan_carried_between_updates_is_the_shifted_previous_plan(calm_update):
    """Calm air, 5 ft/s fast, the previous plan [hold, V_ref]: with no iterations the update
    flies its shifted plan [V_ref, V_ref] (lower J than holding: the known optimum), and
    carries it."""
    update, measurement, context, strategy = calm_update
    v_ref, v0 = float(context.reference.airspeed), float(measurement.state.airspeed)
    psi, gamma = float(context.reference.heading), float(context.reference.flight_path)
    track = strategy.init(context).track
    previous = HorizonState(jnp.asarray([[v0, psi, gamma], [v_ref, psi, gamma]]), track)
    command, carried, _ = update(measurement, previous)
    assert float(command.airspeed) == pytest.approx(v_ref, abs=1e-14)
    np.testing.assert_allclose(np.asarray(carried.plan), [[v_ref, psi, gamma]] * 2, rtol=0, atol=1e-14)
    # The previous plan without the optimum in it ([hold, hold]) is carried as it is.
    hold = HorizonState(jnp.asarray([[v0, psi, gamma]] * 2), track)
    command, carried, _ = update(measurement, hold)
    assert float(command.airspeed) == pytest.approx(v0, abs=1e-14)
    # Segments of two updates: the next update is still inside the first segment, no shift.
    long = dataclasses.replace(strategy, shift=0)
    context = context._replace(options=context.options._replace(segment_updates=jnp.asarray(2.0)))
    anchor = long._anchor(previous)
    lo, hi = long._box(anchor, context)
    scale = jnp.stack([context.params.dv_max, context.params.dpsi_max])
    np.testing.assert_allclose(np.asarray(long._warm(previous.plan, anchor, context, lo, hi)),
                               np.asarray((previous.plan[:, :2] - previous.plan[0, :2]) / scale), atol=1e-14)


def test_a_non_finite_prediction_holds_the_command_and_is_counted(calm_update):
    """A NaN gradient in the sample (an earlier sample on the track, so the trust is computed
    from it): every rollout is non-finite; the update holds the command, finite, counted."""
    update, measurement, context, strategy = calm_update
    w = measurement.wind
    bad = measurement._replace(wind=WindSample(w.velocity, jnp.full((3, 3), jnp.nan), w.rate))
    init = strategy.init(context)
    init = init._replace(track=init.track._replace(valid=init.track.valid.at[1].set(True)))
    command, carried, events = update(bad, init)
    assert all(math.isfinite(float(c)) for c in command) and np.all(np.isfinite(carried.plan))
    assert bool(events.fallback)
    assert float(command.airspeed) == float(context.reference.airspeed)


@pytest.mark.parametrize("override, key", [
    ({"guidance.horizon.horizon_s": 6.0}, "horizon_s"),  # 2 segments of 3 s < update_s
    ({"guidance.horizon.rollout_dt_s": 5.0}, "rollout_dt_s"),
    ({"guidance.horizon.segments": 0}, "segments"),
    ({"guidance.horizon.iterations": -1}, "iterations"),
    ({"guidance.horizon.prediction": "oracle"}, "prediction"),
    ({"guidance.horizon.weight": "exponential"}, "weight"),
    ({"guidance.horizon.track_samples": 0}, "track_samples"),
    ({"guidance.horizon_s": 8.0}, "moved to each planner"),  # the flat key of old configs: told where it moved
    ({"guidance.strategy": "horizon_3d", "simulation.flight": "level"}, "flight"),
])
def test_bad_horizon_settings_exit_2(override, key, capsys):
    override = {"guidance.strategy": "horizon", **override}
    assert_refused(CONFIGS / "scaneagle.toml", override, key, capsys)


def test_planner_flights_batched_equal_the_single_flights_bit_for_bit():
    """Two flights in one vmapped program (as a sweep batches them) and each alone (the
    program of the tests above): the same numbers, bit for bit."""
    prob = uavwind.problem(str(SHEAR), {**FLY, "guidance.strategy": "horizon"})
    model, comps, schedule = prob.model, prob.components, prob.schedule
    headings = (30.0, 120.0)

    def one(heading):
        m = model._replace(initial=model.initial._replace(heading=heading))
        return flight.run(m, wind_key(prob.base_seed, 0), comps, schedule)

    angles = jnp.stack([jnp.asarray(prob.scales.angle(h), model.initial.heading.dtype) for h in headings])
    batched = jax.jit(jax.vmap(one))(angles)
    for i, heading in enumerate(headings):
        alone = fly("horizon", **{"simulation.heading_deg": heading})
        assert float(batched.mean_power[i]) == alone.mean_power
        assert float(batched.energy_corrected_power[i]) == alone.energy_corrected_power


def test_the_steady_terminal_charges_the_speed_a_plan_ends_at():
    """In calm air from trim: the hold plan costs the trim power with or without the terminal
    term (its last command is V_ref, whose steady power is the trim's); a plan ending 10 ft/s
    fast is charged another horizon at that speed's steady power, rho_bar V^3 C_D0 + K /
    (rho_bar V) (NOTES 2), weighted T against the taper's T/2."""
    prob, _, state, measurement, context = at_start(NOWIND, {"guidance.strategy": "horizon"})
    strategy = prob.components.strategy
    assert strategy.terminal == "none" and strategy.weight == "taper"
    ac = prob.model.aircraft
    steady = lambda v: float(ac.rho_bar) * v**3 * float(ac.cd0) + float(ac.k) / (float(ac.rho_bar) * v)
    v_ref = float(context.reference.airspeed)
    hold = jnp.stack([jnp.asarray([v_ref, 0.0, 0.0])] * strategy.segments)
    fast = hold.at[-1, 0].set(v_ref + prob.scales.speed(10.0))

    @jax.jit
    def values(commands):
        return [dataclasses.replace(strategy, terminal=t).rollout(commands, measurement.state, context, context.loop)[0]
                for t in ("none", "steady")]

    none, with_tail = (float(v) for v in values(hold))
    assert none == pytest.approx(steady(v_ref), rel=1e-6) and with_tail == pytest.approx(none, rel=1e-6)
    none, with_tail = (float(v) for v in values(fast))
    v1 = v_ref + prob.scales.speed(10.0)
    assert with_tail == pytest.approx((0.5 * none + steady(v1)) / 1.5, rel=1e-12)
    assert with_tail > none  # the faster end is dearer than the horizon's own mean
