"""Optimal-control problems on uavwind's own point mass, as transcribed NLPs.

``min_shear_loop`` is Zhao's (Zhao, "Optimal patterns of glider dynamic soaring", Optim.
Control Appl. Meth. 25, 2004; Darby, Hager & Rao 2011; yapss's ``dynamic_soaring``
example): the least shear beta of the linear layer W_x = beta z in which the glider flies
a closed, energy-neutral loop.  Decision: the states and controls at the collocation
points, the loop time T and beta.  Constraints: the collocation defects; x, y and h back at
their start (0); V and gamma periodic; Psi turned by one full circle; the load factor
n = rho_bar V^2 C_L (NOTES 1: lift / (m g) in these units) within its range at every
point; the bounds of the aircraft (C_L, bank, power) and of the problem (airspeed,
flight-path angle, altitude band, loop time).

``max_gain_loop`` keeps the configured wind and maximizes the energy height a periodic
flight gains per cycle (``max_gain_loop``'s docstring): in still air and straight, the
least-sink glide; above beta* in Zhao's shear, a loop that gains energy.

Everything is in the normalized units of ``model.normalization``: the equations are
``model.dynamics.derivatives`` with the configured wind model's ``sample`` (the vector, the
gradient and the rate), exactly as a flight integrates them; in Zhao's problem only the
shear of the wind's parameters is replaced by the decision variable.

The aircraft and the wind's realization are the NLP's parameters (``Parameters``), and
every bound (the initial state, the window, the load factor) is a bound: the compiled
NLP depends on the problem's kind, its mesh and the wind model only, and is built once
per process for all of them (``_window_nlp``, ``_loop_nlp``).
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

from uavwind.errors import ConfigError
from uavwind.model.aircraft import level_lift_coefficient, load_factor, reference_flight_path, v_ref
from uavwind.model.dynamics import Controls, derivatives, wind_rates
from uavwind.optimal.collocation import STATE, Transcription, flight_state, state_vector
from uavwind.optimal.sparse import Block, SparseNLP
from uavwind.trig import sincos
from uavwind.wind.base import wind_key


class Parameters(NamedTuple):
    """The NLP's parameters p (an input of its compiled functions, not constants in them).

    Attributes:
        aircraft: the normalized ``Aircraft``.
        wind: the wind model's realization (its ``realize``), as a flight samples it.
        t0: the flight's time at the transcription's t = 0 (normalized; a later window of a
            flight samples a time-varying wind at its own time).
    """

    aircraft: Any
    wind: Any
    t0: Any = np.float64(0.0)


class Transcribed(NamedTuple):
    """A problem ready for the solver.

    Attributes:
        nlp: the ``SparseNLP``.
        transcription: the layout of z.
        z0: the initial guess.
        lbz, ubz, lbg, ubg: the bounds.
        decode: ``z -> {name: array}`` of the trajectory in dimensional units.
        bounds: ``{variable: (lowest, highest)}`` imposed, in the units of ``decode``.
        rhs: the right-hand side ``rhs(state, controls, t, globals, p)`` that was transcribed.
        parameters: the ``Parameters`` p to solve at.
    """

    nlp: SparseNLP
    transcription: Transcription
    z0: np.ndarray
    lbz: np.ndarray
    ubz: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    decode: Callable[[np.ndarray], dict]
    bounds: dict
    rhs: Callable
    parameters: Parameters


def point_mass(wind_model, wind_of: Callable[[Any, Any], Any]):
    """``rhs(state (6,), controls (3,), t, globals, p) -> (6,)``: ``model.dynamics.derivatives``
    of ``p.aircraft`` in the wind ``wind_model.sample(wind_of(p.wind, globals), position, t)``."""

    def rhs(s, c, t, g, p):
        state = flight_state(s)
        controls = Controls(c[0], c[1], c[2])
        wind = wind_model.sample(wind_of(p.wind, g), state.position, t + p.t0)
        d = derivatives(state, controls, wind, wind_rates(state, wind), p.aircraft)
        return jnp.concatenate([d.position, jnp.stack([d.airspeed, d.heading, d.flight_path])])

    return rhs


def load_factor_at(s, c, p):
    """``aircraft.load_factor`` (n = rho_bar V^2 C_L) at a point, as a path constraint."""
    return jnp.stack([load_factor(p.aircraft, s[3], c[1])])


def _as_configured(wind, g):
    return wind


def _shear_of(wind, g):
    """Zhao's problem: the layer's shear is the second global."""
    return wind._replace(shear=g[1])


def _shear_objective(u, data, p):
    return u[-1:]  # beta, the last global


def _gain_objective(u, data, p):
    """Minus the energy-height gain (h + V^2 / 2)(T) - (h + V^2 / 2)(0), normalized (the
    local vector: the first point, then the last)."""
    n = u.shape[0] // 2
    return -jnp.stack([energy_height(u[n:n + STATE]) - energy_height(u[:STATE])])


def energy_height(s):
    """h + V^2 / (2 g) of a state (normalized by V_n^2 / g)."""
    return s[..., 2] + 0.5 * s[..., 3] ** 2


def min_shear_loop(problem) -> Transcribed:
    """Zhao's problem (module docstring) for ``problem`` (a ``simulation.problem.Problem``
    whose wind is the linear boundary layer), with its config's ``[optimal]`` settings; the
    highest airspeed and load factor are the aircraft's (``v_max_fts``, ``load_factor_max``).
    Globals: the loop time T and the shear beta (the objective)."""
    cfg = problem.config
    wind = cfg["wind"]
    if wind["model"] != "boundary_layer" or cfg["wind.boundary_layer"]["profile"] != "linear":
        raise ConfigError(f"{cfg.where('optimal', 'problem')}: [optimal] problem = 'min_shear_loop' needs the linear "
                          f"shear layer: [wind] model = \"boundary_layer\" with [wind.boundary_layer] profile = \"linear\" "
                          f"(this config flies {wind['model']!r})")
    sc = problem.scales
    return _loop(problem, shear=True, closed=True, turn=2 * math.pi,
                 extra_bounds=([0.0], [sc.per_time(cfg["optimal"]["shear_max_per_s"])]),
                 extra_guess=[sc.per_time(cfg["optimal"]["guess_shear_per_s"])])


def max_gain_loop(problem) -> Transcribed:
    """The periodic flight of greatest energy-height gain per cycle, (h + V^2/(2g))(T) -
    (h + V^2/(2g))(0), in the configured wind (any model; realization 0 of the base seed):
    gamma periodic, Psi turned by ``[optimal] turn_deg``; with ``[optimal] closed`` x, y and
    h back at the start (a loop over the ground, gaining airspeed), else V periodic and x,
    y, h free (gaining height).  In still air and straight (turn 0, not closed) it is the
    glide of least sink; above Zhao's beta* in his shear, a loop that gains energy every
    cycle.  Globals: T only."""
    cfg = problem.config
    return _loop(problem, shear=False, closed=bool(cfg["optimal"]["closed"]),
                 turn=problem.scales.angle(cfg["optimal"]["turn_deg"]), extra_bounds=([], []), extra_guess=[])


def initial_state(problem) -> np.ndarray:
    """The flight's initial state (``problem.model.initial``) as a (6,) normalized vector."""
    return np.asarray(state_vector(problem.model.initial), float)


