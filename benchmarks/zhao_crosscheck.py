"""Zhao's least-shear loop solved by uavwind and by a published open implementation, yapss's
``dynamic_soaring`` example (yapss 0.2.3, pseudospectral, IPOPT), on the same constants.

    python -m venv .venv-yapss && .venv-yapss/bin/pip install -e . yapss
    .venv-yapss/bin/python benchmarks/zhao_crosscheck.py [--nodes 81]

yapss pins casadi <= 3.7.2, so it gets its own environment (uavwind needs casadi >= 3.6).
The example's constants are g = 32.2 ft/s^2 and rho = 0.002378 slug/ft^3; uavwind's are
g = 32.174 (NOTES 1) and the ISA sea-level density.  The example is solved twice: as
published (beta* = 0.06359 1/s) and with uavwind's g, density and mass m = W / g, which is
the problem ``configs/zhao.toml`` states; the two implementations must agree on that one.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from uavwind import api
from uavwind.model.normalization import GRAVITY_FTS2, isa_density


def yapss_loop(g0=None, rho0=None, mass=None):
    from yapss.examples.dynamic_soaring import setup

    ocp = setup()
    ocp.ipopt_options.print_level = 0
    aux = ocp.auxdata
    if g0 is not None:
        aux.g0, aux.rho0, aux.m = g0, rho0, mass
    start = time.perf_counter()
    solution = ocp.solve()
    wall = time.perf_counter() - start
    t = np.asarray(solution.phase[0].time)
    return {"shear_per_s": float(solution.parameter[0]), "loop_time_s": float(t[-1] - t[0]), "wall_s": wall,
            "g": aux.g0, "rho": aux.rho0, "mass_slug": aux.m}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--nodes", type=int, default=81)
    args = parser.parse_args()
    start = time.perf_counter()
    ours = api.optimize("configs/zhao.toml", {"optimal.nodes": args.nodes})
    weight = ours.config["aircraft"]["weight_lb"]
    out = {
        "uavwind": {"shear_per_s": ours.shear_per_s, "loop_time_s": ours.loop_time_s, "status": ours.status,
                    "nodes": args.nodes, "wall_s": time.perf_counter() - start},
        "yapss_published_constants": yapss_loop(),
        "yapss_uavwind_constants": yapss_loop(GRAVITY_FTS2, isa_density(0.0), weight / GRAVITY_FTS2),
    }
    same = out["yapss_uavwind_constants"]
    out["relative_difference"] = {
        "shear": ours.shear_per_s / same["shear_per_s"] - 1.0,
        "loop_time": ours.loop_time_s / same["loop_time_s"] - 1.0,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
