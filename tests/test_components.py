"""The component contract, driven by the registries: every registered wind model and sensor model.

The models are read from ``wind.WIND_MODELS`` and ``sensors.SENSORS`` when this module is
collected, so a model that a module registers (the "Extending uavwind" example of docs/extending.md,
executed here as tests/test_extending.py executes it) is checked like the built-in ones and
no list of models is written here.  Every wind model, with its default table (a config that
extends configs/scaneagle.toml with ``wind.model = NAME``), must

1. give the closed-form ``gradient`` = ``jax.jacfwd`` of ``sample(...).velocity`` in
   position and ``rate`` = its ``jax.jvp`` in time, at every point to 1e-12 of that point's
   largest entry (float64), over several realizations (``wind_key(0, i)`` and
   ``wind_key(3, 1)``); and keep the run's dtype (float64 and float32) in its realization
   and its samples;
2. vmap over positions: bit for bit a Python loop of single calls (with the realization
   copied per point, as a sweep carries it; shared by the batch, to 16 epsilons);
3. be, in a sum of two fields (``[wind] model = [a, b]``), one term of a field that samples
   to the sum of its terms (wind, gradient, rate), each the same realization as alone;
4. refuse, for each key of its table, the values that the key's check refuses: one
   ``ConfigError`` naming the table, the key, the value and what is allowed (exit 2 on the
   command line).

A few settings of the built-in models that the defaults do not reach are checked too
(``_edge_cases``: the sinusoid's frequencies with a phase drift, random linear fields, the
boundary layer's profiles at points on both sides of the floor, the gust's shapes on both
sides of the ends of the 1-cosine, turbulence variants and a sum of four fields).

Every sensor model must measure purely (the same key gives the same ``Measurement``) and
vmap like a loop of single calls.

Compiles: one jitted function per model (and parameter shape, dtype) realizes the field and
computes the samples, the jacobians and the time derivatives of a batch of 64 points
together; the spec and the key are arguments, so every realization and every edge case of
one model reuses it.  Each check's other programs (the batch, the single call, a sum) are
likewise one per model.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS, extending_example
from helpers import assert_refused

from uavwind import config, wind
from uavwind.errors import ConfigError
from uavwind.guidance import STRATEGIES
from uavwind.model import sensors
from uavwind.model.dynamics import FlightState
from uavwind.simulation import problem
from uavwind.simulation.problem import sensor_key, wind_key
from uavwind.wind.base import WindSample

SCANEAGLE = CONFIGS / "scaneagle.toml"
N_POINTS = 64
EPS64 = float(np.finfo(np.float64).eps)


def _docs_extension():
    """Run docs/extending.md's example (as tests/test_extending.py's fixture does)
    and take back what it registered: ``({"wind": {name: model}, "sensors": {...}}, error)``.

    Unregistered at once, so that test_extending.py's fixture can register its own copy; the
    ``extension`` fixture below registers these objects for this module's tests only.
    ``error`` is the reason the block did not run (then nothing of it is checked here).
    """
    registries = {"wind": wind.WIND_MODELS, "sensors": sensors.SENSORS, "strategies": STRATEGIES}
    before = {kind: set(r.names()) for kind, r in registries.items()}
    error = None
    try:
        exec(compile(extending_example(), "docs/extending.md", "exec", dont_inherit=True),  # noqa: S102 -- the docs' own code
             {"__name__": "docs_extending_example"})
    except Exception as e:  # noqa: BLE001 -- reported by test_the_docs_extension_is_checked
        error = f"{type(e).__name__}: {e}"
    added = {kind: {n: r.get(n) for n in r.names() if n not in before[kind]} for kind, r in registries.items()}
    for kind, r in registries.items():
        for name in added[kind]:
            r.unregister(name)
    if error is not None:
        added = {kind: {} for kind in registries}
    return {kind: added[kind] for kind in ("wind", "sensors")}, error


EXTENSION, EXTENSION_ERROR = _docs_extension()
WIND_NAMES = sorted({*wind.WIND_MODELS.names(), *EXTENSION["wind"]})
SENSOR_NAMES = sorted({*sensors.SENSORS.names(), *EXTENSION["sensors"]})


@pytest.fixture(scope="module", autouse=True)
def extension():
    """The docs example's wind and sensor models, registered for this module's tests."""
    registries = {"wind": wind.WIND_MODELS, "sensors": sensors.SENSORS}
    for kind, items in EXTENSION.items():
        for name, item in items.items():
            registries[kind].register(name, item)
    yield
    for kind, items in EXTENSION.items():
        for name in items:
            registries[kind].unregister(name)


def test_the_docs_extension_is_checked():
    if EXTENSION_ERROR is not None:
        pytest.skip(f"docs/extending.md's example does not run, its models are not checked here: {EXTENSION_ERROR}")
    assert "rotating" in WIND_NAMES and "wind_bias" in SENSOR_NAMES


_PROBLEMS: dict = {}


def _problem(model, overrides=None):
    """The normalized problem of scaneagle.toml flying ``model`` with ``overrides`` (once each)."""
    key = json.dumps([model, overrides or {}], sort_keys=True)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = problem.normalize(config.load(SCANEAGLE, {"wind.model": model, **(overrides or {})}))
    return _PROBLEMS[key]


def _tolerance(dtype) -> float:
    """1e-12 in float64; as many float32 epsilons in float32."""
    return 1e-12 * float(jnp.finfo(dtype).eps) / EPS64


def _keys():
    return [wind_key(0, i) for i in range(3)] + [wind_key(3, 1)]


def _assert_leaves_identical(a, b, what=""):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb), what
    for x, y in zip(la, lb):
        assert np.asarray(x).dtype == np.asarray(y).dtype, what
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=what)


# ------------------------------------------------------------------ compiled checks (one per model)


@partial(jax.jit, static_argnums=0)
def _derivatives(model, spec, key, positions, times):
    """Samples, jacfwd of the velocity in position and its jvp in time, at every point, of
    the realization of ``spec`` from ``key``."""
    params = model.realize(spec, key)

    def one(r, t):
        velocity = lambda r_, t_: model.sample(params, r_, t_).velocity
        in_time = jax.jvp(lambda t_: velocity(r, t_), (t,), (jnp.ones_like(t),))[1]
        return model.sample(params, r, t), jax.jacfwd(velocity)(r, t), in_time

    return jax.vmap(one)(positions, times)


@partial(jax.jit, static_argnums=0)
def _batched(model, spec, key, positions, times):
    """The realization of ``spec`` from ``key`` and its samples at every point, vmapped with
    the realization shared by the batch, and with copies of it, one per point (a sweep's
    form: every flight carries its own parameters)."""
    params = model.realize(spec, key)
    copies = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (positions.shape[0], *jnp.shape(x))), params)
    return params, jax.vmap(lambda r, t: model.sample(params, r, t))(positions, times), jax.vmap(model.sample)(copies, positions, times)


@partial(jax.jit, static_argnums=0)
def _realized_samples(model, spec, key, positions, times):
    """The realization of ``spec`` from ``key`` and its samples at every point (one
    realization for the batch)."""
    params = model.realize(spec, key)
    return params, jax.vmap(lambda r, t: model.sample(params, r, t))(positions, times)


@partial(jax.jit, static_argnums=0)
def _single(model, params, position, time):
    return model.sample(params, position, time)


# ------------------------------------------------------------------ points


def _box(prob, rng=None):
    """Positions uniform in a box of +-30 normalized lengths (+-17,000 ft), times in [0, 300]."""
    rng = np.random.default_rng(7) if rng is None else rng
    return jnp.asarray(rng.uniform(-30.0, 30.0, (N_POINTS, 3)), prob.dtype), jnp.asarray(rng.uniform(0.0, 300.0, N_POINTS), prob.dtype)


def _boundary_layer_points(table, rng):
    """Altitude changes h putting z = height + h below the ground, on both sides of the
    floor z0 (within a few z0) and up to 2,000 ft; x, y anywhere [ft]."""
    height_ft, floor_ft = table["height_ft"], table["roughness_ft"]
    z_ft = np.concatenate([
        rng.uniform(-30.0, 0.0, 8),
        floor_ft * rng.uniform(0.2, 0.99, 12),
        floor_ft * rng.uniform(1.01, 5.0, 12),
        rng.uniform(1.0, 2000.0, N_POINTS - 32),
    ])
    return np.column_stack([rng.uniform(-5e3, 5e3, N_POINTS), rng.uniform(-5e3, 5e3, N_POINTS), z_ft - height_ft])


def _gust_points(table, rng):
    """Points whose distance s along the front lies on both sides of 0, d and 2 d (the
    ends of the 1-cosine shapes) and across several lengths [ft]."""
    d, start = table["length_ft"], table["start_ft"]
    s = np.concatenate([e + d * rng.uniform(-0.02, 0.02, 8) for e in (0.0, d, 2 * d)] + [d * rng.uniform(-2, 4, N_POINTS - 24)])
    a = math.radians(table["front_direction_deg"])
    n, across = np.array([math.sin(a), math.cos(a), 0.0]), np.array([math.cos(a), -math.sin(a), 0.0])
    pos_ft = (start + s)[:, None] * n + rng.uniform(-3e3, 3e3, N_POINTS)[:, None] * across
    pos_ft[:, 2] = rng.uniform(-500.0, 500.0, N_POINTS)
    return pos_ft


def _at_feet(function, seed):
    """Points from ``function(table, rng)`` in feet, times uniform in [0, 300]."""

    def points(prob, name):
        pos_ft = function(prob.config[f"wind.{name}"], np.random.default_rng(seed))
        times = np.random.default_rng(1).uniform(0.0, 300.0, N_POINTS)
        return jnp.asarray(prob.scales.length(pos_ft), prob.dtype), jnp.asarray(times, prob.dtype)

    return points


# ------------------------------------------------------------------ cases


class Case(NamedTuple):
    """One field to check: ``model`` (a name, or a list: their sum) with config ``overrides``.

    Attributes:
        points: ``(problem, name) -> (positions, times)``; the box by default.
        steady: the rate is exactly 0, in closed form and by autodiff.
        nontrivial: the gradient's largest entry over the points exceeds 1e-3, for every key
            (the comparison is not 0 == 0).
    """

    model: object
    overrides: dict
    points: Callable | None = None
    steady: bool = False
    nontrivial: bool = False


def _defaults():
    """Every registered model with its default table."""
    return {name: Case(name, {}) for name in WIND_NAMES}


def _edge_cases():
    """Settings of the built-in models that their defaults do not reach."""
    out = {}
    # The sinusoidal family over the frequencies sweeps span (1e-4 .. 1e-1 rad/ft, NOTES 5),
    # with a phase drift of 0.7 per normalized time, so that the rate is not 0 == 0.
    drift = 0.7 / (134.5 / 32.174)
    for f in (1e-4, 2e-3, 0.05, 0.1):
        out[f"sinusoidal-{f:g}-drifting"] = Case("sinusoidal", {"wind.sinusoidal.frequency_rad_per_ft": f,
                                                                "wind.sinusoidal.phase_rate_rad_per_s": drift})
    # Linear fields with random (dimensional) wind, gradient and rate.
    rng = np.random.default_rng(42)
    for i in range(3):
        out[f"linear-random-{i}"] = Case("linear", {
            "wind.linear.velocity_fts": rng.normal(0.0, 27.0, 3).tolist(),
            "wind.linear.gradient_per_s": rng.normal(0.0, 0.012, (3, 3)).tolist(),
            "wind.linear.rate_fts2": rng.normal(0.0, 3.2, 3).tolist(),
        })
    # The boundary layer's profiles at points on both sides of the floor z0 and below the
    # ground; the gust's shapes on both sides of the ends of the 1-cosine.  Steady fields.
    profiles = {
        "linear": {"profile": "linear", "shear_per_s": 0.07, "direction_deg": 30.0},
        "power": {"profile": "power", "exponent": 0.142857, "direction_deg": 200.0},
        "log": {"profile": "log", "roughness_ft": 2.0, "direction_deg": 90.0},
    }
    for i, (label, settings) in enumerate(profiles.items()):
        out[f"boundary_layer-{label}-floor"] = Case(
            "boundary_layer", {f"wind.boundary_layer.{k}": v for k, v in settings.items()},
            _at_feet(_boundary_layer_points, 2024 + i), steady=True, nontrivial=True)
    shapes = {
        "one_minus_cosine": {"shape": "one_minus_cosine", "amplitude_fts": [3.0, -4.0, 12.0], "front_direction_deg": 90.0},
        "pulse": {"shape": "pulse", "amplitude_fts": [0.0, 0.0, 10.0], "front_direction_deg": 135.0, "length_ft": 120.0},
        "sinusoidal": {"shape": "sinusoidal", "amplitude_fts": [1.0, 2.0, 10.0], "front_direction_deg": 10.0, "start_ft": -40.0},
    }
    for i, (label, settings) in enumerate(shapes.items()):
        out[f"gust-{label}-ends"] = Case("gust", {f"wind.gust.{k}": v for k, v in settings.items()},
                                         _at_feet(_gust_points, 2025 + i), steady=True, nontrivial=True)
    # Turbulence: the Dryden spectrum frozen to the ground, and the low-altitude standard.
    out["turbulence-dryden-frozen"] = Case("turbulence", {"wind.turbulence.spectrum": "dryden", "wind.turbulence.frozen": True},
                                           steady=True, nontrivial=True)
    out["turbulence-low-altitude"] = Case("turbulence", {"wind.turbulence.altitude_ft": 300.0, "wind.turbulence.modes": 64},
                                          nontrivial=True)
    # A sum of four fields, each with settings of its own.
    out["sum-of-four"] = Case(["boundary_layer", "turbulence", "gust", "sinusoidal"], {
        "wind.turbulence.modes": 64, "wind.gust.shape": "pulse", "wind.gust.amplitude_fts": [3.0, -2.0, 8.0],
        "wind.boundary_layer.profile": "log"}, nontrivial=True)
    return {k: v for k, v in out.items() if all(m in wind.WIND_MODELS for m in ([v.model] if isinstance(v.model, str) else v.model))}


CASES = {**_defaults(), **_edge_cases()}


def _assert_per_point(actual, expected, tol, what):
    """At every point k: max |actual_k - expected_k| <= tol * max |expected_k| (relative to
    the point's largest entry: sums over modes cancel, so entrywise relative error is
    ill-posed; an all-zero expectation must be matched exactly)."""
    a = np.asarray(actual, np.float64).reshape(N_POINTS, -1)
    e = np.asarray(expected, np.float64).reshape(N_POINTS, -1)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(e)), what
    error, scale = np.max(np.abs(a - e), axis=1), np.max(np.abs(e), axis=1)
    bad = np.flatnonzero(error > tol * scale)
    assert bad.size == 0, f"{what}: at point {bad[0]} error {error[bad[0]]:.3e} > {tol:.1e} x {scale[bad[0]]:.3e}"


@pytest.mark.parametrize("case", list(CASES))
def test_gradient_and_rate_equal_autodiff(case):
    c = CASES[case]
    prob = _problem(c.model, c.overrides)
    model = prob.components.wind_model
    positions, times = (c.points or (lambda p, name: _box(p)))(prob, c.model)
    tol = _tolerance(prob.dtype)
    for key in _keys():
        samples, jac_r, jac_t = _derivatives(model, prob.model.wind, key, positions, times)
        for leaf, shape in zip(samples, [(N_POINTS, 3), (N_POINTS, 3, 3), (N_POINTS, 3)]):
            assert leaf.shape == shape and leaf.dtype == prob.dtype
        _assert_per_point(samples.gradient, jac_r, tol, f"{case}: gradient vs jacfwd")
        _assert_per_point(samples.rate, jac_t, tol, f"{case}: rate vs jvp in time")
        if c.steady:
            np.testing.assert_array_equal(np.asarray(samples.rate), 0.0)
            np.testing.assert_array_equal(np.asarray(jac_t), 0.0)
        if c.nontrivial:
            assert float(np.max(np.abs(np.asarray(jac_r)))) > 1e-3


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("name", WIND_NAMES)
def test_realizations_and_samples_keep_the_dtype_of_the_run(name, dtype):
    """Shapes and dtypes only (traced, not compiled): every floating leaf of the realization
    and of the sample is in the run's dtype."""
    prob = _problem(name, {"simulation.dtype": dtype})
    model = prob.components.wind_model

    def realized_sample(spec, key, r, t):
        params = model.realize(spec, key)
        return params, model.sample(params, r, t)

    params, sample = jax.eval_shape(realized_sample, prob.model.wind, wind_key(0, 0), jnp.zeros(3, dtype), jnp.zeros((), dtype))
    assert [leaf.shape for leaf in sample] == [(3,), (3, 3), (3,)]
    for leaf in jax.tree_util.tree_leaves((params, sample)):
        assert not jnp.issubdtype(leaf.dtype, jnp.floating) or leaf.dtype == jnp.dtype(dtype), (name, leaf)


