"""Step-size convergence of the benefit curves (issue #16 item 6; benchmarks/README.md).

    python benchmarks/step_size.py --out DIR [--resume]   # about 10 min here
    python benchmarks/step_size.py --out DIR --from-results

Flies one reduced paper.toml grid (every strategy, 5 frequencies from 1e-4 to 1e-1 rad/ft,
8 seeds, 24 headings, 1200 s) at dt = 0.04, 0.02 (the paper's 50 Hz) and 0.01 s, one sweep
per step in ``DIR/dt_<step>``, and prints, for both measures, every strategy's benefit at
each step with its 95 % interval over seeds, and the paired difference from the finest
step (the same seeds fly the same winds at every step, so the per-seed difference is the
step's own effect).  A point's verdict is the sign of its interval: above zero, below zero,
or containing it; the script reports every point whose verdict changes between steps.
Nothing here is tuned: the grid and the criteria are fixed before the runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import uavwind
from uavwind.results import metrics

REPO = Path(__file__).resolve().parent.parent
STEPS = (0.04, 0.02, 0.01)
FINEST = min(STEPS)
GRID = {
    "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 15.0},
    "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": [1e-4, 1e-3, 5e-3, 2e-2, 1e-1]},
    "sweep.seeds": 8,
}
MEASURES = {"mean_power": "paper's measure", "energy_corrected_power": "energy-corrected"}


def directory(out: Path, dt: float) -> Path:
    return out / f"dt_{dt:g}"


def run(out: Path, resume: bool) -> None:
    for dt in STEPS:
        path = directory(out, dt)
        finish = resume and (path / "manifest.json").exists()
        uavwind.sweep(REPO / "configs" / "paper.toml", {**GRID, "simulation.dt_s": dt}, out=path, resume=finish,
                      overwrite=not finish, progress="lines", figures=False)


def verdict(low: float, high: float) -> str:
    return "+" if low > 0 else ("-" if high < 0 else "0")


def report(out: Path) -> str:
    data = {dt: uavwind.open_sweep(directory(out, dt)) for dt in STEPS}
    lines = []
    for measure, label in MEASURES.items():
        benefit = {dt: metrics.benefit(ds, measure) for dt, ds in data.items()}
        stats = {dt: metrics.seed_statistics(b) for dt, b in benefit.items()}
        lines += [f"### {label}", "",
                  "| strategy | frequency [rad/ft] | " + " | ".join(f"dt {dt:g} s [%]" for dt in STEPS)
                  + " | " + " | ".join(f"dt {dt:g} - {FINEST:g} [points]" for dt in STEPS if dt != FINEST) + " |",
                  "| --- | --- | " + " | ".join("---" for _ in range(2 * len(STEPS) - 1)) + " |"]
        largest, changed = 0.0, []
        ref = stats[FINEST]
        for strategy in [s for s in ref["strategy"].values if s != "reference"]:
            for f in ref["frequency"].values:
                cells, verdicts = [], []
                for dt in STEPS:
                    st = stats[dt].sel(strategy=strategy, frequency=f)
                    lo, hi = float(st["ci_low"]), float(st["ci_high"])
                    cells.append(f"{100 * float(st['mean']):+.2f} [{100 * lo:+.2f}, {100 * hi:+.2f}]")
                    verdicts.append(verdict(lo, hi))
                diffs = []
                for dt in STEPS:
                    if dt == FINEST:
                        continue
                    d = metrics.seed_statistics(benefit[dt].sel(strategy=strategy, frequency=f)
                                                - benefit[FINEST].sel(strategy=strategy, frequency=f))
                    largest = max(largest, abs(float(d["mean"])))
                    diffs.append(f"{100 * float(d['mean']):+.2f} [{100 * float(d['ci_low']):+.2f}, "
                                 f"{100 * float(d['ci_high']):+.2f}]")
                if len(set(verdicts)) > 1:
                    changed.append(f"{strategy} at {f:g} rad/ft: " + ", ".join(f"dt {dt:g}: {v}" for dt, v in zip(STEPS, verdicts)))
                lines.append(f"| {strategy} | {f:g} | " + " | ".join(cells) + " | " + " | ".join(diffs) + " |")
        lines += ["", f"Largest mean difference from dt {FINEST:g} s: {100 * largest:.2f} points.  "
                  + (f"Verdicts that change with the step ({len(changed)}): " + "; ".join(changed) + "."
                     if changed else "No verdict (interval above, below or containing zero) changes with the step."), ""]
    walls = ", ".join(f"dt {dt:g} s: {float(ds.attrs['wall_time_s']):.0f} s" for dt, ds in data.items())
    nonfinite = ", ".join(f"dt {dt:g} s: {int((ds['nonfinite_steps'] > 0).sum())}" for dt, ds in data.items())
    lines += [f"Wall time of each sweep (2 devices, compile included): {walls}.  Flights with a non-finite step: {nonfinite}."]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--resume", action="store_true", help="finish the sweeps in --out")
    ap.add_argument("--from-results", action="store_true", help="only print the tables from --out")
    args = ap.parse_args(argv)
    if not args.from_results:
        run(args.out, args.resume)
    print(report(args.out))


if __name__ == "__main__":
    main()
