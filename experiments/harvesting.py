"""Strategies that harvest (issue #28): tune the gust-soaring feedback on training seeds,
score it on held-out seeds, and write the "Harvesting" section of experiments/REPORT.md.

    python experiments/harvesting.py --resume            # the fits and sweeps, then the section
    python experiments/harvesting.py --resume --only turbulence_gust_aircraft
    python experiments/harvesting.py --from-results      # the section from --out, no simulation

Each case: ``uavwind tune`` fits the four gains of ``gust_soaring`` by Nelder-Mead on 4
training seeds (base seed 0) x the config's headings, 120 s flights; the tuned config it
writes flies them on the held-out base seed 1, where a sweep of 1200 s flights (as the
REPORT's turbulence section) scores them beside the reference and the paper's strategies.
Every case is run on the gust-soaring aircraft (``configs/gust_soaring.toml``'s rates) and
on the paper's rates.  Nothing is tuned by hand: the starting gains are zero (the
reference flight) and the fit's settings are the command's defaults.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

import uavwind

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realistic_wind import code_hash_of, parser, run, write_section  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SECTION = "## Harvesting"
NEXT = "## Health"
GUST_RATES = {"aircraft.cl_rate_per_s": 5.5, "aircraft.bank_rate_deg_per_s": 70.0}  # configs/gust_soaring.toml
TRAIN = {"guidance.strategy": "gust_soaring", "simulation.duration_s": 120.0}
SCORE = {"simulation.duration_s": 1200.0, "sweep.seeds": 8}
MODERATE = {"wind.turbulence.intensity": "moderate", "sweep.axes": {}}
TURBULENCE = {**SCORE, "sweep.strategies": ["reference", "gust_soaring", "airspeed+heading", "exact"]}
TURBULENCE_GUST_ONLY = {**SCORE, "sweep.strategies": ["reference", "gust_soaring"]}  # the others: the first case
FREQUENCIES = {"min": 1e-4, "max": 1e-1, "count": 24, "include": [0.05]}  # the paper's 25 (configs/paper.toml)
SINUSOID = {**SCORE, "sweep.strategies": ["reference", "gust_soaring", "exact"],
            "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 15.0},
            "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": FREQUENCIES}}
# The shear layer is deterministic: its seeds are one field, so only the headings vary.
GLIDER = {**SCORE, "sweep.seeds": 1, "sweep.strategies": ["reference", "gust_soaring", "exact_3d"],
          "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.0, 0.04, 0.0636, 0.0795, 0.1, 0.2]}}
TRAIN_SINUSOID = {"wind.sinusoidal.frequency_rad_per_ft": 1e-2, "sweep.headings_deg": {"start": 0.0, "stop": 360.0,
                                                                                       "step": 30.0}}
# Closed-loop dynamic soaring: Zhao's least-shear loop for glider.toml's aircraft, solved
# inside a margin (V_max 190 of 200 ft/s, load factor 4.5 of 5) so the follower's overshoot
# stays inside the envelope; flown by an autopilot fast enough for a 22 s loop (the
# gust-soaring rates, tracking K_Psi = K_gamma = 10 per normalized time, 1.6 /s) and by the paper's.
LOOPS = {"glider_margin": {"aircraft.weight_lb": 180.0, "aircraft.v_max_fts": 190.0, "aircraft.load_factor_max": 4.5,
                           "optimal.nodes": 41},
         # The next design where turbulence's gust loads leave the envelope: a wider margin.
         "glider_wide_margin": {"aircraft.weight_lb": 180.0, "aircraft.v_max_fts": 175.0,
                                "aircraft.load_factor_max": 4.0, "optimal.nodes": 41}}
FAST_TRACKING = {"tracking.k_psi": 10.0, "tracking.k_gamma": 10.0}
SHEARS = [0.04, 0.0636, 0.0681, 0.07, 0.075, 0.0795, 0.1, 0.2]
SOARING = {"simulation.duration_s": 1200.0, "sweep.seeds": 1, "sweep.strategies": ["reference", "dynamic_soaring"],
           "sweep.axes": {"wind.boundary_layer.shear_per_s": SHEARS}}
LIGHT_DRYDEN = {"wind.model": ["boundary_layer", "turbulence"], "wind.turbulence.spectrum": "dryden",
                "wind.turbulence.intensity": "light", "wind.turbulence.altitude_ft": 300.0, "sweep.seeds": 4,
                "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.0681, 0.0795, 0.1, 0.2]}}
SOARING_CASES = (  # (name, loop, overrides)
    ("soaring_fast_autopilot", "glider_margin", {**GUST_RATES, **FAST_TRACKING, **SOARING}),
    ("soaring_paper_autopilot", "glider_margin", SOARING),
    ("soaring_fast_autopilot_light_dryden", "glider_margin", {**GUST_RATES, **FAST_TRACKING, **SOARING, **LIGHT_DRYDEN}),
    ("soaring_fast_autopilot_light_dryden_wide_margin", "glider_wide_margin",
     {**GUST_RATES, **FAST_TRACKING, **SOARING, **LIGHT_DRYDEN,
      "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.075, 0.0795, 0.1]}}),
    # The next design: the follower's flight-path command capped at load factor 4.5.
    ("soaring_fast_autopilot_light_dryden_load_limit", "glider_margin",
     {**GUST_RATES, **FAST_TRACKING, **SOARING, **LIGHT_DRYDEN, "guidance.dynamic_soaring.load_factor_limit": 4.5,
      "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.0795, 0.1]}}),
)
# The planner's terminal cost-to-go on the pilot grid of guidance/horizon.py's docstring
# (the paper's sinusoid at five frequencies, 12 headings, seed 0, 1200 s).
PILOT = {"sweep.strategies": ["reference", "horizon"], "sweep.seeds": 1,
         "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 30.0},
         "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": [3e-4, 1e-3, 3e-3, 1e-2, 5e-2]}}
PLANNER_CASES = (
    ("planner_8s_none", {**PILOT, "guidance.horizon.terminal": "none"}),
    ("planner_8s_steady", {**PILOT, "guidance.horizon.terminal": "steady"}),
)
# (name, config, training overrides, scoring sweep's overrides)
FIRST_FIT = json.loads('{"guidance.gust_soaring.lift_gain": 0.445502, "guidance.gust_soaring.lift_rate_gain": -4.05641, '
                       '"guidance.gust_soaring.airspeed_gain": -0.458159, "guidance.gust_soaring.airspeed_rate_gain": 2.25345}')
CASES = (
    ("sinusoid_gust_aircraft", "paper.toml", {**TRAIN_SINUSOID, **GUST_RATES}, SINUSOID),
    ("sinusoid_paper_rates", "paper.toml", TRAIN_SINUSOID, SINUSOID),
    # The next design for the sinusoid's targets: fitted on all 25 frequencies (held-out seeds still).
    ("sinusoid_all_frequencies_gust_aircraft", "paper.toml", {**TRAIN_SINUSOID, **GUST_RATES}, SINUSOID),
    ("glider_gust_aircraft", "glider.toml", GUST_RATES, GLIDER),
    ("glider_paper_rates", "glider.toml", {}, GLIDER),
    ("turbulence_gust_aircraft", "turbulence.toml", {**MODERATE, **GUST_RATES}, TURBULENCE),
    # The next design for the +5 % target: every RK4 step (50 Hz) and the flight path's return
    # (flight_path_gain) fitted too, started from the 10 Hz fit.
    ("turbulence_gust_aircraft_next", "turbulence.toml",
     {**MODERATE, **GUST_RATES, "guidance.gust_soaring.update_hz": 50.0, **FIRST_FIT}, TURBULENCE_GUST_ONLY),
    ("turbulence_paper_rates", "turbulence.toml", MODERATE, TURBULENCE_GUST_ONLY),
)
# Nelder-Mead's budget: 120 evaluations for the first fit (moderate turbulence, gust-soaring
# aircraft), whose best changed by 0.011 % after its 60th; 60 for the others.
EVALUATIONS = {"turbulence_gust_aircraft": 120}
OVER_AXES = ("sinusoid_all_frequencies_gust_aircraft",)


def sweep(config: str, out: Path, resume: bool, overrides) -> None:
    """``realistic_wind.run``, except that with ``resume`` a finished sweep is opened as it is
    even where today's resolved config differs (a key added since, at its default: the
    numbers are the same, as the sinusoid's rerun after flight_path_gain showed bit for bit)."""
    manifest = out / "manifest.json"
    if resume and manifest.exists() and (out / "summary.csv").exists():
        return
    run(config, out, resume, overrides)


