"""The Python API: config in, results out.  The CLI is a thin layer over these functions."""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path
from typing import Any, Mapping

import jax
import numpy as np
from tqdm import tqdm

from uavwind import config as config_mod
from uavwind import errors, runtime
from uavwind.model.aircraft import trim_power
from uavwind.results import dataset, metrics, plots
from uavwind.results import store as store_mod
from uavwind.results.metrics import nearest
from uavwind.results.simulation import (
    SUMMARY_CSV,
    TRAJECTORY_NPZ,
    SimulationResult,
    finite_or_none,
)
from uavwind.results.variables import CONTROL_NAMES, GUIDANCE_EVENT_NAMES
from uavwind.runtime import versions
from uavwind.simulation.flight import run
from uavwind.simulation.problem import Problem, normalize, wind_key
from uavwind.sweep import backends, cost, executor, grid

# One compiled flight per (components, schedule, record): shared by every caller.
run_jit = jax.jit(run, static_argnames=("components", "schedule", "record"))


def problem(config, overrides: Mapping[str, Any] | None = None, **sections) -> Problem:
    """The normalized ``Problem`` of a config (path, dict or Config) with overrides.

    Calls ``uavwind.setup()`` (after the config is validated, before any array is made).
    """
    cfg = config_mod.load(config, overrides, **sections)
    runtime.setup()
    return normalize(cfg)


def simulate(config, overrides: Mapping[str, Any] | None = None, *, seed_index: int = 0, record: bool = False, **sections) -> SimulationResult:
    """Fly one closed loop.

    Args:
        config: a TOML path, a nested dict, or a ``Config``.
        overrides: ``{"section.key": value}``.
        seed_index: which wind realization of the base seed (a sweep's seed axis), an
            integer >= 0.
        record: keep the trajectory (every step) in ``result.trajectory``.
        **sections: ``section={key: value}`` overrides, e.g. ``simulation={"heading_deg": 135}``.

    Returns:
        ``SimulationResult``.
    """
    if not isinstance(seed_index, (int, np.integer)) or isinstance(seed_index, bool) or seed_index < 0:
        raise config_mod.ConfigError(f"seed_index {seed_index!r}: must be an integer >= 0 (a wind realization of the base seed)")
    prob = problem(config, overrides, **sections)  # sets the runtime up
    key = wind_key(prob.base_seed, int(seed_index))
    out = run_jit(prob.model, key, prob.components, prob.schedule, record)
    summary, records = out if record else (out, None)
    return _result(prob, summary, records)