def window_energy(problem, seed: int = 0, state=None, time: float = 0.0, window: float | None = None,
                  altitude_origin: float | None = None, guess=None, nodes: int | None = None) -> Transcribed:
    """The energy a field offers over a window (issue #27, 2b): from a state of the flight
    (default its initial state, ``initial_state``: the origin, the configured heading, V_ref
    plus the offset, the reference flight path), over ``window`` (normalized; default
    ``[optimal] window_s``), the least mean energy-corrected power (int P dt - Delta(V^2/2)
    - int V sin(gamma) dt) / T, a flight's own measure (``simulation.flight``), in
    realization ``seed`` of the configured wind (a sweep's seed index), from the flight's
    ``time`` (normalized) on.  ``[optimal] terminal``: ``"free"``; ``"energy_neutral"``
    (h + V^2/(2g) back at its initial value); or ``"steady"`` (V and gamma back at their
    initial values: the window ends in the flight condition it began in).  A free end
    rewards an unsustainable final state (in still air a low-lift arc beats trim power over
    a minute), so a bound on strategies needs one of the others.  For a glider (P = 0) the
    objective is minus the energy-height rate.  The heading range is relative to the
    window's initial heading, the altitude band to ``altitude_origin`` (default the
    window's initial altitude; ``optimal.bound`` passes the flight's).  ``guess``: the
    initial guess's ``(states (points, 6), controls (points, 3))`` (default: straight,
    steady flight at the initial state, at the mean power, through still air); ``nodes``:
    the mesh (default ``[optimal] nodes``)."""
    cfg, settings, sc, a, tr, parameters = _setup(problem, 1, seed, nodes)
    parameters = parameters._replace(t0=np.float64(time))
    terminal = cfg["optimal"]["terminal"]
    nlp, rhs = _window_nlp(tr, problem.components.wind_model, terminal, parameters)
    rows = {"free": 0, "energy_neutral": 1, "steady": 2}[terminal]
    initial = initial_state(problem) if state is None else np.asarray(state, float)
    origin = initial.copy()
    origin[2] = initial[2] if altitude_origin is None else altitude_origin
    lbz, ubz = _point_bounds(tr, sc, a, settings, origin)
    lbz[:STATE] = ubz[:STATE] = initial
    window = sc.time(cfg["optimal"]["window_s"]) if window is None else float(window)
    lbz = np.concatenate([lbz, [window]])
    ubz = np.concatenate([ubz, [window]])
    intervals = tr.nodes - 1
    lbg = np.concatenate([np.zeros(nlp.sizes[0] * intervals), np.full(tr.points, settings.load_factor_min), np.zeros(rows)])
    ubg = np.concatenate([np.zeros(nlp.sizes[0] * intervals), np.full(tr.points, float(problem.model.envelope.load_factor_max)),
                          np.zeros(rows)])
    if guess is None:
        t = tr.times(window)
        v, psi, gamma = initial[3], initial[4], initial[5]
        states = np.stack([initial[0] + v * np.cos(gamma) * np.sin(psi) * t,
                           initial[1] + v * np.cos(gamma) * np.cos(psi) * t, initial[2] + v * np.sin(gamma) * t,
                           np.full_like(t, v), np.full_like(t, psi), np.full_like(t, gamma)], axis=1)
        controls = np.stack([np.full_like(t, 0.5 * (float(a.power_min) + float(a.power_max))),
                             np.full_like(t, np.cos(gamma) * float(level_lift_coefficient(a, v))), np.zeros_like(t)],
                            axis=1)
    else:
        states, controls = guess
    z0 = np.clip(tr.pack(states, controls, [window]), lbz, ubz)
    decode = _decoder(tr, sc, a, extra=False)
    return Transcribed(nlp, tr, z0, lbz, ubz, lbg, ubg, decode, _bounds(cfg, settings), rhs, parameters)