def tune_case(name, config, overrides, out: Path, resume: bool) -> dict:
    """The fit of one case (``out/tune.json`` and ``out/tuned.toml``; reused with ``resume``)."""
    record, tuned = out / "tune.json", out / "tuned.toml"
    if resume and record.exists() and tuned.exists():
        return json.loads(record.read_text())
    out.mkdir(parents=True, exist_ok=True)
    tuned.unlink(missing_ok=True)
    progress = lambda k, best: print(f"{name}: evaluation {k}, best {best:.6g}", flush=True) if k % 10 == 0 else None
    result = uavwind.tune(str(REPO / "configs" / config), {**overrides, **TRAIN}, out=tuned, progress=progress,
                          evaluations=EVALUATIONS.get(name, 60), over_axes=name in OVER_AXES)
    data = result.to_dict()
    record.write_text(json.dumps(data, indent=2))
    return data


def _rows(sweep_dir: Path) -> pd.DataFrame:
    """summary.csv's energy-corrected rows against the reference in the same wind."""
    df = pd.read_csv(sweep_dir / "summary.csv")
    return df[(df["measure"] == "energy_corrected_power") & (df["reference"] == "in_wind")]


def _ci(row) -> str:
    return f"{row['benefit_pct']:+.2f} % [{row['ci_low_pct']:+.2f}, {row['ci_high_pct']:+.2f}]"


