"""Every strategy in realistic wind: write the "Realistic wind" section of experiments/REPORT.md.

    python experiments/realistic_wind.py --resume          # both sweeps (turbulence: ~40 min here), then the section
    python experiments/realistic_wind.py --from-results    # the section from --out, no simulation

Sweeps ``configs/turbulence.toml`` (von Karman turbulence of MIL-F-8785C / MIL-HDBK-1797 at
the three intensities) and ``configs/shear_layer.toml`` (the linear shear layer of dynamic
soaring, beta from 0 to 0.1 1/s), then writes the benefit of every strategy against
intensity and shear, both measures, with 95 % intervals over seeds, into the report's
"Realistic wind" section (replacing it; the rest of the report is kept, and
``reproduce_paper.py`` keeps this section when it rewrites the others).  The statements
are made from the numbers; nothing here is tuned.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import uavwind
from uavwind.model.aircraft import v_ref
from uavwind.results import metrics, plots, provenance, store
from uavwind.results.variables import key_metadata
from uavwind.montecarlo import grid
from uavwind.wind import turbulence as T

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SECTION = "## Realistic wind"
NEXT = "## Health"
MEASURES = (("mean_power", "paper's measure (mean power)"), ("energy_corrected_power", "energy-corrected mean power"))


def pct(x):
    return f"{100 * x:+.2f} %"


def ci(row):
    return f"{pct(float(row['mean']))} [{pct(float(row['ci_low']))}, {pct(float(row['ci_high']))}]"


def width(row):
    return 100 * (float(row["ci_high"]) - float(row["ci_low"]))


# The same flights with waves down to 10 ft (the main grid's band stops at 80 ft), at one intensity.
SHORT_WAVES = {"wind.turbulence.min_wavelength_ft": 10.0, "sweep.axes": {"wind.turbulence.intensity": ["moderate"]},
               "sweep.seeds": 8}


def run(config: str, out: Path, resume: bool, overrides=None):
    """The sweep of ``config`` in ``out``: with ``resume``, a finished one is opened as it is
    (whatever code wrote it: ``--resume`` would refuse a changed code even with nothing left
    to compute), an unfinished one finished and a missing one started."""
    path = REPO / "configs" / config
    manifest = out / "manifest.json"
    if resume and manifest.exists():
        cfg = uavwind.config.load(path, overrides or {})
        written = json.loads(manifest.read_text())
        same = written.get("config_hash") == provenance.config_hash(cfg.to_dict())
        if same and len(written.get("chunks", {})) == len(grid.plan(cfg).chunks):
            return uavwind.open_sweep(out)
    exists = manifest.exists()
    uavwind.sweep(path, overrides or {}, out=out, resume=resume and exists, overwrite=not (resume and exists))
    return uavwind.open_sweep(out)  # as --from-results reads it (the section names the manifest's code hash)


def code_hash_of(ds) -> str:
    """The code hash the manifest beside a sweep's results.zarr records (the code that ran it)."""
    return json.loads((Path(ds.encoding["source"]).parent / store.MANIFEST).read_text())["code_hash"]


