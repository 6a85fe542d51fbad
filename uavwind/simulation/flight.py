"""One closed-loop flight: ``init`` and ``step`` composed under ``lax.scan``.

Time is organised as ``updates`` guidance intervals of ``steps_per_update`` RK4 steps:
an outer scan recomputes the command from the in-situ measurement at the start of each
interval (or of each of its ``Strategy.updates_per_interval`` equal parts) and holds it; an
inner scan integrates the tracking loop.  No Python loop runs
over time, and everything composes under ``jit`` and ``vmap``.  One step is
``closed_loop.advance`` (dynamics, tracking and rate limits) plus the health counters.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from uavwind.guidance.base import GuidanceContext, GuidanceEvents, GuidanceParams, Strategy
from uavwind.model.aircraft import Aircraft, load_factor, reference_flight_path, v_min, v_ref
from uavwind.model.closed_loop import Loop, Work, advance, vector_field
from uavwind.model.dynamics import Controls, FlightState
from uavwind.model.sensors import SensorModel
from uavwind.model.tracking import Command, TrackingGains
from uavwind.wind.base import WindModel


class Schedule(NamedTuple):
    """Static time grid: step ``dt`` (normalized), steps per guidance update, number of
    updates, and the samples per update of a stateful sensor model (``SensorModel.rate_hz``;
    a whole multiple of the strategy's ``updates_per_interval``)."""

    dt: float
    steps_per_update: int
    updates: int
    samples_per_update: int = 1

    @property
    def steps(self) -> int:
        return self.steps_per_update * self.updates

    @property
    def duration(self) -> float:
        return self.dt * self.steps


class Envelope(NamedTuple):
    """The flight envelope that ``Health`` counts departures from (normalized).  Nothing in the
    flight enforces it: it says where a flight's numbers stop meaning anything physical.

    Attributes:
        load_factor_max: largest load factor n = L/(m g) = rho_bar V^2 C_L.
        altitude_band: largest |h - h_0|.
    """

    load_factor_max: Any = math.inf
    altitude_band: Any = math.inf


class Model(NamedTuple):
    """All normalized parameters of one flight (a pytree: vmap over any leaf).

    Attributes:
        aircraft, gains, guidance: aircraft, tracking and guidance parameters.
        wind: the wind model's spec (``run`` replaces it with the realized parameters).
        initial: the initial flight state.
        sensors: the sensor model's parameters.
        envelope: the envelope the health counters check.
        strategies: ``{strategy name: its normalized options}`` of the strategies the
            config flies (``Strategy.normalize``); a flight reads its own strategy's.
    """

    aircraft: Aircraft
    gains: TrackingGains
    guidance: GuidanceParams
    wind: object
    initial: FlightState
    sensors: Any = ()
    envelope: Envelope = Envelope()
    strategies: Any = ()


class Components(NamedTuple):
    """The static parts of a flight, chosen by name in the config (hashable: a static
    argument of the compiled flight).

    Attributes:
        wind_model: the field model (``wind.WindModel``).
        strategy: the configured guidance strategy (``guidance.Strategy``).
        sensors: the sensor model (``sensors.SensorModel``).
        flight: the flight model, ``"3d"`` or ``"level"`` (``dynamics``; ``[simulation] flight``).
        unpowered: the aircraft has no power authority (power_min = power_max): the tracking
            law's flight-path channel also tracks the airspeed (``tracking``).
        cancel_wind_rates: the tracking law cancels the true wind rates (``[tracking]
            cancel_wind_rates``; ``closed_loop.Loop``).
    """

    wind_model: WindModel
    strategy: Strategy
    sensors: SensorModel
    flight: str = "3d"
    unpowered: bool = False
    cancel_wind_rates: bool = True


class Health(NamedTuple):
    """Counters of a flight.  Step counts unless stated.

    Attributes:
        nonfinite_steps: steps that started from a non-finite state (once non-finite, a flight
            stays so; its mean power is then NaN and reported as missing).
        below_vmin_steps: steps that started below V_min.
        bound_steps: (3,) steps where the (P, C_L, mu) law exceeded its bound.
        rate_steps: (3,) steps where a rate limit acted on (P, C_L, mu).
        guidance: (4,) guidance updates with each ``GuidanceEvents`` flag set.
        above_vmax_steps: steps that started above V_max.
        altitude_band_steps: steps that started more than ``Envelope.altitude_band`` from h_0.
        load_factor_steps: steps whose applied controls gave a load factor above
            ``Envelope.load_factor_max``.

    The last three are the envelope: a flight with any of them is outside what the model's
    numbers describe (``outside_envelope``).
    """

    nonfinite_steps: jnp.ndarray
    below_vmin_steps: jnp.ndarray
    bound_steps: jnp.ndarray
    rate_steps: jnp.ndarray
    guidance: jnp.ndarray
    above_vmax_steps: jnp.ndarray
    altitude_band_steps: jnp.ndarray
    load_factor_steps: jnp.ndarray

    @property
    def outside_envelope(self):
        """True where any envelope counter is non-zero."""
        return (self.above_vmax_steps > 0) | (self.altitude_band_steps > 0) | (self.load_factor_steps > 0)


class SimState(NamedTuple):
    """The carry of the scan (``strategy_state``: what the strategy keeps between updates)."""

    flight: FlightState
    work: Work
    actuators: Controls
    command: Command
    health: Health
    step: jnp.ndarray
    strategy_state: Any = ()
    sensors: Any = ()  # a stateful sensor model's carry (``SensorModel.observe``)


class Summary(NamedTuple):
    """What a flight returns (normalized).

    Attributes:
        mean_power: (1/t_f) int P dt (the paper's measure), or NaN when any step was non-finite.
        energy_corrected_power: (int P dt - Delta(V^2/2) - int V sin(gamma) dt) / t_f: the mean
            power had the flight ended at its initial airspeed and altitude (NaN likewise).
        energy_rate: the mean energy-state rate (1/t_f) int (P - V D - V W_V' + W_h) dt of
            e = V^2/2 + h (normalized: times V_n it is the energy-height rate in ft/s), the
            measure of an unpowered aircraft: negative unless it harvests (NaN likewise).
        final: the final flight state.
        work: the work integrals.
        health: the counters.
        final_command: the last command.
        strategy_state: the strategy's state after its last update.
        outputs: ``{name: value}`` of the ``OUTPUTS`` the strategy and the sensor model
            declare, from their final states.
        sensor_state: a stateful sensor model's carry after the last sample.
    """

    mean_power: jnp.ndarray
    energy_corrected_power: jnp.ndarray
    energy_rate: jnp.ndarray
    final: FlightState
    work: Work
    health: Health
    final_command: Command
    strategy_state: Any = ()
    outputs: Any = ()
    sensor_state: Any = ()


class Record(NamedTuple):
    """One recorded sample of a trajectory (normalized)."""

    time: jnp.ndarray
    flight: FlightState
    controls: Controls
    command: Command
    wind: jnp.ndarray


def reference_command(model: Model) -> Command:
    """Scenario-0's command: V_ref at the initial heading, level (or, for an aircraft whose
    P_max cannot hold level flight at V_ref, such as a glider, its steady descent:
    ``aircraft.reference_flight_path``)."""
    heading = model.initial.heading
    return Command(v_ref(model.aircraft), heading, reference_flight_path(model.aircraft) + jnp.zeros_like(heading))


def _loop(model: Model, components: Components) -> Loop:
    """The closed loop of a flight, in its true (realized) wind field."""
    return Loop(model.aircraft, model.gains, lambda r, t: components.wind_model.sample(model.wind, r, t),
                components.flight, components.unpowered, components.cancel_wind_rates)


def strategy_options(model: Model, strategy: Strategy):
    """The normalized options of ``strategy`` (``()`` where it has none)."""
    return (model.strategies or {}).get(strategy.name, ())


def _context(model: Model, strategy: Strategy, components: Components | None = None, state: "SimState | None" = None,
             t=None) -> GuidanceContext:
    """The guidance context of ``strategy``; at an update (``state`` given) with the time,
    the actuator state and the closed loop (``GuidanceContext``)."""
    options = strategy_options(model, strategy)
    if state is None:
        return GuidanceContext(model.aircraft, model.guidance, reference_command(model), options=options)
    return GuidanceContext(model.aircraft, model.guidance, reference_command(model), t, state.actuators,
                           _loop(model, components), options)


def init(model: Model, strategy: Strategy) -> SimState:
    """The state at t = 0 with the reference command and the strategy's initial state;
    ``run`` then sets the first guidance command and the actuators to the law's unlimited
    value for it."""
    dtype = jnp.result_type(model.initial.airspeed)
    flight = model.initial
    wind_zero = jnp.zeros((), dtype)
    # The work integrals accumulate in float64 whatever the run dtype: 60,000 float32
    # additions of a nearly constant power bias the mean by ~1e-4.
    work_zero = jnp.zeros((), jnp.float64)
    command = reference_command(model)
    count = jnp.int32(0)
    per_control, per_event = jnp.zeros(len(Controls._fields), jnp.int32), jnp.zeros(len(GuidanceEvents._fields), jnp.int32)
    return SimState(
        flight=flight,
        work=Work(work_zero, work_zero, work_zero, work_zero, work_zero),
        actuators=Controls(wind_zero, wind_zero, wind_zero),  # replaced in ``run`` before stepping
        command=command,
        health=Health(nonfinite_steps=count, below_vmin_steps=count, bound_steps=per_control, rate_steps=per_control,
                      guidance=per_event, above_vmax_steps=count, altitude_band_steps=count, load_factor_steps=count),
        step=jnp.int32(0),
        strategy_state=strategy.init(_context(model, strategy)),
    )


def step(state: SimState, model: Model, components: Components, dt: float):
    """Advance one RK4 step of the closed loop.  Returns ``(state, Record)``."""
    t = state.step * dt
    y = (state.flight, state.work)
    (flight, work), (applied, flags, wind) = advance(_loop(model, components), state.command, state.flight, state.work,
                                                     state.actuators, t, dt)
    # Checked on the carried state (already in memory): a check of the new state would make
    # XLA's CPU fusion recompute the whole RK4 step inside every consumer of the flag.
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves(y)]))
    h = state.health
    now, count = state.flight, lambda flag: flag.astype(jnp.int32)
    n = jnp.abs(load_factor(model.aircraft, now.airspeed, applied.lift_coefficient))
    health = h._replace(
        nonfinite_steps=h.nonfinite_steps + count(~finite),
        below_vmin_steps=h.below_vmin_steps + count(now.airspeed < v_min(model.aircraft)),
        bound_steps=h.bound_steps + count(flags.bound),
        rate_steps=h.rate_steps + count(flags.rate),
        above_vmax_steps=h.above_vmax_steps + count(now.airspeed > model.aircraft.v_max),
        altitude_band_steps=h.altitude_band_steps
        + count(jnp.abs(now.position[2] - model.initial.position[2]) > model.envelope.altitude_band),
        load_factor_steps=h.load_factor_steps + count(n > model.envelope.load_factor_max),
    )
    record = Record(t, state.flight, applied, state.command, wind.velocity)
    return state._replace(flight=flight, work=work, actuators=applied, health=health, step=state.step + 1), record


