"""The seams of the outputs: units of config keys, the coordinates of extra axes, and a
module graph that goes one way (no simulation here; the sweeps are in test_sweep.py)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import uavwind
from uavwind import config, dataset, montecarlo
from uavwind.variables import key_metadata

from conftest import CONFIGS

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
    plan = montecarlo.plan(cfg)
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
    assert "uavwind.results" in graph["uavwind.store"] and "uavwind.store" not in graph["uavwind.results"]
    assert "uavwind.dataset" in graph["uavwind.store"] and not graph["uavwind.dataset"] & {"uavwind.store", "uavwind.api"}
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