def _result(prob: Problem, summary, records) -> SimulationResult:
    sc = prob.scales
    steps = prob.schedule.steps
    h = jax.device_get(summary.health)
    mean = finite_or_none(summary.mean_power)
    f = jax.device_get(summary.final)
    final_state = {
        "x_ft": float(sc.to_feet(f.position[0])),
        "y_ft": float(sc.to_feet(f.position[1])),
        "h_ft": float(sc.to_feet(f.position[2])),
        "airspeed_fts": float(sc.to_fts(f.airspeed)),
        "heading_deg": float(sc.to_degrees(f.heading)),
        "flight_path_deg": float(sc.to_degrees(f.flight_path)),
    }
    health = {
        "nonfinite_steps": int(h.nonfinite_steps),
        "steps": steps,
        "below_vmin_fraction": float(h.below_vmin_steps) / steps,
        # The envelope (flight.Envelope): time outside it, and whether there was any.
        "above_vmax_fraction": float(h.above_vmax_steps) / steps,
        "altitude_band_fraction": float(h.altitude_band_steps) / steps,
        "load_factor_fraction": float(h.load_factor_steps) / steps,
        "outside_envelope": bool(h.outside_envelope),
        "bound_fraction": {n: float(c) / steps for n, c in zip(CONTROL_NAMES, h.bound_steps)},
        "rate_fraction": {n: float(c) / steps for n, c in zip(CONTROL_NAMES, h.rate_steps)},
        "guidance_updates": prob.schedule.updates,
        "guidance_events": {n: int(c) for n, c in zip(GUIDANCE_EVENT_NAMES, h.guidance)},
    }
    work = {k: float(v) for k, v in summary.work._asdict().items()}
    trajectory = None
    if records is not None:
        r = jax.device_get(records)
        trajectory = {
            "time_s": np.asarray(sc.to_seconds(r.time)),
            "x_ft": np.asarray(sc.to_feet(r.flight.position[:, 0])),
            "y_ft": np.asarray(sc.to_feet(r.flight.position[:, 1])),
            "h_ft": np.asarray(sc.to_feet(r.flight.position[:, 2])),
            "airspeed_fts": np.asarray(sc.to_fts(r.flight.airspeed)),
            "heading_deg": sc.to_degrees(np.asarray(r.flight.heading)),
            "flight_path_deg": sc.to_degrees(np.asarray(r.flight.flight_path)),
            "power": np.asarray(r.controls.power),
            "power_hp": np.asarray(sc.to_hp(r.controls.power)),
            "lift_coefficient": np.asarray(r.controls.lift_coefficient),
            "bank_deg": sc.to_degrees(np.asarray(r.controls.bank)),
            "airspeed_command_fts": np.asarray(sc.to_fts(r.command.airspeed)),
            "heading_command_deg": sc.to_degrees(np.asarray(r.command.heading)),
            "flight_path_command_deg": sc.to_degrees(np.asarray(r.command.flight_path)),
            "wind_x_fts": np.asarray(sc.to_fts(r.wind[:, 0])),
            "wind_y_fts": np.asarray(sc.to_fts(r.wind[:, 1])),
            "wind_h_fts": np.asarray(sc.to_fts(r.wind[:, 2])),
        }
    return SimulationResult(
        mean_power=mean,
        mean_power_hp=None if mean is None else float(sc.to_hp(mean)),
        energy_corrected_power=finite_or_none(summary.energy_corrected_power),
        energy_rate_fts=None if finite_or_none(summary.energy_rate) is None else float(sc.to_fts(summary.energy_rate)),
        trim_power=float(trim_power(prob.model.aircraft)),
        final_state=final_state,
        health=health,
        work=work,
        config=prob.config.to_dict(),
        versions=versions(),
        trajectory=trajectory,
    )


PROGRESS_MODES = ("auto", "bar", "lines", "quiet")


