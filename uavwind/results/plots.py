"""Figures, drawn from results only (never by simulating)."""

from __future__ import annotations

import itertools
import json
import textwrap
from pathlib import Path

import matplotlib
import numpy as np
import xarray as xr
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uavwind.config.validation import component_names
from uavwind.errors import ConfigError, OutputError
from uavwind.results import metrics
from uavwind.results.metrics import nearest
from uavwind.results.simulation import TRAJECTORY_NPZ
from uavwind.results.store import open_sweep


def _figure(**kwargs) -> Figure:
    """A figure on its own Agg canvas, outside pyplot: drawing one neither changes the caller's
    backend (a notebook keeps its inline figures) nor needs a display."""
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def check_figure_path(path: str | Path) -> None:
    """Raise ``ConfigError`` when matplotlib cannot write the format that ``path``'s suffix
    names (no suffix: matplotlib's default, PNG)."""


    if Path(path).is_dir():  # matplotlib would write PATH.png beside it
        raise ConfigError(f"--plot {path}: is a directory; name the figure's file (e.g. {Path(path) / 'trajectory.png'})")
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
NO_POWER = "no benefit of the mean power: " + metrics.UNPOWERED.replace(" (", "\n(").replace("; ", ";\n")


def fit_texts(fig) -> None:
    """Rewrap, at spaces, the figure's title and every panel's title and x label that is
    wider than its room (the figure's width; the panel's, as laid out), so none is cut off
    at the edge of the figure."""
    fig.draw_without_rendering()  # the constrained layout: each panel's width
    renderer = fig.canvas.get_renderer()

    def fit(text, room):
        lines = text.get_text().split("\n")
        width = max(map(len, lines), default=0)
        while width > 12 and text.get_window_extent(renderer).width > room:
            width = int(width * 0.85)
            text.set_text("\n".join(textwrap.fill(line, width) or line for line in lines))

    title = getattr(fig, "_suptitle", None)
    if title is not None:
        fit(title, 0.98 * fig.bbox.width)
    for ax in fig.axes:
        fit(ax.title, ax.bbox.width)
        fit(ax.xaxis.label, ax.bbox.width)


def _no_data_note(ax, what=NO_BENEFIT):
    ax.text(0.5, 0.6, what, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.3",
            bbox=dict(fc="white", ec="0.7"))


def trajectory_figure(result, path: str | Path, arrows: int = 12, seed_index: int = 0):
    """Ground track with wind arrows, and V, Psi, P, C_L, mu against time [s], titled with
    ``trajectory_title``.

    Args:
        result: a ``SimulationResult`` with a trajectory (``simulate(..., record=True)``).
        path: output file; the format follows its suffix (.png, .pdf, ...).
        arrows: number of wind arrows along the track.
        seed_index: the wind realization ``result`` was flown with (``simulate``'s seed_index).
    """
    if result.trajectory is None:
        raise ValueError("the result holds no trajectory; simulate with record=True")
    if not Path(path).suffix:  # matplotlib writes its default format under the name with that suffix
        path = Path(f"{path}.{matplotlib.rcParams['savefig.format']}")
    return _trajectory_figure(result.trajectory, trajectory_title(result.config, seed_index), path, arrows)