def update_inputs(state: SimState, model: Model, components: Components, dt: float, sensor_key):
    """What the strategy receives at an update from ``state``: ``(Measurement, GuidanceContext)``."""
    t = state.step * dt
    sensors = components.sensors
    if sensors.stateful:
        measurement = sensors.read(model.sensors, state.sensors)
    else:
        wind = components.wind_model.sample(model.wind, state.flight.position, t)
        measurement = sensors.measure(jax.random.fold_in(sensor_key, state.step), state.flight, wind, model.sensors)
    return measurement, _context(model, components.strategy, components, state, t)


def observe(state: SimState, model: Model, components: Components, dt: float, sensor_key, interval: float) -> SimState:
    """One sample of a stateful sensor model: the true state and wind at this step, key
    ``fold_in(sensor_key, step)``, ``interval`` (normalized) after its previous sample."""
    wind = components.wind_model.sample(model.wind, state.flight.position, state.step * dt)
    carry = components.sensors.observe(model.sensors, jax.random.fold_in(sensor_key, state.step), state.sensors,
                                       state.flight, wind, interval)
    return state._replace(sensors=carry)


def guide(state: SimState, model: Model, components: Components, dt: float, sensor_key) -> SimState:
    """Recompute the command at the start of an update interval: the true wind sample is
    measured (``components.sensors``, key ``fold_in(sensor_key, step)``) and the strategy
    updates from the measurement and its state."""
    measurement, context = update_inputs(state, model, components, dt, sensor_key)
    command, strategy_state, events = components.strategy.update(measurement, state.strategy_state, context)
    events_count = jnp.stack([jnp.asarray(e) for e in events]).astype(jnp.int32)
    health = state.health._replace(guidance=state.health.guidance + events_count)
    return state._replace(command=command, health=health, strategy_state=strategy_state)


