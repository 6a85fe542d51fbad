"""Benefit statistics of a sweep (paper, 'Evaluation criterion' and 'Benefit criterion').

* P_avg: a strategy's mean power averaged over the initial headings (paper: 1/N_Psi sum).
* Benefit B_i = (P0_avg - Pi_avg) / P0_avg against the reference strategy flown through
  the same wind (``in_wind``, the default: NOTES 4.iv) or against the no-wind trim power
  (``no_wind``).
* Across seeds: the mean and a 95 % Student-t confidence interval of the per-seed
  benefits, mean +- t(0.975, n - 1) s / sqrt(n) (the seeds are independent realizations;
  headings within a seed are not, so they are averaged first, not counted as samples).

Exclusion rule (explicit, reported): a trajectory with any non-finite step has no mean
power; the heading is then dropped from that (strategy, grid point, seed) average *and*
from the reference's, so every benefit stays paired.  ``excluded`` counts these.
Trajectories that spent time below V_min are kept and reported (``below_vmin_fraction``), and so
are those that left the flight envelope (``outside_envelope``: counted in ``summary.csv``).

Every result carries CF ``long_name`` and ``units`` attributes saying which quantity it is.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import xarray as xr
from scipy import stats

from uavwind.model.aircraft import unpowered as has_no_power

MEASURES = ("mean_power", "energy_corrected_power")
# reference -> what the benefit is measured against.
REFERENCES = {"in_wind": "the reference strategy in the same wind", "no_wind": "the no-wind trim power"}


def _described(da: xr.DataArray, long_name: str, units: str | None) -> xr.DataArray:
    """``da`` with only these attributes (xarray carries an input's attributes into a result,
    but a derived quantity is another quantity); ``units=None``: none known."""
    da = da.copy(deep=False)
    da.attrs = {"long_name": long_name, **({"units": units} if units is not None else {})}
    return da


def heading_average(ds: xr.Dataset, measure: str = "mean_power") -> xr.DataArray:
    """P_avg over headings with the paired exclusion rule (dims: all but ``heading``; the
    units of ``measure``)."""
    power = ds[measure]
    ref = power.sel(strategy="reference")
    valid = np.isfinite(power) & np.isfinite(ref)
    return _described(power.where(valid).mean("heading"), f"heading average of {power.attrs.get('long_name', measure)}",
                      power.attrs.get("units"))


UNPOWERED = ("undefined for an unpowered aircraft (its power is zero throughout; its measure is "
             "the energy-height rate energy_rate_fts)")


def unpowered(ds: xr.Dataset) -> bool:
    """Whether the sweep's aircraft has no power authority (power_min = power_max, a glider)."""
    if "unpowered" in ds.attrs:
        return bool(ds.attrs["unpowered"])
    if "config" not in ds.attrs:  # built by hand: no aircraft to ask
        return False
    return has_no_power(json.loads(ds.attrs["config"])["aircraft"])  # a dataset written before the attribute


def benefit(ds: xr.Dataset, measure: str = "mean_power", reference: str = "in_wind") -> xr.DataArray:
    """Per-seed benefit B_i (a fraction, units "1") of every strategy; ``reference`` is a
    key of ``REFERENCES`` (in_wind or no_wind).  Missing (NaN) for the mean power of an
    unpowered aircraft: 0 against 0 in wind, and a fictitious 100 % against the trim power."""
    avg = heading_average(ds, measure)
    if measure == "mean_power" and unpowered(ds):
        return _described(xr.full_like(avg, np.nan), f"benefit of mean_power: {UNPOWERED}", "1")
    # The reference's own average, over the headings paired with each strategy.
    paired = np.isfinite(ds[measure]) & np.isfinite(ds[measure].sel(strategy="reference"))
    p0 = _reference_power(ds, measure, reference, paired, avg)
    what = f"benefit (P0 - P) / P0, P the heading average of {measure}, against {REFERENCES[reference]}"
    return _described((p0 - avg) / p0, what, "1")


