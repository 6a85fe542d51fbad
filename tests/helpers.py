"""Helpers shared by several test modules (import them from here, never from another test module)."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr
from conftest import CONFIGS

from uavwind.results import store

QUICK = CONFIGS / "quick.toml"
# 4 chunks of 2 strategies x 2 seeds x 12 headings, 200 s flights: about a second each.
FAULT = {
    "sweep.strategies": ["reference", "airspeed+heading"],
    "sweep.headings_deg": [30.0 * i for i in range(12)],
    "sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [1e-3, 5e-3, 2e-2, 5e-2],
    "sweep.seeds": 2,
    "sweep.values_per_chunk": 1,
}
CHUNKS = 4
FAULT_SETS = sum((["--set", f"{k}={json.dumps(v)}"] for k, v in FAULT.items()), [])


def assert_identical(a: xr.Dataset, b: xr.Dataset):
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        assert np.array_equal(a[name].values, b[name].values, equal_nan=True), name


def manifest(path):
    return json.loads((path / store.MANIFEST).read_text())


def assert_refused(config, override: dict, key: str, capsys):
    """``override`` of ``config`` is a ConfigError naming ``key`` in the API, and exit 2 with
    one message naming it (no traceback) on the command line."""
    import pytest

    import uavwind
    from uavwind import cli
    from uavwind.errors import ConfigError

    with pytest.raises(ConfigError, match=key):
        uavwind.load(str(config), override)
    args = ["simulate", str(config)]
    for k, v in override.items():
        args += ["--set", f"{k}={v if not isinstance(v, (list, str)) else repr(v).replace(chr(39), chr(34))}"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err


# The per-sample arrays of a recorded flight that the figures read.
TRAJECTORY_NAMES = ("time_s x_ft y_ft h_ft airspeed_fts heading_deg power power_hp lift_coefficient bank_deg "
                    "airspeed_command_fts heading_command_deg wind_x_fts wind_y_fts").split()


def fake_chunk(plan, chunk, n_devices=None) -> dict:
    """Stands for ``executor.run_chunk`` in tests of file logic: no flight is compiled or flown.

    Every value is a function of the variable's name and of the value's place in the whole
    grid (not in the chunk), so a chunk written to the wrong region, computed twice or lost
    reads back different from an uninterrupted sweep.
    """
    import zlib

    from uavwind.results import dataset

    coords = dataset.sweep_coords(plan)
    region = dataset.chunk_region(plan, chunk)
    arrays = {}
    for name, v in plan.variables.items():
        shape = plan.shape + tuple(coords[d].size for d in v.dims)
        place = np.arange(int(np.prod(shape))).reshape(shape)[tuple(region[d] for d in plan.dims)]
        value = (place * 7 + zlib.crc32(name.encode())) % 1009  # >= 0: a count, never a fill value (-1)
        arrays[name] = (value + 0.25 if np.issubdtype(v.dtype, np.floating) else value).astype(v.dtype)
    return arrays


def fake_sample_flight(prob, seed_index=0, record=False):
    """Stands for ``results.simulation.fly`` of the sample-trajectory figure: a level circle."""
    from types import SimpleNamespace

    t = np.linspace(0.0, 200.0, 201)
    trajectory = {n: np.cos(t / 30.0 + i) for i, n in enumerate(TRAJECTORY_NAMES)}
    trajectory["time_s"] = t
    return SimpleNamespace(trajectory=trajectory, config=prob.config.to_dict(), mean_power=1.0)


def fake_dataset(config_path, overrides: dict):
    """The sweep dataset of ``config_path`` with ``overrides``, filled from ``fake_chunk``
    (nothing is compiled or flown): for tests of what is computed from a dataset."""
    from uavwind import config
    from uavwind.montecarlo import grid
    from uavwind.results import dataset

    plan = grid.plan(config.load(config_path, overrides))
    ds = dataset.sweep_template(plan)
    for chunk in plan.chunks:
        region = dataset.chunk_region(plan, chunk)
        for name, values in fake_chunk(plan, chunk).items():
            ds[name][tuple(region[d] for d in plan.dims)] = values
    return ds
