# %% [markdown]
# # The paper in ten minutes
#
# Turkoglu's question: in a stochastic sinusoidal wind, does adjusting the airspeed and heading
# commands every few seconds by one second-order step on the projected power save power
# against flying the reference command (V_ref at the initial heading)?  This tutorial flies
# one closed loop, sweeps a small grid of headings, seeds and wind frequencies, and reads the
# results the way a paper's figure is made: `summary.csv` for the table, `results.zarr` with
# xarray for everything else.  (This page is executed each time the documentation is built.)

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd

import uavwind
from uavwind.config import CONFIG_DIR

QUICK = CONFIG_DIR / "quick.toml"  # the README's main job: paper.toml's physics, a coarse grid
print(QUICK.read_text())

# %% [markdown]
# ## One flight
#
# `simulate` flies one closed loop: a config (a path, a dict or a `Config`), overrides as
# `{"section.key": value}` or as section tables.  The paper's strategy is `airspeed+heading`
# (its Scenario-1); `reference` is Scenario-0.  Both fly the same wind realization (seed index
# 0 of the base seed), so their mean powers compare pairwise.

# %%
flights = {
    strategy: uavwind.simulate(QUICK, {"guidance.strategy": strategy,
                                       "wind.sinusoidal.frequency_rad_per_ft": 0.01},
                               simulation={"heading_deg": 45.0})
    for strategy in ("reference", "airspeed+heading")
}
for strategy, r in flights.items():
    print(f"{strategy:>17}: mean power {r.mean_power_hp:.4f} hp, "
          f"energy-corrected {r.energy_corrected_power:.5f} (normalized), "
          f"power at a bound {r.health['bound_fraction']['power']:.1%} of the time")
ref, paper = flights["reference"], flights["airspeed+heading"]
print(f"benefit, paper's measure: {100 * (ref.mean_power - paper.mean_power) / ref.mean_power:+.2f} %")
print(f"benefit, energy-corrected: "
      f"{100 * (ref.energy_corrected_power - paper.energy_corrected_power) / ref.energy_corrected_power:+.2f} %")

# %% [markdown]
# The two measures differ when the strategy ends lower or slower than it started: the paper's
# measure credits the altitude and airspeed spent as a saving, the energy-corrected one charges
# the flight for them (see [Concepts](../concepts.md)).

# %% [markdown]
# ## A sweep
#
# A sweep flies every strategy over headings x seeds x the axes in one compiled, vmapped
# computation.  Here: 6 headings, 4 wind seeds and 3 frequencies of the paper's range, 200 s
# flights (quick.toml's), three strategies.  `out` is the results directory.

# %%
out = Path(tempfile.mkdtemp()) / "paper_small"
ds = uavwind.sweep(
    QUICK,
    {"sweep.strategies": ["reference", "airspeed", "airspeed+heading"],
     "sweep.seeds": 4,
     "sweep.axes": {"wind.sinusoidal.frequency_rad_per_ft": [1e-3, 1e-2, 5e-2]}},
    out=out, progress="quiet",
)
print(sorted(p.name for p in out.iterdir()))
ds

# %% [markdown]
# ## The table: `summary.csv`
#
# One row per (measure, reference, strategy, grid point): the benefit on both measures against
# two references (the reference strategy in the same wind, `in_wind`, and the no-wind trim
# power, `no_wind`), the mean over seeds (headings averaged first) with its 95 % interval, and
# the health counts.

# %%
summary = pd.read_csv(out / "summary.csv")
print(list(summary.columns))
columns = ["measure", "strategy", "frequency_rad_per_ft", "benefit_pct", "ci_low_pct", "ci_high_pct"]
summary.query("reference == 'in_wind' and strategy != 'reference'")[columns]

# %% [markdown]
# ## Everything else: `results.zarr` with xarray
#
# `uavwind.open_sweep` opens the store (it reads the manifest first, so a sweep still running
# shows its unfinished chunks as missing values); `ds.uavwind.config` is the resolved config
# the numbers came from, `ds.uavwind.versions` the versions.  `uavwind.results.metrics` holds
# the statistics `summary.csv` is made of.

# %%
from uavwind.results import metrics

ds = uavwind.open_sweep(out)
print(ds.uavwind.versions)
print(ds["mean_power"].dims, ds["mean_power"].attrs["long_name"])

# The benefit per seed (headings averaged first), then its mean and 95 % interval over seeds:
# the numbers of summary.csv, from the dataset.
fig, ax = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
for panel, measure in zip(ax, metrics.MEASURES):
    stats = 100 * metrics.seed_statistics(metrics.benefit(ds, measure, "in_wind"))[["mean", "ci_low", "ci_high"]]
    for strategy in ("airspeed", "airspeed+heading"):
        s = stats.sel(strategy=strategy)
        x = s["frequency"].values
        panel.errorbar(x, s["mean"], yerr=[s["mean"] - s["ci_low"], s["ci_high"] - s["mean"]],
                       marker="o", capsize=3, label=strategy)
    panel.set_xscale("log")
    panel.axhline(0.0, color="k", lw=0.5)
    panel.set_xlabel("wind frequency [rad/ft]")
    panel.set_title(measure)
ax[0].set_ylabel("benefit over reference [%]")
ax[0].legend()
plt.show()

# %% [markdown]
# With 4 seeds the interval is the mean +- t(0.975, 3) s / sqrt(4), t = 3.18: wide.  The
# paper's measure and the energy-corrected one part where the strategy ends lower or slower
# than the reference: the [Report](../report.md) measures how much of the paper's benefit
# that is, on the full grid.

# %% [markdown]
# The sweep also wrote its own figures (`figures/` of the results directory, listed below); the
# full paper grid is `configs/paper.toml` (72 headings x 25 frequencies x 8 seeds,
# `uavwind sweep configs/paper.toml --out results/paper --resume`), and
# [the Report](../report.md) reads it.

# %%
print(sorted(p.name for p in (out / "figures").iterdir()))