# The sensor key of a flight is fold_in(its wind key, SENSOR_STREAM): a function of (base
# seed, seed index) alone, and a stream apart from the wind's draws.
SENSOR_STREAM = 1
# A stateful sensor model's initial draws: fold_in(sensor key, SENSOR_INIT), apart from every
# step's fold_in(sensor key, step) (steps are int32).
SENSOR_INIT = 2**32 - 1


def start(model: Model, key, components: Components, dt: float):
    """The flight before its first update: ``(model with the realized wind, state, sensor key)``.

    Actuators start at the unlimited law for the first command (no start-up transient).
    This look-ahead update is not counted: its events and strategy state are discarded, and
    the first interval's update (at the same time, with the same measurement) counts.
    """
    model = model._replace(wind=components.wind_model.realize(model.wind, key))
    sensor_key = jax.random.fold_in(key, SENSOR_STREAM)
    state = init(model, components.strategy)
    looked = state
    if components.sensors.stateful:  # the initial carry, and the first sample for the look-ahead only
        wind = components.wind_model.sample(model.wind, state.flight.position, 0.0)
        state = state._replace(sensors=components.sensors.init(model.sensors, jax.random.fold_in(sensor_key, SENSOR_INIT),
                                                               state.flight, wind))
        looked = observe(state, model, components, dt, sensor_key, 0.0)
    first = guide(looked, model, components, dt, sensor_key)
    _, (actuators, _, _) = vector_field(
        _loop(model, components), first.command, (first.flight, first.work), 0.0, first.actuators, jnp.inf
    )
    return model, first._replace(actuators=actuators, health=state.health, strategy_state=state.strategy_state,
                                 sensors=state.sensors), sensor_key


