"""The labelled dataset of a sweep: dimensions, coordinates and variables, with CF attributes.

A plan's dataset has the dimensions ``plan.dims`` (strategy, [extra axes], frequency, seed,
heading), then each variable's own (``control``, ``event``); its data variables are the
rows of ``variables.VARIABLES``.  Every data variable and coordinate carries ``units`` and
``long_name`` (CF conventions, so xarray labels its plots).  It is the sweep's result in
memory and, chunked like the work, ``results.zarr`` on disk (``store``).

The attributes that hold JSON (the config, the versions) are read back parsed by
``sweep_config`` and ``sweep_versions``, and on any dataset by the ``ds.uavwind``
accessor (``SweepAccessor``), registered when this module is imported.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from uavwind.model.aircraft import trim_power
from uavwind.results.variables import CONTROL_DIM, CONTROL_NAMES, EVENT_DIM, GUIDANCE_EVENT_NAMES, LABELS
from uavwind.runtime import versions


def _cf(long_name: str, units: str) -> dict:
    return {"long_name": long_name, "units": units}


def sweep_coords(plan) -> dict:
    """Every coordinate of a plan's dataset: ``{name: xarray.Variable}`` with its attributes."""
    values = {"strategy": list(plan.strategies), "seed": np.arange(plan.seeds),
              CONTROL_DIM: list(CONTROL_NAMES), EVENT_DIM: list(GUIDANCE_EVENT_NAMES)}
    coords = {name: xr.Variable(name, v, _cf(*LABELS[name])) for name, v in values.items()}
    for ax in plan.axes:
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in ax.values)
        values = np.asarray(ax.values, dtype=float) if numeric else list(ax.values)
        # ``key``: the config key behind the axis (the figures look up its configured value).
        coords[ax.name] = xr.Variable(ax.name, values, {**_cf(ax.long_name, ax.units), "key": ax.key})
    return coords


def sweep_attrs(plan) -> dict:
    """The dataset's attributes: the resolved config, versions, dtype, trim power, whether the
    aircraft is unpowered, chunks."""
    return {
        "config": json.dumps(plan.config.to_dict()),
        "versions": json.dumps(versions()),
        "dtype": str(plan.problem.dtype),
        "trim_power": float(trim_power(plan.problem.model.aircraft)),
        "unpowered": int(plan.problem.components.unpowered),
        "chunks": len(plan.chunks),
        "exclusion_rule": "a non-finite trajectory is dropped from its heading average and so is its paired reference",
    }


def grid_dims(plan, v) -> tuple:
    """The grid dimensions of variable ``v``: the plan's, less ``strategy`` for a grid-only one."""
    return plan.dims[1:] if v.grid_only else plan.dims


def sweep_template(plan):
    """The plan's full dataset, every variable at its fill value (to be filled chunk by chunk)."""
    coords = sweep_coords(plan)
    sizes = dict(zip(plan.dims, plan.shape))
    data = {
        name: xr.Variable(grid_dims(plan, v) + v.dims,
                          np.full(tuple(sizes[d] for d in grid_dims(plan, v)) + tuple(coords[d].size for d in v.dims),
                                  v.fill, v.dtype), v.attrs)
        for name, v in plan.variables.items()
    }
    return xr.Dataset(data, coords=coords, attrs=sweep_attrs(plan))


def _json_attr(ds, name: str):
    try:
        text = ds.attrs[name]
    except KeyError:
        raise KeyError(f"not a uavwind sweep dataset: its attrs have no {name!r}") from None
    return json.loads(text)


def sweep_config(ds) -> dict:
    """The resolved config of a sweep dataset (``attrs["config"]``, a JSON string), as a
    nested dict."""
    return _json_attr(ds, "config")


def sweep_versions(ds) -> dict:
    """The package versions a sweep dataset was computed with (``attrs["versions"]``)."""
    return _json_attr(ds, "versions")


@xr.register_dataset_accessor("uavwind")
class SweepAccessor:
    """``ds.uavwind``: a sweep dataset's JSON attributes, parsed (``ds.uavwind.config``,
    ``ds.uavwind.versions``); each read parses the attribute as it is now."""

    def __init__(self, ds):
        self._ds = ds

    @property
    def config(self) -> dict:
        return sweep_config(self._ds)

    @property
    def versions(self) -> dict:
        return sweep_versions(self._ds)


def chunk_dataset(plan, chunk, arrays):
    """The region of one chunk as a Dataset (coordinates and attributes omitted: they are in
    the template).

    Args:
        arrays: ``executor.run_chunk``'s ``{name: array shaped like the chunk's block}``.
    """
    return xr.Dataset({name: (grid_dims(plan, v) + v.dims, arrays[name]) for name, v in plan.variables.items()})


def chunk_region(plan, chunk) -> dict:
    """``{dim: slice}`` of one chunk in the plan's dataset (its grid dimensions)."""
    return {d: slice(*chunk.slices[d]) if d in chunk.slices else slice(None) for d in plan.dims}