def turbulence_lines(ds) -> list[str]:
    names = [s for s in ds["strategy"].values if s != "reference"]
    levels = [str(v) for v in ds["intensity"].values]
    cfg = ds.uavwind.config  # the sweep's own resolved config, not today's file
    t = cfg["wind.turbulence"]
    prob = uavwind.problem(cfg)
    scales = prob.scales
    sigmas = [float(scales.to_fts(uavwind.problem(cfg, {"wind.turbulence.intensity": lv}).model.wind.sigma)) for lv in levels]
    length = float(scales.to_feet(prob.model.wind.length_scale))
    resolved = T.resolved_fraction(prob.model.wind)
    lines = ["### Turbulence: benefit against intensity", "",
             f"`configs/turbulence.toml`: {t['spectrum']} turbulence, {t['modes']} random Fourier modes over wavelengths "
             f"{t['min_wavelength_ft']:g} to {t['max_wavelength_ft']:g} ft ({100 * resolved:.1f} % of the variance), carried with a {t['mean_speed_fts']:g} ft/s mean "
             f"wind; the standard's sigma and L at the density altitude {cfg['atmosphere']['altitude_ft']:g} ft: "
             + ", ".join(f"{lv} sigma = {s:.1f} ft/s" for lv, s in zip(levels, sigmas)) + f", L = {length:.0f} ft. "
             f"Grid {ds.sizes['strategy']} strategies x {len(levels)} intensities x {ds.sizes['seed']} seeds x "
             f"{ds.sizes['heading']} headings, {cfg['simulation']['duration_s']:g} s flights at "
             f"{1 / cfg['simulation']['dt_s']:g} Hz; wall time {ds.attrs['wall_time_s']:.0f} s on {ds.attrs.get('devices', '?')} "
             f"CPU devices (shared with other work); versions {ds.attrs['versions']}; code hash "
             f"{code_hash_of(ds)[:12]} (the code writing this section: {provenance.code_hash()[:12]}).", ""]
    stats = {m: metrics.seed_statistics(metrics.benefit(ds, m)) for m, _ in MEASURES}
    for measure, title in MEASURES:
        st = stats[measure]
        lines += [f"Benefit, {title} (mean over seeds [95 % interval]; interval width in points):", "",
                  "| strategy | " + " | ".join(levels) + " |", "| --- |" + " --- |" * len(levels)]
        for s in names:
            cells = [f"{ci(st.sel(strategy=s, intensity=lv))} ({width(st.sel(strategy=s, intensity=lv)):.2f})" for lv in levels]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("")
    # Statements from the numbers (energy-corrected: the flights' altitude changes are large here).
    st = stats["energy_corrected_power"]
    mean = {(s, lv): float(st["mean"].sel(strategy=s, intensity=lv)) for s in names for lv in levels}
    hi = {(s, lv): float(st["ci_high"].sel(strategy=s, intensity=lv)) for s in names for lv in levels}
    lo = {(s, lv): float(st["ci_low"].sel(strategy=s, intensity=lv)) for s in names for lv in levels}
    wid = {(s, lv): width(st.sel(strategy=s, intensity=lv)) for s in names for lv in levels}
    gains = [(s, lv) for (s, lv) in mean if lo[s, lv] > 0]
    losses = [(s, lv) for (s, lv) in mean if hi[s, lv] < 0]
    best = {lv: max(names, key=lambda s: mean[s, lv]) for lv in levels}
    # The share of the gradient's variance (2 int k^2 E dk, isotropic) in waves shorter than one update's flight.
    spec = prob.model.wind
    reach = float(scales.to_fts(v_ref(prob.model.aircraft))) * cfg["guidance"]["update_s"]
    k = np.geomspace(float(spec.shell_edges[0]), float(spec.shell_edges[-1]), 20001)
    g = k**3 * T.energy_spectrum(k, float(spec.sigma), float(spec.length_scale), float(spec.dryden))  # k^2 E per ln k
    cut = k > 2 * np.pi / scales.length(reach)
    short = float(np.trapezoid(g[cut], np.log(k[cut])) / np.trapezoid(g, np.log(k)))
    ref_alt = ds["final_altitude_ft"].sel(strategy="reference")
    drift = {lv: float(np.sqrt((ref_alt.sel(intensity=lv) ** 2).mean())) for lv in levels}
    outside = metrics.outside_envelope(ds)
    band = (ds["altitude_band_fraction"] > 0)
    seeds = ds.sizes["seed"]
    flights = ds.sizes["strategy"] * seeds * ds.sizes["heading"]
    def overlapping(lv):
        return [f"{x} and {y}" for i, x in enumerate(names) for y in names[i + 1:]
                if lo[x, lv] <= hi[y, lv] and lo[y, lv] <= hi[x, lv]]

    if not gains and len(losses) == len(mean):
        verdict = "every strategy loses significantly at every intensity (no interval reaches zero)"
    else:
        verdict = ("significant gains: " + (", ".join(f"{s} at {lv} ({pct(mean[s, lv])})" for s, lv in gains) or "none")
                   + "; significant losses: " + (", ".join(f"{s} at {lv} ({pct(mean[s, lv])})" for s, lv in losses) or "none"))
    lines += [
        f"* Energy-corrected, {verdict}. Best strategy per intensity: "
        + ", ".join(f"{lv} {best[lv]} ({pct(mean[best[lv], lv])})" for lv in levels) + ".",
        "* Interval widths (energy-corrected) under 1 point: "
        + "; ".join(f"{lv}: " + (", ".join(s for s in names if wid[s, lv] < 1.0) or "none") for lv in levels)
        + ". Widest per intensity: " + ", ".join(f"{lv} {max(wid[s, lv] for s in names):.1f}" for lv in levels)
        + f" points; at this per-seed scatter a 1-point interval takes about {seeds} x width^2 seeds. "
        + "Strategies whose intervals overlap (not told apart by this grid): "
        + "; ".join(f"{lv}: " + (", ".join(overlapping(lv)) or "none") for lv in levels) + ".",
        "* Why, as far as the numbers say: the guidance samples the wind's gradient at one point every "
        f"{cfg['guidance']['update_s']:g} s and holds it for the next interval ({reach:.0f} ft of flight at V_ref). "
        f"In this spectrum {100 * short:.0f} % of the gradient's variance is in waves shorter than that "
        "(the gradient spectrum k^2 E(k) grows toward the shortest resolved wave), so the held gradient "
        "describes little of what the aircraft meets next: the main section's finding at short sinusoid "
        "wavelengths, here at every intensity.",
        "* Altitude: no strategy here commands the flight path, and the vertical gusts carry the aircraft up and "
        "down with the air (h' = V sin gamma + W_h): the reference's flights end "
        + " / ".join(f"{drift[lv]:.0f}" for lv in levels) + " ft (rms) from their start altitude at "
        + " / ".join(levels) + ". The paper's measure credits altitude lost as a saving and charges altitude gained; only the "
        "energy-corrected measure, which closes the energy balance, compares the strategies fairly.",
        f"* Envelope: flights outside it (counted per flight; mostly the altitude band of "
        f"{cfg['simulation']['envelope_altitude_ft']:g} ft, which the drift above exceeds): "
        + ", ".join(f"{lv} {int(outside.sel(intensity=lv).sum())} of {flights}" for lv in levels)
        + f"; beyond the altitude band {int(band.sum())} of {band.size}. Non-finite flights: "
        f"{int((ds['nonfinite_steps'] > 0).sum())}."
        + "".join(f" At {lv} every flight leaves the envelope: its numbers describe an aircraft that cannot hold "
                  "its envelope in that turbulence (sigma against V_ref), not a choice of guidance."
                  for lv in levels if int(outside.sel(intensity=lv).sum()) == flights),
        "", "![benefit vs intensity](figures/benefit_vs_intensity.png)", ""]
    return lines


