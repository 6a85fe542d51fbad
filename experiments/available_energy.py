"""The energy a wind field offers, and how much of it the strategies capture: write the
"Available energy" section of experiments/REPORT.md (issue #27, item 6).

    python experiments/available_energy.py --resume              # the sweeps (about an hour here), then the section
    python experiments/available_energy.py --resume --only glider  # one sweep (run several side by side)
    python experiments/available_energy.py --from-results        # the section from --out, no simulation

Each sweep flies the strategies and computes the optimum (``[bound]``: ``optimal.bound``,
the whole flight as one transcription, four initial guesses) at every grid point, from the
same initial state in the same wind: the paper's sinusoidal family at five frequencies, the
sinusoidal vertical gust at three wavelengths, the linear shear layer with Zhao's glider,
and MIL-spec turbulence (light, moderate).  Flights are 120 s (turbulence 60 s), shorter
than the other sections' 1200 s: the optimum of a whole flight is one NLP whose mesh must
resolve the wind, and its cost grows with the flight.  The optimum is a local optimum (the
best of its starts), so a strategy can beat it: where one does, the table says so.  The
statements are made from the numbers; nothing here is tuned.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import uavwind
from uavwind import optimal
from uavwind.optimal import bound, problems
from uavwind.results import metrics, plots

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realistic_wind import code_hash_of, parser, run, write_section  # noqa: E402

HERE = Path(__file__).resolve().parent
SECTION = "## Available energy"
NEXT = "## Health"
SHORT = {"simulation.duration_s": 120.0, "bound.seeds": 4}
EVERY_90 = {"start": 0.0, "stop": 360.0, "step": 90.0}
RUNS = (
    ("sinusoid", "paper.toml", {
        **SHORT, "sweep.strategies": ["reference", "airspeed+heading", "exact", "horizon", "clairvoyant"],
        "sweep.headings_deg": EVERY_90, "sweep.seeds": 4,
        "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": [1e-4, 3e-4, 1e-3, 3e-3, 1e-2]},
        "optimal.altitude_band_ft": [-100.0, 100.0]}),
    ("vertical_gust", "vertical_gust.toml", {
        **SHORT, "sweep.strategies": ["reference", "exact", "exact_3d", "horizon_3d", "clairvoyant_3d"],
        "sweep.headings_deg": EVERY_90, "sweep.axes": {"wind.gust.length_ft": [1000.0, 3000.0, 10000.0]},
        "guidance.altitude_band_ft": [-100.0, 100.0], "optimal.altitude_band_ft": [-100.0, 100.0]}),
    # The minimum-sink glide loses 364 ft in 120 s: a band floored 400 ft below the start
    # (300 ft into the linear layer's continuation below its ground, as in the 3-D section)
    # keeps that flight, the reference's and the optimum's first guess, feasible.  (Floored
    # at the ground, -90 ft, the optimum was infeasible from every glide guess below 0.2 1/s.)
    ("glider", "glider.toml", {
        **SHORT, "bound.seeds": 1, "sweep.strategies": ["reference", "exact_3d", "horizon_3d", "clairvoyant_3d"],
        "sweep.headings_deg": EVERY_90, "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.0, 0.04, 0.0636, 0.1, 0.2]},
        "guidance.altitude_band_ft": [-400.0, 500.0], "optimal.altitude_band_ft": [-400.0, 500.0],
        "bound.node_spacing_s": 0.75}),
    # Waves down to 80 ft pass in about a second: a finer mesh, a shorter flight, two starts.
    ("turbulence", "turbulence.toml", {
        "simulation.duration_s": 60.0, "bound.seeds": 4, "sweep.seeds": 4,
        "sweep.strategies": ["reference", "airspeed", "airspeed+heading", "horizon", "clairvoyant"],
        "sweep.headings_deg": [0.0, 180.0], "sweep.axes": {"wind.turbulence.intensity": ["light", "moderate"]},
        "optimal.altitude_band_ft": [-300.0, 300.0], "bound.node_spacing_s": 0.5, "bound.starts_deg": [0.0, 90.0]}),
)
TITLES = {"sinusoid": "The paper's sinusoidal family", "vertical_gust": "Sinusoidal vertical gust",
          "glider": "Shear layer: Zhao's glider", "turbulence": "Turbulence (von Karman, MIL-spec)"}
BOUNDS = ("clairvoyant", "clairvoyant_3d")  # planners flown in the true field: not real-time
NOTES = {
    "glider": "The altitude band is floored 400 ft below the start, 300 ft into the linear layer's continuation below "
              "its ground (the minimum-sink glide loses 364 ft in 120 s); a first run floored at the ground (-90 ft) "
              "left the optimum infeasible from every glide guess at 0 to 0.1 1/s (the glide leaves the band; "
              "0.2 1/s: +4.17 ft/s).  V_max is glider.toml's 200 ft/s, under which Zhao's least shear of an "
              "energy-neutral loop is 0.065465 1/s (docs/optimal.md); an energy-neutral flight has benefit "
              "100 %.",
    "vertical_gust": "The wavelengths of 100 and 300 ft of the 3-D section (1 to 4 s of flight) are left out: the "
                     "mesh (nodes 1.5 s apart) does not resolve them.",
    "turbulence": "The mesh's points are 0.25 s apart (nodes 0.5 s, and their midpoints), about 19 ft of flight: four "
                  "to the field's shortest wave (80 ft); the replay check below says how well that resolves it.",
}


def ci(mean, low, high) -> str:
    if not np.isfinite(mean):
        return "-"
    return f"{mean:+.2f} % [{low:+.2f}, {high:+.2f}]" if np.isfinite(low) else f"{mean:+.2f} %"


def section_lines(name: str, ds) -> list[str]:
    """The table of one sweep: per axis value, the optimum's energy-corrected benefit, the
    best real-time strategy's and the clairvoyant's, and the fractions they capture."""
    cfg = ds.uavwind.config
    axis = plots.grid_axes(ds)[0]
    measure, reference = "energy_corrected_power", "in_wind"
    table = metrics.summary_table(ds)
    table = table[(table.measure == measure) & (table.reference == reference)]
    column = "frequency_rad_per_ft" if axis == "frequency" else axis
    strategies = [s for s in ds["strategy"].values if s != "reference"]
    realtime = [s for s in strategies if s not in BOUNDS]
    clair = next((s for s in strategies if s in BOUNDS), None)
    b = cfg["bound"]
    converged = int((ds["optimum_converged"] == 1).sum())
    computed = int((ds["optimum_converged"] >= 0).sum())
    lines = [f"### {TITLES[name]}", "",
             f"`configs/{dict((r[0], r[1]) for r in RUNS)[name]}` with the overrides of its entry in "
             f"`experiments/available_energy.py`: grid {ds.sizes['strategy']} "
             f"strategies x {ds.sizes[axis]} values of {axis} x {ds.sizes['seed']} seeds x {ds.sizes['heading']} headings, "
             f"{cfg['simulation']['duration_s']:g} s flights at {1 / cfg['simulation']['dt_s']:g} Hz; the optimum at every "
             f"grid point ({computed}; converged {converged}), mesh nodes {b['node_spacing_s']:g} s apart "
             f"({cfg['optimal']['method']}), {len(b['starts_deg'])} starts (the closed loop turned by "
             f"{', '.join(f'{x:g}' for x in b['starts_deg'])} deg), terminal {cfg['optimal']['terminal']!r}, altitude "
             f"band {cfg['optimal']['altitude_band_ft']} ft; wall time {ds.attrs['wall_time_s']:.0f} s on "
             f"{ds.attrs.get('devices', '?')} CPU devices (shared); code hash {code_hash_of(ds)[:12]}.", "",
             *([NOTES[name], ""] if name in NOTES else []),
             "Energy-corrected benefit against the reference in the same wind, mean over seeds [95 % interval]; "
             "fraction: of the optimum's benefit, per seed, then averaged:", "",
             f"| {axis} | optimum | best real-time | its fraction | " + (f"{clair} | its fraction |" if clair else ""),
             "| --- | --- | --- | --- |" + (" --- | --- |" if clair else "")]
    beaten, summary = [], {"optimum": [], "real": [], "clair": []}
    for value in ds[axis].values:
        rows = table[table[column] == value]
        opt = rows[rows.strategy == metrics.OPTIMUM_ROW].iloc[0]
        real = rows[rows.strategy.isin(realtime)]
        best = real.loc[real.benefit_pct.idxmax()]
        cells = [f"{value:g}" if isinstance(value, float) else str(value),
                 ci(opt.benefit_pct, opt.ci_low_pct, opt.ci_high_pct),
                 f"{best.strategy}: " + ci(best.benefit_pct, best.ci_low_pct, best.ci_high_pct),
                 ci(best.captured_pct, best.captured_ci_low_pct, best.captured_ci_high_pct)]
        if clair:
            c = rows[rows.strategy == clair].iloc[0]
            cells += [ci(c.benefit_pct, c.ci_low_pct, c.ci_high_pct), ci(c.captured_pct, c.captured_ci_low_pct,
                                                                         c.captured_ci_high_pct)]
        lines.append("| " + " | ".join(cells) + " |")
        label = f"{value:g}" if isinstance(value, float) else str(value)
        # Significant: its interval above zero (one seed, a deterministic field: its mean above zero).
        summary["optimum"].append(((opt.ci_low_pct if opt.n_seeds > 1 else opt.benefit_pct) > 0, label))
        summary["real"].append((best.captured_pct, best.strategy, label))
        if clair:
            summary["clair"].append((rows[rows.strategy == clair].iloc[0].captured_pct, clair, label))
        for _, r in rows[rows.strategy.isin(strategies)].iterrows():
            if np.isfinite(r.captured_pct) and r.captured_pct > 100:
                beaten.append(f"{r.strategy} at {value:g} ({r.captured_pct:.1f} %)")
    significant = [label for ok, label in summary["optimum"] if ok]
    lines += ["", f"* The optimum gains {'significantly (interval above zero)' if ds.sizes['seed'] > 1 else '(one seed)'} "
              f"at {len(significant)} of {ds.sizes[axis]} values ({', '.join(significant) or 'none'})."]
    for key, what in (("real", "the best real-time strategy"), ("clair", "the clairvoyant planner")):
        finite = [x for x in summary[key] if np.isfinite(x[0])]
        if finite:
            top = max(finite, key=lambda x: x[0])
            lines.append(f"* Largest fraction captured by {what}: {top[0]:+.1f} % ({top[1]} at {top[2]}); "
                         f"smallest {min(x[0] for x in finite):+.1f} %.")
    # Per flight: how often a strategy's flight beat the optimum of its own start.
    per_flight = ds[measure].sel(strategy=strategies) < ds[metrics.OPTIMUM[measure]]
    lines += [f"* Flights whose energy-corrected power is below the optimum of their own start: "
              f"{int(per_flight.sum())} of {int(np.isfinite(ds[metrics.OPTIMUM[measure]]).sum()) * len(strategies)}"
              + (f"; strategies above 100 % of the optimum's benefit: {', '.join(beaten)}" if beaten else "") + "."]
    if metrics.unpowered(ds):
        rate = ds["optimum_energy_rate_fts"].mean(("seed", "heading"))
        ref = ds["energy_rate_fts"].sel(strategy="reference").mean(("seed", "heading"))
        lines.append("* Energy-height rate [ft/s], optimum / reference (mean over headings): " + ", ".join(
            f"{v:g}: {float(rate.sel({axis: v})):+.2f} / {float(ref.sel({axis: v})):+.2f}" for v in ds[axis].values)
            + " (an energy-neutral flight: 0; benefit 100 %).")
        top = float(np.max(cfg["optimal"]["altitude_band_ft"]))
        at_top = float(ds["optimum_energy_rate_fts"].max()) * cfg["simulation"]["duration_s"]
        lines.append(f"* The largest gain, {float(ds['optimum_energy_rate_fts'].max()):+.2f} ft/s, is {at_top:.0f} ft of "
                     f"energy height over the flight, against the band's top {top:g} ft above the start (a flight "
                     "ending at its initial airspeed keeps its gain as height): where it is reached, the band, not the "
                     "wind, bounds the optimum.")
    return lines + [""], summary


def replay_check(name: str, ds, value) -> dict:
    """The optimum of one grid point (seed 0, the first heading, axis value ``value``) solved
    again from its best start and its controls flown open loop by the flights' RK4 at 50 Hz
    (``optimal.replay``): the replay's energy-corrected power against the optimum's, and
    how far the replay strays (open-loop flight drifts: an upper bound on the mesh's error)."""
    cfg = ds.uavwind.config
    axis_key = next(iter(cfg["sweep"]["axes"]))
    prob = uavwind.problem(cfg, {axis_key: value, "simulation.heading_deg": float(ds["heading"].values[0])})
    window, _, nodes = bound.windows_of(prob)
    state = problems.initial_state(prob)
    best = None
    for offset in cfg["bound"]["starts_deg"]:
        guess = bound.steady_guess(prob, 0, state, 0.0, window, nodes, prob.scales.angle(offset))
        tp = problems.window_energy(prob, 0, state=state, window=window, guess=guess, nodes=nodes)
        solution = optimal.solve(tp.nlp, tp.z0, tp.lbz, tp.ubz, tp.lbg, tp.ubg, tp.parameters)
        if solution.success and (best is None or solution.objective < best[1].objective):
            best = (tp, solution)
    tp, solution = best
    flown = optimal.replay(tp, solution.z, prob.scales.time(cfg["simulation"]["dt_s"]))
    t, v, gamma, power = flown.times, flown.states[:, 3], flown.states[:, 5], flown.controls[:, 0]
    mean = lambda y: np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / t[-1]
    replayed = mean(power) - mean(v * np.sin(gamma)) - 0.5 * (v[-1] ** 2 - v[0] ** 2) / t[-1]  # flight.py's measure
    s, _, g = tp.transcription.unpack(solution.z)
    at = tp.transcription.times(g[0])
    strayed = np.abs(np.stack([np.interp(at, t, flown.states[:, i]) for i in range(6)], axis=1) - s)
    return {"value": value, "optimum": solution.objective, "replay": float(replayed),
            "feet": float(prob.scales.to_feet(strayed[:, :3].max()))}


def main(argv=None):
    ap = parser(__doc__, "available_energy")
    ap.add_argument("--only", choices=[r[0] for r in RUNS], help="run one sweep, write no section")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    runs = {}
    for name, config, over in RUNS:
        if args.only and name != args.only:
            continue
        runs[name] = uavwind.open_sweep(out / name) if args.from_results else run(config, out / name, args.resume, over)
    if args.only:
        return 0
    figs = Path(args.report).parent / "figures"
    figs.mkdir(exist_ok=True)
    fig = plots.benefit_plot(runs["sinusoid"])
    fig.savefig(figs / "available_energy_sinusoid.png", dpi=110)
    plt.close(fig)
    lines = [SECTION, "",
             "How much energy the wind offers a flight, and how much of it the strategies take (issue #27): the optimum "
             "(`[bound]`, `uavwind/optimal/bound.py`) is the least energy-corrected power of any flight of the same "
             "point mass from the same initial state in the same wind realization, over the whole flight, ending in "
             "its initial airspeed and flight path, within the aircraft's bounds (C_L, bank, power, V_max, load "
             "factor) and an altitude band, with no actuator rate limits; IPOPT's local optimum, the best of several "
             "initial guesses (the reference's own closed-loop flight first).", ""]
    checks, body, gains, captured = [], [], 0, []
    for name, _, _ in RUNS:
        part, summary = section_lines(name, runs[name])
        body += part
        gains += sum(ok for ok, _ in summary["optimum"])
        captured += [x[0] for x in summary["real"] if np.isfinite(x[0])]
        total = sum(len(runs[n][plots.grid_axes(runs[n])[0]]) for n, _, _ in RUNS)
        axis = plots.grid_axes(runs[name])[0]
        for value in (runs[name][axis].values[0], runs[name][axis].values[-1]):
            r = replay_check(name, runs[name], value.item() if hasattr(value, "item") else value)
            swept = float(runs[name]["optimum_energy_corrected_power"].sel({axis: value}).isel(seed=0, heading=0))
            checks.append(f"{name} at {r['value']}: {r['optimum']:.6f} / {r['replay']:.6f} "
                          f"({100 * (r['replay'] / r['optimum'] - 1):+.2f} %, strays up to {r['feet']:.0f} ft; "
                          f"the sweep's optimum there {swept:.6f})")
    lines += [f"The optimum gains significantly at {gains} of the {total} swept values; the best real-time "
              f"strategy's fraction of it is at most {max(captured):+.1f} % (the median over the values "
              f"{np.median(captured):+.1f} %)." + (
                  "  So the energy is there and the strategies miss most of it: the negative energy-corrected numbers "
                  "of the sections above are the strategies', not the wind's." if gains > total / 2 and
                  np.median(captured) < 50 else ""), ""]
    lines += body
    lines += ["### The mesh, checked by replay", "",
              "The optimum of seed 0 at the first heading, at the first and last value of each sweep, solved again "
              "and its controls flown open loop by the flights' RK4 at 50 Hz (`optimal.replay`): energy-corrected "
              "power, optimum / replay (the replay's departure from the optimum's points grows along the flight, as "
              "open-loop flight does):", ""] + [f"* {c}" for c in checks] + [""]
    lines += ["![available energy, sinusoid](figures/available_energy_sinusoid.png)", ""]
    write_section(Path(args.report), lines, SECTION, NEXT)
    print(f"wrote the {SECTION[3:]} section of {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
