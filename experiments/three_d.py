"""The 2-D and 3-D strategies where vertical wind pays: write the "3-D" section of experiments/REPORT.md.

    python experiments/three_d.py --resume          # the three sweeps (~30 min here), then the section
    python experiments/three_d.py --from-results    # the section from --out, no simulation

Sweeps ``configs/vertical_gust.toml`` (the sinusoidal vertical gust against wavelength),
``configs/turbulence.toml`` with the 2-D and 3-D strategies (against intensity) and
``configs/glider.toml`` (Zhao's glider in the linear shear layer, beta swept), then writes
the energy-corrected benefits (powered) and the energy-height rates (glider), with 95 %
intervals, and the smallest shear at which each strategy holds its energy beside Zhao's
offline optimum, into the report's "3-D" section (replacing it; ``reproduce_paper.py``
keeps it).  The statements are made from the numbers; nothing here is tuned.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy import stats

import uavwind
from uavwind.model.aircraft import v_min
from uavwind.results import metrics, provenance

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realistic_wind import ci, code_hash_of, parser, pct, run, write_section  # noqa: E402

HERE = Path(__file__).resolve().parent
SECTION = "## 3-D"
STRATEGIES = ["reference", "airspeed+heading", "exact", "airspeed+heading+gamma", "safeguarded_3d", "exact_3d"]
TURBULENCE_3D = {"sweep.strategies": STRATEGIES, "sweep.seeds": 4, "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 45.0}}
ZHAO_BETA = 0.0636  # 1/s: the offline optimum's minimum linear shear for an energy-neutral cycle (Zhao 2004)
RUNS = (("vertical_gust", "vertical_gust.toml", None), ("turbulence_3d", "turbulence.toml", TURBULENCE_3D),
        ("glider", "glider.toml", None))

MEASURES = (("energy_corrected_power", "energy-corrected"), ("mean_power", "paper's measure"))


def objectives(cfg, ds) -> str:
    """The one-step strategies' ``objective`` (each strategy's own table): one value, or each."""
    each = {str(s): cfg[f"guidance.{s}"]["objective"] for s in ds["strategy"].values
            if "objective" in cfg.get(f"guidance.{s}", {})}
    return repr(next(iter(each.values()))) if len(set(each.values())) == 1 else ", ".join(f"{k} {v!r}" for k, v in each.items())


def header(ds, what: str) -> str:
    cfg = ds.uavwind.config  # the sweep's own resolved config
    return (f"Grid {ds.sizes['strategy']} strategies x {what} x {ds.sizes['seed']} seeds x {ds.sizes['heading']} headings, "
            f"{cfg['simulation']['duration_s']:g} s flights at {1 / cfg['simulation']['dt_s']:g} Hz; 3-D strategies with "
            f"|dgamma| <= {cfg['guidance']['dgamma_max_deg']:g} deg, altitude band {cfg['guidance']['altitude_band_ft']} ft, "
            f"objective {objectives(cfg, ds)}; wall time {ds.attrs['wall_time_s']:.0f} s on "
            f"{ds.attrs.get('devices', '?')} CPU devices (shared); code hash {code_hash_of(ds)[:12]}.")


def benefit_lines(ds, dim: str, label) -> list[str]:
    """Benefit tables (both measures) of every strategy against ``dim``, the final altitudes and the envelope."""
    names = [s for s in ds["strategy"].values if s != "reference"]
    values = list(ds[dim].values)
    lines = []
    stats = {m: metrics.seed_statistics(metrics.benefit(ds, m)) for m, _ in MEASURES}
    for measure, title in MEASURES:
        st = stats[measure]
        lines += [f"Benefit, {title} (mean over seeds [95 % interval]):", "",
                  "| strategy | " + " | ".join(label(v) for v in values) + " |", "| --- |" + " --- |" * len(values)]
        for s in names:
            lines.append(f"| {s} | " + " | ".join(ci(st.sel({"strategy": s, dim: v})) for v in values) + " |")
        lines.append("")
    alt = ds["final_altitude_ft"].mean(("seed", "heading"))
    outside = metrics.outside_envelope(ds)
    flights = ds.sizes["seed"] * ds.sizes["heading"]
    lines += ["Mean final altitude [ft] / flights outside the envelope (of " + f"{flights}):", "",
              "| strategy | " + " | ".join(label(v) for v in values) + " |", "| --- |" + " --- |" * len(values)]
    for s in ds["strategy"].values:
        lines.append(f"| {s} | " + " | ".join(f"{float(alt.sel({'strategy': s, dim: v})):+.0f} / "
                                             f"{int(outside.sel({'strategy': s, dim: v}))}" for v in values) + " |")
    st = stats["energy_corrected_power"]
    mean = {(s, v): float(st["mean"].sel({"strategy": s, dim: v})) for s in names for v in values}
    lo = {(s, v): float(st["ci_low"].sel({"strategy": s, dim: v})) for s in names for v in values}
    hi = {(s, v): float(st["ci_high"].sel({"strategy": s, dim: v})) for s in names for v in values}
    gains = [(s, v) for s, v in mean if lo[s, v] > 0]
    best = {v: max(names, key=lambda s: mean[s, v]) for v in values}
    three_d = [s for s in names if uavwind.guidance.get(s).commands_flight_path]
    level = [s for s in names if s not in three_d]
    better = [(s, v) for s in three_d for v in values if lo[s, v] > max(hi[t, v] for t in level)]
    lines += ["",
              "* Energy-corrected, significant gains: " + (", ".join(f"{s} at {label(v)} ({pct(mean[s, v])})" for s, v in gains)
                                                          or "none") + ". Best per value: "
              + ", ".join(f"{label(v)} {best[v]} ({pct(mean[best[v], v])})" for v in values) + ".",
              "* A 3-D strategy significantly above every level-flight one (energy-corrected): "
              + (", ".join(f"{s} at {label(v)}" for s, v in better) or "nowhere") + ".", ""]
    return lines


def glider_lines(ds) -> list[str]:
    """Energy-height rates of the glider against shear and the smallest shear that holds energy."""
    cfg = ds.uavwind.config
    names = list(ds["strategy"].values)
    betas = [float(b) for b in ds["shear"].values]
    rate = ds["energy_rate_fts"].isel(seed=0)  # one seed: the field is deterministic; intervals over headings
    n = ds.sizes["heading"]
    t = stats.t.ppf(0.975, n - 1)
    mean, half = rate.mean("heading"), t * rate.std("heading", ddof=1) / np.sqrt(n)
    outside = metrics.outside_envelope(ds)
    lines = ["### Dynamic soaring: Zhao's glider in the linear shear layer", "",
             f"`configs/glider.toml`: Zhao's glider (180 lb, S = 45.1 ft^2, C_D0 = {cfg['aircraft']['cd0']:g}, "
             f"K = {cfg['aircraft']['k']:g}, (L/D)max 25.2, no power), sea level, bank <= {cfg['aircraft']['bank_max_deg']:g} deg, "
             f"in W_x = beta z (toward +x, z the height above ground, {cfg['wind.boundary_layer']['height_ft']:g} ft at "
             "the start). The measure is the energy-height rate d/dt(h + V^2/2g) averaged over the flight "
             f"(`energy_rate_fts`), mean over the {n} initial headings [95 % Student-t interval over headings]. "
             + header(ds, f"{len(betas)} shears"), "",
             "| beta [1/s] | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    for b in betas:
        cells = [f"{float(mean.sel(strategy=s, shear=b)):+.2f} [{float(mean.sel(strategy=s, shear=b) - half.sel(strategy=s, shear=b)):+.2f}, "
                 f"{float(mean.sel(strategy=s, shear=b) + half.sel(strategy=s, shear=b)):+.2f}] ({int(outside.sel(strategy=s, shear=b))})"
                 for s in names]
        lines.append(f"| {b:g} | " + " | ".join(cells) + " |")
    lines += ["", "(In brackets: flights outside the envelope, of " + f"{n}, mostly above V_max = "
              f"{cfg['aircraft']['v_max_fts']:g} ft/s.)", "",
              "Smallest swept shear at which a strategy holds its total energy (heading-mean energy-height rate >= 0), "
              "beside the offline optimum:", "", "| strategy | smallest beta [1/s] | inside the envelope there |", "| --- | --- | --- |"]
    for s in names:
        held = [b for b in betas if float(mean.sel(strategy=s, shear=b)) >= 0]
        where = (f"{held[0]:g}", f"{n - int(outside.sel(strategy=s, shear=held[0]))} of {n}") if held else (f"none up to {betas[-1]:g}", "-")
        lines.append(f"| {s} | {where[0]} | {where[1]} |")
    lines += [f"| Zhao 2004, offline optimal control | {ZHAO_BETA:g} | (a periodic energy-neutral loop) |", ""]
    calm = {s: float(mean.sel(strategy=s, shear=betas[0])) for s in names}
    worse = [s for s in names if calm[s] < calm["reference"] - 0.01]
    lines += [f"* In still air (beta = {betas[0]:g}) " + (", ".join(f"{s} has {calm[s]:+.2f} ft/s" for s in worse)
              or "no strategy loses more than the reference") + f" against the reference's {calm['reference']:+.2f}: "
              "the projection's steady lift rho_bar V^2 C_L = cos(gamma) - W_gamma' makes any steep flight path look "
              "cheaper in induced drag, so J too prefers climbs and dives the glider cannot hold."
              if worse else "* In still air every strategy loses what the reference loses.", ""]
    zhao = min(betas, key=lambda b: abs(b - ZHAO_BETA))
    ref = float(mean.sel(strategy="reference", shear=zhao))
    best = max(names, key=lambda s: float(mean.sel(strategy=s, shear=zhao)))
    top = float(ds["final_altitude_ft"].isel(seed=0).sel(shear=betas[-1]).max())
    lines += [f"* At Zhao's shear ({zhao:g} 1/s) the best strategy is {best} "
              f"({float(mean.sel(strategy=best, shear=zhao)):+.2f} ft/s; the reference's minimum-sink glide "
              f"{ref:+.2f} ft/s): no one-step strategy comes near an energy-neutral flight there. The offline optimum is "
              "a planned closed loop (climb into the wind, turn, dive downwind); a step that sees one update ahead "
              "(and turns at most dpsi_max per update) does not find it: the receding-horizon planner's question (issue #15).",
              f"* Where a strategy gains (beta = {betas[-1]:g}), every such flight leaves the envelope: the linear layer "
              f"grows without bound with height, and the highest flight ends {top:+.0f} ft from its start, where the "
              "wind is hundreds of ft/s. Those are numbers of the model, not of a glider.", ""]
    return lines


def descent_lines(ds) -> list[str]:
    """Where the 3-D strategies' altitude goes, from the sweep and one traced flight of its config."""
    cfg = ds.uavwind.config
    floor = cfg["guidance"]["altitude_band_ft"][0]
    three_d = [s for s in ds["strategy"].values if uavwind.guidance.get(s).commands_flight_path]
    final = ds["final_altitude_ft"]
    median = {s: float(final.sel(strategy=s).median()) for s in three_d}
    gap = metrics.benefit(ds, "mean_power") - metrics.benefit(ds, "energy_corrected_power")
    gap = {s: float(gap.sel(strategy=s).mean()) for s in three_d}
    # The deepest flight of the strategy that falls furthest, flown again and traced.
    worst = min(three_d, key=lambda s: float(final.sel(strategy=s).min()))
    at = final.sel(strategy=worst).argmin(...)
    point = {d: ds[d].values[int(i)] for d, i in at.items()}
    flown = uavwind.simulate(cfg, {"guidance.strategy": worst, "simulation.heading_deg": float(point["heading"]),
                                   "wind.gust.length_ft": float(point["gust_length"])},
                             seed_index=int(point["seed"]), record=True)
    trace, again = flown.trajectory, flown.final_state["h_ft"] == float(final.sel(strategy=worst).min())
    below = trace["h_ft"] < floor
    stalled = below & (trace["lift_coefficient"] >= cfg["aircraft"]["cl_max"] - 1e-9)
    lines = [f"* Altitude: median final altitude of the 3-D strategies over every flight, with the band's floor at "
             f"{floor:g} ft: " + ", ".join(f"{s} {median[s]:+.0f} ft" for s in three_d) + ". The paper's measure "
             "less the energy-corrected benefit, mean over the grid: " + ", ".join(f"{s} {100 * gap[s]:+.1f}" for s in three_d)
             + " points on average" + (": " + ", ".join(s for s in three_d if gap[s] > 0.01) + " credited by the paper's "
                                       "measure with altitude spent (with objective 'power' the I's V sin(gamma) makes a "
                                       "descent look like a saving)." if any(gap[s] > 0.01 for s in three_d) else "."),
             f"* The band bounds the one-step problem's projected climb, not the flight. The deepest flight ({worst}, "
             f"wavelength {float(point['gust_length']):g} ft, heading {float(point['heading']):g} deg, seed "
             f"{int(point['seed'])}; final altitude {flown.final_state['h_ft']:+.0f} ft, "
             f"{'as in the sweep, bit for bit' if again else 'NOT the sweep value'}), flown again and traced: below the band's floor {100 * below.mean():.0f} % of the "
             f"time; there its C_L is at C_Lmax {100 * stalled.sum() / max(below.sum(), 1):.0f} % of the time, its "
             f"mean airspeed command {trace['airspeed_command_fts'][below].mean():.1f} ft/s (V_min "
             f"{float(uavwind.problem(cfg).scales.to_fts(v_min(uavwind.problem(cfg).model.aircraft))):.1f}), its mean "
             f"power {trace['power'][below].mean():.4f} (normalized) and the mean vertical wind it meets "
             f"{trace['wind_h_fts'][below].mean():+.1f} ft/s: the band forces a climb, the I prefers the least climb "
             "power (the lowest speed), the lift saturates and the air carries the aircraft down.", ""]
    return lines


