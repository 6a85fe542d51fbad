"""Receding-horizon guidance: a command plan improved by ``jax.grad`` through the closed loop.

At each update ``horizon`` plans the commands over the next ``horizon_s`` seconds as
``segments`` piecewise-constant pieces (V_c, Psi_c and, for ``horizon_3d``, gamma_c), flies
the first and keeps the plan, shifted by one update, as the next update's starting point.
A plan is scored by rolling out the closed loop the simulation flies (``closed_loop.advance``:
the same dynamics, tracking laws and rate limits, with ``rollout_steps`` RK4 steps per
segment, a coarser step than the flight's) from the measured state and the actuator state,
in a *prediction* of the wind, on the energy-corrected power e_c = P - d/dt(V^2/2 + h)
(the issue's objective: a plan cannot win by spending altitude or speed; for an unpowered
aircraft it is minus the energy-height rate).  Not the paper's projected power: the
paper's strategies look one update ahead along a projected path; this one flies the loop.

Objective (its table's ``weight``), normalized, T the horizon:

* ``"uniform"``: J = (int P dt - Delta(V^2/2) - Delta h) / T, the plain mean of e_c.
* ``"taper"`` (default): J = int w e_c dt / int w dt with w = 1 - t/T; by parts
  J = (int w P dt - (<V^2/2> - V_0^2/2) - (<h> - h_0)) / (T/2), <.> the horizon mean.
  Why: in a gust field the uniform mean rewards a plan for where its horizon *ends*: the
  wind work V (W_along(T) - W_along(0)) telescopes over a flight but not over one horizon,
  and a plan picks its end phase (by its speed or heading) to collect it.  Measured with the
  clairvoyant on the paper's family (12 headings, seed 0, 1200 s): uniform +7.5 / +10.8 /
  -5.5 % energy-corrected at 1e-3 / 1e-2 / 5e-2 rad/ft, taper +4.9 / +15.4 / +0.9 %.  The
  taper weights the wind work by the mean over the horizon instead of its end, and in
  steady flight (and in the linear shear) both give the same J.

Terminal cost-to-go (its table's ``terminal``): ``"steady"`` appends another horizon flown
at the last segment's airspeed command at its steady no-wind power V D (in the
energy-corrected measure the change to that speed costs nothing extra), so a plan is charged
for the speed it leaves the aircraft at; ``"none"`` (default) ends the plan at its horizon.
The numbers: ``experiments/REPORT.md``, "Harvesting".

Predictions (its table's ``prediction``):

* ``"taylor"``: the in-situ sample extended by its gradient and rate,
  W(r, t) = W_0 + G_0 (r - r_0) + W_t0 (t - t_0): what the paper's projection assumes.
* ``"track"`` (default): the same field with its change scaled by a trust kappa in [0, 1]
  fitted to the last ``track_samples`` samples met along the aircraft's own path (kept in
  the strategy state): the least-squares factor by which G_0 (r_k - r_0) + W_t0 (t_k - t_0)
  backcasts W_k - W_0 (``track_trust``).  Where the field is linear over the track (a shear,
  long waves) kappa = 1 and it is ``"taylor"``; where the field varies on scales shorter
  than the track (short waves, turbulence) the backcast fails, kappa -> 0 and the planner
  sees a uniform wind, so holds its command.  Measured (as above): taylor -30 % at 5e-2
  rad/ft (plans exploiting an extrapolated gradient that is not there), track +0.0 %.

``clairvoyant`` (and ``clairvoyant_3d``) is the same planner flown in the true field (the
context's closed loop): not flyable, the bound on what planning over this horizon can gain.

Rollout step: with the flight's step (and one segment per update) a rollout in the true
field is the simulated flight of its plan to 1e-12 (tested).  At the default 0.5 s its J
differs from the 0.02 s one by 1e-4 to 2e-2 relative across random plans at 1e-2 rad/ft
and 2e-3 at 2e-3 rad/ft (measured): small beside the differences between plans the
optimizer ranks, at a twenty-fifth of the cost.

Horizon length: 8 s (two segments of one update) by default, for the cost (at most 5x a
sweep with ``exact``).  Pilot (taper, track, 12 headings, seed 0, 1200 s), energy-corrected
benefit at 3e-4 / 1e-3 / 3e-3 / 1e-2 / 5e-2 rad/ft: horizon 8 s +1.1 / +3.0 / -10.5 / -0.9 /
+0.0 %, 16 s +1.8 / +3.7 / -12.4 / -0.5 / -0.4 %; clairvoyant 8 s +1.5 / +4.9 / +15.6 /
+15.4 / +0.9 %, 16 s +2.0 / +8.0 / +18.5 / +13.8 / +4.2 %; horizon with the taylor
prediction, 8 s: +1.3 / +3.5 / -4.3 / -8.0 / -30.2 %.

Optimizer: fixed counts, so it vmaps.  The start is the better of the shifted previous
plan and the hold plan; then ``iterations`` steps of projected steepest descent in
box-scaled coordinates (the direction -g / max|g|, the largest component moving by the
trial radius), three trial radii (2r, r, r/4) evaluated at once and the best kept if it
lowers J; r grows or shrinks with the accepted trial (r/8 when none is accepted).

Bounds: segment j (0-based) of a plan lies within (j + 1) tau / Delta t adjustment boxes
(dv_max, dpsi_max, dgamma_max; tau the segment length) of the *command in effect* (the last
plan's first segment; at the first update the reference command), with V_c in [V_min,
V_max] and |gamma_c| <= GAMMA_MAX; so the flown command changes by at most the paper's
per-update bounds, and the hold plan (u = 0) keeps flying the command.  Not the paper's
anchor (its step is taken from the measured V_0, Psi_0): in gusts the measured airspeed is
biased above the command (the power is bounded below by 0, so a gust's surplus cannot be
braked away), and a box around it ratchets the command up; measured with the clairvoyant
at 5e-2 rad/ft, anchored on the measured state: final airspeed 111 to 129 ft/s (V_max
134.5) and -35 to -46 %; on the command: 85 ft/s and +0.9 %.  The altitude band (3-D) is
a quadratic penalty on the rolled-out altitude outside it (``BAND_WEIGHT``), not a hard
constraint.

A plan whose rollout is non-finite everywhere (a non-finite prediction) holds the command
in effect, counted as a fallback; no update returns a non-finite command from a finite
measurement.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from uavwind.guidance.base import GuidanceEvents, Strategy, register
from uavwind.guidance.problem import DECISIONS, GAMMA
from uavwind.model.aircraft import level_power, v_min
from uavwind.model.closed_loop import Loop, Work, advance
from uavwind.model.tracking import GAMMA_MAX, Command, wrap_angle
from uavwind.numerics import matvec
from uavwind.settings import choice, integer, number
from uavwind.wind.base import WindSample

PREDICTIONS = ("taylor", "track")
TRIAL_RADII = (2.0, 1.0, 0.25)  # relative to the trust radius
INITIAL_RADIUS = 0.5  # in box units (the first segment's box is [-1, 1])
SHRINK = 0.125  # the radius after an iteration that lowered nothing
BAND_WEIGHT = 100.0  # altitude-band penalty per (normalized length)^2, mean over the rollout


class Track(NamedTuple):
    """The last K samples along the path (newest first): position (K, 3), wind (K, 3),
    time (K,), and which slots hold a sample (K,)."""

    position: Any
    velocity: Any
    time: Any
    valid: Any


class HorizonState(NamedTuple):
    """The strategy state: the plan (segments, 3) of absolute commands (V_c, Psi_c, gamma_c)
    from the last update, and the track (``"track"`` prediction; ``()`` otherwise)."""

    plan: Any
    track: Any = ()


def taylor_wind(sample: WindSample, origin, time0):
    """The field W_0 + G_0 (r - r_0) + W_t0 (t - t_0) of one sample taken at (r_0, t_0)."""

    def wind(position, time):
        return WindSample(sample.velocity + matvec(sample.gradient, position - origin) + sample.rate * (time - time0),
                          sample.gradient, sample.rate)

    return wind


def track_trust(track: Track, sample: WindSample, origin, time0):
    """The ``"track"`` prediction's trust kappa in [0, 1] (module docstring): the least-squares
    factor of the in-situ linear model's change, G_0 (r_k - r_0) + W_t0 (t_k - t_0), that best
    backcasts the earlier samples W_k - W_0 on the track; 0 without earlier samples."""
    earlier = track.valid.at[0].set(False)  # slot 0 is this update's own sample
    d = track.position - origin
    model = matvec(sample.gradient[None], d) + sample.rate[None] * (track.time - time0)[:, None]  # (K, 3)
    seen = track.velocity - sample.velocity[None]
    w = earlier.astype(d.dtype)[:, None]
    num = jnp.sum(w * model * seen)
    den = jnp.sum(w * model * model)
    return jnp.clip(jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0), 0.0, 1.0)


def _push(track: Track, position, velocity, time) -> Track:
    """The track with the newest sample in front (the oldest dropped)."""
    push = lambda buf, new: jnp.concatenate([new[None], buf[:-1]], axis=0)
    return Track(push(track.position, position), push(track.velocity, velocity), push(track.time, time),
                 push(track.valid, jnp.asarray(True)))


HORIZON_S = number("planning horizon [s], at least segments x update_s", 0.0, lo_open=True,
                   example="8.0", default=8.0)
SEGMENTS = integer("piecewise-constant command segments of a plan", 1, example="2", default=2)
ITERATIONS = integer("projected-gradient iterations per update (fixed, so it vmaps)", 0,
                     example="6", default=6)
PREDICTION = choice('the wind a plan is rolled out in, "taylor" (the in-situ sample extended by its gradient '
                    'and rate) or "track" (that extension scaled by how well it backcasts the samples met along the path)',
                    lambda: list(PREDICTIONS), example='"track"', default="track")
ROLLOUT_DT_S = number("the rollout's RK4 step [s] (at most; a whole number of steps per segment)",
                      0.0, lo_open=True, example="0.5", default=0.5)
WEIGHTS = ("taper", "uniform")
HORIZON_WEIGHT = choice('the weight of the energy-corrected power over the horizon, "taper" (1 - t/T) or '
                        '"uniform" (the plain mean, whose end-of-horizon wind work a plan can game)',
                        lambda: list(WEIGHTS), example='"taper"', default="taper")
TERMINALS = ("none", "steady")
TERMINAL = choice('the cost-to-go after the horizon, "none" or "steady" (the last segment\'s airspeed command held '
                  "for another horizon at its steady no-wind power, V D)", lambda: list(TERMINALS), example='"none"',
                  default="none")
TRACK_SAMPLES = integer('prediction = "track": samples kept (one per update, the newest included) for the backcast',
                        1, example="4", default=4)


class HorizonOptions(NamedTuple):
    """The planner's numeric option: the segment length in update intervals,
    horizon_s / (segments update_s)."""

    segment_updates: Any


@dataclass(frozen=True)
class Horizon(Strategy):
    """The receding-horizon planner (module docstring).

    Attributes:
        axes: decision coordinates (indices into ``DECISIONS``; with gamma, 3-D).
        prediction: ``"taylor"``, ``"track"`` or ``"truth"`` (the clairvoyant bound).
        segments: plan segments.
        iterations: optimizer iterations per update.
        shift: segments a plan moves by from one update to the next (floor(1 / segment_updates)).
        rollout_steps: RK4 steps per segment (ceil(segment length / rollout_dt_s)).
        track_samples: samples of the ``"track"`` fit.
        weight: ``"taper"`` or ``"uniform"`` (``weight``).
        terminal: ``"none"`` or ``"steady"`` (``terminal``: the module docstring).
    """

    axes: tuple = (0, 1)
    prediction: str = "track"
    segments: int = 2
    iterations: int = 6
    shift: int = 1
    rollout_steps: int = 8
    track_samples: int = 4
    weight: str = "taper"
    terminal: str = "none"
    reads: ClassVar = ("guidance.update_s",)

    @property
    def keys(self):
        keys = {"horizon_s": HORIZON_S, "segments": SEGMENTS, "iterations": ITERATIONS, "rollout_dt_s": ROLLOUT_DT_S,
                "weight": HORIZON_WEIGHT, "terminal": TERMINAL}
        if self.prediction != "truth":  # the clairvoyant flies the true field
            keys.update(prediction=PREDICTION, track_samples=TRACK_SAMPLES)
        return keys

    @property
    def commands_flight_path(self) -> bool:
        return GAMMA in self.axes

    def normalize(self, table, scales):
        del scales  # a ratio of two durations
        return HorizonOptions(table["horizon_s"] / table["segments"] / table["guidance.update_s"])

    def configure(self, table, scales):
        segment_s = table["horizon_s"] / table["segments"]
        truth = self.prediction == "truth"
        return dataclasses.replace(
            self,
            prediction=self.prediction if truth else table["prediction"],
            segments=int(table["segments"]),
            iterations=int(table["iterations"]),
            shift=math.floor(table["guidance.update_s"] / segment_s + 1e-9),
            rollout_steps=max(1, math.ceil(segment_s / table["rollout_dt_s"] - 1e-9)),
            track_samples=self.track_samples if truth else int(table["track_samples"]),
            weight=table["weight"],
            terminal=table["terminal"],
        )

    def check(self, table):
        segment_s = table["horizon_s"] / table["segments"]
        update_s = table["guidance.update_s"]
        out = []
        if segment_s < update_s * (1.0 - 1e-9):
            out.append(("horizon_s", table["horizon_s"], f"at least segments x update_s = {table['segments']} x "
                        f"{update_s:g} s (a segment is at least one update long: the first is what is flown)"))
        if table["rollout_dt_s"] > segment_s * (1.0 + 1e-9):
            out.append(("rollout_dt_s", table["rollout_dt_s"], f"at most the segment length horizon_s / segments = {segment_s:g} s"))
        return out

    # ------------------------------------------------------------------ plan coordinates

    def _tracked(self):
        return self.prediction == "track"

    def init(self, context):
        ref = context.reference
        plan = jnp.stack([jnp.broadcast_to(c, (self.segments,)) for c in ref], axis=1)
        if not self._tracked():
            return HorizonState(plan)
        dtype = plan.dtype
        k = self.track_samples
        return HorizonState(plan, Track(jnp.zeros((k, 3), dtype), jnp.zeros((k, 3), dtype), jnp.zeros(k, dtype),
                                        jnp.zeros(k, bool)))

    def _scale(self, params):
        return jnp.stack([[params.dv_max, params.dpsi_max, params.dgamma_max][i] for i in self.axes])

    def _box(self, state, context):
        """(lo, hi), each (segments, n): the box of u (module docstring)."""
        p, ac = context.params, context.aircraft
        reach = (jnp.arange(1, self.segments + 1, dtype=state.airspeed.dtype) * context.options.segment_updates)[:, None]
        full = jnp.stack([p.dv_max, p.dpsi_max, p.dgamma_max])[None, :] * reach
        lower = jnp.stack([jnp.clip(v_min(ac) - state.airspeed, -full[:, 0], full[:, 0]), -full[:, 1],
                           jnp.clip(-GAMMA_MAX - state.flight_path, -full[:, 2], full[:, 2])], axis=1)
        upper = jnp.stack([jnp.clip(ac.v_max - state.airspeed, -full[:, 0], full[:, 0]), full[:, 1],
                           jnp.clip(GAMMA_MAX - state.flight_path, -full[:, 2], full[:, 2])], axis=1)
        scale = self._scale(p)
        pick = lambda a: jnp.stack([a[:, i] for i in self.axes], axis=1) / scale
        return pick(lower), pick(upper)

    def _commands(self, u, state, context):
        """The plan's absolute commands (segments, 3) of u (held coordinates at the state's,
        gamma at the reference's in the level problem)."""
        delta = u * self._scale(context.params)
        col = lambda i: delta[:, self.axes.index(i)] if i in self.axes else jnp.zeros(self.segments, u.dtype)
        v = state.airspeed + col(0)
        psi = state.heading + col(1)
        gamma = state.flight_path + col(GAMMA) if self.commands_flight_path else jnp.broadcast_to(
            context.reference.flight_path, (self.segments,))
        return jnp.stack([v, psi, gamma], axis=1)

    def _warm(self, plan, state, context, lo, hi):
        """u of the previous plan shifted by one update (module docstring), clipped to the box."""
        shifted = plan[jnp.asarray([min(j + self.shift, self.segments - 1) for j in range(self.segments)])]
        delta = jnp.stack([shifted[:, 0] - state.airspeed, wrap_angle(shifted[:, 1] - state.heading),
                           shifted[:, 2] - state.flight_path], axis=1)
        u = jnp.stack([delta[:, i] for i in self.axes], axis=1) / self._scale(context.params)
        return jnp.clip(jnp.where(jnp.isfinite(u), u, 0.0), lo, hi)

    # ------------------------------------------------------------------ rollout and objective

    def _loop(self, measurement, state, context) -> Loop:
        """The closed loop a plan is rolled out in: the context's, with the predicted wind."""
        loop = context.loop
        if self.prediction == "truth":
            return loop
        sample, r0, t0 = measurement.wind, measurement.state.position, context.time
        if self.prediction == "taylor":
            return loop._replace(wind=taylor_wind(sample, r0, t0))
        kappa = track_trust(state.track, sample, r0, t0)
        return loop._replace(wind=taylor_wind(WindSample(sample.velocity, kappa * sample.gradient, kappa * sample.rate), r0, t0))

    def rollout(self, commands, flight, context, loop):
        """Fly ``commands`` (segments, 3) from ``flight`` in ``loop``.  Returns
        ``(J, final flight state, work)`` (module docstring).

        The sums run in the scan's carry, in step order (a reduction over the steps could
        be associated differently by different programs, and change last bits with the
        batch size)."""
        dtype = flight.airspeed.dtype
        tau = context.options.segment_updates * context.params.update_interval
        dt = tau / self.rollout_steps
        n = self.segments * self.rollout_steps
        zero = jnp.zeros((), dtype)
        lo, hi = context.params.altitude_band[0], context.params.altitude_band[1]
        taper = self.weight == "taper"

        def segment(carry, c):
            def one(carry, _):
                f, w, act, t, k, sums = carry
                (f_new, w_new), (applied, _, _) = advance(loop, Command(c[0], c[1], c[2]), f, w, act, t, dt)
                h = f_new.position[2]
                excess = jnp.maximum(h - hi, 0.0) + jnp.maximum(lo - h, 0.0)
                weight = 1.0 - (k + 0.5) / n if taper else 1.0  # at the step's midpoint
                sums = (sums[0] + weight * (w_new.power - w.power), sums[1] + 0.5 * f_new.airspeed**2, sums[2] + h,
                        sums[3] + excess**2)
                return (f_new, w_new, applied, t + dt, k + 1.0, sums), None

            return jax.lax.scan(one, carry, None, length=self.rollout_steps)[0], None

        carry = (flight, Work(zero, zero, zero, zero, zero), context.actuators, jnp.asarray(context.time, dtype), zero,
                 (zero, zero, zero, zero))
        (final, work, _, _, _, (power, ke_sum, h_sum, band_sum)), _ = jax.lax.scan(segment, carry, commands)
        ke0, ke1 = 0.5 * flight.airspeed**2, 0.5 * final.airspeed**2
        h0, h1 = flight.position[2], final.position[2]
        if taper:
            # int w (P - e') dt / int w with w = 1 - t/T: by parts, the energy terms become the
            # horizon means of V^2/2 and h (trapezoid) less their initial values.
            mean = lambda total, first, last: (total + 0.5 * first - 0.5 * last) / n
            value = (power - (mean(ke_sum, ke0, ke1) - ke0) - (mean(h_sum, h0, h1) - h0)) / (0.5 * n * dt)
        else:
            value = (power - (ke1 - ke0) - (h1 - h0)) / (n * dt)
        if self.terminal == "steady":
            # Another horizon at the last airspeed command's steady power, weighted as long as
            # it lasts against the horizon's own weight (its integral: T/2 tapered, T uniform).
            span = (0.5 if taper else 1.0) * n * dt
            tail = level_power(context.aircraft, commands[-1, 0])
            value = (value * span + tail * n * dt) / (span + n * dt)
        if self.commands_flight_path:
            value = value + BAND_WEIGHT * band_sum / n
        return value, final, work

    # ------------------------------------------------------------------ update

    def planning_problem(self, measurement, state, context):
        """``(objective, lo, hi, state)``: J(u) of a plan u (segments, n) in box-scaled
        coordinates (inf where the rollout is non-finite), the box, and the state with this
        update's sample on the track."""
        flight = measurement.state
        if self._tracked():
            state = state._replace(track=_push(state.track, flight.position, measurement.wind.velocity,
                                               jnp.asarray(context.time, flight.airspeed.dtype)))
        loop = self._loop(measurement, state, context)
        anchor = self._anchor(state)
        lo, hi = self._box(anchor, context)

        def objective(u):
            value = self.rollout(self._commands(u, anchor, context), flight, context, loop)[0]
            return jnp.where(jnp.isfinite(value), value, jnp.inf)

        return objective, lo, hi, state

    @staticmethod
    def _anchor(state):
        """The command flown since the last update (the plan's first segment): the box's centre."""
        return Command(state.plan[0, 0], state.plan[0, 1], state.plan[0, 2])

    def update(self, measurement, state, context):
        flight = measurement.state
        dtype = flight.airspeed.dtype
        objective, lo, hi, state = self.planning_problem(measurement, state, context)
        anchor = self._anchor(state)
        starts = jnp.stack([self._warm(state.plan, anchor, context, lo, hi), jnp.zeros_like(lo)])
        values = jax.vmap(objective)(starts)
        first = jnp.argmin(values)  # the warm start only where strictly better than holding
        u, value = starts[first], values[first]
        eps = jnp.finfo(dtype).eps

        def iterate(carry, _):
            u, value, radius, trouble = carry
            g = jax.grad(objective)(u)
            finite = jnp.all(jnp.isfinite(g))
            g = jnp.where(finite, g, 0.0)
            gmax = jnp.max(jnp.abs(g))
            direction = -g / jnp.where(gmax > 0, gmax, 1.0)
            trials = jnp.stack([jnp.clip(u + (f * radius) * direction, lo, hi) for f in TRIAL_RADII])
            vals = jax.vmap(objective)(trials)
            k = jnp.argmin(vals)
            # Accept only gains above round-off, so last-bit noise never decides the path.
            better = vals[k] < value - 64.0 * eps * jnp.abs(value)
            radius = jnp.where(better, jnp.asarray(TRIAL_RADII, dtype)[k] * radius, SHRINK * radius)
            return (jnp.where(better, trials[k], u), jnp.where(better, vals[k], value), radius,
                    trouble | ~finite), None

        init = (u, value, jnp.asarray(INITIAL_RADIUS, dtype), jnp.asarray(False))
        (u, value, _, trouble), _ = jax.lax.scan(iterate, init, None, length=self.iterations)
        plan = self._commands(u, anchor, context)
        hold = self._commands(jnp.zeros_like(u), anchor, context)
        ok = jnp.isfinite(value) & jnp.all(jnp.isfinite(plan))
        plan = jnp.where(ok, plan, hold)
        command = Command(plan[0, 0], plan[0, 1], plan[0, 2])
        events = GuidanceEvents(
            not_positive_definite=jnp.asarray(False),
            clipped=jnp.any((u[0] <= lo[0]) | (u[0] >= hi[0])) & ok,
            fallback=~ok | trouble,
            singular_projection=jnp.asarray(False),
        )
        return command, state._replace(plan=plan), events


_LEVEL = tuple(DECISIONS.index(a) for a in ("airspeed", "heading"))
_SPATIAL = tuple(range(len(DECISIONS)))
register("horizon", Horizon(_LEVEL))
register("horizon_3d", Horizon(_SPATIAL))
register("clairvoyant", Horizon(_LEVEL, prediction="truth"))
register("clairvoyant_3d", Horizon(_SPATIAL, prediction="truth"))