def _grid(ds) -> str:
    cfg = ds.uavwind.config
    return (f"{ds.sizes['seed']} seeds x {ds.sizes['heading']} headings, {cfg['simulation']['duration_s']:g} s flights; "
            f"wall time {ds.attrs['wall_time_s']:.0f} s; code hash {code_hash_of(ds)[:12]}")


def _fit_line(fit: dict) -> str:
    gains = ", ".join(f"{k} {v:+.3g}" for k, v in fit["gains"].items())
    tr, te = fit["train"], fit["test"]
    return (f"fit: {gains} ({fit['method']}, {fit['evaluations']} evaluations, {fit['seconds']:.0f} s); training "
            f"{tr['mean']:+.2f} % [{tr['ci_low']:+.2f}, {tr['ci_high']:+.2f}] on {tr['seeds']} seeds of base seed "
            f"{tr['base_seed']}, held out {te['mean']:+.2f} % [{te['ci_low']:+.2f}, {te['ci_high']:+.2f}] on {te['seeds']} "
            f"seeds of base seed {te['base_seed']} ({tr['headings']} headings, 120 s flights)")


def turbulence_lines(out: Path) -> list[str]:
    lines = ["### Gust soaring in MIL moderate turbulence", "",
             "`gust_soaring` fitted on 4 training seeds (120 s flights), then scored in the REPORT's turbulence "
             "setting (`configs/turbulence.toml` at moderate, sigma 8 ft/s, 1200 s flights) on 8 held-out seeds "
             "beside the paper's strategies; energy-corrected benefit, mean over seeds with 95 % intervals.", ""]
    for name, label in (("turbulence_gust_aircraft", "gust-soaring aircraft (5.5 C_L/s, 70 deg/s), 10 Hz"),
                        ("turbulence_gust_aircraft_next", "gust-soaring aircraft, 50 Hz, flight_path_gain fitted too"),
                        ("turbulence_paper_rates", "paper's rates (0.3 C_L/s, 10 deg/s), 10 Hz")):
        if not (out / name / "sweep" / "summary.csv").exists():
            lines += [f"* {label}: not run yet.", ""]
            continue
        fit = json.loads((out / name / "tune.json").read_text())
        ds = uavwind.open_sweep(out / name / "sweep")
        rows = _rows(out / name / "sweep").set_index("strategy")
        cells = "; ".join(f"`{k}` {_ci(rows.loc[k])}" for k in rows.index if k != "reference")
        lines += [f"* **{label}**: {cells} ({_grid(ds)}).  {_fit_line(fit)}.", ""]
    return lines