def _short(value) -> str:
    """A config value for a title: numbers to 3 significant digits, lists bracketed."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_short(v) for v in value) + "]"
    return f"{value:.3g}" if isinstance(value, (float, np.floating)) else str(value)


def trajectory_title(cfg: dict, seed_index: int = 0, swept: dict | None = None) -> str:
    """The title of a flight's figure: strategy, wind model with its parameters, initial
    heading and wind seed.

    Args:
        cfg: the resolved config (``Config.to_dict()``, the flat sections).
        seed_index: the wind realization of the base seed ``wind.seed`` (``simulate``'s seed_index).
        swept: further ``{"section.key": value}`` to name (a sweep's grid point off the wind model).
    """

    models = component_names(cfg, "wind")
    extra = "".join(f", {k} = {_short(v)}" for k, v in (swept or {}).items())
    head = (f"{cfg['guidance']['strategy']} in {' + '.join(models)} wind, initial heading "
            f"{cfg['simulation']['heading_deg']:g} deg, wind seed {cfg['wind']['seed']} realization {seed_index}{extra}")
    lines = [head]
    for model in models:
        params = ", ".join(f"{k} = {_short(v)}" for k, v in cfg.get(f"wind.{model}", {}).items())
        lines += textwrap.wrap(f"{model}: {params}", 110) if params else []
    return "\n".join(lines)


def _trajectory_figure(tr, title, path, arrows=12):
    t = tr["time_s"]
    fig = _figure(figsize=(11, 8), constrained_layout=True)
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
    if _finite_range(np.asarray(tr["x_ft"]) + np.asarray(tr["y_ft"])) is None:
        _no_data_note(ax, "non-finite: no point of this ground track is finite")
    ax.set_xlabel("east x [kft]")
    ax.set_ylabel("north y [kft]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title, fontsize=10)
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
    fit_texts(fig)
    fig.savefig(path, dpi=150)
    return Path(path)


# Line styles of the paper's Fig. RB1 (airspeed dashed, airspeed+heading solid), then the
# rest; each strategy also has its own colour and marker (no triangles: they mark clipping).
_STYLE = {
    "airspeed": dict(ls="--", color="C0", marker="s"),
    "airspeed+heading": dict(ls="-", color="C1", marker="o"),
    "heading": dict(ls=":", color="C2", marker="D"),
    "safeguarded": dict(ls="-.", color="C3", marker="P"),
    "exact": dict(ls=(0, (1, 1)), color="C4", marker="X"),
    metrics.OPTIMUM_ROW: dict(ls="-", color="k", marker="*"),  # the bound, beside the strategies
}
_OTHER_LINES = ("-", "--", "-.", ":", (0, (3, 1, 1, 1, 1, 1)))
_OTHER_MARKERS = ("*", "p", "h", "8", "d")


def _style(name, i):
    return _STYLE.get(name, dict(ls=_OTHER_LINES[i % 5], color=f"C{5 + i % 5}", marker=_OTHER_MARKERS[i % 5]))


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
    return values.size >= 2 and np.all(values > 0) and values.max() / values.min() >= 100  # two decades or more


def _config(ds) -> dict:
    return json.loads(ds.attrs["config"])


def _config_value(ds, dim):
    """The config's own value of the key behind axis ``dim`` (its ``key`` attribute, else the dim)."""
    key = ds[dim].attrs.get("key", dim)
    sec, _, name = key.rpartition(".")
    return _config(ds).get(sec, {}).get(name)


def _nearest_index(ds, dim) -> int:
    return nearest(list(ds[dim].values), _config_value(ds, dim))


_CAPTURED = "captured"  # the fraction-captured panel of benefit_plot
_MEASURE_TITLES = {"mean_power": "mean power (paper's measure)",
                   "energy_corrected_power": "energy-corrected mean power",
                   _CAPTURED: "fraction of the optimum's benefit captured"}
_CLIPPED = "▲/▼ on an axis edge: the interval runs off the axis"
_DODGED = " (strategies set slightly apart along x)"


def mean_limits(means, margin: float = 0.1) -> tuple[float, float]:
    """y-limits that show every finite mean and zero, widened by ``margin`` of their span on
    each side; intervals do not widen them (with few seeds one would flatten every curve)."""
    v = np.concatenate([np.ravel(np.asarray(m, dtype=float)) for m in means])  # the panels' arrays may differ in shape
    v = v[np.isfinite(v)]
    lo, hi = (min(v.min(), 0.0), max(v.max(), 0.0)) if v.size else (0.0, 0.0)
    span = hi - lo if hi > lo else 1.0  # all zero (or nothing finite): +- a margin around 0
    return lo - margin * span, hi + margin * span


def dodged(x, i: int, n: int, log: bool, width: float = 0.4) -> np.ndarray:
    """Sampled values ``x`` shifted for the ``i``-th of ``n`` strategies, so that intervals at
    one value stand side by side instead of on top of each other: the shifts spread evenly
    over ``width`` of the smallest spacing of ``x``, but of at most a fifth of their span
    (two values far apart would put the outer points beyond the axis' range), in log10 on
    a log axis; one value: over ``width`` of a tenth of its magnitude (1 at 0)."""
    x = np.asarray(x, dtype=float)
    u = np.log10(x) if log else x
    gaps = np.diff(np.unique(u))
    if gaps.size:
        unit = min(gaps.min(), np.ptp(u) / 5)
    else:
        unit = 1.0 if log or not np.any(u) else 0.1 * float(np.max(np.abs(u)))
    step = width * unit / max(n - 1, 1)
    u = u + (i - (n - 1) / 2) * step
    return 10 ** u if log else u


def _intervals(ax, x, st, name, i, ylim, joined: bool = True) -> bool:
    """One strategy's means (markers joined by its line, or apart when ``joined`` is false:
    categories, between which nothing lies) with 95 % intervals as error bars, and a
    triangle on the axis edge where an interval runs off it.  ``st``: percent values
    ``mean``, ``ci_low``, ``ci_high`` along x.  Returns whether any interval was clipped."""
    style = _style(name, i) if joined else {**_style(name, i), "ls": "none"}
    mean, low, high = (np.asarray(st[k], dtype=float) for k in ("mean", "ci_low", "ci_high"))
    bars = ax.errorbar(x, mean, yerr=[mean - low, high - mean], label=name, lw=1.6, ms=5, capsize=3,
                       elinewidth=0.9, **style)
    for part in bars.lines[2]:  # the bars lighter than the line, so the means stay readable
        part.set_alpha(0.6)
    clipped = False
    x = np.asarray(x)
    for edge, beyond, marker in ((ylim[1], high > ylim[1], "^"), (ylim[0], low < ylim[0], "v")):
        if beyond.any():
            ax.plot(x[beyond], np.full(beyond.sum(), edge), ls="none", marker=marker, ms=6, color=style["color"],
                    clip_on=False, gid="clipped")
            clipped = True
    return clipped


def benefit_plot(ds):
    """The figure of ``benefit_figure`` (a matplotlib Figure, not saved)."""


    axes_ = grid_axes(ds)
    x_dim = next((d for d in axes_ if _numeric(ds, d)), None)
    # Without a numeric axis the first (categorical) one is the x axis, in the config's order.
    categorical = x_dim is None and bool(axes_)
    x_dim = axes_[0] if categorical else x_dim
    further = [d for d in axes_ if d != x_dim]
    combos = list(itertools.product(*[range(ds.sizes[d]) for d in further])) or [()]
    strategies = [s for s in ds["strategy"].values if s != "reference"]
    columns = ["mean", "ci_low", "ci_high"]
    stats = {m: 100 * metrics.seed_statistics(metrics.benefit(ds, m, "in_wind")).sel(strategy=strategies)[columns]
             for m in metrics.MEASURES}
    bound = metrics.has_optimum(ds)
    names = strategies + ([metrics.OPTIMUM_ROW] if bound else [])
    panels = list(metrics.MEASURES)
    if bound:  # the optimum's benefit as one more series, and a panel of the fraction of it each strategy captures
        for m in metrics.MEASURES:
            optimum = 100 * metrics.seed_statistics(metrics.optimum_benefit(ds, m, "in_wind"))[columns]
            stats[m] = xr.concat([stats[m], optimum.expand_dims(strategy=[metrics.OPTIMUM_ROW])], "strategy")
        stats[_CAPTURED] = 100 * metrics.seed_statistics(
            metrics.fraction_captured(ds, "energy_corrected_power", "in_wind")).sel(strategy=strategies)[columns]
        panels.append(_CAPTURED)
    ylim = mean_limits([stats[m]["mean"].values for m in metrics.MEASURES])  # one range on the benefit panels
    n = int(ds.sizes["seed"])
    fig = _figure(figsize=(5.5 * len(panels), 4.2 * len(combos)), constrained_layout=True)
    grid = fig.subplots(len(combos), len(panels), squeeze=False)
    clipped = False
    for row, combo in zip(grid, combos):
        where = dict(zip(further, combo))
        note = ", ".join(f"{_label(ds, d)} = {ds[d].values[i]}" for d, i in where.items())
        for ax, measure in zip(row, panels):
            st = stats[measure].isel(where)
            names = strategies if measure == _CAPTURED else strategies + ([metrics.OPTIMUM_ROW] if bound else [])
            panel_ylim = mean_limits([st["mean"].values]) if measure == _CAPTURED else ylim
            if x_dim is None:
                x = np.arange(len(names))
            else:
                x = np.arange(ds.sizes[x_dim], dtype=float) if categorical else ds[x_dim].values
            for i, name in enumerate(names):
                r = st.sel(strategy=name)
                if x_dim is None:
                    r = r.expand_dims("strategy")
                    clipped |= _intervals(ax, x[i:i + 1], r, name, i, panel_ylim)
                else:
                    clipped |= _intervals(ax, dodged(x, i, len(names), not categorical and _log_scale(x)), r, name, i,
                                          panel_ylim, joined=not categorical)
            ax.axhline(0, color="k", lw=0.6)
            empty = not np.isfinite(st["mean"].sel(strategy=names).values).any()
            if empty:  # every flight non-finite (or not computed yet), or no power: say so, and give the axis its range
                _no_data_note(ax, NO_POWER if measure == "mean_power" and metrics.unpowered(ds) else NO_BENEFIT)
                if x_dim is not None and ds.sizes[x_dim] > 1 and not categorical:
                    ax.set_xlim(np.min(ds[x_dim].values), np.max(ds[x_dim].values))
            if x_dim is None:
                ax.set_xticks(range(len(names)), names, rotation=20, fontsize=8)
            elif categorical:
                ax.set_xticks(range(ds.sizes[x_dim]), [str(v) for v in ds[x_dim].values])
                ax.set_xlim(-0.5, ds.sizes[x_dim] - 0.5)
                ax.set_xlabel(_label(ds, x_dim))
            else:
                if _log_scale(ds[x_dim].values):
                    ax.set_xscale("log")
                ax.set_xlabel(_label(ds, x_dim))
            ax.set_ylim(*panel_ylim)
            if measure == _CAPTURED:
                ax.set_ylabel(f"fraction of the optimum's benefit [%]\nmean over {n} seeds, energy-corrected", fontsize=9)
                ax.axhline(100, color="k", lw=0.6, ls="--")
            else:
                ax.set_ylabel(f"benefit B of {measure} [%]\nmean over {n} seeds, vs the in-wind reference", fontsize=9)
            ax.set_title(_MEASURE_TITLES.get(measure, measure) + (f"\n{note}" if note else ""), fontsize=10)
            ax.grid(alpha=0.3, which="both")
    if grid[0][0].get_legend_handles_labels()[0]:  # none where the reference is the only strategy
        grid[0][0].legend(fontsize=8)
    against = f" vs {_label(ds, x_dim)}" if x_dim else ""
    fig.suptitle(f"Benefit{against}: mean over {n} seeds with 95 % t-intervals" + (_DODGED if x_dim and len(names) > 1 else "")
                 + "; y-range set by the means" + (f"\n{_CLIPPED}" if clipped else ""), fontsize=10)
    fit_texts(fig)
    return fig


def benefit_figure(ds, path_stem):
    """Benefit per strategy with 95 % intervals (error bars) against the sweep's first numeric
    axis (else its first axis, e.g. turbulence intensity, its values in the config's
    order), one panel per measure (the paper's and the energy-corrected one), on one y-range
    set by the means (an interval that runs off it is marked on the edge); one row of
    panels per combination of the further axes' values.  Without any axis the strategies
    are the x axis.  Writes ``path_stem``.png and .pdf; returns the paths."""
    return _save(benefit_plot(ds), path_stem)


def benefit_heading_plot(ds):
    """The figure of ``benefit_heading_figure`` (a matplotlib Figure, not saved)."""

    where = {d: _nearest_index(ds, d) for d in grid_axes(ds)}
    note = ", ".join(f"{_label(ds, d)} = {ds[d].values[i]:.3g}" if _numeric(ds, d) else f"{d} = {ds[d].values[i]}"
                     for d, i in where.items())
    sub = ds.isel(where)
    names = [s for s in ds["strategy"].values if s != "reference"]
    stats = {m: 100 * metrics.seed_statistics(metrics.heading_benefit(sub, m)).sel(strategy=names)[["mean", "ci_low", "ci_high"]]
             for m in metrics.MEASURES}
    ylim = mean_limits([st["mean"].values for st in stats.values()])
    n = int(ds.sizes["seed"])
    fig = _figure(figsize=(11, 4.2), constrained_layout=True)
    row = fig.subplots(1, 2)
    clipped = False
    for ax, measure in zip(row, metrics.MEASURES):
        for i, name in enumerate(names):
            r = stats[measure].sel(strategy=name).transpose("heading")
            clipped |= _intervals(ax, dodged(sub["heading"].values, i, len(names), False), r, name, i, ylim)
        ax.axhline(0, color="k", lw=0.6)
        if not np.isfinite(stats[measure]["mean"].values).any():
            _no_data_note(ax)
        ax.set_ylim(*ylim)
        ax.set_xlabel("initial heading Ψ₀ [deg]")
        ax.set_ylabel(f"benefit B of {measure} [%]\nmean over {n} seeds, vs the in-wind reference", fontsize=9)
        ax.set_title(_MEASURE_TITLES.get(measure, measure), fontsize=10)
        ax.grid(alpha=0.3)
    if row[0].get_legend_handles_labels()[0]:
        row[0].legend(fontsize=8)
    fig.suptitle("Benefit vs initial heading" + (f" at {note}" if note else "")
                 + f": mean over {n} seeds with 95 % t-intervals" + (_DODGED if len(names) > 1 else "")
                 + (f"\n{_CLIPPED}" if clipped else ""), fontsize=10)
    fit_texts(fig)
    return fig


def benefit_heading_figure(ds, path_stem):
    """Benefit vs initial heading, one panel per measure: the mean over seeds of the
    per-heading benefit with 95 % intervals, on every axis at the value nearest the config's
    own value of that key (the sample point).  Writes ``path_stem``.png and .pdf."""
    return _save(benefit_heading_plot(ds), path_stem)


def _save(fig, path_stem):
    paths = []
    for ext in ("png", "pdf"):
        p = Path(f"{path_stem}.{ext}")
        fig.savefig(p, dpi=150)
        paths.append(p)
    return paths


def sweep_figures(directory, ds=None):
    """Every figure of a results directory: benefit vs frequency, benefit vs heading, and the
    sample trajectory.  Returns the written paths, for the directory's manifest to list
    (``store.record_outputs``: ``--overwrite`` may replace them).

    Args:
        directory: the results directory.
        ds: its dataset, where the caller holds it (the sweep that just wrote it); read
            from disk (``open_sweep``) otherwise.
    """
    directory = Path(directory)
    ds = open_sweep(directory) if ds is None else ds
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
        # The sweep's config at the sample point: the same title as ``simulate --plot``'s.
        cfg = _config(ds)
        cfg["guidance"] = {**cfg["guidance"], "strategy": meta["strategy"]}
        point = {k: v for k, v in meta.items() if "." in k}
        for key, value in point.items():
            sec, _, name = key.rpartition(".")
            cfg[sec] = {**cfg.get(sec, {}), name: value}
        own = tuple(f"wind.{m}." for m in component_names(cfg, "wind"))
        swept = {k: v for k, v in point.items() if not k.startswith(own) and k not in ("simulation.heading_deg", "wind.model")}
        title = trajectory_title(cfg, meta["seed"], swept)
        for ext in ("png", "pdf"):
            paths.append(_trajectory_figure(tr, title, figs / f"trajectory.{ext}"))
    return paths


def optimum_figure(result, path_stem) -> list[Path]:
    """An optimal-control answer (``optimum.OptimalResult``): the 3-D path coloured by
    airspeed, and h, V, C_L, bank and load factor against time, with the bounds dashed.
    Writes ``path_stem``.png and .pdf; returns the paths."""
    from matplotlib import cm, colors
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    tr = result.trajectory
    t = tr["time_s"]
    fig = _figure(figsize=(12, 7), constrained_layout=True)
    grid = fig.add_gridspec(5, 2, width_ratios=[1.3, 1])
    ax = fig.add_subplot(grid[:, 0], projection="3d")
    norm = colors.Normalize(np.min(tr["airspeed_fts"]), np.max(tr["airspeed_fts"]))
    x, y, h, v = tr["x_ft"], tr["y_ft"], tr["h_ft"], tr["airspeed_fts"]
    points = np.stack([x, y, h], axis=1)
    path = Line3DCollection(np.stack([points[:-1], points[1:]], axis=1), cmap="viridis", norm=norm, lw=2)
    path.set_array(0.5 * (v[:-1] + v[1:]))  # each segment at its mean airspeed
    ax.add_collection3d(path)
    ax.auto_scale_xyz(x, y, h)
    ax.set_xlabel("east x [ft]")
    ax.set_ylabel("north y [ft]")
    ax.set_zlabel("altitude h [ft]")
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax, shrink=0.6, label="airspeed V [ft/s]")
    panels = (("h_ft", "h [ft]"), ("airspeed_fts", "V [ft/s]"), ("lift_coefficient", "C_L"), ("bank_deg", "μ [deg]"),
              ("load_factor", "n"))
    for i, (key, label) in enumerate(panels):
        a = fig.add_subplot(grid[i, 1])
        a.plot(t, tr[key], lw=1.0)
        lo, hi = result.bounds.get(key, (None, None))
        for b in (lo, hi):
            if b is not None and key != "h_ft":
                a.axhline(b, color="C3", lw=0.7, ls="--")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
        if i < len(panels) - 1:
            a.tick_params(labelbottom=False)
    a.set_xlabel("time [s]")
    objective = (f"beta* = {result.shear_per_s:.5f} 1/s" if result.shear_per_s is not None
                 else f"mean energy-corrected power {result.energy_corrected_power_hp:.4f} hp"
                 if result.energy_corrected_power is not None else f"gain {result.gain_ft:+.2f} ft per cycle")
    fig.suptitle(f"{result.problem}: {objective}, cycle {result.loop_time_s:.2f} s "
                 f"({result.method}, {result.nodes} nodes; dashed: bounds)", fontsize=10)
    fit_texts(fig)
    return _save(fig, path_stem)