def short_wave_lines(main, short) -> list[str]:
    """The benefit at one intensity with the band down to 10 ft beside the main grid's."""
    level = str(short["intensity"].values[0])
    names = [s for s in main["strategy"].values if s != "reference"]
    lam = (main.uavwind.config["wind.turbulence"]["min_wavelength_ft"], short.uavwind.config["wind.turbulence"]["min_wavelength_ft"])
    st = {which: {m: metrics.seed_statistics(metrics.benefit(ds.sel(intensity=[level]), m)).isel(intensity=0)
                  for m, _ in MEASURES} for which, ds in (("main", main), ("short", short))}
    lines = [f"Sensitivity to the band: {level} turbulence with waves down to {lam[1]:g} ft ({short.sizes['seed']} seeds) "
             f"beside the main grid's {lam[0]:g} ft ({main.sizes['seed']} seeds), energy-corrected / paper's measure:", "",
             f"| strategy | from {lam[0]:g} ft, energy-corrected | from {lam[1]:g} ft, energy-corrected | "
             f"from {lam[0]:g} ft, paper's | from {lam[1]:g} ft, paper's |", "| --- | --- | --- | --- | --- |"]
    for s in names:
        cells = [ci(st[w][m].sel(strategy=s)) for m in ("energy_corrected_power", "mean_power") for w in ("main", "short")]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    e = {w: {s: float(st[w]["energy_corrected_power"]["mean"].sel(strategy=s)) for s in names} for w in st}
    worse = [s for s in names if e["short"][s] < e["main"][s]]
    lines += ["", f"* With the shorter waves (steeper gradients, the same variance to within a few per cent) "
              f"{len(worse)} of {len(names)} strategies do worse energy-corrected"
              + (f" ({', '.join(worse)})" if worse else "") + ".", ""]
    return lines


