"""The bound of a flight: the least energy-corrected power any trajectory from its initial
state reaches in its wind over the flight, the yardstick a strategy's benefit is scored
against (issue #27, item 5).

``[bound] window_s = 0`` (the default): ``window_energy`` over the whole flight, one
transcription with nodes ``[bound] node_spacing_s`` apart, ending as ``[optimal] terminal``
says (default "steady": V and gamma back at the flight's initial values).  Its initial
guess is the reference strategy's flight (``steady_guess``: the flight's own closed loop
holding the initial airspeed, heading and flight path), so IPOPT starts at the reference's
power and descends; a local optimum, so a bound up to the solver's reach (and the mesh's
accuracy), not a global certificate.

``window_s > 0``: receding windows stitched, window k from the state where window k - 1
ended, at its time (a time-varying wind is sampled at the flight's time), the altitude
band about the flight's start altitude.  The energy-corrected power is additive over
contiguous windows (int P dt - Delta(V^2/2) - Delta h telescopes), so the stitched mean is
the windows' time-weighted mean.  Each window optimizes its own minute greedily, and may end
where the next does worse than the reference: a stitched flight is no bound (measured in
benchmarks/README.md), only what a planner of that horizon could reach.

The windows are solved in sequence, each from where the last ended: a Python loop over
NLP solves, not over time steps.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavwind.model.closed_loop import Loop, Work, advance, vector_field
from uavwind.model.dynamics import Controls
from uavwind.model.tracking import Command
from uavwind.optimal.collocation import Transcription, flight_state, state_vector
from uavwind.optimal.ipopt import solve
from uavwind.optimal.problems import initial_state, window_energy
from uavwind.wind.base import wind_key

# RK4 steps of the guess's closed-loop flight per interval between collocation points (a
# count fixed per mesh, so one compiled program serves every window of it).
GUESS_SUBSTEPS = 16


class FlightBound(NamedTuple):
    """The optimum of one flight (normalized units, as the flight's own measures).

    Attributes:
        energy_corrected_power: the mean energy-corrected power over the windows solved
            (NaN unless every window converged).
        mean_power: the mean power (int P dt / T) of the same trajectory.
        duration: the time the windows cover (normalized).
        windows: windows solved.
        converged: whether every window converged.
        status: IPOPT's status of the last window solved (the failing one, if any).
        iterations: IPOPT iterations, all windows together.
        wall_s: wall time of the solves [s].
    """

    energy_corrected_power: float
    mean_power: float
    duration: float
    windows: int
    converged: bool
    status: str
    iterations: int
    wall_s: float


def windows_of(problem) -> tuple[float, int, int]:
    """``(window, windows, nodes)`` of ``problem``'s ``[bound]``: the window (normalized; the
    whole flight for ``window_s = 0``), the windows solved (the last one shorter if the
    flight is not a whole number of them; at most ``[bound] windows`` if set) and the mesh
    nodes of a window (``node_spacing_s`` apart, at least 3)."""
    b, sc = problem.config["bound"], problem.scales
    duration = problem.schedule.duration
    window = duration if b["window_s"] == 0 else min(sc.time(b["window_s"]), duration)
    count = math.ceil(duration / window - 1e-9)
    count = min(count, b["windows"]) if b["windows"] > 0 else count
    nodes = max(3, math.ceil(window / sc.time(b["node_spacing_s"]) - 1e-9) + 1)
    return window, count, nodes


def flight_bound(problem, seed: int = 0) -> FlightBound:
    """The optimum (module docstring) of the flight of ``problem`` (its initial state,
    aircraft and wind spec) in wind realization ``seed``, as ``[bound]`` sets it."""
    settings = problem.config["optimal"]
    window, count, nodes = windows_of(problem)
    duration = problem.schedule.duration
    state = initial_state(problem)
    origin = float(state[2])
    t0, energy_corrected, power, iterations, wall = 0.0, 0.0, 0.0, 0, 0.0
    status = "not run"
    for k in range(count):
        length = min(window, duration - t0)
        best = None
        for offset in problem.config["bound"]["starts_deg"]:
            guess = steady_guess(problem, seed, state, t0, length, nodes, problem.scales.angle(offset))
            tp = window_energy(problem, seed, state=state, time=t0, window=length, altitude_origin=origin,
                               guess=guess, nodes=nodes)
            start = time.perf_counter()
            solution = solve(tp.nlp, tp.z0, tp.lbz, tp.ubz, tp.lbg, tp.ubg, tp.parameters,
                             tolerance=settings["tolerance"], max_iterations=settings["max_iterations"])
            wall += time.perf_counter() - start
            iterations += solution.iterations
            if solution.success and (best is None or solution.objective < best.objective):
                best = solution
            status = solution.status if best is None else best.status
        if best is None:
            return FlightBound(math.nan, math.nan, t0, k + 1, False, status, iterations, wall)
        solution = best
        s, c, _ = tp.transcription.unpack(solution.z)
        energy_corrected += solution.objective * length
        power += float(tp.transcription.mean_weights() @ c[:, 0]) * length
        state = np.asarray(s[-1], float)
        t0 += length
    return FlightBound(energy_corrected / t0, power / t0, t0, count, True, status, iterations, wall)


def steady_guess(problem, seed: int, state, t0: float, length: float, nodes: int, turn: float = 0.0):
    """A window's initial guess: the flight's own closed loop (``model.closed_loop``: the
    tracking law, its rate limits, the true wind) holding the window's initial airspeed and
    flight path and its heading plus ``turn`` (rad), from ``state`` at the flight's time
    ``t0`` for ``length`` (normalized), at the points of a ``nodes`` mesh.  From the
    flight's start with no turn it is the reference strategy's flight, so that start begins
    at the reference's power (a straight line through still air ignored the wind's drift,
    and IPOPT then settled in local optima above the reference's power)."""
    tr = Transcription(problem.config["optimal"]["method"], nodes)
    steps = GUESS_SUBSTEPS * (tr.points - 1)
    wind = problem.components.wind_model.realize(problem.model.wind, wind_key(problem.base_seed, seed))
    states, controls = _closed_loop(problem.components.wind_model, problem.components.unpowered,
                                    problem.components.cancel_wind_rates, steps)(
        problem.model.aircraft, problem.model.gains, wind, jnp.asarray(state, jnp.float64), jnp.float64(t0),
        jnp.float64(length), jnp.float64(turn))
    return np.asarray(states)[::GUESS_SUBSTEPS], np.asarray(controls)[::GUESS_SUBSTEPS]


