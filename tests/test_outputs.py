"""The seams of the outputs: units of config keys, the coordinates of extra axes, a module
graph that goes one way, and the figures and summary table drawn from a small synthetic
dataset shaped like a sweep's (no simulation here; the sweeps are in test_sweep.py)."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from conftest import CONFIGS

import uavwind
from uavwind import config
from uavwind.results import dataset, metrics, plots
from uavwind.results.variables import key_metadata
from uavwind.montecarlo import grid

PACKAGE = Path(uavwind.__file__).resolve().parent
WORDED = {"aircraft.power_rate_frac_per_s": "1/s"}  # documented as "fraction of power_max per second"


def test_key_units_follow_the_name_and_agree_with_the_documented_units():
    seen = set()
    for section, keys in config.load(CONFIGS / "scaneagle.toml").to_dict().items():
        if section == "sweep":  # not axes; their docs bracket other things
            continue
        for key, value in keys.items():
            if isinstance(value, str):  # names (a model, a strategy): no units
                continue
            dotted = f"{section}.{key}"
            long_name, units = key_metadata(dotted)
            doc = config.key_spec(dotted).doc
            documented = re.findall(r"\[([^\]]*)\]", doc)
            assert units == (documented[-1] if documented else WORDED.get(dotted, "1")), dotted
            assert long_name and f"[{units}]" not in long_name and long_name in doc.replace(f" [{units}]", ""), dotted
            seen.add(units)
    # The suffixes the configs use, compound ones included.
    assert {"deg", "ft", "ft^2", "ft/s", "ft/s^2", "s", "lb", "1/s", "deg/s", "rad/s", "rad/ft", "1"} <= seen
    assert key_metadata("simulation.heading_deg") == ("initial heading Psi_0, clockwise from north", "deg")


def test_extra_axes_are_coordinates_with_their_key_units():
    cfg = config.load(CONFIGS / "quick.toml", {"sweep.axes": {"wind.sinusoidal.eps_m": [0.1, 0.3],
                                                              "aircraft.bank_rate_deg_per_s": [5.0, 10.0]}})
    plan = grid.plan(cfg)
    coords = dataset.sweep_template(plan).coords
    assert coords["wind.sinusoidal.eps_m"].attrs == {"long_name": "relative amplitude of the speed modulation", "units": "1",
                                                     "key": "wind.sinusoidal.eps_m"}
    assert coords["aircraft.bank_rate_deg_per_s"].attrs == {"long_name": "bank-angle rate limit", "units": "deg/s",
                                                           "key": "aircraft.bank_rate_deg_per_s"}
    for ax in plan.axes:
        assert (ax.long_name, ax.units) == key_metadata(ax.key)
    for name, c in coords.items():
        assert c.attrs["units"] and c.attrs["long_name"], name


def _imports() -> dict[str, set[str]]:
    """module -> the package modules it imports anywhere in its source (lazy imports
    included), the package itself left out: ``uavwind/__init__`` is the facade that imports
    the API, and every ``from . import x`` passes through it."""
    modules = {}
    for f in PACKAGE.rglob("*.py"):
        parts = ("uavwind",) + f.relative_to(PACKAGE).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    graph = {}
    for name, f in modules.items():
        package = name if f.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                deps |= {target} | {f"{target}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names}
        graph[name] = {d for d in deps if d in modules and d not in (name, "uavwind")}
    return graph


def test_the_module_graph_has_no_cycle():
    graph = _imports()
    store, dataset = "uavwind.results.store", "uavwind.results.dataset"
    assert "uavwind.results.simulation" in graph[store] and store not in graph["uavwind.results.simulation"]
    assert dataset in graph[store] and not graph[dataset] & {store, "uavwind.api"}
    done, path = set(), []

    def visit(m):
        assert m not in path, "import cycle: " + " -> ".join(path[path.index(m):] + [m])
        if m in done:
            return
        path.append(m)
        for d in sorted(graph[m]):
            visit(d)
        path.pop()
        done.add(m)

    for m in sorted(graph):
        visit(m)


# The layers of docs/layout.md, in order: a module imports only from its own layer and
# the ones above it (the leaves first, the public faces last).
LAYERS = (("uavwind.errors", "uavwind.numerics", "uavwind.trig", "uavwind.registry", "uavwind.settings", "uavwind.runtime",
           "uavwind.filenames"),
          ("uavwind.wind",), ("uavwind.model",), ("uavwind.estimation",), ("uavwind.guidance",), ("uavwind.optimal",), ("uavwind.config",),
          ("uavwind.simulation",),
          ("uavwind.results",), ("uavwind.montecarlo",), ("uavwind.api", "uavwind.cli", "uavwind.__main__"))


def test_the_public_functions_are_not_shadowed_by_subpackages():
    """``uavwind.sweep`` stays the function once every subpackage is imported (a subpackage
    called ``sweep`` would replace it as an attribute of the package)."""
    import importlib

    import uavwind
    from uavwind import api

    for f in PACKAGE.rglob("*.py"):
        parts = ("uavwind",) + f.relative_to(PACKAGE).with_suffix("").parts
        if parts[-1] != "__main__":
            importlib.import_module(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    assert uavwind.sweep is api.sweep and uavwind.simulate is api.simulate and uavwind.estimate is api.estimate


def test_imports_flow_down_the_layers():
    def layer(module):
        return next(i for i, names in enumerate(LAYERS) if any(module == n or module.startswith(n + ".") for n in names))

    graph = _imports()
    assert all(any(m == n or m.startswith(n + ".") for names in LAYERS for n in names) for m in graph if m != "uavwind")
    upward = [(m, d) for m, deps in graph.items() if m != "uavwind" for d in deps if layer(d) > layer(m)]
    assert not upward, f"imports against the layers: {upward}"


STRATEGIES = ["reference", "airspeed", "heading", "airspeed+heading"]
FREQUENCIES = [1e-4, 1e-3, 1e-2, 5e-2]
FREQ_KEY = "wind.sinusoidal.frequency_rad_per_ft"


def _sweep_like(benefits, seeds=2, headings=(0.0, 90.0, 180.0, 270.0)):
    """A dataset shaped like a sweep's (strategy, frequency, seed, heading) with the reference
    at power 1 and strategy s at 1 - benefits[s][frequency][seed] at every heading (so its
    per-seed benefit is exactly that); energy-corrected power a tenth of the saving."""
    b = np.asarray(benefits, float)  # (strategy but reference, frequency, seed)
    power = np.ones((len(STRATEGIES), len(FREQUENCIES), seeds, len(headings)))
    power[1:] -= b[..., None]
    dims = ("strategy", "frequency", "seed", "heading")
    cfg = config.load(CONFIGS / "quick.toml").to_dict()
    # Envelope: one airspeed flight above V_max and beyond the altitude band (one flight, counted
    # once), one heading flight above the load factor.
    envelope = {name: np.zeros(power.shape) for name in metrics.ENVELOPE}
    envelope["above_vmax_fraction"][1, 0, 0, 0] = 0.1
    envelope["altitude_band_fraction"][1, 0, 0, 0] = 0.2
    envelope["load_factor_fraction"][2, 1, 1, 2] = 0.01
    return xr.Dataset(
        {"mean_power": (dims, power), "energy_corrected_power": (dims, 1 - (1 - power) / 10),
         **{name: (dims, v) for name, v in envelope.items()}},
        coords={"strategy": STRATEGIES,
                "frequency": ("frequency", FREQUENCIES, {"long_name": "wind frequency", "units": "rad/ft", "key": FREQ_KEY}),
                "seed": np.arange(seeds), "heading": ("heading", list(headings), {"long_name": "initial heading", "units": "deg"})},
        attrs={"trim_power": 1.0, "config": json.dumps(cfg)},
    )


# Per-seed benefits: airspeed near 1 % with seeds 0.5 % apart (t(0.975, 1) = 12.7: an interval
# of +- 3.2 %, far beyond the means); heading near -0.5 % with a narrow interval; airspeed+heading the same in both seeds.
BENEFITS = [[[0.0075, 0.0125]] * 4, [[-0.005, -0.0049]] * 4, [[0.002, 0.002], [0.003, 0.003], [0.004, 0.004], [0.005, 0.005]]]


@pytest.fixture
def benefit_fig():
    fig = plots.benefit_plot(_sweep_like(BENEFITS))
    yield fig
    plt.close(fig)


def test_benefit_panels_share_a_y_range_set_by_the_means_and_mark_clipped_intervals(benefit_fig):
    axes = benefit_fig.axes
    assert len(axes) == 2  # one panel per measure
    assert axes[0].get_ylim() == axes[1].get_ylim()
    lo, hi = axes[0].get_ylim()
    means = [100 * np.mean(b) for b in np.asarray(BENEFITS).reshape(-1, 2)] + [0.0]  # percent; zero shown
    span = max(means) - min(means)
    assert min(means) - 0.11 * span <= lo < min(means) and max(means) < hi <= max(means) + 0.11 * span
    # The airspeed interval (+- 3.2 %) runs off both edges at every frequency: marked there;
    # the other intervals, and every energy-corrected one (a tenth of it), fit inside.
    color = plots._style("airspeed", 0)["color"]
    marks = [line for line in axes[0].get_lines() if line.get_gid() == "clipped"]
    assert {m.get_color() for m in marks} == {color} and all(m.get_clip_on() is False for m in marks)
    assert sorted(float(y) for m in marks for y in m.get_ydata()) == [lo] * 4 + [hi] * 4
    assert not [line for line in axes[1].get_lines() if line.get_gid() == "clipped"]
    assert "runs off the axis" in benefit_fig.get_suptitle()


def test_benefit_strategies_have_markers_at_the_sampled_values_and_distinct_styles(benefit_fig):
    for ax in benefit_fig.axes:
        bars = {c.get_label(): c for c in ax.containers}
        assert list(bars) == STRATEGIES[1:]
        styles = set()
        gap = np.diff(np.log10(FREQUENCIES)).min()
        for name, c in bars.items():
            line = c.lines[0]
            assert c.has_yerr and line.get_marker() not in (None, "None", "", " ")
            # At the sampled frequencies, set apart by less than a fifth of their spacing.
            np.testing.assert_allclose(np.log10(line.get_xdata()), np.log10(FREQUENCIES), atol=0.21 * gap)
            styles.add((line.get_color(), str(line.get_linestyle()), line.get_marker()))
        colors, lines, markers = zip(*styles)
        assert len(set(colors)) == len(set(lines)) == len(set(markers)) == len(bars)
        assert ax.get_xscale() == "log"


def test_benefit_vs_heading_says_the_measure_and_mean_over_seeds_with_intervals():
    ds = _sweep_like(BENEFITS)
    ds["mean_power"][{"strategy": 1, "heading": 1, "seed": 0}] = 0.9  # airspeed, heading 90, seed 0: 10 %
    fig = plots.benefit_heading_plot(ds)
    try:
        assert [ax.get_title() for ax in fig.axes] == ["mean power (paper's measure)", "energy-corrected mean power"]
        for ax, measure in zip(fig.axes, metrics.MEASURES):
            assert measure in ax.get_ylabel() and "mean over 2 seeds" in ax.get_ylabel()
            bars = {c.get_label(): c for c in ax.containers}
            assert list(bars) == STRATEGIES[1:] and all(c.has_yerr for c in bars.values())
        # At the config's frequency (0.05 rad/ft): airspeed's seeds 10 % and 1.25 % at heading 90.
        y = fig.axes[0].containers[0].lines[0].get_ydata()
        np.testing.assert_allclose(y, [1.0, (10 + 1.25) / 2, 1.0, 1.0])
        assert fig.axes[0].get_ylim() == fig.axes[1].get_ylim()
        assert "mean over 2 seeds" in fig.get_suptitle() and "0.05" in fig.get_suptitle()
    finally:
        plt.close(fig)


def test_trajectory_title_names_the_wind_model_its_values_the_heading_and_the_seed(monkeypatch, tmp_path):
    cfg = config.load(CONFIGS / "quick.toml", {"simulation.heading_deg": 135.0, "wind.seed": 7,
                                                "wind.sinusoidal.frequency_rad_per_ft": 0.02}).to_dict()
    seen = {}
    monkeypatch.setattr(plots, "_trajectory_figure", lambda tr, title, path, arrows=12: seen.setdefault("title", title))
    plots.trajectory_figure(SimpleNamespace(trajectory={}, config=cfg), tmp_path / "t.png", seed_index=3)
    title = seen["title"]
    for part in ("reference in sinusoidal wind", "initial heading 135 deg", "wind seed 7 realization 3",
                 "frequency_rad_per_ft = 0.02", "eps_m = 0.3", "mean_speed_fts = [10, 30]"):
        assert part in title, (part, title)


def test_summary_table_is_in_percent_with_intervals_beside_the_mean_and_one_row_order():
    ds = _sweep_like(BENEFITS)
    table = metrics.summary_table(ds)
    assert list(table.columns) == ["measure", "reference", "strategy", "frequency_rad_per_ft", "benefit_pct", "ci_low_pct",
                                   "ci_high_pct", "n_seeds", "excluded", "outside_envelope"]
    blocks = [g.reset_index(drop=True) for _, g in table.groupby(["measure", "reference"], sort=False)]
    assert len(blocks) == 4
    for block in blocks:  # strategy as swept, then frequency ascending: the same in every block
        assert list(block["strategy"]) == [s for s in STRATEGIES for _ in FREQUENCIES]
        assert list(block["frequency_rad_per_ft"]) == FREQUENCIES * len(STRATEGIES)
    row = table[(table.measure == "mean_power") & (table.reference == "in_wind") & (table.strategy == "airspeed")].iloc[0]
    assert row["benefit_pct"] == 1.0  # seeds 0.75 % and 1.25 %
    half = 12.706204736174707 * 0.0025 * np.sqrt(2) / np.sqrt(2) * 100  # t(0.975, 1) sd / sqrt(2), in percent
    assert row["ci_low_pct"] == round(1.0 - half, 3) and row["ci_high_pct"] == round(1.0 + half, 3)
    st = metrics.seed_statistics(metrics.benefit(ds, "energy_corrected_power", "no_wind"))
    ec = table[(table.measure == "energy_corrected_power") & (table.reference == "no_wind")]
    np.testing.assert_array_equal(ec["benefit_pct"], np.round(100 * st["mean"].transpose("strategy", "frequency").values.ravel(), 3))
    assert not any(np.signbit(table["benefit_pct"]) & (table["benefit_pct"] == 0))  # no "-0.0"
    # flights that left the envelope, per strategy and frequency (any counter > 0, once per flight)
    for block in blocks:
        counts = {(r.strategy, r.frequency_rad_per_ft): r.outside_envelope for r in block.itertuples()}
        assert counts.pop(("airspeed", FREQUENCIES[0])) == 1 and counts.pop(("heading", FREQUENCIES[1])) == 1
        assert set(counts.values()) == {0}


def test_a_categorical_axis_is_the_x_axis_in_the_configs_order():
    """Turbulence intensity (strings): one panel row, x = the intensities in sweep order."""
    ds = _sweep_like(BENEFITS).isel(frequency=[0, 1, 2])
    ds = ds.rename({"frequency": "intensity"}).assign_coords(
        intensity=("intensity", ["light", "moderate", "severe"], {"long_name": "turbulence intensity", "units": "1"}))
    fig = plots.benefit_plot(ds)
    try:
        assert len(fig.axes) == 2
        for ax in fig.axes:
            assert [t.get_text() for t in ax.get_xticklabels()] == ["light", "moderate", "severe"]
            assert "turbulence intensity" in ax.get_xlabel() and ax.get_xscale() == "linear"
            line = ax.containers[2].lines[0]  # airspeed+heading: 0.2, 0.3, 0.4 % at the three values
            np.testing.assert_allclose(np.round(line.get_xdata()), [0, 1, 2])
        y = fig.axes[0].containers[2].lines[0].get_ydata()
        np.testing.assert_allclose(y, [0.2, 0.3, 0.4])
    finally:
        plt.close(fig)


def _texts_outside(fig) -> list[str]:
    """The titles and x labels of a laid-out figure that reach past its edges."""
    fig.draw_without_rendering()
    renderer, box = fig.canvas.get_renderer(), fig.bbox
    texts = [fig._suptitle] + [t for ax in fig.axes for t in (ax.title, ax.xaxis.label)]
    out = []
    for t in texts:
        e = t.get_window_extent(renderer)
        if t.get_text() and (e.x0 < box.x0 - 0.5 or e.x1 > box.x1 + 0.5 or e.y0 < box.y0 - 0.5 or e.y1 > box.y1 + 0.5):
            out.append(t.get_text())
    return out


@pytest.mark.parametrize("config_path, overrides", [
    ("glider.toml", {}),  # six strategies, no power: the longest title
    ("quick.toml", {"sweep.axes": {"wind.seed": [0, 1, 2]}}),  # an axis with a long description
], ids=["glider-shear", "wind-seed"])
def test_no_title_or_axis_label_is_cut_off_at_the_figures_edge(config_path, overrides):
    from helpers import fake_dataset

    ds = fake_dataset(CONFIGS / config_path, overrides)
    for draw in (plots.benefit_plot, plots.benefit_heading_plot):
        fig = draw(ds)
        try:
            assert _texts_outside(fig) == []
            words = lambda text: text.split()
            assert words(fig.get_suptitle())[:2] == ["Benefit", "vs"]  # rewrapped, not shortened
        finally:
            plt.close(fig)


def test_strategies_are_set_apart_within_the_axis_range_and_between_neighbours():
    for x, n in (([0.0, 0.1], 6), ([0.0, 0.01, 0.02, 0.5], 4), ([0.0, 0.02, 0.04, 0.0636, 0.08, 0.1], 6)):
        x = np.asarray(x)
        shifts = np.array([plots.dodged(x, i, n, log=False) - x for i in range(n)])
        span, gap = np.ptp(x), np.diff(x).min()
        assert np.abs(shifts).max() <= 0.05 * span  # the outer points stay near the sampled range
        assert np.abs(shifts).max() < gap / 2  # and nearer their own value than the next one
        assert np.all(np.diff(shifts, axis=0) > 0)  # in the legend's order, evenly
    one = plots.dodged(np.array([0.05]), 0, 3, log=False)  # one value: a shift on its own scale
    assert abs(one[0] - 0.05) <= 0.01


# What the trajectory figure draws from a flight's record.
TRAJECTORY_KEYS = ("time_s", "x_ft", "y_ft", "wind_x_fts", "wind_y_fts", "airspeed_fts", "airspeed_command_fts", "heading_deg",
                   "heading_command_deg", "power_hp", "lift_coefficient", "bank_deg")


def test_a_trajectory_without_a_finite_point_says_so_on_every_panel(monkeypatch, tmp_path):
    tr = {k: np.full(5, np.nan) for k in TRAJECTORY_KEYS}
    tr["time_s"] = np.arange(5.0)
    drawn, figure = [], plots._figure
    monkeypatch.setattr(plots, "_figure", lambda **kwargs: drawn.append(figure(**kwargs)) or drawn[-1])  # keep it to look at
    plots._trajectory_figure(tr, "a non-finite flight", tmp_path / "t.png")
    (fig,) = drawn
    notes = [[t.get_text() for t in ax.texts] for ax in fig.axes]
    assert len(notes) == 6 and all(any("non-finite" in n for n in panel) for panel in notes), notes


def test_drawing_figures_leaves_the_callers_matplotlib_alone(tmp_path):
    """The figures are drawn outside pyplot: the backend a notebook or script chose is the one
    it has after uavwind drew (and wrote) a figure, and pyplot holds no figure of uavwind's."""
    script = f"""
import matplotlib
matplotlib.use("svg")
import matplotlib.pyplot as plt
import numpy as np
from uavwind.results import plots
tr = {{k: np.linspace(0.0, 1.0, 5) for k in {TRAJECTORY_KEYS!r}}}
plots._trajectory_figure(tr, "a flight", {str(tmp_path / "t.png")!r})
print(matplotlib.get_backend(), len(plt.get_fignums()))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.split() == ["svg", "0"]
    assert (tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_readme_and_docs_cite_files_of_the_repository_and_the_apis_own_signatures():
    """What the README and the docs' pages cite is in a clone (no ../shared), and the
    signatures docs/getting-started.md writes out are the functions' own."""
    import inspect
    import re

    from conftest import REPO

    from uavwind import api

    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), *sorted((REPO / "docs/tutorials").glob("*.py"))]
    assert len(pages) > 10
    cited = set()
    for page in pages:
        text = page.read_text()
        assert "../shared" not in text, page
        cited |= set(re.findall(r"`((?:docs|configs|experiments|benchmarks|tests|uavwind)/[\w./-]+\.(?:md|toml|py))`", text))
    assert {"docs/NOTES.md", "docs/getting-started.md", "experiments/REPORT.md"} <= cited
    assert [c for c in sorted(cited) if not (REPO / c).exists()] == []
    # the README's links (the docs' own are checked by their build, mkdocs --strict)
    links = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", (REPO / "README.md").read_text())
    assert len(links) > 10 and [link for link in links if not (REPO / link).exists()] == []
    text = (REPO / "docs/getting-started.md").read_text()
    for fn in (api.sweep, api.simulate):
        params = [(p.name if p.kind is not p.VAR_KEYWORD else f"**{p.name}") for p in inspect.signature(fn).parameters.values()]
        documented = re.search(rf"`{fn.__name__}\(([^`]*)\)`", text).group(1)
        names = [re.sub(r"=.*", "", part.strip()) for part in documented.replace("\n", " ").split(",") if part.strip() != "*"]
        assert names == params, fn.__name__


def test_the_python_blocks_of_the_readme_and_docs_name_what_exists():
    """Every Python block of README.md and docs/*.md parses, and every uavwind module, name
    and ``uavwind.X`` attribute it uses exists (the blocks that fly sweeps are not run here;
    docs/extending.md's is, by tests/test_extending.py, and the tutorials by the docs build)."""
    import ast
    import importlib
    import re

    from conftest import REPO

    import uavwind

    blocks = [(page.name, code) for page in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
              for code in re.findall(r"```python\n(.*?)```", page.read_text(), re.S)]
    assert len(blocks) >= 4
    missing = []
    for page, code in blocks:
        tree = ast.parse(code, page)
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "uavwind":
                module = importlib.import_module(node.module)
                missing += [f"{page}: {node.module}.{a.name}" for a in node.names
                            if not hasattr(module, a.name) and importlib.util.find_spec(f"{node.module}.{a.name}") is None]
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "uavwind" and importlib.util.find_spec(a.name) is None:
                        missing.append(f"{page}: {a.name}")
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "uavwind":
                if not hasattr(uavwind, node.attr):
                    missing.append(f"{page}: uavwind.{node.attr}")
    assert missing == []