def shear_lines(ds) -> list[str]:
    names = [s for s in ds["strategy"].values if s != "reference"]
    betas = ds["shear"].values
    lines = ["### Shear layer: benefit against shear", "",
             f"`configs/shear_layer.toml`: the linear shear layer W_x = beta z of dynamic soaring (z the height above "
             f"ground, {ds.uavwind.config['wind.boundary_layer']['height_ft']:g} ft at the start), sea-level air, "
             f"beta from {betas[0]:g} to {betas[-1]:g} 1/s, {ds.sizes['heading']} headings, one seed (a deterministic "
             "field). Benefit over the headings, paper's measure / energy-corrected:", "",
             "| beta [1/s] | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names)]
    ben = {m: metrics.benefit(ds, m).isel(seed=0) for m, _ in MEASURES}
    for b in betas:
        cells = [f"{pct(float(ben['mean_power'].sel(strategy=s, shear=b)))} / "
                 f"{pct(float(ben['energy_corrected_power'].sel(strategy=s, shear=b)))}" for s in names]
        lines.append(f"| {b:g} | " + " | ".join(cells) + " |")
    largest = max(abs(float(ben[m].sel(strategy=names).max())) for m in ben)
    largest = max(largest, max(abs(float(ben[m].sel(strategy=names).min())) for m in ben))
    alt = float(np.abs(ds["final_altitude_ft"]).max())
    lines += ["", f"* The largest |benefit| of any strategy at any shear is {100 * largest:.2g} %, and no flight ends more "
              f"than {alt:.2g} ft from its start altitude."
              + (" A shear layer's only gradient is dW/dh, and every strategy here commands level flight (gamma = 0) "
                 "and projects the power with the horizontal gradients only, so none harvests it: dynamic soaring "
                 "needs the flight-path channel (the 3-D guidance issue)." if largest < 1e-3 else
                 " Some strategy changes the power by 0.1 % or more: see the table."), ""]
    return lines


def write_section(report: Path, lines: list[str], head: str = SECTION, before: str = NEXT):
    """Replace the report's section ``head`` with ``lines`` (or insert it before ``before``)."""
    text = report.read_text() if report.exists() else ""
    section = "\n".join(lines) + "\n"
    start = text.find(head)
    end = text.find(before)
    if start >= 0:
        stop = text.find("\n## ", start + len(head))
        text = text[:start] + section + (text[stop + 1:] if stop >= 0 else "")
    elif end >= 0:
        text = text[:end] + section + text[end:]
    else:
        text = text + "\n" + section
    report.write_text(text)


def parser(doc: str, results: str) -> argparse.ArgumentParser:
    """The options of a script that sweeps into ``experiments/results/RESULTS`` and writes a report section."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "results" / results))
    ap.add_argument("--report", default=str(HERE / "REPORT.md"))
    ap.add_argument("--from-results", action="store_true", help="write the section from --out without simulating")
    ap.add_argument("--resume", action="store_true", help="finish the sweeps in --out; a sweep not started yet is started")
    return ap


def main(argv=None):
    args = parser(__doc__, "realistic").parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    runs = {}
    for name, cfg, over in (("turbulence", "turbulence.toml", None), ("turbulence_short_waves", "turbulence.toml", SHORT_WAVES),
                            ("shear_layer", "shear_layer.toml", None)):
        runs[name] = uavwind.open_sweep(out / name) if args.from_results else run(cfg, out / name, args.resume, over)
    turb = runs["turbulence"]
    # The coordinate's description by today's code (a sweep stores the one of its own day).
    long_name, units = key_metadata("wind.turbulence.intensity")
    turb["intensity"].attrs.update(long_name=long_name, units=units)
    figs = Path(args.report).parent / "figures"
    figs.mkdir(exist_ok=True)
    fig = plots.benefit_plot(turb)
    fig.savefig(figs / "benefit_vs_intensity.png", dpi=110)
    plt.close(fig)
    lines = [SECTION, "",
             "The paper's strategies in the wind of the flight-simulation standards and of dynamic soaring (issue #13). "
             "Benefits against the reference flown through the same wind, mean over seeds with 95 % Student-t "
             "intervals, both measures as above.", ""]
    lines += turbulence_lines(turb) + short_wave_lines(turb, runs["turbulence_short_waves"]) + shear_lines(runs["shear_layer"])
    write_section(Path(args.report), lines)
    print(f"wrote the {SECTION[3:]} section of {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