@functools.lru_cache(maxsize=8)
def _closed_loop(wind_model, unpowered: bool, cancel_wind_rates: bool, steps: int):
    """The jitted closed-loop flight of ``steady_guess``: ``steps`` RK4 steps, the states and
    the applied controls at each step's start and at the end."""

    def flight(aircraft, gains, wind, y0, t0, length, turn):
        loop = Loop(aircraft, gains, lambda r, t: wind_model.sample(wind, r, t), "3d", unpowered, cancel_wind_rates)
        start = flight_state(y0)
        command = Command(y0[3], y0[4] + turn, y0[5])
        zero = jnp.zeros((), jnp.float64)
        work = Work(zero, zero, zero, zero, zero)
        dt = length / steps
        # Actuators at the law's unlimited value for the command (as a flight starts).
        _, (actuators, _, _) = vector_field(loop, command, (start, work), t0, Controls(zero, zero, zero), jnp.inf)

        def step(carry, k):
            flight_, work_, actuators_ = carry
            (flight_, work_), (applied, _, _) = advance(loop, command, flight_, work_, actuators_, t0 + k * dt, dt)
            return (flight_, work_, applied), (flight_, applied)

        _, (flown, applied) = jax.lax.scan(step, (start, work, actuators), jnp.arange(steps, dtype=jnp.float64))
        states = state_vector(flown)
        controls = jnp.stack([applied.power, applied.lift_coefficient, applied.bank], axis=1)
        return jnp.concatenate([y0[None, :], states]), jnp.concatenate([controls, controls[-1:]])

    return jax.jit(flight)
