"""Command line: ``uavwind simulate | ...``.  A thin layer over ``uavwind.api``.

Bad input (a config or option that cannot be used) prints one message and exits with status 2;
Ctrl-C prints one line (for a sweep: the command that finishes it) and exits with status 130.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import shlex
import sys
import threading
import warnings
from pathlib import Path

from uavwind import api
from uavwind.config.files import CONFIG_DIR, parse_assignments
from uavwind.errors import ConfigError, OptionError, OutputError
from uavwind.settings import SEED_INDEX_MAX, SEED_MAX
from uavwind.guidance import check
from uavwind.results.simulation import json_safe
from uavwind.montecarlo.backends import ChunkFailed


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"uavwind: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _overrides(pairs):
    return parse_assignments(pairs)


INTERRUPTED = 130  # the shell's status of a process ended by SIGINT (128 + 2)


class Interrupted(Exception):
    """Ctrl-C during a command; the message says what to do next.  ``running``: the work
    still runs in its thread (only ``os._exit`` ends the process at once)."""

    def __init__(self, message: str, running: bool):
        super().__init__(message)
        self.running = running


def _interruptible(work, hint):
    """``work()``, run in a thread while this (main) thread waits for it.

    Python delivers Ctrl-C to the main thread only between bytecodes: a main thread inside
    an XLA compile or a chunk's flights would not see it for minutes, a waiting one sees it
    at once.  Returns ``work()``'s value or raises its exception; on Ctrl-C raises
    ``Interrupted(hint())``.
    """
    box = {}

    def target():
        try:
            box["value"] = work()
        except BaseException as e:  # handed to the main thread, which decides
            box["error"] = e

    thread = threading.Thread(target=target, name="uavwind-work", daemon=True)
    thread.start()
    try:
        while thread.is_alive():
            thread.join(0.25)
    except KeyboardInterrupt:
        raise Interrupted(hint(), running=thread.is_alive()) from None
    if isinstance(box.get("error"), KeyboardInterrupt):
        raise Interrupted(hint(), running=False) from None
    if "error" in box:
        raise box["error"]
    return box["value"]


def _stamp(path):
    """Identity of a file's current version (a new one each atomic replace), or None."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns


def _sweep_command(args, out, resume: bool) -> str:
    """The ``uavwind sweep`` command line of ``args`` (with ``--resume``, or as given)."""
    cmd = ["uavwind", "sweep", args.config, "--out", out]
    for s in args.set or []:
        cmd += ["--set", s]
    if args.backend != "local":
        cmd += ["--backend", args.backend]
    for flag, value in (("--scheduler", args.scheduler), ("--workers", args.workers), ("--devices", args.devices)):
        if value is not None:
            cmd += [flag, str(value)]
    if args.quiet:
        cmd.append("--quiet")
    if args.no_figures:
        cmd.append("--no-figures")
    if resume or args.resume:
        cmd.append("--resume")
    elif args.overwrite:
        cmd.append("--overwrite")
    return shlex.join(cmd)


def _cmd_simulate(args):
    from uavwind.results import plots

    if args.plot:
        plots.check_figure_path(args.plot)  # a format matplotlib cannot write: refused before the flight
    if not 0 <= args.seed_index <= SEED_INDEX_MAX:  # spelled as typed (the API says seed_index)
        raise ConfigError(f"--seed-index {args.seed_index}: must be an integer >= 0, <= {SEED_INDEX_MAX}")
    result = api.simulate(args.config, _overrides(args.set), seed_index=args.seed_index, record=args.plot is not None)
    # The flight first: a figure that cannot be written never costs the computed result.
    print(result.to_json() if args.json else result.summary())
    if args.plot:
        try:
            written = plots.trajectory_figure(result, args.plot)
        except OSError as e:
            raise OutputError(f"--plot {args.plot}: cannot write the figure ({e.strerror or e}); "
                              "the flight is printed above") from None
        if not args.json:
            print(f"figure: {written}")
    return 0 if result.valid else 1


