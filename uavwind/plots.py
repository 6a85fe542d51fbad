"""Figures, drawn from results only (never by simulating)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def check_figure_path(path: str | Path) -> None:
    """Raise ``ConfigError`` when matplotlib cannot write the format that ``path``'s suffix
    names (no suffix: matplotlib's default, PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from .config import ConfigError

    formats = FigureCanvasAgg.get_supported_filetypes()
    suffix = Path(path).suffix.lstrip(".").lower()
    if suffix and suffix not in formats:
        raise ConfigError(f"--plot {path}: matplotlib cannot write .{suffix} files; use one of "
                          + ", ".join(f".{f}" for f in sorted(formats)))


def _finite_range(values):
    """(min, max) of the finite values, or ``None`` when there is none (a non-finite flight)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return (values.min(), values.max()) if values.size else None


# The note of a benefit panel without a finite value.
NO_BENEFIT = "no finite benefit: every flight here went non-finite or is not computed"


def _no_data_note(ax, what=NO_BENEFIT):
    ax.text(0.5, 0.6, what, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.3",
            bbox=dict(fc="white", ec="0.7"))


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
    wind = np.hypot(tr["wind_x_fts"], tr["wind_y_fts"])
    idx = idx[np.isfinite(wind[idx] + tr["x_ft"][idx] + tr["y_ft"][idx])]  # a non-finite flight: where all is known
    if idx.size and wind[idx].max() > 0:  # calm air: no arrows (matplotlib cannot scale zero-length ones)
        speed = _finite_range(wind)[1]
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
        span = _finite_range(tr[key])
        if span is None:
            _no_data_note(a, "non-finite")
        elif span[1] - span[0] < 1e-6 * max(1.0, abs(span[1])):  # a constant signal: show it flat, not its round-off
            a.set_ylim(span[0] - 1.0, span[1] + 1.0)
        a.grid(alpha=0.3)
        if i < len(panels) - 1:
            a.tick_params(labelbottom=False)
    a.set_xlabel("time [s]")
    try:
        fig.savefig(path, dpi=150)
    finally:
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


def grid_axes(ds) -> list[str]:
    """The sweep's declared axes: the dimensions of ``mean_power`` other than strategy, seed and heading."""
    return [d for d in ds["mean_power"].dims if d not in ("strategy", "seed", "heading")]


def _numeric(ds, dim) -> bool:
    return np.issubdtype(ds[dim].dtype, np.number)


def _label(ds, dim) -> str:
    units = ds[dim].attrs.get("units", "")
    return f"{ds[dim].attrs.get('long_name', dim)}" + (f" [{units}]" if units not in ("", "1") else "")


def _log_scale(values) -> bool:
    values = np.asarray(values, dtype=float)
    return values.size > 2 and np.all(values > 0) and values.max() / values.min() >= 100


def _config(ds) -> dict:
    import json

    return json.loads(ds.attrs["config"])


def _config_value(ds, dim):
    """The config's own value of the key behind axis ``dim`` (its ``key`` attribute, else the dim)."""
    key = ds[dim].attrs.get("key", dim)
    sec, _, name = key.rpartition(".")
    return _config(ds).get(sec, {}).get(name)


def _nearest_index(ds, dim) -> int:
    from .metrics import nearest

    return nearest(list(ds[dim].values), _config_value(ds, dim))


def benefit_figure(ds, path_stem):
    """Benefit per strategy with 95 % bands against the sweep's first numeric axis (paper measure
    and energy-corrected side by side); one row of panels per combination of the further
    axes' values.  Without a numeric axis the strategies are the x axis."""
    import itertools

    from . import metrics

    axes_ = grid_axes(ds)
    x_dim = next((d for d in axes_ if _numeric(ds, d)), None)
    further = [d for d in axes_ if d != x_dim]
    combos = list(itertools.product(*[range(ds.sizes[d]) for d in further])) or [()]
    titles = {"mean_power": "mean power (paper's measure)", "energy_corrected_power": "energy-corrected mean power"}
    stats = {m: metrics.seed_statistics(metrics.benefit(ds, m, "in_wind")) for m in metrics.MEASURES}
    names = [s for s in ds["strategy"].values if s != "reference"]
    fig, grid = plt.subplots(len(combos), 2, figsize=(11, 4.2 * len(combos)), squeeze=False, constrained_layout=True)
    for row, combo in zip(grid, combos):
        where = dict(zip(further, combo))
        note = ", ".join(f"{_label(ds, d)} = {ds[d].values[i]}" for d, i in where.items())
        for ax, measure in zip(row, metrics.MEASURES):
            st = stats[measure].isel(where)
            for i, name in enumerate(names):
                r = st.sel(strategy=name)
                style = _style(name, i)
                if x_dim is None:
                    ax.errorbar([i], 100 * r["mean"], yerr=[[100 * (r["mean"] - r["ci_low"])], [100 * (r["ci_high"] - r["mean"])]],
                                fmt="o", color=style["color"], label=name)
                    continue
                x = ds[x_dim].values
                ax.plot(x, 100 * r["mean"], label=name, lw=1.6, **style)
                ax.fill_between(x, 100 * r["ci_low"], 100 * r["ci_high"], color=style["color"], alpha=0.15, lw=0)
            ax.axhline(0, color="k", lw=0.6)
            empty = not np.isfinite(st["mean"].sel(strategy=names).values).any()
            if empty:  # every flight non-finite (or not computed yet): say so, and give the axis its range
                _no_data_note(ax)
                if x_dim is not None and ds.sizes[x_dim] > 1:
                    ax.set_xlim(np.min(ds[x_dim].values), np.max(ds[x_dim].values))
            if x_dim is None:
                ax.set_xticks(range(len(names)), names, rotation=20, fontsize=8)
            else:
                if _log_scale(ds[x_dim].values):
                    ax.set_xscale("log")
                ax.set_xlabel(_label(ds, x_dim))
            ax.set_ylabel("benefit B against the in-wind reference [%]")
            ax.set_title(titles[measure] + (f"\n{note}" if note else ""), fontsize=10)
            ax.grid(alpha=0.3, which="both")
    grid[0][0].legend(fontsize=8)
    n = int(ds.sizes["seed"])
    against = f" vs {_label(ds, x_dim)}" if x_dim else ""
    fig.suptitle(f"Benefit{against}: mean over {n} seeds, 95 % t-interval bands", fontsize=10)
    return _save(fig, path_stem)


def benefit_heading_figure(ds, path_stem):
    """Benefit vs initial heading (mean over seeds), on every axis at the value nearest the
    config's own value of that key (the sample point)."""
    where = {d: _nearest_index(ds, d) for d in grid_axes(ds)}
    note = ", ".join(f"{_label(ds, d)} = {ds[d].values[i]:.3g}" if _numeric(ds, d) else f"{d} = {ds[d].values[i]}"
                     for d, i in where.items())
    sub = ds.isel(where)
    power = sub["mean_power"]
    ref = power.sel(strategy="reference")
    per = ((ref - power) / ref).mean("seed")
    fig, ax = plt.subplots(figsize=(7, 4.2), constrained_layout=True)
    names = [s for s in ds["strategy"].values if s != "reference"]
    for i, name in enumerate(names):
        ax.plot(sub["heading"].values, 100 * per.sel(strategy=name), label=name, lw=1.4, **_style(name, i))
    ax.axhline(0, color="k", lw=0.6)
    if not np.isfinite(per.sel(strategy=names).values).any():
        _no_data_note(ax)
    ax.set_xlabel("initial heading Ψ₀ [deg]")
    ax.set_ylabel("benefit against the in-wind reference [%]")
    ax.set_title("Benefit vs initial heading" + (f" at {note}" if note else ""), fontsize=10)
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
    from .store import OutputError, open_sweep

    directory = Path(directory)
    ds = open_sweep(directory)
    if ds.attrs.get("finished_chunks") == 0:
        raise OutputError(f"{directory}: no chunk of this sweep is finished, so there is nothing to plot; "
                          "finish it with `uavwind sweep CONFIG --out DIR --resume`")
    figs = directory / "figures"
    figs.mkdir(exist_ok=True)
    x_dim = next((d for d in grid_axes(ds) if _numeric(ds, d)), None)
    paths = benefit_figure(ds, figs / (f"benefit_vs_{x_dim.rpartition('.')[2]}" if x_dim else "benefit"))
    paths += benefit_heading_figure(ds, figs / "benefit_vs_heading")
    npz = directory / TRAJECTORY_NPZ
    if npz.exists():
        with np.load(npz) as data:
            meta = json.loads(str(data["meta"]))
            tr = {k: data[k] for k in data.files if k != "meta"}
        point = ", ".join(f"{k.rpartition('.')[2]} = {v:.3g}" if isinstance(v, float) else f"{k.rpartition('.')[2]} = {v}"
                          for k, v in meta.items() if k not in ("strategy", "wind", "seed", "mean_power"))
        title = f"{meta['strategy']} in {meta['wind']} wind, {point}, seed {meta['seed']}"
        for ext in ("png", "pdf"):
            paths.append(_trajectory_figure(tr, title, figs / f"trajectory.{ext}"))
    return paths