class _Progress:
    """A tqdm bar on a terminal, one line per chunk otherwise, nothing when quiet.

    The first chunk holds the compile: it shows as "compiling" while it runs, and the ETA
    comes from the chunks after it (after the first chunk alone, from ``chunk_s``, the
    estimate's seconds per chunk, if given; from the first chunk less ``compile_s`` when
    that estimate is ``rough``, a default that can be far off, e.g. 30x for turbulence), so
    the compile does not inflate it.

    Args:
        total: chunks to compute.
        mode: "auto", "bar", "lines" or "quiet".
        chunk_s: estimated seconds of one chunk without compile, or ``None``.
        clock: seconds now (``time.monotonic``; a fake one in tests).
        rough: ``chunk_s`` is from a default rate, not a measurement.
        compile_s: the estimate's compile seconds (used when ``rough``).
    """

    def __init__(self, total: int, mode: str, chunk_s: float | None = None, clock=time.monotonic, rough: bool = False,
                 compile_s: float = 0.0):
        self.total, self.mode, self.chunk_s, self.clock = total, mode, chunk_s, clock
        self.rough, self.compile_s = rough, compile_s
        self.start = self.last = clock()
        self.done, self.first_s, self.first_steps, self.later_steps = 0, 0.0, 0, 0
        self.bar = None
        if mode == "auto":
            self.mode = "bar" if sys.stderr.isatty() else "lines"
        if self.mode == "bar":
            # tqdm's own rate and remaining time would count the compile: our ETA is in the postfix.
            self.bar = tqdm(total=total, unit="chunk", desc="sweep", file=sys.stderr,
                            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]")
            self.bar.set_postfix_str("compiling, then the first chunk")
        elif self.mode == "lines" and total:
            print(f"compiling (the first of {total} chunks holds the compile)", file=sys.stderr, flush=True)

    def eta(self) -> float | None:
        """Seconds left, from the chunks after the first; ``None`` while not known."""
        left = self.total - self.done
        if self.done >= 2:
            return (self.last - self.start - self.first_s) / (self.done - 1) * left
        if self.done == 1 and self.rough:
            # The first chunk's flights, less the estimated compile (at least a tenth of it).
            return max(self.first_s - self.compile_s, 0.1 * self.first_s) * left
        if self.done == 1 and self.chunk_s is not None:
            return self.chunk_s * left
        return None

    def update(self, label: str, steps: int = 0):
        """One chunk of ``steps`` trajectory-steps finished."""
        self.last = self.clock()
        self.done += 1
        if self.done == 1:
            self.first_s, self.first_steps = self.last - self.start, steps
        else:
            self.later_steps += steps
        eta = self.eta()
        eta_text = "ETA after the next chunk" if eta is None else f"ETA {eta:.1f} s"
        if self.bar is not None:
            self.bar.set_postfix_str(f"{label}; {eta_text}")
            self.bar.update(1)
        elif self.mode == "lines":
            compiled = " (compile included)" if self.done == 1 else ""
            print(f"chunk {self.done}/{self.total} ({label}): {self.last - self.start:.1f} s elapsed{compiled}, {eta_text}",
                  file=sys.stderr, flush=True)

    def measured(self) -> tuple[float, float] | None:
        """``(trajectory-steps/s after the first chunk, compile s)``, or ``None`` (``cost.measured``)."""

        if self.done < 2:
            return None
        return cost.measured(self.first_s, self.first_steps, self.last - self.start - self.first_s, self.later_steps)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def estimate(config, overrides: Mapping[str, Any] | None = None, *, out=None, resume: bool = False,
             devices: int | None = None, **sections):
    """What ``sweep`` with these arguments would compute, and how long it should take;
    nothing is compiled, simulated or written.

    Args:
        config, overrides, **sections: as for ``sweep``.
        out, resume: with ``resume=True``, the results directory whose finished chunks
            are not counted (its manifest also measures the throughput).
        devices: as for ``sweep``.

    Returns:
        ``cost.Estimate``: ``flights``, ``trajectory_steps``, ``chunks``, ``seconds``,
        ``source`` (where the throughput comes from), ``describe()`` (the printed lines).
    """

    cfg = config_mod.load(config, overrides, **sections)
    runtime.setup()
    plan = grid.plan(cfg)
    _check_devices(devices)  # the checks of a real sweep: a dry run never passes what the run refuses
    if resume and out is None:
        raise config_mod.ConfigError("resume=True needs out=DIR, the results directory to finish")
    if resume:  # the checks of a real resume (read only): its manifest must be of this config
        store_mod.prepare(out, plan, resume=True)
    return _estimate(plan, config, {**(overrides or {}), **sections}, out if resume else None, devices)


def _check_devices(devices: int | None, backend: str = "local") -> None:
    """Refuse a device limit above this process's CPU devices (local backend; before anything is written)."""

    available = len(executor.devices())
    executor.devices(devices)  # validates the limit's type and sign
    if backend == "local" and devices is not None and devices > available:
        raise config_mod.ConfigError(
            f"--devices {devices}: this process has {available} CPU devices (one per core, or as XLA_FLAGS sets); "
            f"use at most {available}"
        )


def _estimate(plan, config, overrides: Mapping, resume_dir, devices, backend: str = "local"):
    """The ``cost.Estimate`` of a plan, with a note where the grid is not the config file's own."""

    notes = []
    if isinstance(config, (str, Path)):
        origin = config_mod.section_origin(config, "sweep")
        if origin is not None and origin != Path(config).resolve():
            changed = any(k.startswith("sweep") for k in overrides)
            default = "the default grid, " if origin.parent == config_mod.CONFIG_DIR.resolve() and not changed else ""
            notes.append(f"{config} has no [sweep] table of its own: it runs {default}the [sweep] of {origin.name}"
                         + (" with the overrides given" if changed else ""))
    n_devices = len(executor.devices(devices))
    if backend != "local":
        notes.append(f"note: the time is estimated for {n_devices} local devices; the Dask workers' speed is not known here")
    manifest = store_mod.read_manifest(resume_dir) if resume_dir is not None and Path(resume_dir).is_dir() else None
    done = {int(i) for i in manifest["chunks"]} if manifest else set()
    return cost.estimate(plan, devices=n_devices, done=done, manifest=manifest, notes=notes)


