"""The Python API: config in, results out.  A thin face: a flight is ``results.simulation.fly``,
a sweep ``montecarlo.runner``; the CLI is a thin layer over these functions.

The sweep machinery is imported by the functions that run it: with it the results stack
(xarray, zarr, pandas, scipy.stats, matplotlib) doubles the time ``import uavwind`` takes
(1.9 s to 3.8 s on the 2-core machine), which every command, subprocess and Dask worker pays.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from uavwind import config as config_mod
from uavwind import runtime
from uavwind.results.simulation import SimulationResult, fly
from uavwind.settings import SEED_INDEX_MAX
from uavwind.simulation.problem import Problem, normalize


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
    if not isinstance(seed_index, (int, np.integer)) or isinstance(seed_index, bool) or not 0 <= seed_index <= SEED_INDEX_MAX:
        raise config_mod.ConfigError(f"seed_index {seed_index!r}: must be an integer >= 0, <= {SEED_INDEX_MAX} "
                                     "(a wind realization of the base seed)")
    return fly(problem(config, overrides, **sections), int(seed_index), record)  # problem() sets the runtime up


def estimate(config, overrides: Mapping[str, Any] | None = None, *, out=None, resume: bool = False,
             devices: int | None = None, **sections):
    """What ``sweep`` with these arguments would compute, and how long it should take;
    nothing is compiled, simulated or written.

    Args:
        config: as for ``sweep``.
        overrides: as for ``sweep``.
        out: with ``resume=True``, the results directory whose finished chunks are not
            counted (its manifest also measures the throughput).
        resume: leave out the chunks ``out`` holds.
        devices: as for ``sweep``.
        **sections: as for ``sweep``.

    Returns:
        ``cost.Estimate``: ``flights``, ``trajectory_steps``, ``chunks``, ``seconds``,
        ``source`` (where the throughput comes from), ``describe()`` (the printed lines).
    """
    from uavwind.montecarlo import grid, runner

    cfg = config_mod.load(config, overrides, **sections)
    runtime.setup()
    options = runner.RunOptions(out=out, resume=resume, devices=devices)
    return runner.estimate(grid.plan(cfg), options, config, {**(overrides or {}), **sections})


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
        overrides: as for ``simulate``.
        out: results directory to write (``results.zarr``, ``manifest.json``,
            ``summary.csv``, the sample trajectory and the figures); ``None`` writes nothing.
        overwrite: replace an existing results directory.
        resume: finish the sweep in ``out``: only the chunks its manifest does not list (or
            whose files fail their checksum) are computed; refused if ``out`` holds another
            config.
        backend: "local" (this process, every core) or "dask" (see ``uavwind.montecarlo.backends``).
        scheduler: with ``backend="dask"``, a scheduler address; ``None`` starts a
            ``LocalCluster`` of ``workers`` single-threaded workers.
        workers: with ``backend="dask"`` and no ``scheduler``, the local cluster's workers
            (default one per core).
        progress: "auto" (bar on a terminal, lines otherwise), "bar", "lines" or "quiet".
        devices: shard each chunk over at most this many CPU devices (default: all, one per
            core; more than the process has is refused); the numbers do not depend on it.
        figures: with ``out``, fly the sample trajectory and draw the figures at the end
            (``plots.sweep_figures`` draws them later from disk; the sample flight is written
            only with them).
        **sections: as for ``simulate``.

    Returns:
        ``xarray.Dataset`` with dimensions (strategy, [extra axes], frequency, seed, heading).
        ``attrs["computed_chunks"]`` lists the chunks this call computed.
    """
    from uavwind.montecarlo import grid, runner

    cfg = config_mod.load(config, overrides, **sections)
    runtime.setup()
    options = runner.RunOptions(out, overwrite, resume, backend, scheduler, workers, progress, devices, figures)
    return runner.sweep(grid.plan(cfg), options, config, {**(overrides or {}), **sections})