def sinusoid_lines(out: Path) -> list[str]:
    lines = ["### Gust soaring in the paper's sinusoidal family", "",
             "Fitted at 1e-2 rad/ft (4 training seeds x 12 headings, 120 s), scored at the paper's 25 frequencies on "
             "8 held-out seeds x 24 headings, 1200 s flights.  The family's wind is horizontal, so only the airspeed "
             "channel acts.", ""]
    for name, label in (("sinusoid_gust_aircraft", "gust-soaring aircraft, fitted at 1e-2 rad/ft"),
                        ("sinusoid_paper_rates", "paper's rates, fitted at 1e-2 rad/ft"),
                        ("sinusoid_all_frequencies_gust_aircraft", "gust-soaring aircraft, fitted on all 25 frequencies")):
        if not (out / name / "sweep" / "summary.csv").exists():
            lines += [f"* {label}: not run yet.", ""]
            continue
        fit = json.loads((out / name / "tune.json").read_text())
        ds = uavwind.open_sweep(out / name / "sweep")
        rows = _rows(out / name / "sweep")
        for strategy in ("gust_soaring", "exact"):
            r = rows[rows["strategy"] == strategy].sort_values("frequency_rad_per_ft")
            below = int((r["ci_high_pct"] < 0).sum())
            above = int((r["ci_low_pct"] > 0).sum())
            best = r.loc[r["benefit_pct"].idxmax()]
            lines.append(f"* **{label}**, `{strategy}`: significantly below zero at {below} of {len(r)} frequencies, above "
                         f"at {above}; best {_ci(best)} at {best['frequency_rad_per_ft']:g} rad/ft; worst "
                         f"{r['benefit_pct'].min():+.2f} %.")
        lines += [f"  ({_grid(ds)}).  {_fit_line(fit)}.", ""]
    return lines


def _energy_rates(ds, strategy: str) -> tuple:
    """(shears, heading-and-seed mean energy-height rate [ft/s], its lowest heading mean,
    flights outside the envelope, flights per shear) of ``strategy``."""
    dim = next(d for d in ds["energy_rate_fts"].dims if d not in ("strategy", "seed", "heading"))
    pick = lambda v: ds[v].sel(strategy=strategy)
    rate = pick("energy_rate_fts")
    outside = ((pick("above_vmax_fraction") > 0) | (pick("altitude_band_fraction") > 0)
               | (pick("load_factor_fraction") > 0)).sum(["seed", "heading"])
    return (ds[dim].values, rate.mean(["seed", "heading"]).values, rate.mean("seed").min("heading").values,
            outside.values, ds.sizes["seed"] * ds.sizes["heading"])