def _reference_power(ds: xr.Dataset, measure: str, reference: str, valid: xr.DataArray, like: xr.DataArray):
    """P0 of a benefit: the reference strategy's heading average of ``measure`` over the
    headings ``valid`` pairs (``in_wind``), or the no-wind trim power shaped ``like``."""
    if reference == "in_wind":
        return ds[measure].sel(strategy="reference").where(valid).mean("heading")
    if reference == "no_wind":
        return xr.full_like(like, float(ds.attrs["trim_power"]))
    raise ValueError(f"reference must be one of {', '.join(REFERENCES)}, not {reference!r}")


def excluded(ds: xr.Dataset, measure: str = "mean_power") -> xr.DataArray:
    """Headings dropped by the exclusion rule, per strategy and grid point (summed over seeds)."""
    power = ds[measure]
    ref = power.sel(strategy="reference")
    n = (~(np.isfinite(power) & np.isfinite(ref))).sum(("heading", "seed"))
    return _described(n, f"headings dropped from the {measure} averages by the exclusion rule", "1")


ENVELOPE = ("above_vmax_fraction", "altitude_band_fraction", "load_factor_fraction")


def outside_envelope(ds: xr.Dataset) -> xr.DataArray:
    """Flights that left the envelope (``flight.Envelope``: above V_max, beyond the altitude
    band or above the load factor) at any time, per strategy and grid point (summed over
    seeds and headings).  They stay in the averages, flagged: their power is no physical saving."""
    outside = sum((ds[name] > 0) for name in ENVELOPE)
    return _described((outside > 0).sum(("heading", "seed")), "flights outside the flight envelope", "1")


def seed_statistics(per_seed: xr.DataArray, level: float = 0.95) -> xr.Dataset:
    """Mean, Student-t confidence interval and count over the ``seed`` dimension.

    Args:
        per_seed: values with a ``seed`` dimension (e.g. ``benefit``); its ``long_name`` and
            ``units`` describe the results.
        level: confidence level of the interval.

    Returns:
        Dataset of ``mean``, ``ci_low``, ``ci_high`` (in the units of ``per_seed``) and
        ``n_seeds`` (the seeds with a value), each with ``long_name`` and ``units``.
    """
    n = per_seed.notnull().sum("seed")
    mean = per_seed.mean("seed")
    sd = per_seed.std("seed", ddof=1)
    t = xr.apply_ufunc(lambda k: stats.t.ppf(0.5 + level / 2, np.maximum(k - 1, 1)), n)
    half = xr.where(n > 1, t * sd / np.sqrt(n), np.nan)
    what, units = per_seed.attrs.get("long_name", per_seed.name or "the per-seed values"), per_seed.attrs.get("units")
    interval = f"{100 * level:g} % Student-t confidence interval of the mean over seeds of {what}"
    return xr.Dataset({
        "mean": _described(mean, f"mean over seeds of {what}", units),
        "ci_low": _described(mean - half, f"lower end of the {interval}", units),
        "ci_high": _described(mean + half, f"upper end of the {interval}", units),
        "n_seeds": _described(n, f"seeds with a value of {what}", "1"),
    })


# The optimum's variable of each measure (``variables.BOUND_VARIABLES``; ``[bound]``).
OPTIMUM = {"mean_power": "optimum_mean_power", "energy_corrected_power": "optimum_energy_corrected_power"}
OPTIMUM_ROW = "optimum"  # its rows' strategy in summary.csv


def has_optimum(ds: xr.Dataset) -> bool:
    """Whether the sweep computed the optimum (``[bound] seeds`` > 0)."""
    return OPTIMUM["energy_corrected_power"] in ds


def _bound_headings(ds: xr.Dataset, measure: str) -> xr.DataArray:
    """Where the optimum has a value and the reference flew (the headings every benefit
    against the optimum is averaged over, paired)."""
    return np.isfinite(ds[OPTIMUM[measure]]) & np.isfinite(ds[measure].sel(strategy="reference", drop=True))


def optimum_benefit(ds: xr.Dataset, measure: str = "energy_corrected_power", reference: str = "in_wind") -> xr.DataArray:
    """Per-seed benefit (P0 - P*) / P0 of the optimum (a fraction; no ``strategy``
    dimension): P* its heading average, P0 the reference's over the same headings (or the
    no-wind trim power); NaN where the optimum was not computed (or did not converge at any
    heading of the seed)."""
    valid = _bound_headings(ds, measure)
    optimum = ds[OPTIMUM[measure]].where(valid).mean("heading")
    if measure == "mean_power" and unpowered(ds):
        return _described(xr.full_like(optimum, np.nan), f"benefit of the optimum's mean_power: {UNPOWERED}", "1")
    p0 = _reference_power(ds, measure, reference, valid, optimum).drop_vars("strategy", errors="ignore")
    return _described((p0 - optimum) / p0, f"benefit (P0 - P*) / P0 of the optimum, P* the heading average of its "
                                           f"{measure}, against {REFERENCES[reference]}", "1")