def _cmd_check_hessian(args):
    if args.samples < 1:
        raise ConfigError(f"--samples {args.samples}: must be an integer >= 1")
    if not 0 <= args.seed <= SEED_MAX:
        raise ConfigError(f"--seed {args.seed}: must be an integer >= 0, <= {SEED_MAX}")
    if not (args.tolerance > 0 and math.isfinite(args.tolerance)):
        raise ConfigError(f"--tolerance {args.tolerance:g}: must be a number > 0")
    prob = api.problem(args.config, {"simulation.dtype": "float64"})
    report = check.check_hessian(prob, args.samples, args.seed)
    report["tolerance"] = args.tolerance
    # A non-finite error fails (max() would pass a NaN that comes second).
    errors = (report["max_rel_error_t1"], report["max_rel_error_t2"], report["max_rel_error_t1_3d"], report["max_rel_error_t2_3d"])
    report["passed"] = all(math.isfinite(e) and e <= args.tolerance for e in errors)
    if args.json:
        print(json.dumps(json_safe(report), indent=2, allow_nan=False))
    else:
        print(
            f"{report['samples']} samples (seed {report['seed']}, {report['dtype']}), "
            f"min |Q_level|/c^2 = {report['min_abs_q_over_c2']:.2e}\n"
            f"T1: max abs error {report['max_abs_error_t1']:.3e}, max rel error {report['max_rel_error_t1']:.3e}"
            f" ({report['worst_t1']['kind']} wind)\n"
            f"T2: max abs error {report['max_abs_error_t2']:.3e}, max rel error {report['max_rel_error_t2']:.3e}"
            f" ({report['worst_t2']['kind']} wind)\n"
            f"3-D T1: max abs error {report['max_abs_error_t1_3d']:.3e}, max rel error {report['max_rel_error_t1_3d']:.3e}\n"
            f"3-D T2: max abs error {report['max_abs_error_t2_3d']:.3e}, max rel error {report['max_rel_error_t2_3d']:.3e}\n"
            f"{'PASS' if report['passed'] else 'FAIL'}: tolerance {args.tolerance:g}"
        )
    return 0 if report["passed"] else 1


def _cmd_sweep(args):
    if args.out == "":
        raise ConfigError("--out '': must name a directory (without --out: results/CONFIG_STEM)")
    out = args.out or str(Path("results") / Path(args.config).stem)
    if args.dry_run:
        print(api.estimate(args.config, _overrides(args.set), out=out, resume=args.resume, devices=args.devices).describe())
        return 0
    progress = "quiet" if args.quiet else "auto"
    from uavwind.results.store import MANIFEST  # the results stack where a command uses it (api.py says why)

    before = _stamp(Path(out) / MANIFEST)

    def hint():
        # This run's manifest (a new version of the file) means chunks can be resumed.
        if _stamp(Path(out) / MANIFEST) not in (None, before):
            return f"finish the sweep with: {_sweep_command(args, out, resume=True)}"
        return f"nothing of this run was written to {out}; start it again with: {_sweep_command(args, out, resume=False)}"

    ds = _interruptible(lambda: api.sweep(
        args.config, _overrides(args.set), out=out, overwrite=args.overwrite, resume=args.resume, backend=args.backend,
        scheduler=args.scheduler, workers=args.workers, progress=progress, devices=args.devices,
        figures=not args.no_figures), hint)
    n_bad = int((ds["nonfinite_steps"] > 0).sum())
    if not args.quiet:
        from uavwind.montecarlo.cost import counted
        from uavwind.results.metrics import outside_envelope

        n_out = int(outside_envelope(ds).sum())
        n_done = len(json.loads(ds.attrs["computed_chunks"]))
        where = f"on {counted(ds.attrs['devices'], 'device')}" if args.backend == "local" else "on Dask"
        files = "results.zarr, summary.csv" + ("" if args.no_figures else ", figures/")
        print(
            f"{ds['mean_power'].size} trajectories ({n_done} of {counted(ds.attrs['chunks'], 'chunk')} computed by this run),"
            f" {ds.attrs['wall_time_s']:.1f} s wall time in all runs {where} ({n_bad} non-finite, excluded by the paired rule;"
            f" {n_out} outside the flight envelope, counted per point in summary.csv);"
            f" results in {out}/ ({files})"
        )
    if n_bad == ds["nonfinite_steps"].size:  # nothing to compare: a failed run, as a non-finite `simulate` is
        print(f"uavwind: every flight went non-finite, so there is no benefit to report; what was computed is in {out}/",
              file=sys.stderr)
        return 1
    return 0


def _cmd_plot(args):
    try:
        from uavwind.results import store
        from uavwind.results.plots import sweep_figures

        paths = sweep_figures(args.results)
        store.record_outputs(args.results, paths)
    except FileNotFoundError as e:  # not a results directory: an error of the argument, not of a config
        raise OutputError(str(e)) from None
    except OSError as e:  # figures/ cannot be created or written
        raise OutputError(f"{args.results}: cannot write the figures ({e.strerror or e})") from None
    for p in paths:
        print(p)
    return 0