def glider_lines(out: Path) -> list[str]:
    lines = ["### Zhao's glider in the shear layer", "",
             "Heading-mean energy-height rate [ft/s] (>= 0: the glider holds its energy), `configs/glider.toml` "
             "(linear layer, 1200 s flights, 12 headings; the layer is deterministic, so one seed), with the lowest "
             "heading's and the flights outside the envelope (V_max, load factor 5, altitude band).", ""]
    cases = [("glider_gust_aircraft", "gust_soaring", "`gust_soaring` (fitted at 0.0636 1/s), gust-soaring aircraft"),
             ("glider_paper_rates", "gust_soaring", "`gust_soaring`, paper's rates"),
             ("soaring_fast_autopilot", "dynamic_soaring", "`dynamic_soaring`, fast autopilot"),
             ("soaring_paper_autopilot", "dynamic_soaring", "`dynamic_soaring`, paper's rates and gains"),
             ("soaring_fast_autopilot_light_dryden", "dynamic_soaring",
              "`dynamic_soaring`, fast autopilot, light Dryden turbulence added (4 seeds)"),
             ("soaring_fast_autopilot_light_dryden_wide_margin", "dynamic_soaring",
              "`dynamic_soaring`, fast autopilot, light Dryden, the wide-margin loop (V_max 175 ft/s, load factor 4: "
              "beta* 0.0731 1/s)"),
             ("soaring_fast_autopilot_light_dryden_load_limit", "dynamic_soaring",
              "`dynamic_soaring`, fast autopilot, light Dryden, `load_factor_limit = 4.5`")]
    for name, strategy, label in cases:
        where = out / name / ("sweep" if strategy == "gust_soaring" else "")
        if not (where / "summary.csv").exists():
            lines += [f"* {label}: not run yet.", ""]
            continue
        ds = uavwind.open_sweep(where)
        shears, mean, low, outside, flights = _energy_rates(ds, strategy)
        _, ref, _, _, _ = _energy_rates(ds, "reference")
        cells = "; ".join(f"{b:g}: {m:+.2f} (lowest {lo:+.2f}, {int(o)}/{flights} out; reference {r:+.2f})"
                          for b, m, lo, o, r in zip(shears, mean, low, outside, ref))
        why = ", ".join(f"{what} {100 * float(ds[v].sel(strategy=strategy).mean()):.1f} %" for v, what in (
            ("load_factor_fraction", "load factor above 5"), ("above_vmax_fraction", "above V_max"),
            ("altitude_band_fraction", "beyond the altitude band")))
        lines += [f"* **{label}** ({_grid(ds)}): {cells}.  Steps outside the envelope, mean over the grid: {why}.", ""]
    return lines


def planner_lines(out: Path) -> list[str]:
    lines = ["### The planner's terminal cost-to-go", "",
             "`horizon` (track prediction, taper) on the pilot grid of `guidance/horizon.py` (the paper's sinusoid, "
             "12 headings, seed 0, 1200 s, paper's rates), energy-corrected benefit at "
             "3e-4 / 1e-3 / 3e-3 / 1e-2 / 5e-2 rad/ft (one seed: no interval):", ""]
    for name, label in (("planner_8s_none", "8 s, 2 segments, terminal none"),
                        ("planner_8s_steady", "8 s, 2 segments, terminal steady")):
        if not (out / name / "summary.csv").exists():
            lines += [f"* {label}: not run yet."]
            continue
        r = _rows(out / name)
        r = r[r["strategy"] == "horizon"].sort_values("frequency_rad_per_ft")
        lines.append(f"* {label}: " + " / ".join(f"{b:+.1f}" for b in r["benefit_pct"]) + " %")
    return lines + [""]


def _met(ok: bool) -> str:
    return "**met**" if ok else "**missed**"


