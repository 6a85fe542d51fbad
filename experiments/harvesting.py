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

import uavwind

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realistic_wind import parser, run  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SECTION = "## Harvesting"
NEXT = "## Health"
GUST_RATES = {"aircraft.cl_rate_per_s": 5.5, "aircraft.bank_rate_deg_per_s": 70.0}  # configs/gust_soaring.toml
TRAIN = {"guidance.strategy": "gust_soaring", "simulation.duration_s": 120.0}
SCORE = {"simulation.duration_s": 1200.0, "sweep.seeds": 8}
MODERATE = {"wind.turbulence.intensity": "moderate", "sweep.axes": {}}
TURBULENCE = {**SCORE, "sweep.strategies": ["reference", "gust_soaring", "airspeed+heading", "exact"]}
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
LOOP = {"aircraft.weight_lb": 180.0, "aircraft.v_max_fts": 190.0, "aircraft.load_factor_max": 4.5,
        "optimal.nodes": 41}
FAST_TRACKING = {"tracking.k_psi": 10.0, "tracking.k_gamma": 10.0}
SHEARS = [0.04, 0.0636, 0.0681, 0.07, 0.075, 0.0795, 0.1, 0.2]
SOARING = {"simulation.duration_s": 1200.0, "sweep.seeds": 1, "sweep.strategies": ["reference", "dynamic_soaring"],
           "sweep.axes": {"wind.boundary_layer.shear_per_s": SHEARS}}
LIGHT_DRYDEN = {"wind.model": ["boundary_layer", "turbulence"], "wind.turbulence.spectrum": "dryden",
                "wind.turbulence.intensity": "light", "wind.turbulence.altitude_ft": 300.0, "sweep.seeds": 4,
                "sweep.axes": {"wind.boundary_layer.shear_per_s": [0.0681, 0.0795, 0.1, 0.2]}}
SOARING_CASES = (
    ("soaring_fast_autopilot", {**GUST_RATES, **FAST_TRACKING, **SOARING}),
    ("soaring_paper_autopilot", SOARING),
    ("soaring_fast_autopilot_light_dryden", {**GUST_RATES, **FAST_TRACKING, **SOARING, **LIGHT_DRYDEN}),
)
# (name, config, training overrides, scoring sweep's overrides)
CASES = (
    ("turbulence_gust_aircraft", "turbulence.toml", {**MODERATE, **GUST_RATES}, TURBULENCE),
    ("turbulence_paper_rates", "turbulence.toml", MODERATE, TURBULENCE),
    ("sinusoid_gust_aircraft", "paper.toml", {**TRAIN_SINUSOID, **GUST_RATES}, SINUSOID),
    ("sinusoid_paper_rates", "paper.toml", TRAIN_SINUSOID, SINUSOID),
    ("glider_gust_aircraft", "glider.toml", GUST_RATES, GLIDER),
    ("glider_paper_rates", "glider.toml", {}, GLIDER),
)


def tune_case(name, config, overrides, out: Path, resume: bool) -> dict:
    """The fit of one case (``out/tune.json`` and ``out/tuned.toml``; reused with ``resume``)."""
    record, tuned = out / "tune.json", out / "tuned.toml"
    if resume and record.exists() and tuned.exists():
        return json.loads(record.read_text())
    out.mkdir(parents=True, exist_ok=True)
    tuned.unlink(missing_ok=True)
    progress = lambda k, best: print(f"{name}: evaluation {k}, best {best:.6g}", flush=True) if k % 10 == 0 else None
    result = uavwind.tune(str(REPO / "configs" / config), {**overrides, **TRAIN}, out=tuned, progress=progress)
    data = result.to_dict()
    record.write_text(json.dumps(data, indent=2))
    return data


def loop(out: Path) -> Path:
    """The loop ``dynamic_soaring`` flies (``uavwind optimize``, once)."""
    where = out / "loops" / "glider_margin"
    if not (where / "optimum.json").exists():
        uavwind.optimize(str(REPO / "configs" / "zhao.toml"), LOOP, out=where)
    return where


def main(argv=None):
    ap = parser(__doc__, "harvesting")
    ap.add_argument("--only", action="append", help="run only this case (repeatable)")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    for name, config, overrides, score in CASES:
        if args.only and name not in args.only:
            continue
        if not args.from_results:
            fit = tune_case(name, config, overrides, out / name, args.resume)
            print(name, json.dumps(fit["gains"]), fit["test"], flush=True)
            run(str(out / name / "tuned.toml"), out / name / "sweep", args.resume, score)
    for name, overrides in SOARING_CASES:
        if args.only and name not in args.only:
            continue
        if not args.from_results:
            settings = {**overrides, "guidance.dynamic_soaring.loop": str(loop(out))}
            run("glider.toml", out / name, args.resume, settings)


if __name__ == "__main__":
    main()
