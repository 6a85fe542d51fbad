"""Opcode counts of the optimized HLO of the `uavwind bench --quick` chunk program (one device).

    python benchmarks/hlo_opcodes.py

A deterministic complement to the timings: run it on two commits to see whether a change
added work to the compiled flight (benchmarks/README.md, issue #11).
"""

import collections
import re

import uavwind
from uavwind import config
from uavwind.montecarlo import executor
from uavwind.montecarlo import grid

uavwind.setup()
plan = grid.plan(config.load(config.CONFIG_DIR / "quick.toml", {
    "sweep.strategies": ["reference", "airspeed", "airspeed+heading"],
    "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 22.5},
    "sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [1e-4, 1e-3],
    "sweep.values_per_chunk": 2, "sweep.seeds": 1, "simulation.duration_s": 100.0,
}))
_, calls = executor.device_calls(plan, plan.chunks[0], 1)
text = calls[0][1](compile_only=True).as_text()
ops = collections.Counter(m.group(1) for m in re.finditer(r"= \S+ (\w[\w-]*)\(", text))
print("instructions", sum(ops.values()))
for name in ("sine", "cosine", "atan2", "divide", "multiply", "add", "fusion", "conditional"):
    print(f"{name:12s} {ops[name]}")