@pytest.mark.parametrize("name", WIND_NAMES)
def test_vmap_over_positions_is_a_loop_of_single_calls(name):
    """Bit for bit with a realization per point.  With one realization shared by the batch
    a model may round differently (turbulence: its sums over the modes become one
    matrix-matrix product, associated otherwise than the single call's vector-matrix one),
    but only in the last bits: 16 epsilons of the point's largest entry."""
    prob = _problem(name)
    model = prob.components.wind_model
    positions, times = _box(prob, np.random.default_rng(3))
    for key in _keys()[:2]:
        params, shared, copied = _batched(model, prob.model.wind, key, positions, times)
        copied = jax.tree_util.tree_map(np.asarray, copied)
        r, t = np.asarray(positions), np.asarray(times)
        singles = [jax.tree_util.tree_map(np.asarray, _single(model, params, r[k], t[k])) for k in range(N_POINTS)]
        for k, one in enumerate(singles):
            _assert_leaves_identical(one, jax.tree_util.tree_map(lambda x, k=k: x[k], copied), f"{name} at point {k}")
        for field in WindSample._fields:
            expected = np.stack([getattr(one, field) for one in singles])
            _assert_per_point(getattr(shared, field), expected, 16 * EPS64, f"{name}: {field}, one realization for the batch")