# Below this benefit the optimum offers nothing to capture (a fraction of it is noise: in
# still air the glider's optimum is its minimum-sink glide, B* ~ 1e-8).
CAPTURABLE = 1e-3


def fraction_captured(ds: xr.Dataset, measure: str = "energy_corrected_power", reference: str = "in_wind") -> xr.DataArray:
    """Per-seed fraction of the optimum's benefit each strategy reaches, B_i / B*, both
    averaged over the headings where the optimum, the strategy and the reference all have a
    value (NaN where the optimum was not computed, or offers less than ``CAPTURABLE``).
    Above 1 where a strategy beat the optimum found (IPOPT's optima are local, the mesh
    finite): it is then no bound there."""
    valid = _bound_headings(ds, measure) & np.isfinite(ds[measure])
    avg = ds[measure].where(valid).mean("heading")
    optimum = ds[OPTIMUM[measure]].where(valid).mean("heading")
    p0 = _reference_power(ds, measure, reference, valid, avg)
    fraction = ((p0 - avg) / (p0 - optimum)).where((p0 - optimum) / np.abs(p0) > CAPTURABLE)
    if measure == "mean_power" and unpowered(ds):
        fraction = xr.full_like(fraction, np.nan)
    return _described(fraction, f"fraction of the optimum's benefit captured, of {measure} against "
                                f"{REFERENCES[reference]}", "1")


# summary.csv gives benefits in percent to this many decimals (0.001 % is far below any
# seed-to-seed spread; more digits would only be noise).
PERCENT_DIGITS = 3
# summary.csv's statistics columns, in this order: seed_statistics' name -> column name.
SUMMARY_COLUMNS = {"mean": "benefit_pct", "ci_low": "ci_low_pct", "ci_high": "ci_high_pct", "n_seeds": "n_seeds",
                   "excluded": "excluded", "outside_envelope": "outside_envelope"}


def _percent(fraction: xr.DataArray) -> xr.DataArray:
    """A fraction in percent, rounded to ``PERCENT_DIGITS`` decimals (-0.0 written as 0.0)."""
    return (100 * fraction).round(PERCENT_DIGITS) + 0.0


def summary_table(ds: xr.Dataset):
    """Benefit statistics per measure, reference, strategy and grid point, as a pandas DataFrame.

    Columns, in this order: ``measure``, ``reference``, ``strategy``, the grid axes in the
    dataset's order (``frequency`` written ``frequency_rad_per_ft``), ``benefit_pct`` (mean
    over seeds), ``ci_low_pct`` and ``ci_high_pct`` (its 95 % Student-t interval), all three
    in percent rounded to ``PERCENT_DIGITS`` decimals, ``n_seeds``, ``excluded`` and
    ``outside_envelope`` (flights that left the flight envelope, over seeds and headings).
    With the optimum (``has_optimum``): its rows (strategy ``optimum``; ``excluded``: its
    grid points that did not converge) after each block's strategies, and the columns
    ``captured_pct``, ``captured_ci_low_pct``, ``captured_ci_high_pct`` (``captured_table``).  Every
    (measure, reference) block lists its rows in one order: strategy as swept, then the grid
    axes, the last varying fastest.
    """

    order = [d for d in ds["mean_power"].dims if d not in ("seed", "heading")]
    frames = []
    for measure in MEASURES:
        for reference in REFERENCES:
            st = seed_statistics(benefit(ds, measure, reference))
            st["excluded"] = excluded(ds, measure)
            st["outside_envelope"] = outside_envelope(ds)
            for name in ("mean", "ci_low", "ci_high"):
                st[name] = _percent(st[name])
            # Transposed: xarray orders a result's dims by its operands, differently per reference.
            df = st.transpose(*order).to_dataframe(dim_order=order).reset_index()
            df = df[order + list(SUMMARY_COLUMNS)].rename(columns=SUMMARY_COLUMNS)
            if has_optimum(ds):
                df = pd.concat([df, _optimum_rows(ds, measure, reference, order)], ignore_index=True)
            df.insert(0, "reference", reference)
            df.insert(0, "measure", measure)
            frames.append(df)
    table = pd.concat(frames, ignore_index=True)
    if has_optimum(ds):  # each strategy's fraction of the optimum's benefit, beside its benefit
        captured = captured_table(ds).drop(columns="n_seeds").rename(columns={"frequency_rad_per_ft": "frequency"})
        table = table.merge(captured, how="left", on=["measure", "reference", *order], sort=False)
    return table.rename(columns={"frequency": "frequency_rad_per_ft"})


