"""The NumPy baseline of benchmarks/ flies the same closed loop as the production path.

A wrong port (or a production change the baseline does not share) shows up as a mean-power
difference far above round-off; the benchmark's speed ratios are only meaningful while this
holds.
"""

from __future__ import annotations

import numpy as np
import pytest

from uavwind import bench


@pytest.fixture(scope="module")
def small_plan():
    return bench._workload(True, **{"simulation.duration_s": 40.0, "sweep.headings_deg": [0.0, 100.0, 230.0],
                                    "sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [2e-4, 2e-3]})


@pytest.mark.parametrize("strategy_index", [0, 1, 2])
def test_numpy_baseline_agrees_with_production(small_plan, strategy_index):
    from uavwind import montecarlo

    prod = montecarlo.run_chunk(small_plan, small_plan.chunks[0])["mean_power"]
    prod = prod.reshape(len(small_plan.strategies), -1)[strategy_index]
    base = bench.run_numpy(small_plan, strategy_index)
    assert base.shape == prod.shape and np.all(np.isfinite(base))
    np.testing.assert_allclose(base, prod, rtol=1e-9)
    # and the strategies really differ, so agreement is not agreement of three copies of one flight
    if strategy_index:
        ref = montecarlo.run_chunk(small_plan, small_plan.chunks[0])["mean_power"].reshape(3, -1)[0]
        assert np.max(np.abs(base - ref) / ref) > 1e-4