def run(model: Model, key, components: Components, schedule: Schedule, record: bool = False):
    """Fly one closed loop.  Pure; jit it with ``components``, ``schedule``, ``record`` static.

    Args:
        model: normalized parameters; ``model.wind`` is the wind model's *spec*.
        key: PRNG key of the flight's seed index (``problem.wind_key``): the wind
            realization is drawn from it, the sensor errors from ``fold_in(key, SENSOR_STREAM)``.
        components: the wind model, the strategy and the sensor model.
        schedule: the time grid.
        record: also return every step's ``Record``.

    Returns:
        ``Summary``, or ``(Summary, Record)`` when ``record``.
    """
    dt = schedule.dt
    model, state, sensor_key = start(model, key, components, dt)
    # A strategy may update several times per guidance interval (``Strategy.updates_per_interval``),
    # and a stateful sensor model samples ``samples_per_update`` times (a multiple of that).
    per = components.strategy.updates_per_interval
    stateful = components.sensors.stateful
    samples = schedule.samples_per_update // per if stateful else 1
    steps = schedule.steps_per_update // per // samples
    between = dt * steps  # normalized time between two sensor samples

    def inner(c, __):
        c, rec = step(c, model, components, dt)
        return c, (rec if record else None)

    def sample(carry, _):
        carry = observe(carry, model, components, dt, sensor_key, between)
        return jax.lax.scan(inner, carry, None, length=steps)

    def interval(carry, _):
        if stateful:
            carry = observe(carry, model, components, dt, sensor_key, between)
        carry = guide(carry, model, components, dt, sensor_key)
        carry, first = jax.lax.scan(inner, carry, None, length=steps)
        if samples == 1:
            return carry, first
        carry, rest = jax.lax.scan(sample, carry, None, length=samples - 1)
        joined = None if not record else jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([a, b.reshape((-1,) + b.shape[2:])]), first, rest)
        return carry, joined

    final, records = jax.lax.scan(interval, state, None, length=schedule.updates * per)
    duration = schedule.duration
    ok = final.health.nonfinite_steps == 0
    mean_power = jnp.where(ok, final.work.power / duration, jnp.nan)
    kinetic = 0.5 * (final.flight.airspeed**2 - model.initial.airspeed**2)
    corrected = jnp.where(ok, (final.work.power - kinetic - final.work.climb) / duration, jnp.nan)
    w = final.work
    energy_rate = jnp.where(ok, (w.power - w.drag - w.wind + w.updraft) / duration, jnp.nan)
    strategy = components.strategy
    options = strategy_options(model, strategy)
    outputs = {name: out.take(options, final.strategy_state) for name, out in strategy.OUTPUTS.items()}
    both = set(outputs) & set(components.sensors.OUTPUTS)
    if both:
        raise ValueError(f"strategy {strategy.name!r} and sensor model {components.sensors.name!r} both declare "
                         f"outputs {sorted(both)}")
    outputs.update({name: out.take(model.sensors, final.sensors) for name, out in components.sensors.OUTPUTS.items()})
    summary = Summary(mean_power, corrected, energy_rate, final.flight, final.work, final.health, final.command,
                      final.strategy_state, outputs, final.sensors)
    if record:
        flat = jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:]), records)
        return summary, flat
    return summary


# One compiled flight per (components, schedule, record), shared by every caller.
run_compiled = jax.jit(run, static_argnames=("components", "schedule", "record"))