def sweep(
    config,
    overrides: Mapping[str, Any] | None = None,
    *,
    out=None,
    overwrite: bool = False,
    resume: bool = False,
    backend: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
    progress: str = "auto",
    devices: int | None = None,
    figures: bool = True,
    **sections,
):
    """Evaluate every ``[sweep] strategies`` over the grid; returns the labelled dataset.

    Calls ``uavwind.setup()`` once the config is validated, before anything is computed.

    Args:
        config: a TOML path, a nested dict or a ``Config``.
        overrides, **sections: as for ``simulate``.
        out: results directory to write (``results.zarr``, ``manifest.json``,
            ``summary.csv``, the sample trajectory and the figures); ``None`` writes nothing.
        overwrite: replace an existing results directory.
        resume: finish the sweep in ``out``: only the chunks its manifest does not list (or
            whose files fail their checksum) are computed; refused if ``out`` holds another
            config.
        backend: "local" (this process, every core) or "dask" (see ``uavwind.sweep.backends``).
        scheduler: with ``backend="dask"``, a scheduler address; ``None`` starts a
            ``LocalCluster`` of ``workers`` single-threaded workers (default one per core).
        progress: "auto" (bar on a terminal, lines otherwise), "bar", "lines" or "quiet".
        devices: shard each chunk over at most this many CPU devices (default: all, one per
            core; more than the process has is refused); the numbers do not depend on it.
        figures: with ``out``, draw the figures at the end (about 3 s; ``plots.sweep_figures``
            draws them later from disk).

    Returns:
        ``xarray.Dataset`` with dimensions (strategy, [extra axes], frequency, seed, heading).
        ``attrs["computed_chunks"]`` lists the chunks this call computed.
    """

    cfg = config_mod.load(config, overrides, **sections)
    runtime.setup()
    plan = grid.plan(cfg)
    backend_context = backends.get(backend)
    backend_options = {k: v for k, v in {"scheduler": scheduler, "workers": workers}.items() if v is not None}
    _check_devices(devices, backend)
    if progress not in PROGRESS_MODES:
        raise config_mod.ConfigError(f"progress={progress!r}: must be one of {', '.join(map(repr, PROGRESS_MODES))}")
    if backend_options and backend != "dask":
        raise config_mod.ConfigError("--scheduler and --workers: only with --backend dask")
    if resume and out is None:
        raise config_mod.ConfigError("resume=True needs out=DIR, the results directory to finish")
    if workers is not None and workers < 1:
        raise config_mod.ConfigError(f"--workers {workers}: must be an integer >= 1")
    if workers is not None and scheduler is not None:
        raise config_mod.ConfigError("--workers: only without --scheduler (a running cluster has its own workers)")
    if backend == "dask":
        backends.import_distributed()
    path = store_mod.prepare(out, plan, overwrite=overwrite, resume=resume) if out is not None else None
    # The cost before any compile (``estimate``): a config's default grid can take hours.
    est = _estimate(plan, config, {**(overrides or {}), **sections}, path if resume else None, devices, backend)
    if progress != "quiet":
        print(est.describe(), file=sys.stderr, flush=True)
    # The backend is made ready (a cluster reached or started) before the results directory
    # is touched, so an unreachable scheduler never costs the results of an earlier run.
    with backend_context(devices=devices, **backend_options) as run_chunks, \
            (store_mod.exclusive(path) if path is not None else contextlib.nullcontext()):
        start = time.time()
        template = dataset.sweep_template(plan)
        store = store_mod.open_store(path, plan, template, resume=resume) if path is not None else None
        if store is not None:
            store.load_done(template)
        earlier = store.previous_wall_time_s if store is not None else 0.0
        todo = [c for c in plan.chunks if store is None or c.index not in store.done]
        computed = []
        bar = _Progress(len(todo), progress, chunk_s=est.chunk_seconds, rough=est.rough, compile_s=est.compile_s)
        if store is not None and store.recomputed and bar.mode != "quiet":
            print(f"chunks {store.recomputed} failed their checksum; recomputing them", file=sys.stderr)
        try:
            for chunk, arrays in run_chunks(plan, todo):
                part = dataset.chunk_dataset(plan, chunk, arrays)
                region = dataset.chunk_region(plan, chunk)
                if store is not None:
                    store.write_chunk(chunk, part, earlier + time.time() - start)
                for name in part.data_vars:
                    template[name][tuple(region[d] for d in plan.dims)] = part[name].values
                computed.append(chunk.index)
                label = f"chunk {chunk.index}: " + ", ".join(
                    f"{d} {_short(template[d].values[s[0]])}" + (f"..{_short(template[d].values[s[1] - 1])}" if s[1] - s[0] > 1 else "")
                    for d, s in chunk.slices.items()
                )
                bar.update(label, plan.chunk_trajectory_steps(chunk))
        finally:
            bar.close()
    rate = bar.measured()
    if rate is not None and backend == "local":  # the next estimate on this machine starts from it

        cost.record(cost.machine_key(len(executor.devices(devices)), cfg["simulation"]["dtype"]), *rate,
                    chunk_flights=plan.chunk_flights, config=cfg.source, wind=cost.wind_class(plan))
    wall = earlier + time.time() - start  # every call on this directory, when resumed
    template.attrs.update({"wall_time_s": wall, "backend": backend, "computed_chunks": json.dumps(sorted(computed))})
    template.attrs["devices"] = len(executor.devices(devices)) if backend == "local" else "per worker"
    if store is not None:
        try:
            store.set_attrs({k: template.attrs[k] for k in ("wall_time_s", "backend", "devices", "computed_chunks")})
            metrics.summary_table(template).to_csv(path / SUMMARY_CSV, index=False)
            _write_sample_trajectory(plan, path)
            if figures:
                plots.sweep_figures(path)
        except OSError as e:
            raise errors.OutputError(
                f"{path}: every chunk is saved, but writing the summary and figures failed ({e.strerror or e}); "
                "fix the cause and rerun with --resume (nothing is recomputed)"
            ) from None
    return template