# Each model a term of a sum (of one, or of two if their number is odd): model i with model i + n/2.
_HALF = (len(WIND_NAMES) + 1) // 2
PAIRS = [[WIND_NAMES[i], WIND_NAMES[(i + _HALF) % len(WIND_NAMES)]] for i in range(_HALF)]


@pytest.mark.parametrize("terms", PAIRS, ids=["+".join(p) for p in PAIRS])
def test_a_sum_of_two_fields_is_the_sum_of_its_terms_each_the_same_realization_as_alone(terms):
    summed = _problem(terms)
    model = summed.components.wind_model
    assert model is wind.sum_of(tuple(wind.get(t) for t in terms))
    alone = [_problem(t) for t in terms]
    for spec, prob in zip(summed.model.wind, alone, strict=True):
        _assert_leaves_identical(spec, prob.model.wind, f"{terms}: the spec of {prob.components.wind_model.name}")
    positions, times = _box(summed, np.random.default_rng(5))
    for key in _keys()[:2]:
        params, total = _realized_samples(model, summed.model.wind, key, positions, times)
        parts = []
        for p, prob in zip(params, alone, strict=True):
            term = prob.components.wind_model
            realized, sampled, _ = _batched(term, prob.model.wind, key, positions, times)
            _assert_leaves_identical(p, realized, f"{terms}: the realization of {term.name}")
            parts.append(sampled)
        for field in WindSample._fields:
            expected = getattr(parts[0], field) + getattr(parts[1], field)
            np.testing.assert_array_equal(np.asarray(getattr(total, field)), np.asarray(expected), err_msg=f"{terms}: {field}")