def _built_once(build):
    """``build(*key, example)`` memoized on ``key`` (hashable: the mesh, the wind model, the
    problem's options); ``example``, parameters of the structure, is not part of the key:
    the NLP's output sizes do not depend on it, and jit retraces for new shapes itself."""
    cache = {}

    @functools.wraps(build)
    def built(*args):
        *key, example = args
        if tuple(key) not in cache:
            cache[tuple(key)] = build(*key, example)
        return cache[tuple(key)]

    return built


@_built_once
def _window_nlp(tr: Transcription, wind_model, terminal: str, example: Parameters):
    """``(nlp, rhs)`` of window_energy (its docstring), one per (mesh, wind model, terminal
    condition)."""
    rhs = point_mass(wind_model, _as_configured)
    last, ends = _ends(tr)
    weights = tr.mean_weights()
    pointwise = Block(lambda u, w, p: w[:1] * (u[2:3] - u[0:1] * sincos(u[1:2])[0]),  # w (P - V sin gamma)
                      tr.point_index(np.arange(tr.points))[:, [3, 5, 6]], weights[:, None])
    speed_change = Block(lambda u, data, p: -(0.5 * (u[1:2] ** 2 - u[0:1] ** 2)) / u[2:3],  # - Delta(V^2/2) / T
                         np.array([[3, last + 3, tr.global_index()[0]]]))
    groups = [tr.defects(rhs), tr.at_points(load_factor_at)]
    if terminal == "energy_neutral":
        groups.append(Block(lambda u, data, p: jnp.stack([energy_height(u[tr.per_point:tr.per_point + STATE])
                                                          - energy_height(u[:STATE])]), ends))
    elif terminal == "steady":  # the flight condition it started in: V and gamma
        groups.append(Block(lambda u, data, p: jnp.stack([u[tr.per_point + 3] - u[3], u[tr.per_point + 5] - u[5]]),
                            ends))
    return SparseNLP(tr.n, [pointwise, speed_change], groups, example), rhs