# ``uavwind bench`` runs the benchmark program of a source checkout (it is not part of the package).
BENCH_PROGRAM = Path(__file__).resolve().parent.parent / "benchmarks" / "bench.py"


def _cmd_bench(args):
    if not BENCH_PROGRAM.is_file():
        raise ConfigError(f"uavwind bench: {BENCH_PROGRAM} is not here; it runs the benchmarks of a source checkout "
                          "(git clone, then pip install -e .)")
    spec = importlib.util.spec_from_file_location("benchmarks.bench", BENCH_PROGRAM)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    r = bench.bench(quick=args.quick)
    print(json.dumps(json_safe(r), indent=2, allow_nan=False) if args.json else bench.table(r))
    return 0


def _default_config():
    return CONFIG_DIR / "scaneagle.toml"


def _cmd_optimize(args) -> int:
    if args.out is not None and not args.out.strip():
        raise ConfigError("--out '': name a directory")
    result = api.optimize(args.config, _overrides(args.set), out=args.out, verbose=args.verbose)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print(result.summary())
    if not result.converged:
        print(f"uavwind: error: the solve did not converge ({result.status}); nothing was written", file=sys.stderr)
        return 1
    if args.out is not None and not args.json:
        print(f"optimum in {args.out}/ (optimum.zarr, optimum.json, figures/)")
    return 0