# ------------------------------------------------------------------ bad settings

PROBES = ("not a setting", -1e30, 1e30, True, [1.0])


def _refused(component) -> list:
    """(key, value, allowed) for every probe value that a key of ``component`` refuses."""
    return [(key, value, spec.check(value)) for key, spec in component.keys.items() for value in PROBES
            if spec.check(value) is not None]


def _lookup(kind, name):
    """The registered component (or the docs example's, registered by the fixture)."""
    return EXTENSION[kind].get(name) or {"wind": wind.get, "sensors": sensors.get}[kind](name)


# Components without settings ("none", "exact") have nothing to refuse.
BAD = [(kind, n) for kind, names in (("wind", WIND_NAMES), ("sensors", SENSOR_NAMES)) for n in names if _lookup(kind, n).keys]


@pytest.mark.parametrize("kind, name", BAD, ids=[f"{k}.{n}" for k, n in BAD])
def test_refused_settings_are_one_config_error_naming_the_key(kind, name, capsys):
    refused = _refused(_lookup(kind, name))
    assert refused, f"no probe value is refused by a key of {name!r}"
    select = {f"{kind}.model": name}
    for key, value, allowed in refused:
        with pytest.raises(ConfigError) as e:
            config.load(SCANEAGLE, {**select, f"{kind}.{name}.{key}": value})
        message = str(e.value)
        assert f"[{kind}.{name}] {key} = {value!r}: must be {allowed}" in message, message
        assert "\n" not in message
    # On the command line: exit 2, one message naming the key (the first refused value of the first key).
    key, value, _ = refused[0]
    assert_refused(SCANEAGLE, {**select, f"{kind}.{name}.{key}": value}, f"{kind}.{name}] {key} =", capsys)