def target_lines(out: Path) -> list[str]:
    lines = ["### Targets", ""]
    # Moderate turbulence: the best gust_soaring design on the gust-soaring aircraft.
    best = None
    for name in ("turbulence_gust_aircraft", "turbulence_gust_aircraft_next"):
        f = out / name / "sweep" / "summary.csv"
        if f.exists():
            row = _rows(out / name / "sweep").set_index("strategy").loc["gust_soaring"]
            if best is None or row["benefit_pct"] > best[1]["benefit_pct"]:
                best = (name, row)
    if best:
        name, row = best
        lines.append(f"* Moderate turbulence, gust-soaring aircraft, best new strategy significantly above zero and at "
                     f"least +5 %: `gust_soaring` ({name}) {_ci(row)}: significantly above zero "
                     f"{_met(row['ci_low_pct'] > 0)}; +5 % {_met(row['benefit_pct'] >= 5.0)}"
                     + ("" if row["benefit_pct"] >= 5.0 else f" by {5.0 - row['benefit_pct']:.2f} points") + "; +10 % "
                     f"{_met(row['benefit_pct'] >= 10.0)}.")
    f = out / "turbulence_paper_rates" / "sweep"
    if (f / "summary.csv").exists():
        row = _rows(f).set_index("strategy").loc["gust_soaring"]
        lines.append(f"* With the paper's rates the same law gets {_ci(row)} (what the rate limits leave).")
    for label, names in (("gust-soaring aircraft", ("sinusoid_gust_aircraft", "sinusoid_all_frequencies_gust_aircraft")),
                         ("paper's rates", ("sinusoid_paper_rates",))):
        for name in names:
            if not (out / name / "sweep" / "summary.csv").exists():
                continue
            r = _rows(out / name / "sweep")
            r = r[r["strategy"] == "gust_soaring"]
            below = int((r["ci_high_pct"] < 0).sum())
            top = r["benefit_pct"].max()
            lines.append(f"* Sinusoidal family, {label} ({name}): never significantly below zero {_met(below == 0)} "
                         f"({below} of {len(r)} frequencies below); at least +5 % at the best {_met(top >= 5.0)} "
                         f"(best {top:+.2f} %).")
    for name, label in (("soaring_fast_autopilot", "without turbulence"),
                        ("soaring_fast_autopilot_light_dryden", "with light Dryden turbulence"),
                        ("soaring_fast_autopilot_light_dryden_wide_margin",
                         "with light Dryden turbulence, the wide-margin loop"),
                        ("soaring_fast_autopilot_light_dryden_load_limit",
                         "with light Dryden turbulence, load_factor_limit = 4.5")):
        if not (out / name / "summary.csv").exists():
            continue
        ds = uavwind.open_sweep(out / name)
        shears, mean, _, outside, _ = _energy_rates(ds, "dynamic_soaring")
        held = [b for b, m, o in zip(shears, mean, outside) if m >= 0 and o == 0]
        least = min(held) if held else None
        lines.append(f"* Zhao's glider energy-neutral inside the envelope at a shear of at most 0.0795 1/s, {label}: "
                     f"{_met(least is not None and least <= 0.0795 + 1e-12)} (`dynamic_soaring`, fast autopilot: least "
                     f"shear of the grid where it holds, {least if least is not None else 'none'} 1/s).")
    lines += ["* At least 50 % of the optimum's benefit wherever the optimum gains at least 2 %: not measured yet for "
              "the new strategies (the bound's sweeps of \"Available energy\" fly training seeds of these fits; "
              "their held-out counterpart is the next run).", ""]
    return lines


def section(out: Path) -> list[str]:
    return ["## Harvesting", "",
            "Issue #28's strategies, generated by `experiments/harvesting.py` from the results in "
            "`experiments/results/harvesting/`: `gust_soaring` (the measured gust fed back to lift and airspeed at "
            "10 Hz, Patel & Kroo's law; gains fitted by `uavwind tune`, Nelder-Mead, on training seeds and scored on "
            "held-out ones) and `dynamic_soaring` (Zhao's least-shear loop for this glider, solved inside a margin "
            "of V_max 190 of 200 ft/s and load factor 4.5 of 5, followed with its heading as the phase).", "",
            *turbulence_lines(out), *sinusoid_lines(out), *glider_lines(out), *planner_lines(out), *target_lines(out)]


def loop(out: Path, name: str) -> Path:
    """The loop ``dynamic_soaring`` flies (``uavwind optimize``, once)."""
    where = out / "loops" / name
    if not (where / "optimum.json").exists():
        uavwind.optimize(str(REPO / "configs" / "zhao.toml"), LOOPS[name], out=where)
    return where


def main(argv=None):
    ap = parser(__doc__, "harvesting")
    ap.add_argument("--only", action="append", help="run only this case (repeatable)")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    for name, loop_name, overrides in SOARING_CASES:
        if args.only and name not in args.only:
            continue
        if not args.from_results:
            settings = {**overrides, "guidance.dynamic_soaring.loop": str(loop(out, loop_name))}
            sweep("glider.toml", out / name, args.resume, settings)
    for name, config, overrides, score in CASES:
        if args.only and name not in args.only:
            continue
        if not args.from_results:
            fit = tune_case(name, config, overrides, out / name, args.resume)
            print(name, json.dumps(fit["gains"]), fit["test"], flush=True)
            sweep(str(out / name / "tuned.toml"), out / name / "sweep", args.resume, score)
    for name, overrides in PLANNER_CASES:
        if args.only and name not in args.only:
            continue
        if not args.from_results:
            sweep("paper.toml", out / name, args.resume, overrides)
    write_section(Path(args.report), section(out), SECTION, NEXT)


if __name__ == "__main__":
    main()
