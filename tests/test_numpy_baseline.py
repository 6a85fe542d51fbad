"""The NumPy baseline of benchmarks/ flies the same closed loop as the production path.

A wrong port (or a production change the baseline does not share) shows up as a mean-power
difference far above round-off; the benchmark's speed ratios are only meaningful while this
holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import bench
from uavwind.montecarlo import executor


@pytest.fixture(scope="module")
def small_plan():
    return bench._workload(True, **{"simulation.duration_s": 40.0, "sweep.headings_deg": [0.0, 100.0, 230.0],
                                    "sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [2e-4, 2e-3]})


@pytest.mark.parametrize("strategy_index", [0, 1, 2])
def test_numpy_baseline_agrees_with_production(small_plan, strategy_index):

    # One device (one compile; a trajectory's numbers do not depend on the device count).
    prod = executor.run_chunk(small_plan, small_plan.chunks[0], 1)["mean_power"]
    prod = prod.reshape(len(small_plan.strategies), -1)[strategy_index]
    base = bench.run_numpy(small_plan, strategy_index)
    assert base.shape == prod.shape and np.all(np.isfinite(base))
    np.testing.assert_allclose(base, prod, rtol=1e-9)
    # and the strategies really differ, so agreement is not agreement of three copies of one flight
    if strategy_index:
        ref = executor.run_chunk(small_plan, small_plan.chunks[0], 1)["mean_power"].reshape(3, -1)[0]
        assert np.max(np.abs(base - ref) / ref) > 1e-4


def _bench_result(quick: bool) -> dict:
    """A ``bench()`` result of made-up numbers (the table is formatting only)."""
    n = 96 if quick else 1728
    r = {"workload": {"trajectories": n, "steps": 5000 if quick else 2000, "quick": quick, "devices": 2,
                      "strategies": bench.STRATEGIES},
         "throughput_f64": 2.0e6, "throughput_f64_one_device": 1.0e6, "throughput_f32": 1.5e6, "throughput_autodiff": 1.8e6,
         "throughput_numpy": 4.0e5, "guidance_calls_per_s_closed_form": 3.0e6, "guidance_calls_per_s_autodiff": 1.0e6,
         "compile_s_cold": 18.0, "compile_s_warm": 4.0, "peak_rss_mb": 1500.0, "numpy_max_rel_diff_mean_power": 2e-15,
         "throughput_turbulence": 9.0e4, "throughput_sweep_exact": 1.5e6, "throughput_sweep_horizon": 6.0e5,
         "planner_calls_per_s": {"exact": 2.0e5, "horizon": 4.0e3},
         "wind_queries_per_s": {"turbulence_64": 6.0e5, "turbulence_256": 1.6e5, "turbulence_1024": 4.0e4, "sinusoidal": 2.0e7}}
    if not quick:
        r.update(end_to_end_s=50.0, end_to_end_trajectory_steps=1.0e8, throughput_end_to_end=2.0e6)
    r["ratios_to_production"] = {"numpy": 0.2, "float32": 0.75, "autodiff_guidance": 0.9, "one_device": 0.5,
                                 "turbulence": 0.045, "guidance_closed_form_over_autodiff": 3.0, "sweep_horizon_over_exact": 2.5}
    return r


@pytest.mark.parametrize("quick", [True, False])
def test_bench_table_fills_every_cell_and_shows_the_targets_as_one_table(quick, monkeypatch):
    import re

    monkeypatch.setattr(bench, "_paper_trajectory_steps", lambda: 6_000_000_000)  # 50 min at 2e6/s
    r = _bench_result(quick)
    r["targets"] = bench.targets(r)
    head, *tables = bench.table(r).split("\n\n")
    assert head.startswith("workload:")
    for t in tables:
        header, rule, *rows = t.splitlines()
        cells = lambda line: re.split(r"\s{2,}", line.strip())
        assert rows and set(rule.replace(" ", "")) == {"-"} and all(cells(header))
        for row in rows:
            assert len(cells(row)) == len(cells(header)) and all(cells(row)), (header, row)
    targets = [t for t in tables if "target" in t]
    assert len(targets) == 1 and targets[0].startswith("target")
    rows = targets[0].splitlines()[2:]
    assert len(rows) == len(r["targets"])
    paper = next(row for row in rows if "paper.toml" in row)
    assert "50" in paper and "<= 10" in paper and "MISSED by 5.0x" in paper
    # A near miss reads as a percentage, not "by 1.0x".
    near = bench.table({**r, "targets": {"production_over_numpy": {**r["targets"]["production_over_numpy"],
                                                                  "measured": 9.72, "met": False, "factor": 10 / 9.72,
                                                                  "applies": True}}})
    assert "MISSED by 2.9 %" in near
    numpy_row = next(row for row in rows if "NumPy" in row)
    assert ("n/a at batch 96" in numpy_row) == quick
    # The wind-query rates at 64, 256 and 1,024 modes, with the cost per mode they imply.
    text = bench.table(r)
    assert "turbulence, 256 modes" in text and "1.6e5 queries/s, 24.4 ns per mode" in text
    assert "turbulence, 1024 modes" in text and "256-mode turbulence" in text
    # The planner's cost: its guidance call and its sweep against exact's, with issue #15's target.
    assert "guidance call of horizon" in text and f"{bench._sci(4.0e3)} calls/s" in text
    planner = next(row for row in rows if "horizon" in row)
    assert "2.5" in planner and "<= 5" in planner and planner.rstrip().endswith("met")
