"""Does float32 change the benefit curves of configs/quick.toml by more than 0.05 points?

    python benchmarks/float32_check.py

Runs quick.toml in float64 and float32 and prints the largest difference of the mean
benefit (percentage points, per strategy and frequency, both measures) and the timing.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

import uavwind
from uavwind.results import metrics

QUICK = Path(__file__).resolve().parent.parent / "configs" / "quick.toml"


def main():
    uavwind.setup()
    out = {}
    curves = {}
    for dtype in ("float64", "float32"):
        start = time.perf_counter()
        ds = uavwind.sweep(QUICK, {"simulation.dtype": dtype}, progress="quiet")
        out[f"wall_s_{dtype}"] = time.perf_counter() - start
        curves[dtype] = {m: metrics.seed_statistics(metrics.benefit(ds, m))["mean"].values for m in metrics.MEASURES}
    for m in metrics.MEASURES:
        out[f"max_abs_diff_points_{m}"] = float(100 * np.nanmax(np.abs(curves["float32"][m] - curves["float64"][m])))
    out["within_0.05_points"] = all(out[f"max_abs_diff_points_{m}"] <= 0.05 for m in metrics.MEASURES)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