@_built_once
def _loop_nlp(tr: Transcription, wind_model, shear: bool, example: Parameters):
    """``(nlp, rhs)`` of the periodic flight (``_loop``), one per (mesh, wind model, objective)."""
    rhs = point_mass(wind_model, _shear_of if shear else _as_configured)
    last, ends = _ends(tr)

    def periodic(u, data, p):
        s0, s1 = u[:STATE], u[tr.per_point:tr.per_point + STATE]
        return jnp.stack([s1[3] - s0[3], s1[5] - s0[5], s1[4] - s0[4]])  # V, gamma periodic; Psi turned

    goal = Block(_shear_objective, tr.global_index()[None, :]) if shear else Block(_gain_objective, ends)
    return SparseNLP(tr.n, goal, [tr.defects(rhs), tr.at_points(load_factor_at), Block(periodic, ends)], example), rhs


def _loop(problem, shear: bool, closed, turn, extra_bounds, extra_guess) -> Transcribed:
    """The periodic-flight NLP both problems share: defects, load factor at every point, V
    and gamma periodic, Psi turned by ``turn``, h(0) = 0 (and x, y, h back at 0 when
    ``closed``).  ``shear``: the extra global is the layer's shear and the objective (Zhao's
    problem); else the wind as configured and the objective minus the energy-height gain."""
    cfg, settings, sc, a, tr, parameters = _setup(problem, 1 + len(extra_guess))
    nlp, rhs = _loop_nlp(tr, problem.components.wind_model, shear, parameters)
    last = (tr.points - 1) * tr.per_point
    lbz, ubz = _point_bounds(tr, sc, a, settings)
    lbz[:3] = ubz[:3] = 0.0  # the start is the origin
    if closed:  # x, y, h back at the start
        lbz[last:last + 3] = ubz[last:last + 3] = 0.0
    lbz = np.concatenate([lbz, [sc.time(settings.loop_time_s[0])], extra_bounds[0]])
    ubz = np.concatenate([ubz, [sc.time(settings.loop_time_s[1])], extra_bounds[1]])
    intervals = tr.nodes - 1
    # V periodic, except in a closed loop that may gain energy (its h is periodic: the gain is in V).
    dv = np.inf if closed and not shear else 0.0
    lbg = np.concatenate([np.zeros(nlp.sizes[0] * intervals), np.full(tr.points, settings.load_factor_min),
                          [-dv, 0.0, turn]])
    ubg = np.concatenate([np.zeros(nlp.sizes[0] * intervals), np.full(tr.points, float(problem.model.envelope.load_factor_max)),
                          [dv, 0.0, turn]])
    states, controls = (_loop_guess if closed else _glide_guess)(tr, sc, a, turn)
    z0 = np.clip(tr.pack(states, controls, [sc.time(settings.guess_loop_time_s), *extra_guess]), lbz, ubz)
    return Transcribed(nlp, tr, z0, lbz, ubz, lbg, ubg, _decoder(tr, sc, a, extra=shear), _bounds(cfg, settings),
                       rhs, parameters)


def _ends(tr: Transcription):
    """The position of the last point in z, and the (1, 2 per_point) index of the first and
    last points (one block of boundary conditions)."""
    last = (tr.points - 1) * tr.per_point
    return last, np.concatenate([np.arange(tr.per_point), last + np.arange(tr.per_point)])[None, :]


def _setup(problem, globals_: int, seed: int = 0, nodes: int | None = None):
    """What every problem starts from: ``(config, settings, scales, aircraft, transcription,
    parameters)``; the wind is realization ``seed`` of the base seed (a flight's, ``wind_key``)."""
    cfg = problem.config
    settings = _settings(cfg)
    sc, a = problem.scales, problem.model.aircraft
    tr = Transcription(settings.method, settings.nodes if nodes is None else nodes, globals=globals_)
    wind_model = problem.components.wind_model
    return cfg, settings, sc, a, tr, Parameters(a, wind_model.realize(problem.model.wind, wind_key(problem.base_seed, seed)))


def _point_bounds(tr: Transcription, sc, a, settings, origin=None):
    """(lbz, ubz) of every point's state and controls (the globals' bounds appended by the
    caller): the aircraft's C_L, bank, power and V_max, the problem's lowest airspeed,
    |gamma|, altitude band and heading range, the band and the range about ``origin``'s
    altitude and heading (default 0); x and y unbounded (1e5 ft about ``origin``'s)."""
    x0, y0, h0, _, psi0, _ = np.zeros(STATE) if origin is None else origin
    big = sc.length(1e5)
    deg = sc.angle
    lo_state = [x0 - big, y0 - big, h0 + sc.length(settings.altitude_band_ft[0]), sc.speed(settings.airspeed_min_fts),
                psi0 + deg(settings.heading_range_deg[0]), -deg(settings.flight_path_max_deg)]
    hi_state = [x0 + big, y0 + big, h0 + sc.length(settings.altitude_band_ft[1]), float(a.v_max),
                psi0 + deg(settings.heading_range_deg[1]), deg(settings.flight_path_max_deg)]
    lo_control = [float(a.power_min), float(a.cl_min), -float(a.bank_max)]
    hi_control = [float(a.power_max), float(a.cl_max), float(a.bank_max)]
    return np.tile(lo_state + lo_control, tr.points), np.tile(hi_state + hi_control, tr.points)


