"""``uavwind bench``: throughput of the production path against the baselines a researcher
would write, measured side by side in one run (see benchmarks/README.md).

Workload (full): 72 headings x 4 frequencies x 2 seeds x 3 strategies (reference,
airspeed, airspeed+heading) = 1728 trajectories at 50 Hz.  Every throughput is measured on
the first 40 s (10 guidance intervals, 2000 steps) of these flights, the same window for
every path: the cost per step does not depend on the flight's length.  Each JAX path is
compiled and run once, then run again for at least ``MIN_TIMED_S``; its time is the median
of those runs.  The 1200 s flights are then flown once, end to end with their compile, by
the production path.
``--quick``: 16 headings x 2 x 1 x 3 = 96 trajectories, 100 s.  The same strategies and
headings fly 256-mode turbulence (no frequency axis: a third of the trajectories), and the
wind fields alone are queried in batches of 1,024 points (``_wind_queries``).  The NumPy baseline
(benchmarks/numpy_baseline.py, a source checkout is needed) is timed on the first 10
guidance intervals of the same batch and checked against the production path on the
quick workload's mean powers.
"""

from __future__ import annotations

import importlib.util
import resource
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.compilation_cache import compilation_cache

from uavwind import config as config_mod
from uavwind import guidance, runtime
from uavwind.api import problem
from uavwind.errors import ConfigError
from uavwind.guidance.check import _samples
from uavwind.guidance.projected_power import projected_power
from uavwind.guidance.second_order import derivatives
from uavwind.simulation import flight
from uavwind.simulation.problem import wind_key
from uavwind.montecarlo import executor
from uavwind.montecarlo import grid

STRATEGIES = ["reference", "airspeed", "airspeed+heading"]


THROUGHPUT_WINDOW_S = 40.0  # the full workload's timing window (10 guidance intervals)


def _workload(quick: bool, **over):
    base = config_mod.CONFIG_DIR / "quick.toml"
    sets = {
        "sweep.strategies": STRATEGIES,
        "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 22.5 if quick else 5.0},
        "sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [1e-4, 1e-3] if quick else [1e-4, 1e-3, 1e-2, 5e-2],
        "sweep.seeds": 1 if quick else 2,
        "simulation.duration_s": 100.0 if quick else 1200.0,
    }
    sets["sweep.values_per_chunk"] = len(sets["sweep.axes.wind.sinusoidal.frequency_rad_per_ft"])  # one chunk
    sets.update(over)
    return grid.plan(config_mod.load(base, sets))


def _say(text):
    print(f"bench: {text}", file=sys.stderr, flush=True)


MIN_TIMED_S = 5.0  # each path is run again until this much time was measured


def _timed_chunk(plan, devices=None, label=""):
    """(seconds, arrays) of the plan's single chunk, compiled beforehand: the median of the
    runs made in ``MIN_TIMED_S`` (a shared machine's interruptions fall outside it)."""
    start = time.perf_counter()
    executor.run_chunk(plan, plan.chunks[0], devices)  # compile (and warm up)
    first = time.perf_counter() - start
    times = []
    while sum(times) < MIN_TIMED_S:
        start = time.perf_counter()
        out = executor.run_chunk(plan, plan.chunks[0], devices)
        times.append(time.perf_counter() - start)
    seconds = float(np.median(times))
    _say(f"{label}: {seconds:.2f} s, median of {len(times)} runs (first call, with compile, {first:.1f} s)")
    return seconds, out


def _steps(plan):
    return plan.trajectories * plan.problem.schedule.steps