def tune(config, overrides: Mapping[str, Any] | None = None, *, out=None, gains=None, train_seeds: int = 4,
         test_seeds: int = 8, test_seed: int | None = None, method: str = "nelder-mead", evaluations: int = 120,
         step: float = 0.5, over_axes: bool = False, progress=None, **sections):
    """Fit the gains of the config's ``[guidance] strategy`` on training seeds and score them
    on held-out ones (``montecarlo.tuning``).

    Args:
        config: as for ``simulate``; a TOML path when ``out`` is given (the tuned config
            extends it).
        overrides: as for ``simulate``.
        out: a new TOML file: the config that flies the tuned gains on the held-out seeds
            (``tuning.tuned_config``), with the scores in its header; written after the fit.
        gains: the option keys to fit (default: every numeric option named ``*_gain``).
        train_seeds: seed indices 0 .. train_seeds - 1 of ``[wind] seed`` to fit on.
        test_seeds: seed indices of the held-out base seed to score on.
        test_seed: the held-out base seed (default ``[wind] seed + 1``).
        method: ``"nelder-mead"`` or ``"gradient"``.
        evaluations: the most objective evaluations of the fit.
        step: Nelder-Mead's initial simplex step in each gain [its config units].
        over_axes: train and score on every value of the config's one ``[sweep]`` axis.
        progress: as for ``tuning.tune``.
        **sections: as for ``simulate``.

    Returns:
        ``tuning.TuneResult``.
    """
    import os
    from pathlib import Path

    import tomli_w

    from uavwind.montecarlo import tuning

    target = None
    if out is not None:
        if not isinstance(config, (str, os.PathLike)):
            raise config_mod.ConfigError("out: the tuned config extends the tuning's config file, so config must be "
                                         "a TOML path")
        target = Path(out)
        if target.suffix != ".toml" or target.exists() or not target.parent.is_dir():
            why = ("must end in .toml" if target.suffix != ".toml" else "exists (choose another name or delete it)"
                   if target.exists() else f"its directory {target.parent} does not exist")
            raise config_mod.ConfigError(f"--out {out}: {why}")
    cfg = config_mod.load(config, overrides, **sections)
    runtime.setup()
    result = tuning.tune(cfg, gains=gains, train_seeds=train_seeds, test_seeds=test_seeds, test_seed=test_seed,
                         method=method, evaluations=evaluations, step=step, over_axes=over_axes, progress=progress)
    if target is not None:
        extends = os.path.relpath(Path(config).resolve(), target.parent.resolve())
        tuned = tuning.tuned_config(result, extends, {**(overrides or {}), **{
            f"{sec}.{k}": v for sec, table in sections.items() for k, v in table.items()}})
        header = "".join(f"# {line}\n" for line in ["written by uavwind tune", *result.summary().splitlines()])
        partial = target.with_name(f".{target.name}.partial")
        partial.write_text(header + tomli_w.dumps(tuned))
        partial.replace(target)
    return result


def optimize(config, overrides: Mapping[str, Any] | None = None, *, out=None, verbose: bool = False, **sections):
    """Solve the config's ``[optimal] problem`` by direct transcription and IPOPT.

    Args:
        config: as for ``simulate``.
        overrides: as for ``simulate``.
        out: a new (or empty) directory for ``optimum.zarr``, ``optimum.json`` and
            ``figures/optimum.png``/``.pdf``; written only when the solve converged.
        verbose: print IPOPT's iterations.
        **sections: as for ``simulate``.

    Returns:
        an ``OptimalResult`` (``converged`` False: IPOPT's status says why; nothing written).
    """
    from uavwind import optimal
    from uavwind.results import optimum, plots
    from uavwind.runtime import versions

    prob = problem(config, overrides, **sections)
    if out is not None:
        out = optimum.check_out(out)  # before the solve, not after it
    cfg = prob.config
    settings = cfg["optimal"]
    transcribed = optimal.PROBLEMS[settings["problem"]](prob)
    solution = optimal.solve(transcribed.nlp, transcribed.z0, transcribed.lbz, transcribed.ubz, transcribed.lbg,
                             transcribed.ubg, transcribed.parameters, tolerance=settings["tolerance"],
                             max_iterations=settings["max_iterations"], verbose=verbose)
    decoded = transcribed.decode(solution.z)
    result = optimum.OptimalResult(
        problem=settings["problem"], status=solution.status, converged=solution.success, iterations=solution.iterations,
        wall_s=solution.wall_s, shear_per_s=decoded.pop("shear_per_s"), loop_time_s=decoded.pop("loop_time_s"),
        gain_ft=decoded.pop("gain_ft"),
        energy_corrected_power=solution.objective if settings["problem"] == "window_energy" else None,
        energy_corrected_power_hp=(float(prob.scales.to_hp(solution.objective))
                                   if settings["problem"] == "window_energy" else None),
        trajectory=decoded, bounds=transcribed.bounds, method=settings["method"], nodes=settings["nodes"],
        config=cfg.to_dict(), versions=versions(), transcribed=transcribed, solution=solution)
    if out is not None and result.converged:
        optimum.write(result, out, plots.optimum_figure)
    return result
