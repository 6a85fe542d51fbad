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

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

import uavwind
from uavwind import metrics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realistic_wind import ci, code_hash_of, pct, run, write_section  # noqa: E402

HERE = Path(__file__).resolve().parent
SECTION = "## 3-D"
STRATEGIES = ["reference", "airspeed+heading", "exact", "airspeed+heading+gamma", "safeguarded_3d", "exact_3d"]
TURBULENCE_3D = {"sweep.strategies": STRATEGIES, "sweep.seeds": 4, "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 45.0}}
ZHAO_BETA = 0.0636  # 1/s: the offline optimum's minimum linear shear for an energy-neutral cycle (Zhao 2004)
RUNS = (("vertical_gust", "vertical_gust.toml", None), ("turbulence_3d", "turbulence.toml", TURBULENCE_3D),
        ("glider", "glider.toml", None))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "results" / "three_d"))
    ap.add_argument("--report", default=str(HERE / "REPORT.md"))
    ap.add_argument("--from-results", action="store_true", help="write the section from --out without simulating")
    ap.add_argument("--resume", action="store_true", help="finish the sweeps in --out; a sweep not started yet is started")
    ap.add_argument("--sweeps-only", action="store_true", help="run the sweeps, write nothing")
    args = ap.parse_args(argv)
    uavwind.setup()
    out = Path(args.out)
    runs = {name: uavwind.open_sweep(out / name) if args.from_results else run(cfg, out / name, args.resume, over)
            for name, cfg, over in RUNS}
    if args.sweeps_only:
        return 0
    lines = section_lines(runs)
    write_section(Path(args.report), lines)
    print(f"wrote the {SECTION[3:]} section of {args.report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
