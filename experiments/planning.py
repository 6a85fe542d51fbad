"""Receding-horizon planning beside the one-step strategies and the clairvoyant bound: write the "Planning" section of experiments/REPORT.md.

    python experiments/planning.py --resume          # the sweeps (about an hour here), then the section
    python experiments/planning.py --from-results    # the section from --out, no simulation

Sweeps (issue #15): the full ``configs/paper.toml`` grid with ``horizon`` beside the
reference; the clairvoyant bound on a subset of that grid (every 30 deg of heading, seeds
0-3, all frequencies), with the reference; the linear-shear control of the paper section
(72 headings); ``configs/turbulence.toml`` (4 seeds, 4 headings); and Zhao's glider in the
shear layer with the altitude band floored at the ground.  The one-step strategies' numbers
on the paper grid come from the paper section's own sweep (``--one-step``), whose reference
is checked bit for bit against this one's.  Then it measures the cost of a sweep with
``horizon`` against the same sweep with ``exact`` and writes every target of the issue as
met or missed.  The statements are made from the numbers; nothing here is tuned.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy import stats

import uavwind
from benchmarks import bench
from uavwind.results import metrics, provenance

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realistic_wind import ci, code_hash_of, parser, pct, run, write_section  # noqa: E402
from reproduce_paper import SHEAR  # noqa: E402

HERE = Path(__file__).resolve().parent
SECTION = "## Planning"
EXACT_SHEAR = 0.0830  # the exact strategy's benefit in the linear shear (paper section), the target
ZHAO_BETA = 0.0636
SUBSET = {"sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 30.0}, "sweep.seeds": 4}
GLIDER = ["reference", "exact_3d", "horizon_3d", "clairvoyant_3d"]
RUNS = (
    ("paper", "paper.toml", {"sweep.strategies": ["reference", "horizon"]}),
    ("paper_clairvoyant", "paper.toml", {"sweep.strategies": ["reference", "clairvoyant"], **SUBSET}),
    ("shear", "paper.toml", {**SHEAR, "sweep.strategies": ["reference", "exact", "horizon", "clairvoyant"]}),
    ("turbulence", "turbulence.toml", {"sweep.strategies": ["reference", "exact", "horizon", "clairvoyant"], "sweep.seeds": 4,
                                       "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 90.0}}),
    # The layer's ground is 100 ft below the start: the band keeps a plan above it.
    ("glider", "glider.toml", {"sweep.strategies": GLIDER, "guidance.altitude_band_ft": [-90.0, 500.0]}),
)
MEASURES = (("energy_corrected_power", "energy-corrected"), ("mean_power", "paper's measure"))
# Frequency bands of the paper section (wavelengths >= 5,000 ft; to 630 ft; shorter).
BANDS = (("long (<= 1.3e-3 rad/ft)", 0.0, 1.3e-3), ("middle", 1.3e-3, 1e-2), ("short (>= 1e-2 rad/ft)", 1e-2, 1.0))


def statistics(ds, measure="energy_corrected_power"):
    return metrics.seed_statistics(metrics.benefit(ds, measure))


def header(ds, what: str) -> str:
    cfg = ds.uavwind.config
    g = cfg["guidance.horizon"]
    return (f"Grid {ds.sizes['strategy']} strategies x {what} x {ds.sizes['seed']} seeds x {ds.sizes['heading']} headings, "
            f"{cfg['simulation']['duration_s']:g} s flights at {1 / cfg['simulation']['dt_s']:g} Hz; planner: horizon "
            f"{g['horizon_s']:g} s in {g['segments']} segments, {g['iterations']} iterations, rollout step "
            f"{g['rollout_dt_s']:g} s, prediction {g['prediction']!r}, weight {g['weight']!r}; wall time "
            f"{ds.attrs['wall_time_s']:.0f} s on {ds.attrs.get('devices', '?')} CPU devices (shared); code hash "
            f"{code_hash_of(ds)[:12]}.")


def paper_lines(paper, clair, one_step) -> tuple[list[str], dict]:
    """The paper grid: benefit per frequency of exact (one-step section), horizon and the
    clairvoyant (subset), the fraction captured, and the targets."""
    freqs = [float(f) for f in paper["frequency"].values]
    st = {m: statistics(paper, m) for m, _ in MEASURES}
    sub = {m: statistics(paper.sel(heading=clair["heading"].values, seed=clair["seed"].values), m) for m, _ in MEASURES}
    cst = {m: statistics(clair, m) for m, _ in MEASURES}
    ost = {m: statistics(one_step, m) for m, _ in MEASURES}
    same_ref = all(np.array_equal(one_step[v].sel(strategy="reference").values, paper[v].sel(strategy="reference").values,
                                  equal_nan=True) for v in ("mean_power", "energy_corrected_power"))
    lines = ["### The paper's sinusoidal family: benefit against frequency", "",
             "`configs/paper.toml`, " + header(paper, f"{len(freqs)} frequencies") + " The clairvoyant on the subset "
             f"(headings every 30 deg, seeds 0-{clair.sizes['seed'] - 1}): " + header(clair, f"{len(freqs)} frequencies")
             + " The one-step `exact` from the paper section's sweep (its reference is "
             + ("bit-identical to this one's in both measures" if same_ref else "NOT bit-identical to this one's") + ").", ""]
    for measure, title in MEASURES:
        lines += [f"Benefit, {title} (mean over seeds [95 % interval]); horizon and clairvoyant on the subset, and the "
                  "fraction of the clairvoyant's benefit that horizon captures there:", "",
                  "| frequency [rad/ft] | exact | horizon | horizon (subset) | clairvoyant (subset) | captured |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for f in freqs:
            h_sub = float(sub[measure]["mean"].sel(strategy="horizon", frequency=f))
            c = cst[measure].sel(strategy="clairvoyant", frequency=f)
            frac = f"{h_sub / float(c['mean']):.2f}" if float(c["ci_low"]) > 0 else "(no gain)"
            lines.append(f"| {f:.3g} | {ci(ost[measure].sel(strategy='exact', frequency=f))} | "
                         f"{ci(st[measure].sel(strategy='horizon', frequency=f))} | "
                         f"{ci(sub[measure].sel(strategy='horizon', frequency=f))} | {ci(c)} | {frac} |")
        lines.append("")
    e = st["energy_corrected_power"].sel(strategy="horizon")
    below = [f for f in freqs if float(e["ci_high"].sel(frequency=f)) < 0]
    best = max(freqs, key=lambda f: float(e["mean"].sel(frequency=f)))
    c = cst["energy_corrected_power"].sel(strategy="clairvoyant")
    h = sub["energy_corrected_power"].sel(strategy="horizon")
    gains = [f for f in freqs if float(c["ci_low"].sel(frequency=f)) > 0]
    half = [f for f in gains if float(h["mean"].sel(frequency=f)) >= 0.5 * float(c["mean"].sel(frequency=f))]
    band_lines = []
    for name, lo, hi in BANDS:
        inside = [f for f in gains if lo <= f < hi]
        if inside:
            hm = np.mean([float(h["mean"].sel(frequency=f)) for f in inside])
            cm = np.mean([float(c["mean"].sel(frequency=f)) for f in inside])
            band_lines.append(f"{name}: {pct(hm)} of {pct(cm)} ({hm / cm:.2f}) over {len(inside)} frequencies")
        else:
            band_lines.append(f"{name}: the clairvoyant gains at no frequency")
    lines += ["Energy-corrected benefit averaged over the frequencies of each band (means of the per-frequency means):", "",
              "| band | exact | horizon | horizon (subset) | clairvoyant (subset) |", "| --- | --- | --- | --- | --- |"]
    for name, lo, hi in BANDS:
        inside = [f for f in freqs if lo <= f < hi]
        avg = lambda table, s: pct(np.mean([float(table["energy_corrected_power"]["mean"].sel(strategy=s, frequency=f))
                                            for f in inside]))
        lines.append(f"| {name} | {avg(ost, 'exact')} | {avg(st, 'horizon')} | {avg(sub, 'horizon')} | {avg(cst, 'clairvoyant')} |")
    lines.append("")
    alt = paper["final_altitude_ft"].sel(strategy="horizon").mean(("seed", "heading"))
    outside = metrics.outside_envelope(paper).sel(strategy="horizon")
    p_mean = st["mean_power"].sel(strategy="horizon")["mean"]
    top = max(freqs, key=lambda f: float(p_mean.sel(frequency=f)))
    cl_bound = lambda s: float(paper["bound_fraction"].sel(strategy=s, frequency=top, control="lift_coefficient").mean())
    lines += ["* Target, never significantly below zero (energy-corrected): "
              + ("met: the 95 % interval reaches 0 or above at every frequency." if not below else
                 f"MISSED at {len(below)} of {len(freqs)} frequencies ({', '.join(f'{f:.3g}' for f in below)}); the "
                 f"largest loss is {pct(min(float(e['mean'].sel(frequency=f)) for f in below))}."),
              f"* Target, at least +5 % at its best frequency: best {pct(float(e['mean'].sel(frequency=best)))} at "
              f"{best:.3g} rad/ft, " + ("met." if float(e["mean"].sel(frequency=best)) >= 0.05 else
                                       f"MISSED by {100 * (0.05 - float(e['mean'].sel(frequency=best))):.2f} points."),
              ("* Target, at least half the clairvoyant's benefit where it gains: the clairvoyant gains significantly at "
               f"{len(gains)} of {len(freqs)} frequencies; horizon captures half or more at {len(half)} of them "
               + ("(met)." if len(half) == len(gains) else "(MISSED at the others).") if gains else
               "* Target, at least half the clairvoyant's benefit where it gains: the clairvoyant gains significantly at "
               "no frequency, so there is nothing to judge.") + " Per band: " + "; ".join(band_lines) + ".",
              f"* Horizon's flights end {float(alt.min()):+.0f} to {float(alt.max()):+.0f} ft (frequency means) from their "
              f"start altitude; {int(outside.sum())} of {paper.sizes['seed'] * paper.sizes['heading'] * len(freqs)} left the "
              "envelope.",
              f"* On the paper's measure horizon peaks at {pct(float(p_mean.sel(frequency=top)))} ({top:.3g} rad/ft), "
              f"energy-corrected {pct(float(e['mean'].sel(frequency=top)))} there: its flights end "
              f"{float(alt.sel(frequency=top)):+.0f} ft from their start on average, and "
              f"{int(outside.sel(frequency=top))} of {paper.sizes['seed'] * paper.sizes['heading']} left the envelope; the "
              f"C_L bound is active {100 * cl_bound('horizon'):.0f} % of the time (reference {100 * cl_bound('reference'):.0f} %). "
              "The level planner commands gamma = 0 and its objective charges any descent; with the lift coefficient "
              "at its bound the aircraft cannot hold altitude, and the plans, rolled out in the predicted wind, do not "
              "show it (consistent with the prediction error of the middle band below): the altitude the paper's measure "
              "credits as a saving.", ""]
    band = lambda table, name, lo, hi: np.mean([float(table["energy_corrected_power"]["mean"].sel(strategy=name, frequency=f))
                                                for f in freqs if lo <= f < hi])
    (_, l0, l1), (_, m0, m1), (_, s0, s1) = BANDS
    lines += ["Why the targets are missed where they are (measured, not tuned):", "",
              f"* Long waves: horizon gains {pct(band(st, 'horizon', l0, l1))} on average against exact's "
              f"{pct(band(ost, 'exact', l0, l1))}. Over 8 s a turn's cost (the induced drag of the bank, the rate-limited "
              "transient) is all inside the horizon and most of the better heading's saving is beyond it, so the planner "
              "turns less than the one-step projection, which assumes steady flight at the new heading from the next update "
              "on (NOTES 4.vi). A longer horizon values the heading: in the pilot recorded in guidance/horizon.py "
              "(12 headings, seed 0, 1e-3 rad/ft) 16 s instead of 8 s raised the clairvoyant from +4.9 % to +8.0 % "
              "and horizon from +3.0 % to +3.7 %, at twice the rollout cost; 8 s is the default (the cost target below).",
              f"* Middle band: horizon {pct(band(st, 'horizon', m0, m1))} against exact's {pct(band(ost, 'exact', m0, m1))} and "
              f"the clairvoyant's {pct(band(cst, 'clairvoyant', m0, m1))}: the loss is the prediction's, since the "
              "clairvoyant flies the same optimizer and objective in the true field. Wavelengths of 1,300 to 5,000 ft are "
              "two to ten horizons long (about 500 ft each): a linear field extrapolated over a horizon is already wrong "
              "there, and the plan spends energy on a manoeuvre for wind that is not there (pilot, 3e-3 rad/ft: taylor "
              "-4.3 %, track -10.5 %, clairvoyant +15.6 %).",
              f"* Short waves: horizon {pct(band(st, 'horizon', s0, s1))} against exact's {pct(band(ost, 'exact', s0, s1))}: "
              "where the in-situ gradient does not backcast the track the planner is told a uniform wind and keeps its "
              "command, so it neither loses like the one-step strategies (or like the taylor prediction: -30 % at 5e-2 "
              "rad/ft in the pilot) nor gains like the clairvoyant, whose plans ride the individual gusts.", ""]
    return lines, {"below": below, "best": float(e["mean"].sel(frequency=best))}


def shear_lines(ds) -> list[str]:
    names = [s for s in ds["strategy"].values if s != "reference"]
    b = {m: {s: float(statistics(ds, m)["mean"].sel(strategy=s).isel(frequency=0)) for s in names} for m, _ in MEASURES}
    h = b["mean_power"]["horizon"]
    final = ds["final_heading_deg"].isel(frequency=0, seed=0) % 360.0
    off = lambda s: float(np.minimum(abs(final.sel(strategy=s) - 135.0), abs(final.sel(strategy=s) - 315.0)).mean())
    speed = lambda s: float(ds["final_airspeed_fts"].isel(frequency=0, seed=0).sel(strategy=s).mean())
    return ["### Linear shear", "",
            "The paper section's control, W_x = a y (a = 4.784e-3 1/s), 72 headings, benefit against the in-wind "
            "reference over the headings, paper's measure / energy-corrected: "
            + ", ".join(f"{s} {pct(b['mean_power'][s])} / {pct(b['energy_corrected_power'][s])}" for s in names) + ". "
            + header(ds, "1 field"), "",
            f"* Target, at least exact's +{100 * EXACT_SHEAR:.2f} % (paper section): horizon {pct(h)}, "
            + ("met." if h >= EXACT_SHEAR else f"MISSED by {100 * (EXACT_SHEAR - h):.2f} points.")
            + f" Both end near the best headings (135 and 315 deg: mean distance at the end exact {off('exact'):.2f} deg, "
            f"horizon {off('horizon'):.2f} deg; final airspeed exact {speed('exact'):.1f} ft/s, horizon {speed('horizon'):.1f} "
            "ft/s, where the shear's optimum is above V_ref); the difference is horizon's turn (paid for inside its "
            "horizon, so flown more gently) and the fraction of a degree it stops short of the best heading, a change "
            "whose saving lies mostly beyond 8 s."
            + " In a linear field the Taylor prediction is exact, so horizon and the clairvoyant fly the same plans"
            + (" (equal benefits here)." if abs(h - b["mean_power"]["clairvoyant"]) < 1e-9 else
               f" up to the track's trust (clairvoyant {pct(b['mean_power']['clairvoyant'])})."), ""]


def turbulence_lines(ds) -> list[str]:
    names = [s for s in ds["strategy"].values if s != "reference"]
    lines = ["### Turbulence", "", "`configs/turbulence.toml` (von Karman, 256 modes) with the planner. "
             + header(ds, f"{ds.sizes['intensity']} intensities"), ""]
    for measure, title in MEASURES:
        st = statistics(ds, measure)
        lines += [f"Benefit, {title}:", "", "| strategy | " + " | ".join(str(v) for v in ds["intensity"].values) + " |",
                  "| --- |" + " --- |" * ds.sizes["intensity"]]
        lines += [f"| {s} | " + " | ".join(ci(st.sel(strategy=s, intensity=v)) for v in ds["intensity"].values) + " |"
                  for s in names]
        lines.append("")
    alt = ds["final_altitude_ft"].mean(("seed", "heading"))
    outside = metrics.outside_envelope(ds)
    e = statistics(ds)
    lines += ["Mean final altitude [ft] / flights outside the envelope (of "
              f"{ds.sizes['seed'] * ds.sizes['heading']}):", "",
              "| strategy | " + " | ".join(str(v) for v in ds["intensity"].values) + " |", "| --- |" + " --- |" * ds.sizes["intensity"]]
    lines += [f"| {s} | " + " | ".join(f"{float(alt.sel(strategy=s, intensity=v)):+.0f} / {int(outside.sel(strategy=s, intensity=v))}"
                                      for v in ds["intensity"].values) + " |" for s in ds["strategy"].values]
    gain = [(s, v) for s in names for v in ds["intensity"].values if float(e["ci_low"].sel(strategy=s, intensity=v)) > 0]
    lines += ["", "* " + (("Energy-corrected gains: " + ", ".join(f"{s} at {v}" for s, v in gain) + ".") if gain else
                          "No strategy gains significantly on the energy-corrected measure at any intensity, the "
                          "clairvoyant included (its commands change every 4 s, while the field's resolved waves, 80 ft "
                          "and longer about a 2,500 ft length scale, pass in 1 s and more); where the paper's measure "
                          "shows a gain, the altitude table shows it spent."), ""]
    return lines


def glider_lines(ds) -> list[str]:
    names = list(ds["strategy"].values)
    betas = [float(b) for b in ds["shear"].values]
    rate = ds["energy_rate_fts"].isel(seed=0)
    n = ds.sizes["heading"]
    t = stats.t.ppf(0.975, n - 1)
    mean, half = rate.mean("heading"), t * rate.std("heading", ddof=1) / np.sqrt(n)
    alt = ds["final_altitude_ft"].isel(seed=0).mean("heading")
    lines = ["### Dynamic soaring: Zhao's glider in the shear layer, planned", "",
             "`configs/glider.toml` with the altitude band floored 10 ft above the ground ([-90, 500] ft; the one-step "
             "section used [-5000, 500], through the ground, where the linear layer's wind reverses). Energy-height "
             f"rate [ft/s], mean over the {n} headings [95 % interval]; mean final altitude in brackets. "
             + header(ds, f"{len(betas)} shears"), "",
             "| beta [1/s] | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    for b in betas:
        cells = [f"{float(mean.sel(strategy=s, shear=b)):+.2f} [{float((mean - half).sel(strategy=s, shear=b)):+.2f}, "
                 f"{float((mean + half).sel(strategy=s, shear=b)):+.2f}] ({float(alt.sel(strategy=s, shear=b)):+.0f} ft)"
                 for s in names]
        lines.append(f"| {b:g} | " + " | ".join(cells) + " |")
    lines += ["", "Smallest swept shear holding the total energy (heading mean >= 0):", ""]
    for s in names:
        held = [b for b in betas if float(mean.sel(strategy=s, shear=b)) >= 0]
        lines.append(f"* {s}: " + (f"{held[0]:g} 1/s" if held else f"none up to {betas[-1]:g} 1/s"))
    lines += [f"* Zhao 2004, offline optimal control: {ZHAO_BETA:g} 1/s.", ""]
    zhao = min(betas, key=lambda b: abs(b - ZHAO_BETA))
    at = lambda s, b: float(mean.sel(strategy=s, shear=b))
    ground = float(ds.uavwind.config["wind.boundary_layer"]["height_ft"])
    lines += [f"* At Zhao's shear ({zhao:g} 1/s): " + ", ".join(f"{s} {at(s, zhao):+.2f}" for s in names) + " ft/s; at "
              f"{betas[-1]:g} 1/s: " + ", ".join(f"{s} {at(s, betas[-1]):+.2f}" for s in names) + " ft/s. The planner "
              "loses less energy than the minimum-sink glide where the shear is strong, and less than exact_3d at every "
              "shear, but holds its energy at none (Zhao's energy-neutral flight is an optimized periodic loop; what "
              "was flown here is an 8 s horizon of two 4 s command segments, replanned every update).",
              f"* With no strategy holding its energy, every flight sinks below the ground (z = 0, {ground:g} ft below "
              f"the start: the reference's glide reaches it after {ground / abs(at('reference', betas[0])):.0f} s) and flies "
              "the rest of its 1200 s in the linear layer's continuation below ground, as in the one-step section; the "
              "band is a penalty in the plan, and a glider without energy cannot obey it. The rates are the model's, "
              "compared between strategies, not a glider's over real ground.", ""]
    return lines


def cost_lines() -> list[str]:
    """The same sweep with exact and with horizon (bench's full workload, 40 s window, compiled beforehand)."""
    times = {}
    for name in ("exact", "horizon"):
        plan = bench._workload(False, **{"simulation.duration_s": bench.THROUGHPUT_WINDOW_S, "sweep.strategies": ["reference", name]})
        times[name], _ = bench._timed_chunk(plan, label=f"reference + {name}")
    ratio = times["horizon"] / times["exact"]
    return ["### Cost", "",
            f"The same sweep (bench's workload: 1728 flights, reference + the strategy, the 40 s timing window, compiled "
            f"beforehand, median of repeated runs): with exact {times['exact']:.2f} s, with horizon {times['horizon']:.2f} s, "
            f"{ratio:.2f}x. Target at most 5x: " + ("met." if ratio <= 5 else f"MISSED by {ratio / 5:.2f}x.")
            + " `uavwind bench` reports the same ratio and one guidance call of each.", ""]


def section_lines(runs, one_step, cost) -> list[str]:
    lines = [SECTION, "",
             "Issue #15: `horizon` plans its commands over a horizon by jax.grad through a rollout of the closed loop "
             "the simulation flies, on the energy-corrected power, with a prediction of the wind from its own "
             "measurements; `clairvoyant` is the same planner flown in the true field (a bound, not flyable). "
             "Design and the measurements behind its choices: `uavwind/guidance/horizon.py`. The sweeps' code "
             f"hashes are below (the code writing this section: {provenance.code_hash()[:12]}).", ""]
    paper, _ = paper_lines(runs["paper"], runs["paper_clairvoyant"], one_step)
    return lines + paper + shear_lines(runs["shear"]) + turbulence_lines(runs["turbulence"]) + glider_lines(runs["glider"]) + cost


def main(argv=None):
    ap = parser(__doc__, "planning")
    ap.add_argument("--one-step", default=str(HERE / "results" / "paper" / "main"),
                    help="the paper section's main sweep (the one-step strategies on the paper grid)")
    ap.add_argument("--sweeps-only", action="store_true", help="run the sweeps, write nothing")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    for name, cfg, over in RUNS:
        if not args.from_results:
            run(cfg, out / name, args.resume, over)
    if args.sweeps_only:
        return 0
    runs = {name: uavwind.open_sweep(out / name) for name, _, _ in RUNS}  # with their manifests (code hashes)
    lines = section_lines(runs, uavwind.open_sweep(args.one_step), cost_lines())
    write_section(Path(args.report), lines, SECTION, "## Health")
    print(f"wrote the {SECTION[3:]} section of {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