def section_lines(runs) -> list[str]:
    gust, turb, glider = runs["vertical_gust"], runs["turbulence_3d"], runs["glider"]
    g = gust.uavwind.config["wind.gust"]
    lines = [SECTION, "",
             "The paper's step in 3-D (issue #14): `airspeed+heading+gamma` (its B_4, derived and never flown), "
             "`safeguarded_3d` and `exact_3d` minimize the 3-D projected power over (dV, dPsi, dgamma), beside the "
             "level-flight strategies. Benefits against the reference flown through the same wind, mean over seeds with "
             "95 % Student-t intervals.", "",
             "### Sinusoidal vertical gust: benefit against wavelength", "",
             f"`configs/vertical_gust.toml`: W_h = {g['amplitude_fts'][2]:g} ft/s x sin(2 pi s / d + phi) along the "
             f"front (north), phi random per seed, the ScanEagle-like UAV. " + header(gust, f"{gust.sizes['gust_length']} wavelengths")
             + f" (The code writing this section: {provenance.code_hash()[:12]}.)", ""]
    lines += benefit_lines(gust, "gust_length", lambda v: f"{v:g} ft")
    lines += descent_lines(gust)
    lines += ["### Turbulence: benefit against intensity, 2-D and 3-D", "",
              "`configs/turbulence.toml` (von Karman, isotropic: the vertical gusts have the sigma of the horizontal ones) "
              "with the strategies above. " + header(turb, f"{turb.sizes['intensity']} intensities"), ""]
    lines += benefit_lines(turb, "intensity", str)
    lines += glider_lines(glider)
    return lines


def main(argv=None):
    ap = parser(__doc__, "three_d")
    ap.add_argument("--sweeps-only", action="store_true", help="run the sweeps, write nothing")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    runs = {name: uavwind.open_sweep(out / name) if args.from_results else run(cfg, out / name, args.resume, over)
            for name, cfg, over in RUNS}
    if args.sweeps_only:
        return 0
    lines = section_lines(runs)
    write_section(Path(args.report), lines, SECTION, "## Health")
    print(f"wrote the {SECTION[3:]} section of {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