def _decoder(tr: Transcription, sc, a, extra: bool):
    """``z -> {name: values}`` in dimensional units; ``extra``: the second global is the shear."""

    def decode(z):
        s, c, g = tr.unpack(np.asarray(z, float))
        t = tr.times(g[0])
        energy = energy_height(s)
        return {
            "time_s": sc.to_seconds(t), "x_ft": sc.to_feet(s[:, 0]), "y_ft": sc.to_feet(s[:, 1]),
            "h_ft": sc.to_feet(s[:, 2]), "airspeed_fts": sc.to_fts(s[:, 3]), "heading_deg": sc.to_degrees(s[:, 4]),
            "flight_path_deg": sc.to_degrees(s[:, 5]), "power_hp": sc.to_hp(c[:, 0]), "lift_coefficient": c[:, 1],
            "bank_deg": sc.to_degrees(c[:, 2]), "load_factor": np.asarray(load_factor(a, s[:, 3], c[:, 1])),
            "loop_time_s": float(sc.to_seconds(g[0])), "gain_ft": float(sc.to_feet(energy[-1] - energy[0])),
            "shear_per_s": float(sc.to_per_second(g[1])) if extra else None,  # min_shear_loop's objective
        }

    return decode


def _bounds(cfg, settings) -> dict:
    ac = cfg["aircraft"]
    return {"load_factor": (settings.load_factor_min, ac["load_factor_max"]),
            "lift_coefficient": (ac["cl_min"], ac["cl_max"]), "bank_deg": (-ac["bank_max_deg"], ac["bank_max_deg"]),
            "airspeed_fts": (settings.airspeed_min_fts, ac["v_max_fts"]),
            "flight_path_deg": (-settings.flight_path_max_deg, settings.flight_path_max_deg),
            "h_ft": tuple(settings.altitude_band_ft)}


class _Settings(NamedTuple):
    method: str
    nodes: int
    loop_time_s: list
    airspeed_min_fts: float
    flight_path_max_deg: float
    altitude_band_ft: list
    load_factor_min: float
    heading_range_deg: list
    shear_max_per_s: float
    guess_loop_time_s: float


def _settings(cfg) -> _Settings:
    return _Settings(**{k: cfg["optimal"][k] for k in _Settings._fields})


def _loop_guess(tr: Transcription, sc, a, turn):
    """yapss's guess for Zhao's loop: an ellipse 1,200 ft by 400 ft tilted up by 35 deg, at
    150 ft/s, C_L 0.5, bank 45 deg, Psi turning once (from -180 deg: the loop's south-going
    start), T and beta as set."""
    t = tr.times(1.0)
    theta = 2 * math.pi * t
    x = 600.0 * (np.cos(theta) - 1.0)
    y = -200.0 * np.sin(theta)
    h = -0.7 * x
    states = np.stack([sc.length(x), sc.length(y), sc.length(h), np.full_like(t, sc.speed(150.0)),
                       -math.pi + theta, np.zeros_like(t)], axis=1)
    controls = np.stack([np.full_like(t, float(a.power_min)), np.full_like(t, 0.5), np.full_like(t, sc.angle(45.0))],
                        axis=1)
    return states, controls


def _glide_guess(tr: Transcription, sc, a, turn):
    """A steady glide at the aircraft's reference (V_ref, its steady flight-path angle),
    turning evenly by ``turn``."""
    t = tr.times(sc.time(20.0))
    v, gamma = float(v_ref(a)), float(reference_flight_path(a))
    psi = turn * tr.times(1.0)
    states = np.stack([np.zeros_like(t), v * t, v * np.sin(gamma) * t, np.full_like(t, v), psi, np.full_like(t, gamma)],
                      axis=1)
    controls = np.stack([np.full_like(t, float(a.power_min)), np.full_like(t, np.cos(gamma) * float(level_lift_coefficient(a, v))),
                         np.zeros_like(t)], axis=1)
    return states, controls


PROBLEMS = {"min_shear_loop": min_shear_loop, "max_gain_loop": max_gain_loop, "window_energy": window_energy}