def _cmd_tune(args) -> int:
    gains = None if args.gains is None else [g.strip() for g in args.gains.split(",") if g.strip()]

    def progress(evaluation, best):
        if not args.quiet and (evaluation == 1 or evaluation % 10 == 0):
            print(f"evaluation {evaluation}: best training objective {best:.6g}", file=sys.stderr, flush=True)

    result = _interruptible(lambda: api.tune(
        args.config, _overrides(args.set), out=args.out, gains=gains, train_seeds=args.train_seeds,
        test_seeds=args.test_seeds, test_seed=args.test_seed, method=args.method, evaluations=args.evaluations,
        step=args.step, over_axes=args.over_axes, progress=progress), lambda: "nothing was written" + (f" to {args.out}" if args.out else ""))
    print(json.dumps(json_safe(result.to_dict()), indent=2) if args.json else result.summary())
    if args.out and not args.json:
        print(f"tuned config (the held-out seeds): {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uavwind", description="Real-time wind-energy guidance strategies for UAVs, evaluated by Monte Carlo "
                "simulation: fly one closed loop (simulate), sweep strategies over a grid (sweep), redraw a sweep's "
                "figures (plot), solve an optimal-control problem (optimize), fit a strategy's gains (tune), time the production path (bench), check "
                "the analytic Hessian (check-hessian).")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="fly one closed loop and report its mean power and health")
    s.add_argument("config", help="TOML config file")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a config key (repeatable)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("--plot", metavar="PATH", help="write the trajectory figure (.png or .pdf)")
    s.add_argument("--seed-index", type=int, default=0, metavar="I",
                   help="wind realization I >= 0 of the base seed (a sweep's seed axis; default 0)")
    s.set_defaults(func=_cmd_simulate)

    w = sub.add_parser("sweep", help="every [sweep] strategy over headings x seeds x frequencies; results and figures")
    w.add_argument("config", help="TOML config file with a [sweep] section")
    w.add_argument("--out", metavar="DIR", help="results directory (default results/CONFIG_STEM)")
    w.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a config key (repeatable)")
    w.add_argument("--overwrite", action="store_true",
                   help="replace the results uavwind wrote in --out (refused if it holds anything else)")
    w.add_argument("--resume", action="store_true",
                   help="finish the interrupted sweep in --out (which must hold one): compute only the missing chunks")
    w.add_argument("--backend", choices=("local", "dask"), default="local",
                   help="local: this process, every core (default); dask: Dask distributed")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="with --backend dask: a running scheduler (default: start a LocalCluster, one worker per core)")
    w.add_argument("--workers", type=int, metavar="N", help="with --backend dask and no --scheduler: LocalCluster workers")
    w.add_argument("--quiet", action="store_true", help="print nothing")
    w.add_argument("--no-figures", action="store_true",
                   help="write the results and the table, not the figures (`uavwind plot DIR` draws them later)")
    w.add_argument("--dry-run", action="store_true",
                   help="print the work (flights, trajectory-steps, chunks) and the estimated time, then exit")
    w.add_argument("--devices", type=int, metavar="N",
                   help="use N CPU devices, at most one per core (default: one per core; with dask: per worker)")
    w.set_defaults(func=_cmd_sweep)

    pl = sub.add_parser("plot", help="redraw every figure of a results directory from disk")
    pl.add_argument("results", help="a results directory written by `uavwind sweep`")
    pl.set_defaults(func=_cmd_plot)

    b = sub.add_parser("bench", help="throughput against the NumPy and autodiff baselines (benchmarks/README.md)")
    b.add_argument("--quick", action="store_true", help="a small workload (minutes: its compiles dominate)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_cmd_bench)

    o = sub.add_parser("optimize", help="solve the config's [optimal] problem (e.g. Zhao's least shear of a soaring loop)")
    o.add_argument("config", help="TOML config file (its [optimal] section; configs/zhao.toml)")
    o.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a config key (repeatable)")
    o.add_argument("--out", metavar="DIR", help="a new directory for the optimum (zarr, JSON, figure); written only if it converged")
    o.add_argument("--json", action="store_true", help="print one JSON object")
    o.add_argument("--verbose", action="store_true", help="print IPOPT's iterations")
    o.set_defaults(func=_cmd_optimize)

    t = sub.add_parser("tune", help="fit a strategy's gains on training seeds and score them on held-out seeds")
    t.add_argument("config", help="TOML config file; its [guidance] strategy is tuned (e.g. gust_soaring)")
    t.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a config key (repeatable)")
    t.add_argument("--out", metavar="FILE.toml", help="a new config file flying the tuned gains on the held-out seeds")
    t.add_argument("--gains", metavar="A,B", help="the options to fit (default: every *_gain option of the strategy)")
    t.add_argument("--train-seeds", type=int, default=4, metavar="N", help="seed indices 0..N-1 of [wind] seed (default 4)")
    t.add_argument("--test-seeds", type=int, default=8, metavar="M", help="held-out seed indices 0..M-1 (default 8)")
    t.add_argument("--test-seed", type=int, metavar="S", help="held-out base seed (default [wind] seed + 1)")
    t.add_argument("--method", choices=("nelder-mead", "gradient"), default="nelder-mead",
                   help="nelder-mead (default, derivative-free) or gradient (L-BFGS-B, forward-mode autodiff)")
    t.add_argument("--evaluations", type=int, default=120, metavar="K", help="most objective evaluations (default 120)")
    t.add_argument("--step", type=float, default=0.5, help="Nelder-Mead's initial step per gain (default 0.5)")
    t.add_argument("--over-axes", action="store_true",
                   help="train and score on every value of the config's [sweep] axis (default: its configured value)")
    t.add_argument("--json", action="store_true", help="print one JSON object")
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.set_defaults(func=_cmd_tune)

    c = sub.add_parser("check-hessian", help="compare the closed-form T1/T2 with jax.grad/jax.hessian")
    c.add_argument("--samples", type=int, default=1000, help="random states and wind samples (default 1000)")
    c.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    c.add_argument("--tolerance", type=float, default=1e-10, help="largest allowed relative error (default 1e-10)")
    c.add_argument("--config", default=str(_default_config()), help="aircraft and guidance settings (default scaneagle.toml)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=_cmd_check_hessian)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except OptionError as e:  # spelled as typed here: --workers 0, not workers=0
        print(f"uavwind: error: {e.flag_message()}", file=sys.stderr)
        return 2
    except ConfigError as e:
        kind = "config error" if type(e) is ConfigError else "error"
        print(f"uavwind: {kind}: {e}", file=sys.stderr)
        return 2
    except ChunkFailed as e:
        print(f"uavwind: error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        # zarr's writes cut short leave coroutines that the interpreter's exit reports as
        # "never awaited" after the line below; the chunks they belong to are not committed.
        warnings.filterwarnings("ignore", message="coroutine .* was never awaited", category=RuntimeWarning)
        start = "\n" if sys.stderr.isatty() else ""  # below a progress bar's line, not on it
        line = f"{start}uavwind: interrupted; {e}\n"
        if e.running:  # a compile or a chunk in its thread: every committed chunk is on disk already
            sys.stdout.flush()
            sys.stderr.flush()
            # The line is the last: the work's threads run on until the exit, and what they
            # print meanwhile (zarr's unfinished writes, say) goes to /dev/null, not after it.
            terminal = os.dup(2)
            os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
            os.write(terminal, line.encode())
            os._exit(INTERRUPTED)
        print(line, end="", file=sys.stderr, flush=True)
        return INTERRUPTED
    except KeyboardInterrupt:
        print("uavwind: interrupted", file=sys.stderr, flush=True)
        return INTERRUPTED
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
