"""Figures, drawn from results only (never by simulating)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def trajectory_figure(result, path: str | Path, arrows: int = 12):
    """Ground track with wind arrows, and V, Psi, P, C_L, mu against time [s].

    Args:
        result: a ``SimulationResult`` with a trajectory (``simulate(..., record=True)``).
        path: output file; the format follows its suffix (.png, .pdf, ...).
        arrows: number of wind arrows along the track.
    """
    if result.trajectory is None:
        raise ValueError("the result holds no trajectory; simulate with record=True")
    cfg = result.config
    title = f"{cfg['guidance']['strategy']} in {cfg['wind']['model']} wind"
    return _trajectory_figure(result.trajectory, title, path, arrows)


def _trajectory_figure(tr, title, path, arrows=12):
    t = tr["time_s"]
    fig = plt.figure(figsize=(11, 8), constrained_layout=True)
    grid = fig.add_gridspec(5, 2, width_ratios=[1.1, 1])
    ax = fig.add_subplot(grid[:, 0])
    ax.plot(tr["x_ft"] / 1000, tr["y_ft"] / 1000, lw=1.2, color="C0", label="ground track")
    idx = np.linspace(0, len(t) - 1, arrows).astype(int)
    speed = float(np.nanmax(np.hypot(tr["wind_x_fts"], tr["wind_y_fts"])))
    if speed > 0:  # calm air: no arrows (matplotlib cannot scale zero-length ones)
        q = ax.quiver(
            tr["x_ft"][idx] / 1000, tr["y_ft"][idx] / 1000, tr["wind_x_fts"][idx], tr["wind_y_fts"][idx],
            color="C3", angles="uv", width=0.004, label="wind",
        )
        ref = max(1.0, speed)
        ax.quiverkey(q, 0.9, 0.03, ref, f"{ref:.0f} ft/s", labelpos="N")
    ax.plot(tr["x_ft"][0] / 1000, tr["y_ft"][0] / 1000, "ko", ms=4, label="start")
    ax.set_xlabel("east x [kft]")
    ax.set_ylabel("north y [kft]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title, fontsize=10)
    panels = [
        ("airspeed_fts", "airspeed_command_fts", "V [ft/s]"),
        ("heading_deg", "heading_command_deg", "Ψ [deg]"),
        ("power_hp", None, "P [hp]"),
        ("lift_coefficient", None, "C_L"),
        ("bank_deg", None, "μ [deg]"),
    ]
    for i, (key, cmd, label) in enumerate(panels):
        a = fig.add_subplot(grid[i, 1])
        a.plot(t, tr[key], lw=0.8, label="flown")
        if cmd is not None:
            a.plot(t, tr[cmd], lw=0.8, ls="--", label="command")
            a.legend(fontsize=7, loc="upper right")
        a.set_ylabel(label)
        a.ticklabel_format(axis="y", useOffset=False)
        lo, hi = np.nanmin(tr[key]), np.nanmax(tr[key])
        if hi - lo < 1e-6 * max(1.0, abs(hi)):  # a constant signal: show it flat, not its round-off
            a.set_ylim(lo - 1.0, hi + 1.0)
        a.grid(alpha=0.3)
        if i < len(panels) - 1:
            a.tick_params(labelbottom=False)
    a.set_xlabel("time [s]")
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return Path(path)


# Line styles of the paper's Fig. RB1 (airspeed dashed, airspeed+heading solid), then the rest.
_STYLE = {
    "airspeed": dict(ls="--", color="C0"),
    "airspeed+heading": dict(ls="-", color="C1"),
    "heading": dict(ls=":", color="C2"),
    "safeguarded": dict(ls="-.", color="C3"),
    "exact": dict(ls=(0, (1, 1)), color="C4"),
}


def _style(name, i):
    return _STYLE.get(name, dict(ls="-", color=f"C{5 + i}"))


def _first_of_extra_axes(ds):
    extra = [d for d in ds["mean_power"].dims if d not in ("strategy", "frequency", "seed", "heading")]
    note = ", ".join(f"{d} = {ds[d].values[0]:g}" for d in extra)
    return ds.isel({d: 0 for d in extra}), note


def benefit_frequency_figure(ds, path_stem):
    """Benefit vs wind frequency per strategy with 95 % bands; paper measure and energy-corrected."""
    from . import metrics

    ds, note = _first_of_extra_axes(ds)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharex=True, constrained_layout=True)
    titles = {"mean_power": "mean power (paper's measure)", "energy_corrected_power": "energy-corrected mean power"}
    for ax, measure in zip(axes, metrics.MEASURES):
        st = metrics.seed_statistics(metrics.benefit(ds, measure, "in_wind"))
        f = ds["frequency"].values
        for i, name in enumerate(s for s in ds["strategy"].values if s != "reference"):
            row = st.sel(strategy=name)
            style = _style(name, i)
            ax.plot(f, 100 * row["mean"], label=name, lw=1.6, **style)
            ax.fill_between(f, 100 * row["ci_low"], 100 * row["ci_high"], color=style["color"], alpha=0.15, lw=0)
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xscale("log")
        ax.set_xlabel("wind spatial frequency ω [rad/ft]")
        ax.set_ylabel("benefit B against the in-wind reference [%]")
        ax.set_title(titles[measure], fontsize=10)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    n = int(ds.sizes["seed"])
    fig.suptitle(f"Benefit vs wind frequency: mean over {n} seeds, 95 % t-interval bands" + (f" ({note})" if note else ""), fontsize=10)
    return _save(fig, path_stem)


def benefit_heading_figure(ds, path_stem, frequency=0.05):
    """Benefit vs initial heading at the frequency nearest ``frequency`` (mean over seeds)."""
    ds, note = _first_of_extra_axes(ds)
    f = ds["frequency"].values
    fi = int(np.argmin(np.abs(np.log(f / frequency))))
    sub = ds.isel(frequency=fi)
    power = sub["mean_power"]
    ref = power.sel(strategy="reference")
    per = ((ref - power) / ref).mean("seed")
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    for i, name in enumerate(s for s in ds["strategy"].values if s != "reference"):
        ax.plot(sub["heading"].values, 100 * per.sel(strategy=name), label=name, lw=1.4, **_style(name, i))
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("initial heading Ψ₀ [deg]")
    ax.set_ylabel("benefit against the in-wind reference [%]")
    ax.set_title(f"Benefit vs initial heading at ω = {f[fi]:.3g} rad/ft" + (f" ({note})" if note else ""), fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path_stem)


def _save(fig, path_stem):
    paths = []
    for ext in ("png", "pdf"):
        p = Path(f"{path_stem}.{ext}")
        fig.savefig(p, dpi=150)
        paths.append(p)
    plt.close(fig)
    return paths


def sweep_figures(directory):
    """Every figure of a results directory, from disk only: benefit vs frequency, benefit vs
    heading, and the sample trajectory.  Returns the written paths."""
    import json

    from .results import TRAJECTORY_NPZ
    from .store import open_sweep

    directory = Path(directory)
    ds = open_sweep(directory)
    figs = directory / "figures"
    figs.mkdir(exist_ok=True)
    paths = benefit_frequency_figure(ds, figs / "benefit_vs_frequency")
    paths += benefit_heading_figure(ds, figs / "benefit_vs_heading")
    npz = directory / TRAJECTORY_NPZ
    if npz.exists():
        with np.load(npz) as data:
            meta = json.loads(str(data["meta"]))
            tr = {k: data[k] for k in data.files if k != "meta"}
        title = f"{meta['strategy']} in {meta['wind']} wind, ω = {meta['frequency_rad_per_ft']:.3g} rad/ft, Ψ₀ = {meta['heading_deg']:g}°, seed {meta['seed']}"
        for ext in ("png", "pdf"):
            paths.append(_trajectory_figure(tr, title, figs / f"trajectory.{ext}"))
    return paths