def _numpy_baseline():
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "numpy_baseline.py"
    if not path.exists():
        raise ConfigError(f"{path}: the NumPy baseline is not here; run `uavwind bench` from a source checkout")
    spec = importlib.util.spec_from_file_location("numpy_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def numpy_inputs(plan, strategy_index: int = 0):
    """The NumPy baseline's inputs for every trajectory of one strategy of the plan's chunk."""
    prob = plan.problem
    idx = grid._chunk_indices(plan, plan.chunks[0]).reshape(len(plan.strategies), -1, len(plan.dims))[strategy_index]
    freq_axis, head_axis = plan.axes[-2], plan.axes[-1]
    fleaf = next(iter(freq_axis.leaves))
    hleaf = next(iter(head_axis.leaves))
    leaves = jax.tree_util.tree_leaves(prob.model)
    treedef = jax.tree_util.tree_structure(prob.model)

    def model_at(i):
        ls = list(leaves)
        ls[fleaf] = freq_axis.leaves[fleaf][i[-3]]
        ls[hleaf] = head_axis.leaves[hleaf][i[-1]]
        m = jax.tree_util.tree_unflatten(treedef, ls)
        return m._replace(wind=prob.wind_model.realize(m.wind, wind_key(prob.base_seed, i[-2])))

    models = jax.vmap(model_at)(jnp.asarray(idx))  # leaves stacked over trajectories
    wind = {k: np.asarray(v) for k, v in models.wind._asdict().items()}
    ac = {k: np.asarray(v) for k, v in prob.model.aircraft._asdict().items()}
    gains = {k: np.asarray(v) for k, v in prob.model.gains._asdict().items()}
    guid = {k: np.asarray(v) for k, v in prob.model.guidance._asdict().items()}
    initial = {"airspeed": np.asarray(models.initial.airspeed), "heading": np.asarray(models.initial.heading)}
    return initial, wind, ac, gains, guid


def run_numpy(plan, strategy_index: int, updates: int | None = None):
    """Mean powers by the NumPy baseline (of the first ``updates`` intervals if given)."""
    mod = _numpy_baseline()
    initial, wind, ac, gains, guid = numpy_inputs(plan, strategy_index)
    sch = plan.problem.schedule
    return mod.run(plan.strategies[strategy_index], initial, wind, ac, gains, guid, sch.dt, sch.steps_per_update, updates or sch.updates)


def _guidance_calls(n=10_000, seconds=2.0):
    """Calls per second of the closed-form T1/T2 and of jax.grad/jax.hessian, batch of n:
    the two are called in turn for ``seconds`` and each rate is from its median call time
    (so a slow spell of a shared machine hits both alike)."""

    prob = problem(config_mod.CONFIG_DIR / "scaneagle.toml")
    ac, params = prob.model.aircraft, prob.model.guidance
    delta, v0, psi0, wind, _ = _samples(jax.random.key(0), n, ac, params, prob.scales)
    dt = params.update_interval

    def closed(d, v, p, w):
        so = derivatives(d, v, p, w, ac, dt)
        return so.gradient, so.hessian

    def auto(d, v, p, w):
        f = lambda x: projected_power(x, v, p, w, ac, dt)
        return jax.grad(f)(d), jax.hessian(f)(d)

    calls = {name: jax.jit(jax.vmap(fn)) for name, fn in (("closed_form", closed), ("autodiff", auto))}
    for f in calls.values():
        jax.block_until_ready(f(delta, v0, psi0, wind))  # compile
    times = {name: [] for name in calls}
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        for name, f in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(f(delta, v0, psi0, wind))
            times[name].append(time.perf_counter() - start)
    return {name: n / float(np.median(t)) for name, t in times.items()}


def _planner_calls(n=256, seconds=2.0) -> dict:
    """Guidance calls per second of ``exact`` and ``horizon`` (its default settings), batch of
    n flights at their first update in quick.toml's sinusoid (headings spread over the
    circle), called in turn for ``seconds``, each rate from its median call time."""

    heads = jnp.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    calls = {}
    for name in ("exact", "horizon"):
        prob = problem(config_mod.CONFIG_DIR / "quick.toml", {"guidance.strategy": name})
        comps, dt = prob.components, prob.schedule.dt
        model = prob.model._replace(wind=comps.wind_model.realize(prob.model.wind, wind_key(prob.base_seed, 0)))

        def update(heading, model=model, comps=comps, dt=dt):
            m = model._replace(initial=model.initial._replace(heading=heading))
            state = flight.init(m, comps.strategy)
            measurement, context = flight.update_inputs(state, m, comps, dt, jax.random.key(0))
            return comps.strategy.update(measurement, state.strategy_state, context)[0]

        calls[name] = jax.jit(jax.vmap(update))
        jax.block_until_ready(calls[name](heads))  # compile
    times = {name: [] for name in calls}
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        for name, f in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(f(heads))
            times[name].append(time.perf_counter() - start)
    return {name: n / float(np.median(t)) for name, t in times.items()}


WIND_QUERY_MODES = (64, 256, 1024)


def _wind_queries(batch=1024, seconds=1.5) -> dict:
    """Wind queries per second (wind, 3x3 gradient and time rate at a point), vmapped over a
    batch of points each in its own realization (as a sweep's flights are): the turbulence
    at each of ``WIND_QUERY_MODES`` modes and, for scale, the paper's sinusoid.  The fields
    are timed in turn for ``seconds`` each round and each rate is from its median call."""

    fields = {f"turbulence_{m}": {"wind.model": "turbulence", "wind.turbulence.modes": m} for m in WIND_QUERY_MODES}
    fields["sinusoidal"] = {}
    rng = np.random.default_rng(0)
    points = jnp.asarray(rng.uniform(-200.0, 200.0, (batch, 3)))  # normalized: tens of miles
    times = jnp.asarray(rng.uniform(0.0, 100.0, batch))  # normalized
    keys = jax.vmap(lambda i: wind_key(0, i))(jnp.arange(batch))
    calls = {}
    for name, sets in fields.items():
        prob = problem(config_mod.CONFIG_DIR / "scaneagle.toml", sets)
        m, spec = prob.wind_model, prob.model.wind
        params = jax.jit(jax.vmap(lambda k: m.realize(spec, k)))(keys)
        f = jax.jit(jax.vmap(m.sample))
        jax.block_until_ready(f(params, points, times))  # compile
        calls[name] = (f, params)
    spent = {name: [] for name in calls}
    end = time.perf_counter() + seconds * len(calls)
    while time.perf_counter() < end:
        for name, (f, params) in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(f(params, points, times))
            spent[name].append(time.perf_counter() - start)
    return {name: batch / float(np.median(t)) for name, t in spent.items()}


def _turbulence_workload(quick: bool, **over):
    """The production workload's strategies and headings in 256-mode turbulence (moderate,
    15,000 ft), no other axis."""
    return _workload(quick, **{"wind.model": "turbulence", "sweep.axes": {}, "sweep.values_per_chunk": 1, **over})


def _compile_times(plan):
    """Compile seconds of the production chunk: cold (empty persistent cache), warm (cache hit).

    One compile per device (each runs its own single-device program), one after the other
    as a sweep does."""

    _, calls = executor.device_calls(plan, plan.chunks[0])
    old = jax.config.jax_compilation_cache_dir
    times = {}
    with tempfile.TemporaryDirectory() as cache:
        # JAX opens its cache once: without a reset it keeps the directory it opened first
        # (the "cold" compile then hits the user's cache, and later compiles write to a
        # deleted temporary directory).
        jax.config.update("jax_compilation_cache_dir", cache)
        compilation_cache.reset_cache()
        try:
            for name in ("cold", "warm"):
                jax.clear_caches()
                executor.clear_executables()
                start = time.perf_counter()
                executor.in_parallel(calls, compile_only=True)
                times[name] = time.perf_counter() - start
        finally:
            jax.config.update("jax_compilation_cache_dir", old)
            compilation_cache.reset_cache()
    return times


def bench(quick: bool = False) -> dict:
    """Run every measurement (after ``uavwind.setup()``); returns the JSON object of
    ``uavwind bench --json``, with the runtime settings it ran under in ``"runtime"``."""
    settings = runtime.setup()
    window = {} if quick else {"simulation.duration_s": THROUGHPUT_WINDOW_S}
    plan = _workload(quick, **window)
    n_dev = len(executor.devices())
    out = {"workload": {"trajectories": plan.trajectories, "steps": plan.problem.schedule.steps, "quick": quick,
                        "devices": n_dev, "strategies": STRATEGIES}, "runtime": settings.to_dict()}
    t64, r64 = _timed_chunk(plan, label="production float64")
    out["throughput_f64"] = _steps(plan) / t64
    t1, _ = _timed_chunk(plan, devices=1, label="production float64, one device")
    out["throughput_f64_one_device"] = _steps(plan) / t1
    p32 = _workload(quick, **window, **{"simulation.dtype": "float32"})
    t32, r32 = _timed_chunk(p32, label="production float32")
    out["throughput_f32"] = _steps(p32) / t32
    pad = _workload(quick, **window, **{f"guidance.{name}.autodiff": True for name in STRATEGIES
                                         if "autodiff" in guidance.get(name).keys})
    tad, rad = _timed_chunk(pad, label="guidance by autodiff")
    out["throughput_autodiff"] = _steps(pad) / tad
    out["autodiff_max_rel_diff_mean_power"] = float(np.nanmax(np.abs(rad["mean_power"] - r64["mean_power"]) / np.abs(r64["mean_power"])))
    # NumPy: the first 10 guidance intervals of every strategy, on the same batch.
    updates = min(10, plan.problem.schedule.updates)
    start = time.perf_counter()
    for s in range(len(STRATEGIES)):
        run_numpy(plan, s, updates)
    t_np = time.perf_counter() - start
    _say(f"NumPy baseline, {updates} intervals: {t_np:.1f} s")
    out["throughput_numpy"] = plan.trajectories * updates * plan.problem.schedule.steps_per_update / t_np
    check = _workload(True, **{"simulation.duration_s": 40.0})
    _, rc = _timed_chunk(check, label="production float64, the NumPy agreement check's flights")
    per = rc["mean_power"].reshape(len(STRATEGIES), -1)
    out["numpy_max_rel_diff_mean_power"] = float(max(np.max(np.abs(run_numpy(check, s) - per[s].ravel()) / np.abs(per[s].ravel())) for s in range(len(STRATEGIES))))
    _say("NumPy agreement checked")
    out["wind_queries_per_s"] = _wind_queries()
    _say("wind queries measured")
    tturb, _ = _timed_chunk(_turbulence_workload(quick, **window), label="production float64, 256-mode turbulence")
    out["throughput_turbulence"] = _steps(_turbulence_workload(quick, **window)) / tturb
    # Planning: the same sweep with exact and with horizon (each beside the reference a sweep
    # always flies), and the cost of one guidance call of each.
    planning = {}
    for name in ("exact", "horizon"):
        pw = _workload(quick, **window, **{"sweep.strategies": ["reference", name]})
        planning[name], _ = _timed_chunk(pw, label=f"sweep of reference + {name}")
        out[f"throughput_sweep_{name}"] = _steps(pw) / planning[name]
    out["planner_calls_per_s"] = _planner_calls()
    _say("planner calls measured")
    calls = _guidance_calls()
    out["guidance_calls_per_s_closed_form"] = calls["closed_form"]
    out["guidance_calls_per_s_autodiff"] = calls["autodiff"]
    _say("guidance calls measured")
    ct = _compile_times(plan)
    out["compile_s_cold"], out["compile_s_warm"] = ct["cold"], ct["warm"]
    if not quick:
        full = _workload(False)
        start = time.perf_counter()
        executor.run_chunk(full, full.chunks[0])
        seconds = time.perf_counter() - start
        _say(f"1200 s flights end to end, compile included: {seconds:.1f} s")
        out["end_to_end_s"] = seconds
        out["end_to_end_trajectory_steps"] = _steps(full)
        out["throughput_end_to_end"] = _steps(full) / seconds
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    prod = out["throughput_f64"]
    out["ratios_to_production"] = {
        "numpy": out["throughput_numpy"] / prod,
        "float32": out["throughput_f32"] / prod,
        "autodiff_guidance": out["throughput_autodiff"] / prod,
        "one_device": out["throughput_f64_one_device"] / prod,
        "turbulence": out["throughput_turbulence"] / prod,
        "guidance_closed_form_over_autodiff": calls["closed_form"] / calls["autodiff"],
        "sweep_horizon_over_exact": planning["horizon"] / planning["exact"],
    }
    out["targets"] = targets(out)
    return out


def _paper_trajectory_steps() -> int:
    p = grid.plan(config_mod.load(config_mod.CONFIG_DIR / "paper.toml"))
    return p.trajectories * p.problem.schedule.steps


def targets(r: dict) -> dict:
    """Issue #5's (and #15's planner cost) targets against this run: ``{name: {target, measured, met, factor}}``.

    ``factor`` is how far the measurement is from the target (>= 1 when missed).  The
    paper.toml time is estimated from this run's throughput (end to end when measured).
    """
    ratios = r["ratios_to_production"]
    paper_s = _paper_trajectory_steps() / r.get("throughput_end_to_end", r["throughput_f64"])
    rows = {
        "production_over_numpy": (10.0, 1.0 / ratios["numpy"], "higher"),
        "closed_form_over_autodiff_guidance": (2.0, ratios["guidance_closed_form_over_autodiff"], "higher"),
        "two_devices_over_one": (1.6, 1.0 / ratios["one_device"], "higher"),
        "paper_toml_minutes_estimated": (10.0, paper_s / 60.0, "lower"),
        "peak_rss_gib": (2.0, r["peak_rss_mb"] / 1024.0, "lower"),
        "compile_s_warm": (5.0, r["compile_s_warm"], "lower"),
        "sweep_horizon_over_exact": (5.0, ratios["sweep_horizon_over_exact"], "lower"),
    }
    out = {}
    for name, (target, measured, better) in rows.items():
        met = measured >= target if better == "higher" else measured <= target
        factor = target / measured if better == "higher" else measured / target
        out[name] = {"target": target, "measured": measured, "met": bool(met), "factor": factor}
    # The NumPy target is for batches of 1,000+ trajectories, where NumPy's per-call overhead vanishes.
    out["production_over_numpy"]["batch"] = r["workload"]["trajectories"]
    out["production_over_numpy"]["applies"] = r["workload"]["trajectories"] >= 1000
    return out


def _sci(x: float) -> str:
    """3 significant digits, exponent without padding: 2.33e6."""
    return f"{x:.3g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _grid(header: tuple, rows: list) -> str:
    """Rows of equal length under a header, columns padded to their widest cell."""
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    line = lambda row: "  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip()
    return "\n".join([line(header), line(tuple("-" * w for w in widths))] + [line(row) for row in rows])


# How each target of ``targets`` is read in the table: its measure and the better direction.
_TARGET_TEXT = {
    "production_over_numpy": ("production over NumPy baseline (x)", ">="),
    "closed_form_over_autodiff_guidance": ("guidance call, closed form over grad+hessian (x)", ">="),
    "two_devices_over_one": ("two devices over one (x)", ">="),
    "paper_toml_minutes_estimated": ("configs/paper.toml, estimated (min)", "<="),
    "peak_rss_gib": ("peak resident memory (GiB)", "<="),
    "compile_s_warm": ("compile from a warm cache (s)", "<="),
    "sweep_horizon_over_exact": ("sweep time with horizon over with exact (issue #15)", "<="),
}


def table(r: dict) -> str:
    """The text of ``uavwind bench``: throughputs, the other measurements, and the targets
    (one table each, every cell filled)."""
    ratio = r["ratios_to_production"]
    per_s = "trajectory-steps/s"
    paths = [
        ("production path, float64", _sci(r["throughput_f64"]), "1"),
        ("production path, float64, one device", _sci(r["throughput_f64_one_device"]), f"{ratio['one_device']:.2f}"),
        ("production path, float32", _sci(r["throughput_f32"]), f"{ratio['float32']:.2f}"),
        ("guidance by jax.grad/jax.hessian", _sci(r["throughput_autodiff"]), f"{ratio['autodiff_guidance']:.2f}"),
        (f"NumPy baseline (batch {r['workload']['trajectories']})", _sci(r["throughput_numpy"]), f"{ratio['numpy']:.3f}"),
        ("production path, float64, 256-mode turbulence (no frequency axis)", _sci(r["throughput_turbulence"]),
         f"{ratio['turbulence']:.3f}"),
        ("sweep of reference + exact", _sci(r["throughput_sweep_exact"]), f"{r['throughput_sweep_exact'] / r['throughput_f64']:.3f}"),
        ("sweep of reference + horizon", _sci(r["throughput_sweep_horizon"]),
         f"{r['throughput_sweep_horizon'] / r['throughput_f64']:.3f}"),
    ]
    if "end_to_end_s" in r:
        paths.append(("production path, 1200 s flights end to end, compile included", _sci(r["throughput_end_to_end"]),
                      f"{r['throughput_end_to_end'] / r['throughput_f64']:.2f}"))
    other = [
        ("guidance call, closed form", f"{_sci(r['guidance_calls_per_s_closed_form'])} calls/s"),
        ("guidance call, jax.grad + jax.hessian", f"{_sci(r['guidance_calls_per_s_autodiff'])} calls/s"),
        ("guidance call of exact (one update, batch 256)", f"{_sci(r['planner_calls_per_s']['exact'])} calls/s"),
        ("guidance call of horizon (one update, batch 256)", f"{_sci(r['planner_calls_per_s']['horizon'])} calls/s"),
        ("sweep time, reference + horizon over reference + exact", f"{ratio['sweep_horizon_over_exact']:.2f}x"),
        ("compile, empty cache", f"{r['compile_s_cold']:.1f} s"),
        ("compile, warm cache", f"{r['compile_s_warm']:.1f} s"),
        ("peak resident memory", f"{r['peak_rss_mb']:.0f} MB"),
        ("NumPy vs production, max rel. diff of mean power", f"{r['numpy_max_rel_diff_mean_power']:.1e}"),
    ]
    if "end_to_end_s" in r:
        other.append(("1200 s flights end to end, compile included",
                      f"{r['end_to_end_s']:.1f} s for {_sci(r['end_to_end_trajectory_steps'])} trajectory-steps"))
    queries = r["wind_queries_per_s"]
    for name, rate in queries.items():
        modes = name.rpartition("_")[2]
        what = f"turbulence, {modes} modes" if name.startswith("turbulence_") else name
        per_mode = f", {1e9 / rate / int(modes):.1f} ns per mode" if name.startswith("turbulence_") else ""
        other.append((f"wind queries (wind + gradient + rate), {what}", f"{_sci(rate)} queries/s{per_mode}"))
    goals = []
    for name, t in r.get("targets", {}).items():
        text, sense = _TARGET_TEXT.get(name, (name, ""))
        # A near miss as a percentage ("by 1.0x" would read as met).
        verdict = "met" if t["met"] else (f"MISSED by {t['factor']:.1f}x" if t["factor"] >= 1.1
                                          else f"MISSED by {100 * (t['factor'] - 1):.1f} %")
        if not t.get("applies", True):
            verdict = f"n/a at batch {t['batch']} (applies from 1000)"
        goals.append((text, f"{t['measured']:.3g}", f"{sense} {t['target']:g}".strip(), verdict))
    w = r["workload"]
    head = f"workload: {w['trajectories']} trajectories x {w['steps']} steps (timing window), {w['devices']} devices"
    parts = [head, _grid(("path", per_s, "ratio to production float64"), paths),
             _grid(("measurement", "value"), other)]
    if goals:
        parts.append(_grid(("target (issue #5 unless stated)", "measured", "goal", "verdict"), goals))
    return "\n\n".join(parts)