def _short(value) -> str:
    """An axis value for a progress line."""
    return f"{value:.3g}" if isinstance(value, (int, float, np.number)) else str(value)


def sample_point(plan) -> dict:
    """The grid point of the sample-trajectory figure: ``{"strategy", "seed", key: value}``.

    The strategy is ``safeguarded`` if swept (else the last one), the seed index 0, the
    first heading, and on every other axis the value nearest the config's own value of that
    key (e.g. the paper's 0.05 rad/ft for the sinusoid's frequency).
    """

    strategy = "safeguarded" if "safeguarded" in plan.strategies else plan.strategies[-1]
    point = {"strategy": strategy, "seed": 0}
    for ax in plan.axes[:-1]:
        sec, _, key = ax.key.rpartition(".")
        point[ax.key] = ax.values[nearest(ax.values, plan.config[sec][key])]
    point[plan.axes[-1].key] = plan.axes[-1].values[0]
    return point


def _write_sample_trajectory(plan, path: Path, every: int = 10):
    point = sample_point(plan)
    overrides = {k: v for k, v in point.items() if k not in ("strategy", "seed")}
    r = simulate(plan.config, {"guidance.strategy": point["strategy"], **overrides}, seed_index=point["seed"], record=True)
    arrays = {k: v[::every] for k, v in r.trajectory.items()}
    meta = json.dumps({**point, "wind": r.config["wind"]["model"], "mean_power": r.mean_power})
    np.savez_compressed(path / TRAJECTORY_NPZ, meta=np.array(meta), **arrays)