# With the optimum: summary.csv's columns of the fraction captured (seed_statistics' names).
CAPTURED_COLUMNS = {"mean": "captured_pct", "ci_low": "captured_ci_low_pct", "ci_high": "captured_ci_high_pct"}


def _optimum_rows(ds, measure, reference, order):
    """The optimum's rows (strategy ``optimum``, ``excluded``: its grid points that did not
    converge) below a block's strategies, and the block's fraction-captured columns."""
    grid = [d for d in order if d != "strategy"]
    st = seed_statistics(optimum_benefit(ds, measure, reference))
    failed = (ds["optimum_converged"] == 0).sum(("heading", "seed"))
    for name in ("mean", "ci_low", "ci_high"):
        st[name] = _percent(st[name])
    rows = (st.transpose(*grid).to_dataframe(dim_order=grid).reset_index() if grid
            else pd.DataFrame({k: [st[k].item()] for k in st.data_vars}))  # no axis: one row
    rows = rows[grid + ["mean", "ci_low", "ci_high", "n_seeds"]].rename(columns=SUMMARY_COLUMNS)
    rows["excluded"] = np.ravel(failed.transpose(*grid).values)
    rows["outside_envelope"] = 0
    rows.insert(0, "strategy", OPTIMUM_ROW)
    return rows


def captured_table(ds: xr.Dataset):
    """The fraction of the optimum's benefit each strategy captures, per measure, reference,
    strategy and grid point (columns ``measure``, ``reference``, ``strategy``, the grid axes,
    ``captured_pct``, its 95 % interval over seeds, ``n_seeds``), as a pandas DataFrame."""
    order = [d for d in ds["mean_power"].dims if d not in ("seed", "heading")]
    frames = []
    for measure in MEASURES:
        for reference in REFERENCES:
            st = seed_statistics(fraction_captured(ds, measure, reference))
            for name in ("mean", "ci_low", "ci_high"):
                st[name] = _percent(st[name])
            df = st.transpose(*order).to_dataframe(dim_order=order).reset_index()
            df = df[order + list(CAPTURED_COLUMNS) + ["n_seeds"]].rename(columns=CAPTURED_COLUMNS)
            df = df[df["strategy"] != "reference"]
            df.insert(0, "reference", reference)
            df.insert(0, "measure", measure)
            frames.append(df)
    return pd.concat(frames, ignore_index=True).rename(columns={"frequency": "frequency_rad_per_ft"})


def heading_benefit(ds: xr.Dataset, measure: str = "mean_power") -> xr.DataArray:
    """Per-seed benefit (P0 - P) / P0 of every strategy at each initial heading against the
    reference flown through the same wind from the same heading (a fraction, units "1";
    NaN where either flight went non-finite)."""
    power = ds[measure]
    ref = power.sel(strategy="reference")
    what = f"benefit (P0 - P) / P0 at each initial heading, P the {measure}, against {REFERENCES['in_wind']}"
    return _described((ref - power) / ref, what, "1")


def nearest(values, target) -> int:
    """Index of the value nearest ``target`` (in log distance where all are positive numbers)."""
    values = list(values)
    if target in values:
        return values.index(target)
    try:
        v, t = np.asarray(values, dtype=float), float(target)
    except (TypeError, ValueError):
        return 0
    distance = np.abs(np.log(v / t)) if np.all(v > 0) and t > 0 else np.abs(v - t)
    return int(np.argmin(distance))