# ------------------------------------------------------------------ sensors

N_MEASURED = 8


def _truth(dtype):
    """A batch of true states and wind samples."""
    rng = np.random.default_rng(11)
    a = lambda *shape: jnp.asarray(rng.normal(size=(N_MEASURED, *shape)), dtype)
    state = FlightState(a(3), 1.0 + 0.1 * a(), a(), 0.1 * a())
    return state, WindSample(0.1 * a(3), 0.01 * a(3, 3), 0.01 * a(3))


@pytest.mark.parametrize("name", SENSOR_NAMES)
def test_a_sensor_measures_purely_and_vmaps_like_a_loop(name):
    """The same (key, state, wind) gives the same measurement: in one batch twice, and in
    single calls (between which the other keys are measured) equal to the batch's rows."""
    prob = problem.normalize(config.load(SCANEAGLE, {"sensors.model": name}))
    model, params = prob.components.sensors, prob.model.sensors
    assert model is sensors.get(name)
    state, sample = _truth(prob.dtype)
    keys = jax.vmap(lambda k: jax.random.fold_in(sensor_key(0, 1), k))(jnp.arange(N_MEASURED))
    twice = lambda tree: jax.tree_util.tree_map(lambda x: jnp.concatenate([x, x]), tree)
    measure = model.measure
    if model.stateful:  # one sample after the initial draws, then what a strategy reads
        dt = prob.schedule.dt

        def measure(key, state, sample, params):
            carry = model.init(params, jax.random.fold_in(key, 1), state, sample)
            return model.read(params, model.observe(params, key, carry, state, sample, dt))

    batched = jax.jit(jax.vmap(measure, in_axes=(0, 0, 0, None)))(twice(keys), twice(state), twice(sample), params)
    assert isinstance(batched, sensors.Measurement)
    one = jax.jit(measure)
    for k in range(N_MEASURED):
        at = lambda tree, i=k: jax.tree_util.tree_map(lambda x: x[i], tree)
        single = one(keys[k], at(state), at(sample), params)
        _assert_leaves_identical(single, at(batched), f"{name}: vmap at {k}")
        _assert_leaves_identical(single, at(batched, N_MEASURED + k), f"{name}: the same key again, at {k}")
        measured_values = (single.state, single.wind)  # and the estimator's covariance, where it has one
        for measured, true in zip(jax.tree_util.tree_leaves(measured_values), jax.tree_util.tree_leaves((at(state), at(sample))), strict=True):
            assert measured.shape == true.shape and measured.dtype == true.dtype
