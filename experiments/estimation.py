"""What harvesting keeps without perfect information (issue #29): every strategy family with
the exact wind, and with the ``autopilot`` sensors and wind filter at the default noise
levels and at twice them, in the sinusoid, turbulence and the shear layer; writes the
"Estimation" section of experiments/REPORT.md.

    python experiments/estimation.py --resume          # the sweeps, then the section
    python experiments/estimation.py --resume --only turbulence_moderate
    python experiments/estimation.py --from-results    # the section from --out, no simulation

Each case is one wind and one set of strategies flown three times on the same seeds and
headings (so the three differ only in what the strategies know): ``exact`` sensors,
``autopilot`` at its defaults (PX4 EKF2's airspeed, GPS velocity and position noise; assumed
attitude errors; ``estimation/autopilot.py``), and ``autopilot`` with every sensor error
doubled.  Benefits are energy-corrected (the glider's: its energy-height rate), against the
reference in the same wind.  The gust-soaring gains are the harvesting section's first fit
(moderate turbulence, gust-soaring aircraft, training base seed 0), flown on base seed 1.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

import uavwind

sys.path.insert(0, str(Path(__file__).resolve().parent))
from harvesting import FAST_TRACKING, FIRST_FIT, GUST_RATES, loop  # noqa: E402
from realistic_wind import parser, run, write_section  # noqa: E402

HERE = Path(__file__).resolve().parent
SECTION = "## Estimation"
NEXT = "## Health"
NOISES = ("airspeed_noise_fts", "gps_velocity_noise_fts", "gps_position_noise_ft", "heading_noise_deg",
          "flight_path_noise_deg")
DEFAULTS = {k: uavwind.config.load(HERE.parent / "configs" / "scaneagle.toml",
                                   {"sensors.model": "autopilot"})["sensors.autopilot"][k] for k in NOISES}
LEVELS = {  # name: overrides
    "perfect": {},
    "default": {"sensors.model": "autopilot"},
    "doubled": {"sensors.model": "autopilot", **{f"sensors.autopilot.{k}": 2 * v for k, v in DEFAULTS.items()}},
}
GUST = {**GUST_RATES, **FIRST_FIT, "wind.seed": 1, "guidance.gust_soaring.fitted_seed": 0}
TURBULENCE = {**GUST, "simulation.duration_s": 600.0, "sweep.seeds": 8, "sweep.axes": {},
              "sweep.strategies": ["reference", "gust_soaring", "airspeed+heading", "exact"]}
SINUSOID = {"sweep.strategies": ["reference", "airspeed+heading", "exact", "safeguarded_3d"], "simulation.flight": "3d"}
# The planner costs ~100x a one-step strategy's flight: two frequencies, one seed.
PLANNER = {"sweep.strategies": ["reference", "horizon"], "sweep.seeds": 1,
           "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": [1e-3, 1e-2]}}
SOARING = {**GUST_RATES, **FAST_TRACKING, "simulation.duration_s": 600.0, "sweep.seeds": 1,
           "sweep.strategies": ["reference", "dynamic_soaring"],
           "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.0795, 0.1, 0.2]},
           "sensors.autopilot.rate_hz": 50.0}  # the follower updates at 50 Hz: the filter samples with it
CASES = (  # (name, config, overrides, what it is), the quickest first
    ("sinusoid", "quick.toml", SINUSOID, "the paper's sinusoid, quick.toml's grid (5 frequencies, 2 seeds, 6 headings, 200 s)"),
    ("planner", "quick.toml", PLANNER, "the planner in the paper's sinusoid (2 frequencies, 1 seed, 6 headings, 200 s)"),
    ("turbulence_moderate", "turbulence.toml", {**TURBULENCE, "wind.turbulence.intensity": "moderate"},
     "moderate turbulence, gust-soaring aircraft, 600 s, 8 seeds x 12 headings"),
    ("shear_layer", "glider.toml", SOARING, "Zhao's glider in the shear layer, dynamic soaring (fast autopilot), "
                                            "600 s, 12 headings"),
    ("turbulence_light", "turbulence.toml", {**TURBULENCE, "wind.turbulence.intensity": "light"},
     "light turbulence, gust-soaring aircraft, 600 s, 8 seeds x 12 headings"),
)
# The filter's own settings against its error in moderate turbulence (the reference flight,
# which ignores its measurements, so every value flies the same track): the wind's process
# noise as an axis, at 10 and 50 Hz.
PROCESS = [0.164, 0.5, 1.5, 5.0, 15.0]
# On base seed 0, apart from the cases' seed 1: the next designs below are chosen here and
# scored there.
STUDY = {**TURBULENCE, "wind.turbulence.intensity": "moderate", "simulation.duration_s": 300.0, "sweep.seeds": 4,
         "sweep.headings_deg": [0.0, 90.0, 180.0, 270.0], "sweep.strategies": ["reference"], "sensors.model": "autopilot",
         "wind.seed": 0, "sweep.axes": {"sensors.autopilot.wind_process_fts2": PROCESS}}
GRADIENT_PROCESS = [0.0, 0.001, 0.005, 0.02]
STUDIES = (("filter_10hz", "turbulence.toml", STUDY), ("filter_50hz", "turbulence.toml", {**STUDY, "sensors.autopilot.rate_hz": 50.0}),
           ("filter_gradient", "turbulence.toml", {**STUDY, "sensors.autopilot.wind_process_fts2": 1.5,
                                                   "sweep.axes": {"sensors.autopilot.gradient_process_per_s": GRADIENT_PROCESS}}))
# The next designs, on the moderate case's seeds: the filter chosen by the study (50 Hz,
# q_w = 1.5), and the wind alone (no gradient or rate estimated: the strategies get zero).
WIND_ONLY = {f"sensors.autopilot.{k}": 0.0 for k in ("gradient_process_per_s", "gradient_initial_per_s",
                                                       "rate_process_fts2", "rate_initial_fts2")}
NEXT_LEVELS = {"tuned": {"sensors.model": "autopilot", "sensors.autopilot.rate_hz": 50.0,
                         "sensors.autopilot.wind_process_fts2": 1.5},
               "wind_only": {"sensors.model": "autopilot", **WIND_ONLY},
               "tuned_wind_only": {"sensors.model": "autopilot", "sensors.autopilot.rate_hz": 50.0,
                                   "sensors.autopilot.wind_process_fts2": 1.5, **WIND_ONLY}}
# The shear layer's next design: the dynamic-soaring follower never engaged with the full
# gradient (on its straight glide dW/dh cannot be told from the along-track gradient and the
# rate, so the estimate never reached the loop's shear); the layer's structure as the
# filter's model instead (dW/dh alone, no rate, a prior of 0.1 1/s), as Bird & Langelaan's
# shear model.
LAYER_MODEL = {"sensors.model": "autopilot", "sensors.autopilot.gradient": "vertical",
               "sensors.autopilot.gradient_initial_per_s": 0.1, "sensors.autopilot.rate_initial_fts2": 0.0,
               "sensors.autopilot.rate_process_fts2": 0.0}
NEXT_BY_CASE = {"turbulence_moderate": {**NEXT_LEVELS, "retuned": None},
                "turbulence_light": {"tuned_wind_only": NEXT_LEVELS["tuned_wind_only"]}, "sinusoid": NEXT_LEVELS, "planner": NEXT_LEVELS,
                "shear_layer": {"layer_model": LAYER_MODEL,
                                "layer_model_doubled": {**LEVELS["doubled"], **LAYER_MODEL}}}
NEXT_CASES = tuple(NEXT_BY_CASE)
# Gust soaring's next design: its gains refitted with the estimator in the loop (the first fit
# was made on the exact wind), by `uavwind tune` as the harvesting section's fits (Nelder-Mead
# from the first fit, 4 training seeds of base seed 0 x 12 headings, 120 s), then flown on
# the moderate case's held-out seeds (base seed 1) with the same filter.
RETUNE_FILTER = NEXT_LEVELS["tuned_wind_only"]
NEXT_CASE_RETUNE = "retune_gust_soaring"
RETUNE_TRAIN = {**GUST_RATES, **FIRST_FIT, **RETUNE_FILTER, "wind.turbulence.intensity": "moderate", "sweep.axes": {},
                "guidance.strategy": "gust_soaring", "simulation.duration_s": 120.0}
# The inner loop's knowledge: the tracking laws cancel the true wind rates whatever the sensors
# (the paper's feedback linearization), so "perfect" and "estimated" above differ only in what
# the strategy knows.  The same moderate case with `[tracking] cancel_wind_rates = false` (an
# autopilot without wind feedforward), at the perfect, default and chosen filter levels; with
# the first fit's gains and with gains refitted for that inner loop (perfect information, as
# the first fit, training base seed 0, scored on the case's base seed 1).
NO_FEEDFORWARD = {"tracking.cancel_wind_rates": False}
INNER_CASE = "turbulence_moderate_no_feedforward"
INNER_LEVELS = {"perfect": {}, "default": LEVELS["default"], "tuned_wind_only": NEXT_LEVELS["tuned_wind_only"]}
INNER_REFIT = "refit_no_feedforward"
REFIT_TRAIN = {**GUST_RATES, **FIRST_FIT, **NO_FEEDFORWARD, "wind.turbulence.intensity": "moderate", "sweep.axes": {},
               "guidance.strategy": "gust_soaring", "simulation.duration_s": 120.0}
ERRORS = {"wind_error_horizontal_rms_fts": "horizontal wind [ft/s]", "wind_error_vertical_rms_fts": "vertical wind [ft/s]",
          "gradient_error_rms_per_s": "gradient [1/s]", "gradient_rms_per_s": "true gradient [1/s]",
          "wind_rate_error_rms_fts2": "rate [ft/s^2]", "wind_rate_rms_fts2": "true rate [ft/s^2]",
          "estimator_faults": "rejected updates"}


def _benefits(ds) -> pd.DataFrame:
    """Per strategy and value of the case's axis: the mean energy-corrected benefit [%]
    against the reference (the glider's: energy-height rate gain [ft/s]) and the half-width of
    1.96 standard errors over seeds x headings (flights paired with the reference's)."""
    glider = bool(ds.uavwind.config["aircraft"]["power_min"] == ds.uavwind.config["aircraft"]["power_max"])
    var = "energy_rate_fts" if glider else "energy_corrected_power"
    ref = ds[var].sel(strategy="reference")
    axes = [d for d in ds[var].dims if d not in ("strategy", "seed", "heading")]
    rows = []
    for s in ds["strategy"].values:
        if s == "reference":
            continue
        gain = (ds[var].sel(strategy=s) - ref) if glider else 100 * (ref - ds[var].sel(strategy=s)) / ref
        stacked = gain.stack(flight=("seed", "heading"))
        for point in (stacked.groupby(axes[0]) if axes else [(None, stacked)]):
            value, g = point
            x = np.asarray(g).ravel()
            x = x[np.isfinite(x)]
            half = 1.96 * x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else np.nan
            rows.append({"strategy": s, "value": value, "mean": x.mean() if len(x) else np.nan, "half": half, "n": len(x)})
    return pd.DataFrame(rows)


def _interval(row) -> str:
    """A ``_benefits`` row as "mean [low, high]"."""
    return f"{row['mean']:+.3f} [{row['mean'] - row['half']:+.3f}, {row['mean'] + row['half']:+.3f}]"


def _errors(ds) -> dict:
    """Mean over every flight of each estimation error (the autopilot's outputs)."""
    return {k: float(ds[k].mean()) for k in ERRORS if k in ds}


def case_lines(out: Path, name: str, what: str) -> list[str]:
    sweeps = {level: out / name / level for level in LEVELS}
    if not all((d / "summary.csv").exists() for d in sweeps.values()):
        return [f"### {name}: not computed yet", ""]
    data = {level: uavwind.open_sweep(d) for level, d in sweeps.items()}
    tables = {level: _benefits(ds) for level, ds in data.items()}
    cfg = data["perfect"].uavwind.config
    glider = bool(cfg["aircraft"]["power_min"] == cfg["aircraft"]["power_max"])
    unit = "ft/s" if glider else "%"
    lines = [f"### {what}", "", f"Benefit ({'energy-height rate gain' if glider else 'energy-corrected'}, {unit}, "
             "mean [95 % interval]) with perfect information, at the default noise levels and at twice them; "
             "kept = default / perfect where the perfect benefit is significantly positive.", "",
             "| strategy | value | perfect | default | doubled | kept (default) | kept (doubled) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    base = tables["perfect"]
    for i, row in base.iterrows():
        cells = []
        for level in LEVELS:
            r = tables[level].iloc[i]
            cells.append(_interval(r))
        significant = row["mean"] - row["half"] > 0
        kept = [f"{100 * tables[lv].iloc[i]['mean'] / row['mean']:.0f} %" if significant else "n/a"
                for lv in ("default", "doubled")]
        value = "" if row["value"] is None else f"{row['value']:g}" if isinstance(row["value"], float) else str(row["value"])
        lines.append(f"| {row['strategy']} | {value} | " + " | ".join(cells) + " | " + " | ".join(kept) + " |")
    lines += ["", "Estimation errors (rms over each flight's samples, mean over flights and strategies):", "",
              "| level | " + " | ".join(ERRORS.values()) + " |", "| --- |" + " --- |" * len(ERRORS)]
    for level in ("default", "doubled"):
        e = _errors(data[level])
        lines.append(f"| {level} | " + " | ".join(f"{e.get(k, np.nan):.4g}" for k in ERRORS) + " |")
    return lines + [""]


def study_lines(out: Path) -> list[str]:
    """The filter's errors against its wind process noise, at 10 and 50 Hz."""
    done = [(name, out / name) for name, *_ in STUDIES if (out / name / "summary.csv").exists()]
    if not done:
        return ["### The filter's settings: not computed yet", ""]
    lines = ["### The filter's settings in moderate turbulence", "",
             "The reference flight (base seed 0: 4 seeds x 4 headings, 300 s) at the default noise levels, the wind's "
             "process noise q_w swept (PX4's 0.05 m/s^2/sqrt(Hz) = 0.164 ft/s^2/sqrt(Hz) the default), then the gradient's "
             "q_G at q_w = 1.5; rms errors, mean over flights:", "",
             "| rate | q_w [ft/s^2/sqrt(Hz)] | " + " | ".join(ERRORS.values()) + " |", "| --- | --- |" + " --- |" * len(ERRORS)]
    for name, path in done:
        ds = uavwind.open_sweep(path)
        dim = next(d for d in ds["energy_corrected_power"].dims if d.startswith("sensors."))
        cfg = ds.uavwind.config["sensors.autopilot"]
        for q in ds[dim].values:
            e = _errors(ds.sel({dim: q}))
            setting = (f"{cfg['rate_hz']:g} Hz | {q:g}" if dim.endswith("wind_process_fts2")
                       else f"{cfg['rate_hz']:g} Hz | {cfg['wind_process_fts2']:g}, q_G = {q:g} 1/s/sqrt(s)")
            lines.append(f"| {setting} | " + " | ".join(f"{e.get(k, np.nan):.4g}" for k in ERRORS) + " |")
    return lines + [""]


def next_lines(out: Path, case: str) -> list[str]:
    """The next designs on a case's seeds, against its perfect-information sweep."""
    perfect = out / case / "perfect"
    done = {lv: out / case / lv for lv in NEXT_BY_CASE[case] if (out / case / lv / "summary.csv").exists()}
    if not done or not (perfect / "summary.csv").exists():
        return [f"### The next designs, {case}: not computed yet", ""]
    base = _benefits(uavwind.open_sweep(perfect))
    tables = {lv: _benefits(uavwind.open_sweep(d)) for lv, d in done.items()}
    errs = {lv: _errors(uavwind.open_sweep(d)) for lv, d in done.items()}
    cfg = uavwind.open_sweep(perfect).uavwind.config
    glider = bool(cfg["aircraft"]["power_min"] == cfg["aircraft"]["power_max"])
    what = ("the layer's structure as the filter's model (`layer_model`: dW/dh alone, no rate, prior 0.1 1/s), at the "
            "default and at doubled noise levels. Energy-height rate gain [ft/s]" if glider else
            "the filter the study chose (`tuned`: 50 Hz, q_w = 1.5 ft/s^2/sqrt(Hz)), with the wind alone estimated "
            "(`wind_only`: no gradient or rate, the strategies get zero), and both; default noise levels. "
            "Energy-corrected benefit [%]")
    lines = [f"### The next designs, {case}", "", f"The case's seeds and headings with {what}, mean [95 % interval]:", "",
             "| strategy | value | perfect | " + " | ".join(done) + " |", "| --- | --- | --- |" + " --- |" * len(done)]
    for i, row in base.iterrows():
        cells = [_interval(t.iloc[i]) for t in tables.values()]
        value = "" if row["value"] is None else f"{row['value']:g}"
        lines.append(f"| {row['strategy']} | {value} | {_interval(row)} | " + " | ".join(cells) + " |")
    lines += ["", "| design | " + " | ".join(ERRORS.values()) + " |", "| --- |" + " --- |" * len(ERRORS)]
    for lv, e in errs.items():
        lines.append(f"| {lv} | " + " | ".join(f"{e.get(k, np.nan):.4g}" for k in ERRORS) + " |")
    return lines + [""]


HARVESTING = ("gust_soaring", "dynamic_soaring")


def _compared(out: Path, case: str, levels) -> list[tuple]:
    """(strategy, value, perfect mean, perfect half-width, level, level mean) of a case's
    sweeps at ``levels`` (those computed), and whether the case's aircraft is a glider."""
    perfect = out / case / "perfect"
    if not (perfect / "summary.csv").exists():
        return []
    ds = uavwind.open_sweep(perfect)
    glider = bool(ds.uavwind.config["aircraft"]["power_min"] == ds.uavwind.config["aircraft"]["power_max"])
    base = _benefits(ds)
    rows = []
    for level in levels:
        if not (out / case / level / "summary.csv").exists():
            continue
        table = _benefits(uavwind.open_sweep(out / case / level))
        for i, row in base.iterrows():
            rows.append((row["strategy"], row["value"], row["mean"], row["half"], level, table.iloc[i]["mean"], glider))
    return rows


def _kept_line(rows, what: str) -> str:
    kept = [(f"{s} in {c}" + ("" if v is None else f" at {v:g}"), lv, got / m)
            for c, (s, v, m, h, lv, got, _) in rows if s in HARVESTING and m - h > 0]
    if not kept:
        return f"- {what}: no harvesting strategy with a significantly positive perfect-information benefit."
    worst = min(kept, key=lambda k: k[2])
    below = [f"{w} {lv} {100 * f:.0f} %" for w, lv, f in kept if f < 0.7]
    return (f"- {what}: {len(kept)} (strategy, point, level) pairs, the least {100 * worst[2]:.0f} % ({worst[0]}, "
            f"{worst[1]}): **{'met' if not below else 'missed'}**" + (f"; below 70 %: {'; '.join(below)}" if below else "") + ".")


def _fell_line(rows, what: str) -> str:
    fell = [(f"{s} in {c}" + ("" if v is None else f" at {v:g}"), lv, m, got)
            for c, (s, v, m, h, lv, got, glider) in rows if not glider and m >= 0 and got < -1.0]
    return (f"- {what}: " + (f"**missed** at {len(fell)}: " + "; ".join(f"{w} {lv} ({p:+.2f} -> {g:+.2f} %)"
                                                                      for w, lv, p, g in fell) if fell else "**met**") + ".")


def target_lines(out: Path) -> list[str]:
    """The issue's targets, each met or missed: at the issue's levels (default and doubled
    noise, the default filter) and with each case's next designs."""
    lines = ["### Targets", ""]
    for level in ("default", "tuned", "tuned_wind_only"):
        path = out / "turbulence_moderate" / level
        if (path / "summary.csv").exists():
            err = _errors(uavwind.open_sweep(path))["wind_error_horizontal_rms_fts"]
            lines.append(f"- Horizontal wind error in moderate turbulence at the default noise levels at most 3.3 ft/s "
                         f"(1 m/s), filter `{level}`: {err:.2f} ft/s (rms per flight, mean over flights and strategies): "
                         f"**{'met' if err <= 3.3 else 'missed'}**.")
    issue = [(c, r) for c, *_ in CASES for r in _compared(out, c, ("default", "doubled"))]
    nexts = [(c, r) for c in NEXT_BY_CASE for r in _compared(out, c, NEXT_BY_CASE[c])]
    lines.append(_kept_line(issue, "Each harvesting strategy keeps at least 70 % of a significantly positive "
                                   "perfect-information benefit, default filter, default and doubled noise"))
    lines.append(_kept_line(nexts, "The same with the next designs (every one computed)"))
    lines.append(_fell_line(issue, "No strategy below -1 % energy-corrected where it was at or above zero with perfect "
                                   "information, default filter"))
    lines.append(_fell_line(nexts, "The same with the next designs"))
    return lines + [""]


def _mean(out: Path, case: str, level: str, strategy: str, value=None) -> float:
    """A case's mean benefit of ``strategy`` (at axis ``value``) at ``level``; NaN if not computed."""
    path = out / case / level
    if not (path / "summary.csv").exists():
        return float("nan")
    t = _benefits(uavwind.open_sweep(path))
    row = t[(t["strategy"] == strategy) & ((t["value"] == value) if value is not None else True)]
    return float(row["mean"].iloc[0]) if len(row) else float("nan")


def _inner_loop_reading(out: Path) -> list[str]:
    """The bullet of the inner loop's knowledge (empty until its sweeps are there)."""
    paper, nf = out / "turbulence_moderate" / "perfect", out / INNER_CASE / "first_fit_perfect"
    if not ((paper / "summary.csv").exists() and (nf / "summary.csv").exists()):
        return []
    m, h, _ = _paired_reference(uavwind.open_sweep(paper), uavwind.open_sweep(nf))
    b = {k: _mean(out, INNER_CASE, k, "gust_soaring") for k in ("first_fit_perfect", "refit_perfect", "refit_default",
                                                                "refit_tuned_wind_only")}
    return [f"- **The inner loop knows what the sensors do not.** The tracking laws cancel the true wind rates whatever "
            f"the sensors (the paper's feedback linearization), and that costs energy: in the moderate case a reference "
            f"flown by an autopilot without wind feedforward (`[tracking] cancel_wind_rates = false`) needs "
            f"{m:.2f} % [{m - h:.2f}, {m + h:.2f}] less energy-corrected power than the paper's reference, on the same "
            f"seeds and headings (see \"The inner loop's knowledge\").  Gust soaring's perfect-information "
            f"{_mean(out, 'turbulence_moderate', 'perfect', 'gust_soaring'):+.2f} % is measured from the paper's "
            f"reference; against the reference of its own inner loop, without feedforward, the first fit's gains give "
            f"{b['first_fit_perfect']:+.2f} % and gains refitted for it {b['refit_perfect']:+.2f} % with perfect "
            f"information, {b['refit_default']:+.2f} % with the default filter and {b['refit_tuned_wind_only']:+.2f} % "
            "with the study's filter and the wind alone."]


def reading_lines(out: Path) -> list[str]:
    """What the tables say, with their numbers."""
    m = lambda *a: _mean(out, *a)  # noqa: E731
    e = {lv: _errors(uavwind.open_sweep(out / "turbulence_moderate" / lv)) for lv in ("default", "tuned_wind_only")
         if (out / "turbulence_moderate" / lv / "summary.csv").exists()}
    if len(e) < 2:
        return []
    d = e["default"]
    return ["### What it says", "",
            f"- **The wind is estimated; its gradient and rate are not.** In moderate turbulence the default filter's "
            f"horizontal wind error is {d['wind_error_horizontal_rms_fts']:.2f} ft/s rms (the 1 m/s target met), "
            f"{e['tuned_wind_only']['wind_error_horizontal_rms_fts']:.2f} ft/s with the filter the study chose.  Its "
            f"gradient error, {d['gradient_error_rms_per_s']:.3f} 1/s, and rate error, "
            f"{d['wind_rate_error_rms_fts2']:.1f} ft/s^2, exceed the true gradient's and rate's rms "
            f"({d['gradient_rms_per_s']:.3f} 1/s, {d['wind_rate_rms_fts2']:.2f} ft/s^2): an estimate of zero is better. "
            "The turbulence gradient lives in waves shorter than the track resolves, and on straight legs the "
            "gradient along the track, the rate and (in a glide) dW/dh are one direction of the data.",
            f"- **Strategies that read the gradient are hurt by the estimate, not by its absence.** `exact` in moderate "
            f"turbulence: {m('turbulence_moderate', 'perfect', 'exact'):+.2f} % with perfect information, "
            f"{m('turbulence_moderate', 'default', 'exact'):+.2f} % with the default filter, "
            f"{m('turbulence_moderate', 'wind_only', 'exact'):+.2f} % when it is given a zero gradient and rate (near "
            f"the reference's power).  `airspeed+heading` goes the other way: "
            f"{m('turbulence_moderate', 'perfect', 'airspeed+heading'):+.2f} / "
            f"{m('turbulence_moderate', 'default', 'airspeed+heading'):+.2f} / "
            f"{m('turbulence_moderate', 'wind_only', 'airspeed+heading'):+.2f} %.",
            f"- **Gust soaring keeps little.** {m('turbulence_moderate', 'perfect', 'gust_soaring'):+.2f} % with the exact "
            f"wind; {m('turbulence_moderate', 'default', 'gust_soaring'):+.2f} % with the default filter (whose gradient "
            f"and rate noise enter its gust rate), {m('turbulence_moderate', 'tuned_wind_only', 'gust_soaring'):+.2f} % "
            f"with the study's filter and the wind alone, {m('turbulence_moderate', 'retuned', 'gust_soaring'):+.2f} % "
            "with its gains refitted through that filter (training base seed 0, scored on seed 1).  Its rate terms "
            "are the measured rate and gradient along the path (`wind_rate`): with the default filter's they are "
            "noise, with the wind alone they are zero and only the gust itself is fed back.",
            f"- **Dynamic soaring keeps most of its gain once the filter knows what a shear layer is.** With the full "
            f"gradient the follower never engaged ({m('shear_layer', 'default', 'dynamic_soaring', 0.1):+.3f} ft/s at "
            f"0.1 1/s): on the reference glide dW/dh cannot be told apart from the rest.  With dW/dh alone "
            f"(`gradient = \"vertical\"`, no rate) it keeps {m('shear_layer', 'layer_model', 'dynamic_soaring', 0.0795):+.2f} of "
            f"{m('shear_layer', 'perfect', 'dynamic_soaring', 0.0795):+.2f} ft/s at 0.0795 1/s, "
            f"{m('shear_layer', 'layer_model', 'dynamic_soaring', 0.1):+.2f} of "
            f"{m('shear_layer', 'perfect', 'dynamic_soaring', 0.1):+.2f} at 0.1 and "
            f"{m('shear_layer', 'layer_model', 'dynamic_soaring', 0.2):+.2f} of "
            f"{m('shear_layer', 'perfect', 'dynamic_soaring', 0.2):+.2f} at 0.2.",
            *_inner_loop_reading(out),
            "- Code: each sweep's manifest records the code hash it ran with.  The perfect-information sweeps fly exact "
            "sensors, whose program is the one before the measurement stage bit for bit; the estimated sweeps began "
            "after the review fix of the first sample (febc3c5); the `gradient` key added for the layer model changes "
            "no number at its default (its mask is all ones).", ""]


def section(out: Path) -> list[str]:
    lines = [SECTION, "", "Written by `experiments/estimation.py` (issue #29); what each case is: its docstring. "
             "Intervals are 1.96 standard errors over the flights (seeds x headings, each paired with the reference's); "
             "the headings of one seed share its field, so they are narrower than a per-seed t-interval.", ""]
    lines += reading_lines(out) + target_lines(out)
    for name, _, _, what in CASES:
        lines += case_lines(out, name, what)
    return (lines + study_lines(out) + [x for case in NEXT_CASES for x in next_lines(out, case)]
            + inner_loop_lines(out))


def _paired_reference(cancelled, ignored) -> tuple[float, float, int]:
    """The no-feedforward reference's saving over the paper's reference, energy-corrected [%]:
    mean and 1.96 standard errors over the flights (the same seeds and headings), and n."""
    var = "energy_corrected_power"
    a, b = (ds[var].sel(strategy="reference").stack(flight=("seed", "heading")) for ds in (cancelled, ignored))
    x = np.asarray(100 * (a - b) / a).ravel()
    x = x[np.isfinite(x)]
    return float(x.mean()), float(1.96 * x.std(ddof=1) / np.sqrt(len(x))), len(x)


def _power_limits(ds) -> tuple[float, float]:
    """The reference's fraction of time with the power at a bound and at its rate limit."""
    ref = {k: ds[k].sel(strategy="reference", control="power") for k in ("bound_fraction", "rate_fraction")}
    return float(ref["bound_fraction"].mean()), float(ref["rate_fraction"].mean())


def inner_loop_lines(out: Path) -> list[str]:
    """The inner loop's knowledge: the moderate case without wind feedforward."""
    sweeps = {(gains, lv): out / INNER_CASE / f"{gains}_{lv}" for gains in ("first_fit", "refit") for lv in INNER_LEVELS}
    done = {k: d for k, d in sweeps.items() if (d / "summary.csv").exists()}
    lines = ["### The inner loop's knowledge", ""]
    if not done:
        return lines + ["Not computed yet.", ""]
    lines += ["The sensor model is what the strategy sees; below it the tracking laws cancel the true wind rates "
              "W_V', W_Psi', W_gamma' whatever the sensors (the paper's feedback linearization).  The moderate case again "
              "(the same seeds, headings and strategies) with `[tracking] cancel_wind_rates = false`, an autopilot "
              "without wind feedforward: first with the first fit's gust-soaring gains, then with gains refitted for "
              "this inner loop (`uavwind tune`, perfect information, training base seed 0).  Energy-corrected benefit "
              "against the reference flown with the same inner loop [%], mean [95 % interval]:", ""]
    paper = out / "turbulence_moderate" / "perfect"
    if (paper / "summary.csv").exists() and ("first_fit", "perfect") in done:
        m, h, n = _paired_reference(uavwind.open_sweep(paper), uavwind.open_sweep(done[("first_fit", "perfect")]))
        limits = {name: _power_limits(uavwind.open_sweep(path)) for name, path in
                  (("paper", paper), ("none", done[("first_fit", "perfect")]))}
        lines += [f"- The reference without feedforward against the paper's reference (both with perfect information, "
                  f"{n} flights paired): **{m:+.2f} % [{m - h:+.2f}, {m + h:+.2f}]** energy-corrected.  Holding the "
                  f"commands exactly against the gusts' rates costs that much; it is the baseline every benefit in the "
                  f"sections above is measured from.  Why: cancelling W_V' drives the power into its bounds "
                  f"[P_min, P_max] {100 * limits['paper'][0]:.1f} % of the time and into its rate limit "
                  f"{100 * limits['paper'][1]:.1f} % (without feedforward: {100 * limits['none'][0]:.1f} % and "
                  f"{100 * limits['none'][1]:.1f} %), so the power the law asks for is not the power flown.", ""]
    cols = [k for k in sweeps if k in done]
    lines += ["| strategy | " + " | ".join(f"{g}, {lv}" for g, lv in cols) + " |", "| --- |" + " --- |" * len(cols)]
    tables = {k: _benefits(uavwind.open_sweep(done[k])) for k in cols}
    first = tables[cols[0]]
    for i, row in first.iterrows():
        cells = [_interval(t.iloc[i]) for t in tables.values()]
        lines.append(f"| {row['strategy']} | " + " | ".join(cells) + " |")
    fit = out / INNER_CASE / INNER_REFIT / "tune.json"
    if fit.exists():
        r = json.loads(fit.read_text())
        gains = ", ".join(f"{k.rsplit('.', 1)[-1]} {v:+.3g}" for k, v in r["gains"].items())
        lines += ["", f"Refitted gains: {gains} ({r.get('method', '')}, {r.get('evaluations', '')} evaluations)."]
    kept = []
    for gains in ("first_fit", "refit"):
        if (gains, "perfect") not in done:
            continue
        p = tables.get((gains, "perfect"))
        row = p[p["strategy"] == "gust_soaring"].iloc[0]
        for lv in ("default", "tuned_wind_only"):
            if (gains, lv) in tables:
                t = tables[(gains, lv)]
                got = float(t[t["strategy"] == "gust_soaring"]["mean"].iloc[0])
                sig = row["mean"] - row["half"] > 0
                kept.append(f"{gains} gains, {lv} filter: {got:+.2f} of {row['mean']:+.2f} %"
                            + (f" ({100 * got / row['mean']:.0f} % kept)" if sig else " (perfect not significantly positive)"))
    if kept:
        lines += ["", "Gust soaring without feedforward: " + "; ".join(kept) + "."]
    return lines + [""]


def _fit(train: dict, out: Path, resume: bool) -> None:
    """Gust soaring's gains fitted by `uavwind tune` on ``train`` (Nelder-Mead from its gains, 60
    evaluations, training base seed 0), written to ``out``/tuned.toml and tune.json."""
    if resume and (out / "tuned.toml").exists():
        return
    out.mkdir(parents=True, exist_ok=True)
    progress = lambda k, best: print(f"{out.name}: evaluation {k}, best {best:.6g}", flush=True) if k % 10 == 0 else None  # noqa: E731
    result = uavwind.tune(str(HERE.parent / "configs" / "turbulence.toml"), train, out=out / "tuned.toml",
                          progress=progress, evaluations=60)
    (out / "tune.json").write_text(json.dumps(result.to_dict(), indent=2))


def _score(overrides: dict) -> dict:
    """A case's overrides less the gains and the seed: the tuned config's own (held-out seed)."""
    return {k: v for k, v in overrides.items() if not k.startswith("guidance.gust_soaring.") and k != "wind.seed"}


def main(argv=None):
    ap = parser(__doc__, "estimation")
    ap.add_argument("--only", action="append", help="run only this case (repeatable)")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    for name, config, overrides, _ in CASES:
        if args.only and name not in args.only or args.from_results:
            continue
        if name == "shear_layer":
            overrides = {**overrides, "guidance.dynamic_soaring.loop": str(loop(HERE / "results" / "harvesting",
                                                                                 "glider_margin"))}
        for level, sets in LEVELS.items():
            print(f"{name} {level}", flush=True)
            run(config, out / name / level, args.resume, {**overrides, **sets})
    for name, config, overrides, _ in CASES:
        for level, sets in NEXT_BY_CASE.get(name, {}).items():
            if sets is None or args.only and f"{name}_{level}" not in args.only or args.from_results:
                continue  # None: a level made otherwise (the retuned gains, below)
            if name == "shear_layer":
                overrides = {**overrides, "guidance.dynamic_soaring.loop": str(loop(HERE / "results" / "harvesting",
                                                                                     "glider_margin"))}
            print(f"{name} {level}", flush=True)
            run(config, out / name / level, args.resume, {**overrides, **sets})
    retuned = out / NEXT_CASE_RETUNE
    if not args.from_results and (not args.only or "turbulence_moderate_retuned" in args.only):
        _fit(RETUNE_TRAIN, retuned, args.resume)
        score = _score(TURBULENCE)
        run(str(retuned / "tuned.toml"), out / "turbulence_moderate" / "retuned", args.resume,
            {**score, **RETUNE_FILTER, "wind.turbulence.intensity": "moderate"})
    if not args.from_results and (not args.only or INNER_CASE in args.only):
        moderate = {**TURBULENCE, "wind.turbulence.intensity": "moderate", **NO_FEEDFORWARD}
        for level, sets in INNER_LEVELS.items():
            print(f"{INNER_CASE} first_fit_{level}", flush=True)
            run("turbulence.toml", out / INNER_CASE / f"first_fit_{level}", args.resume, {**moderate, **sets})
        refit = out / INNER_CASE / INNER_REFIT
        _fit(REFIT_TRAIN, refit, args.resume)
        score = _score(moderate)
        for level, sets in INNER_LEVELS.items():
            print(f"{INNER_CASE} refit_{level}", flush=True)
            run(str(refit / "tuned.toml"), out / INNER_CASE / f"refit_{level}", args.resume, {**score, **sets})
    for name, config, overrides in STUDIES:
        if args.only and name not in args.only or args.from_results:
            continue
        print(name, flush=True)
        run(config, out / name, args.resume, overrides)
    write_section(Path(args.report), section(out), SECTION, NEXT)


if __name__ == "__main__":
    main()
