"""The schema: every section and key a config may hold, with what each accepts, its default and
its documentation (the configuration reference of the docs).

``CORE`` holds the sections every config has; each registered component (``COMPONENTS``: wind
models, sensor models, strategies) adds its own ``[SECTION.NAME]`` table.  No component is
named here."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from uavwind.guidance import STRATEGIES
from uavwind.model.dynamics import FLIGHT_MODELS
from uavwind.model.sensors import SENSORS
import uavwind.estimation  # noqa: F401  (registers the estimating sensor models)
from uavwind.optimal.collocation import METHODS as COLLOCATION_METHODS
from uavwind.optimal.problems import PROBLEMS as OPTIMAL_PROBLEMS
from uavwind.wind import WIND_MODELS
from uavwind.settings import SEED_INDEX_MAX, SEED_MAX, Key, boolean, choice, integer, is_number, names, number, vector


def strategy_list(doc, example=""):
    def check(v):
        opts = _strategies()
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x in opts for x in v) or len(set(v)) != len(v):
            return "a non-empty list of distinct strategy names from " + ", ".join(repr(o) for o in opts)
        if "reference" not in v:
            return "a list that includes 'reference' (benefits are relative to it)"
        return None

    return Key(check, doc, example)


def _numbers(v, positive=False):
    return (
        isinstance(v, list)
        and len(v) > 0
        and all(is_number(x) and math.isfinite(x) and (x > 0 if positive else True) for x in v)
    )


def heading_grid(doc, example=""):
    def check(v):
        allowed = ("a non-empty list of distinct numbers in [0, 360), or a table {start, stop, step} with "
                   "step > 0, stop > start and every heading start + i step (below stop) in [0, 360)")
        if isinstance(v, dict):
            ok = set(v) == {"start", "stop", "step"} and all(is_number(v[k]) and math.isfinite(v[k]) for k in v)
            if not (ok and v["step"] > 0 and v["stop"] > v["start"]):
                return allowed
            last = v["start"] + (math.ceil((v["stop"] - v["start"]) / v["step"] - 1e-9) - 1) * v["step"]  # as axis_values
            return None if 0 <= v["start"] and last < 360 else allowed
        # Each heading counts once in the heading average: 360 is 0 again, a repeat twice.
        if not _numbers(v) or not all(0 <= x < 360 for x in v) or len(_dedupe_sorted(v)) != len(v):
            return allowed
        return None

    return Key(check, doc, example, table=True)


# ------------------------------------------------------------------------- sweep axes

AXIS_FORMS = (
    "a non-empty list of values, a table {min, max, count, include} (count values log-spaced from min to max, "
    "0 < min <= max, plus the values of the optional list include) or a table {start, stop, step} (stop excluded)"
)


def _dedupe_sorted(values) -> list:
    """Sorted, numbers within 1e-12 counted once; floats, or ints where every value is one
    (an integer key, e.g. a number of modes, stays an integer)."""
    values = list(values)
    whole = all(isinstance(x, int) and not isinstance(x, bool) for x in values)
    out: list = []
    for v in sorted(int(x) if whole else float(x) for x in values):
        if not out or not math.isclose(v, out[-1], rel_tol=1e-12):
            out.append(v)
    return out


def axis_values(spec) -> list:
    """The values of one sweep axis: a list as given (numbers sorted ascending), or the
    log-spaced ``{min, max, count, include}`` or linear ``{start, stop, step}`` table.
    Numbers that agree to 1e-12 count once."""
    if isinstance(spec, dict) and "count" in spec:
        return _dedupe_sorted(list(np.geomspace(spec["min"], spec["max"], spec["count"])) + list(spec.get("include", [])))
    if isinstance(spec, dict):
        n = math.ceil((spec["stop"] - spec["start"]) / spec["step"] - 1e-9)
        return [float(spec["start"] + i * spec["step"]) for i in range(n)]
    if all(is_number(x) for x in spec):
        return _dedupe_sorted(spec)
    return list(spec)


def _axis_form_problem(v) -> str | None:
    if isinstance(v, dict):
        if {"min", "max", "count"} <= set(v) <= {"min", "max", "count", "include"}:
            ok = is_number(v["min"]) and is_number(v["max"]) and 0 < v["min"] <= v["max"]
            ok = ok and isinstance(v["count"], int) and not isinstance(v["count"], bool) and v["count"] >= 1
            ok = ok and (("include" not in v) or v["include"] == [] or _numbers(v["include"], positive=True))
            return None if ok else AXIS_FORMS
        if set(v) == {"start", "stop", "step"}:
            ok = all(is_number(v[k]) for k in v) and v["step"] > 0 and v["stop"] > v["start"]
            return None if ok else AXIS_FORMS
        return AXIS_FORMS
    if not isinstance(v, list) or not v:
        return AXIS_FORMS
    if not all(isinstance(x, (int, float, str, bool)) for x in v):  # one coordinate value per point
        return ("a list of numbers, strings or booleans (a vector or matrix key is not an axis: "
                "run one sweep per value)")
    if len({json.dumps(x, sort_keys=True) for x in v}) != len(v):
        return "a list of distinct values"
    return None


def axes_table(doc, example=""):
    def check(v):
        if not isinstance(v, dict):
            return "a table of \"section.key\" = values"
        sch = schema()
        for dotted, spec in v.items():
            sec, _, key = dotted.rpartition(".")
            if sec not in sch or sec == "sweep" or key not in sch[sec] or dotted == HEADING_KEY:
                return (f"a table of \"section.key\" = values naming config keys outside [sweep] (not {dotted!r}; "
                        "headings and seeds have their own keys)")
            form = _axis_form_problem(spec)
            if form is not None:
                return f"a table whose {dotted} is {form} (not {spec!r})"
            for x in axis_values(spec):
                bad = sch[sec][key].check(x)
                if bad is not None:
                    return f"a table whose values of {dotted} are each {bad} (not {x!r})"
        return None

    return Key(check, doc, example, table=True)


HEADING_KEY = "simulation.heading_deg"


# The component kinds, by section: a component of one is chosen by name in the section and
# has its settings in its own ``[SECTION.NAME]`` table (``Strategy.keys``, ``WindModel.keys``, ...).
COMPONENTS = {"wind": WIND_MODELS, "sensors": SENSORS, "guidance": STRATEGIES}


def _strategies():
    return STRATEGIES.names()


def _wind_models():
    return WIND_MODELS.names()


def _sensors():
    return SENSORS.names()


def _flight_models():
    return list(FLIGHT_MODELS)


def interval(doc, lo=None, example="", **options):
    """[lowest, highest]: two finite numbers, lowest < highest (and >= ``lo``)."""
    def check(v):
        allowed = "[lowest, highest]: two finite numbers with lowest < highest" + (f", lowest >= {lo:g}" if lo is not None else "")
        if not (isinstance(v, list) and len(v) == 2 and all(is_number(x) and math.isfinite(x) for x in v) and v[0] < v[1]):
            return allowed
        return allowed if lo is not None and v[0] < lo else None

    return Key(check, doc, example, **options)



def number_list(doc, example="", empty: str | None = "all", **options):
    """A list of distinct finite numbers; ``empty``: what an empty one means (``None``: refused)."""
    def check(v):
        ok = isinstance(v, list) and all(is_number(x) and math.isfinite(x) for x in v) and len(set(v)) == len(v)
        if ok and (v or empty is not None):
            return None
        return "a list of distinct numbers" + (f" (empty: {empty})" if empty is not None else ", at least one")

    return Key(check, doc, example, **options)


def value_subsets(doc, example="", **options):
    """A table {"section.key" = [values]} of subsets of sweep axes (empty: every value)."""
    def check(v):
        ok = isinstance(v, dict) and all(isinstance(k, str) and isinstance(x, list) and x for k, x in v.items())
        return None if ok else 'a table {"section.key" = [values]} (each a non-empty list of the axis\'s values)'

    return Key(check, doc, example, table=True, **options)


# The sections every config has.  Components add theirs (``schema``): a wind model its
# [wind.NAME] table, a sensor model its [sensors.NAME] table, a strategy its [guidance] options.
CORE: dict[str, dict[str, Key]] = {
    "aircraft": {
        "weight_lb": number("aircraft weight m g [lb]", 0, lo_open=True, example="44.0"),
        "wing_area_ft2": number("wing reference area S [ft^2]", 0, lo_open=True, example="9.04"),
        "cd0": number("zero-lift drag coefficient C_D0", 0, lo_open=True, example="0.02"),
        "k": number("induced-drag factor K in C_D = C_D0 + K C_L^2", 0, lo_open=True, example="0.045"),
        "cl_max": number("maximum lift coefficient (also sets V_min = 1/sqrt(rho_bar C_Lmax))", example="1.4"),
        "cl_min": number("minimum lift coefficient", example="0.0"),
        "bank_max_deg": number("bank-angle bound |mu| [deg]", 0, 90, lo_open=True, hi_open=True, example="30.0"),
        "power_max": number("upper bound on normalized power P/(m g V_n)", example="0.10"),
        "power_min": number("lower bound on normalized power", example="0.0"),
        "v_max_fts": number("maximum airspeed, also the normalization speed V_n [ft/s]", 0, lo_open=True, example="134.5"),
        "power_rate_frac_per_s": number("power rate limit, fraction of power_max per second", 0, lo_open=True, example="1.0"),
        "cl_rate_per_s": number("lift-coefficient rate limit [1/s]", 0, lo_open=True, example="0.3"),
        "bank_rate_deg_per_s": number("bank-angle rate limit [deg/s]", 0, lo_open=True, example="10.0"),
        "load_factor_max": number("envelope: limit load factor L/(m g); steps above it are counted in the health, "
                                  "not prevented (default 3.8, the FAR 23 normal category)", 1, example="3.8", default=3.8),
    },
    "atmosphere": {
        "altitude_ft": number("flight altitude for the ISA density (troposphere) [ft]", 0, 36089, example="15000.0"),
    },
    "tracking": {
        "k_v": number("airspeed tracking gain K_V, per normalized time (multiply 1/s by V_n/g)", 0, lo_open=True, example="2.0"),
        "k_psi": number("heading tracking gain K_Psi, per normalized time", 0, lo_open=True, example="2.0"),
        "k_gamma": number("flight-path tracking gain K_gamma, per normalized time", 0, lo_open=True, example="2.0"),
        "cancel_wind_rates": boolean("the tracking law cancels the true wind rates W_V', W_Psi', W_gamma' (the paper's "
                                     "feedback linearization: the inner loop knows them exactly, whatever the sensors); "
                                     "false: an autopilot without wind feedforward, which feeds back only its "
                                     "tracking errors", example="true", default=True),
    },
    "guidance": {
        "strategy": choice("guidance strategy", _strategies, example='"reference"'),
        "update_s": number("guidance update interval Delta t [s]; a whole multiple of dt_s", 0, lo_open=True, example="4.0"),
        "dv_max_fts": number("bound on each airspeed adjustment |Delta V| [ft/s]", 0, example="5.0"),
        "dpsi_max_deg": number("bound on each heading adjustment |Delta Psi| [deg]", 0, 180, example="30.0"),
        "dgamma_max_deg": number("3-D strategies: bound on each flight-path adjustment |Delta gamma| [deg]", 0, 90,
                                 example="10.0", default=10.0),
        "altitude_band_ft": vector("3-D strategies: [lowest, highest] altitude relative to the start [ft] that the "
                                   "projected climb of an update may reach (a constraint of the one-step problem); "
                                   "must contain 0", 2, example="[-100.0, 100.0]", default=[-100.0, 100.0]),
    },
    "simulation": {
        "duration_s": number("flight time t_f [s]; a whole multiple of update_s", 0, lo_open=True, example="1200.0"),
        "dt_s": number("RK4 step [s]", 0, lo_open=True, example="0.02"),
        "heading_deg": number("initial heading Psi_0 [deg], clockwise from north", example="0.0", dim="heading"),
        "initial_airspeed_offset_fts": number("initial airspeed minus V_ref [ft/s]", example="0.0"),
        "envelope_altitude_ft": number("envelope: largest altitude change |h - h_0| [ft] counted as inside it (the density "
                                       "is that of atmosphere.altitude_ft throughout; 1,000 ft changes it by about 3 %)",
                                       0, lo_open=True, example="1000.0", default=1000.0),
        "dtype": choice("floating-point precision", lambda: ["float64", "float32"], example='"float64"'),
        "flight": choice('flight model: "3d" (the full point mass) or "level" (the paper\'s level-flight model: '
                         "gamma held at 0, C_L from Eq. CL_control)", _flight_models,
                         example='"3d"', default="3d"),
        "max_steps": integer("largest number of RK4 steps per flight (duration_s / dt_s) accepted: a guard against "
                             "absurd work; raise it to fly longer", 1, example="10000000", default=10_000_000),
    },
    "wind": {
        "model": names("wind field model, or a list of models whose fields are summed; the settings of each are in "
                       "[wind.MODEL]", _wind_models, example='["boundary_layer", "turbulence"]'),
        "seed": integer("base seed of the random wind parameters (realization i uses (seed, i))", 0, example="0", default=0,
                        hi=SEED_MAX),
    },
    "optimal": {
        "problem": choice("optimal-control problem of `uavwind optimize`: min_shear_loop (Zhao's least shear of a "
                          "closed energy-neutral loop in the linear boundary layer), max_gain_loop (the periodic "
                          "flight of greatest energy-height gain per cycle in the configured wind) or window_energy "
                          "(the least mean energy-corrected power over a window from the flight's initial state)", lambda: list(OPTIMAL_PROBLEMS),
                          example='"min_shear_loop"', default="min_shear_loop"),
        "method": choice("collocation: hermite_simpson (4th order) or trapezoidal (2nd order)",
                         lambda: list(COLLOCATION_METHODS), example='"hermite_simpson"', default="hermite_simpson"),
        "nodes": integer("mesh nodes of the transcription (uniform in time)", 3, example="41", default=41, hi=2001),
        "loop_time_s": interval("[shortest, longest] loop time [s]", 0.0, example="[10.0, 30.0]", default=[10.0, 30.0]),
        "airspeed_min_fts": number("lowest airspeed along the optimum [ft/s] (the highest is aircraft.v_max_fts)", 0,
                                   lo_open=True, example="10.0", default=10.0),
        "flight_path_max_deg": number("largest |flight-path angle| along the optimum [deg]", 0, 90, lo_open=True,
                                      hi_open=True, example="75.0", default=75.0),
        "altitude_band_ft": interval("[lowest, highest] altitude along the optimum relative to the start [ft]",
                                     example="[0.0, 1000.0]", default=[0.0, 1000.0]),
        "load_factor_min": number("lowest load factor L / (m g) along the optimum (the highest is "
                                  "aircraft.load_factor_max)", example="-2.0", default=-2.0),
        "heading_range_deg": interval("[lowest, highest] heading along the optimum [deg] (window_energy and the bound: "
                                      "relative to the initial heading)", example="[-225.0, 225.0]",
                                      default=[-225.0, 225.0]),
        "window_s": number("window_energy: the window T [s] over which the energy a field offers is taken", 0,
                           lo_open=True, example="60.0", default=60.0),
        "terminal": choice('window_energy: "free" (any final state), "energy_neutral" (h + V^2/(2g) back at its '
                           'initial value) or "steady" (V and gamma back at their initial values)',
                           lambda: ["free", "energy_neutral", "steady"], example='"steady"', default="steady"),
        "turn_deg": number("max_gain_loop: the heading turned per cycle [deg] (0: straight; min_shear_loop: 360)",
                           example="360.0", default=360.0),
        "closed": boolean("max_gain_loop: x and y back at the start (a loop over the ground; min_shear_loop: true)",
                          example="true", default=True),
        "shear_max_per_s": number("largest shear beta the problem may choose [1/s]", 0, lo_open=True, example="1.0",
                                  default=1.0),
        "guess_loop_time_s": number("the initial guess's loop time [s]", 0, lo_open=True, example="24.0", default=24.0),
        "guess_shear_per_s": number("the initial guess's shear [1/s]", 0, example="0.08", default=0.08),
        "tolerance": number("IPOPT's convergence tolerance (its tol)", 0, lo_open=True, example="1e-8", default=1e-8),
        "max_iterations": integer("IPOPT's iteration limit (its max_iter)", 1, example="1000", default=1000),
    },
    "bound": {
        "seeds": integer("the optimum beside the strategies in a sweep (optimal.bound): on the first N seed indices "
                         "(0: no bound)", 0, example="2", default=0),
        "headings_deg": number_list("the sweep headings the optimum is computed at, each one of the sweep's "
                                    "headings_deg (empty: every heading) [deg]", example="[0.0, 90.0]", default=[]),
        "values": value_subsets("the values of each sweep axis the optimum is computed at (each one of the axis's "
                                "values; an axis not named: every value)",
                                example='{"wind.sinusoidal.frequency_rad_per_ft" = [0.001]}', default={}),
        "window_s": number("the optimum's window: 0, the whole flight as one transcription (a bound on every flight "
                           "from the same start); else receding windows stitched, each ending as optimal.terminal "
                           "says (greedy: no bound) [s]", 0, example="0.0", default=0.0),
        "node_spacing_s": number("time between the transcription's mesh nodes, its resolution (a window's nodes follow "
                                 "from it) [s]", 0, lo_open=True, example="1.5", default=1.5),
        "starts_deg": number_list("initial guesses, each the closed loop turning to the window's initial heading plus "
                                  "this offset; the best converged solution is kept (IPOPT finds local optima) [deg]",
                                  example="[0.0, -90.0, 90.0, 180.0]", default=[0.0, -90.0, 90.0, 180.0], empty=None),
        "windows": integer("with window_s > 0: windows stitched per flight (0: as many as cover the flight)", 0,
                           example="0", default=0),
    },
    "sensors": {
        "model": choice("what the strategy measures; its settings are in [sensors.MODEL]", _sensors,
                        example='"exact"', default="exact"),
    },
    "sweep": {
        "strategies": strategy_list("strategies to evaluate; must include 'reference'", example='["reference", "airspeed", "airspeed+heading"]'),
        "headings_deg": heading_grid("initial headings [deg], distinct, in [0, 360): a list, or {start, stop, step} with stop excluded", example="{start = 0, stop = 360, step = 5}"),
        "seeds": integer("number of wind realizations (seed indices 0 .. seeds-1 of the base seed)", 1, example="8",
                         hi=SEED_INDEX_MAX + 1),
        "axes": axes_table(
            'grid axes: {"section.key" = values}, values a list, {min, max, count, include} (log-spaced) or {start, stop, step}',
            example='{"wind.sinusoidal.frequency_rad_per_ft" = {min = 1e-4, max = 1e-1, count = 24, include = [0.05]}}',
        ),
        "values_per_chunk": integer("values of the last axis per work chunk (the unit of progress and of the zarr chunks)", 1,
                                    example="1", default=1),
    },
}

# Keys that moved; a config that still uses one is told where to.
_MOVED = {
    ("wind.sinusoidal", "seed"): "[wind] seed",
    ("sweep", "frequencies_rad_per_ft"): '[sweep] axes = {"wind.sinusoidal.frequency_rad_per_ft" = ...}',
    ("sweep", "frequencies_per_chunk"): "[sweep] values_per_chunk",
    # Strategy options: each strategy reads its own [guidance.NAME] table.
    ("guidance", "autodiff"): "each one-step strategy's own table, [guidance.NAME] autodiff (e.g. [guidance.exact] autodiff)",
    ("guidance", "objective"): "each one-step strategy's own table, [guidance.NAME] objective (e.g. [guidance.safeguarded_3d] objective)",
    ("guidance", "exact_grid"): "[guidance.exact] grid and [guidance.exact_3d] grid (each strategy has its own table)",
    ("guidance", "exact_grid_gamma"): "[guidance.exact_3d] grid_gamma (each strategy has its own table)",
    ("guidance", "exact_iterations"): "[guidance.exact] iterations and [guidance.exact_3d] iterations (each strategy has its own table)",
    ("guidance", "horizon_s"): "each planner's own table, [guidance.NAME] horizon_s (NAME horizon, horizon_3d, clairvoyant or clairvoyant_3d)",
    ("guidance", "segments"): "each planner's own table, [guidance.NAME] segments (NAME horizon, horizon_3d, clairvoyant or clairvoyant_3d)",
    ("guidance", "iterations"): "each planner's own table, [guidance.NAME] iterations (NAME horizon, horizon_3d, clairvoyant or clairvoyant_3d)",
    ("guidance", "rollout_dt_s"): "each planner's own table, [guidance.NAME] rollout_dt_s (NAME horizon, horizon_3d, clairvoyant or clairvoyant_3d)",
    ("guidance", "horizon_weight"): "each planner's own table, [guidance.NAME] weight (NAME horizon, horizon_3d, clairvoyant or clairvoyant_3d)",
    ("guidance", "prediction"): "the table of the planners that predict the wind, [guidance.horizon] prediction and [guidance.horizon_3d] prediction",
    ("guidance", "track_samples"): "the table of the planners that predict the wind, [guidance.horizon] track_samples and [guidance.horizon_3d] track_samples",
}


_SCHEMA: list = [None, None, None]  # (registered components' identities, the components, the schema)


def schema() -> Mapping[str, Mapping[str, Key]]:
    """Every section and key: ``CORE`` plus the tables of the registered components.

    Rebuilt whenever the registries change, so a wind model, sensor or strategy registered
    after import (a user's own module) is configurable like the built-in ones. Read-only;
    components are immutable, so a registered one's keys never change.
    """
    registered = [(section, name, component) for section, registry in COMPONENTS.items()
                  for name, component in registry.items()]
    identity = tuple((section, name, id(component)) for section, name, component in registered)
    if _SCHEMA[0] == identity:  # _SCHEMA[1] keeps the components alive, so no identity is reused
        return _SCHEMA[2]
    out: dict[str, Mapping[str, Key]] = {}
    for section, keys in CORE.items():
        out[section] = MappingProxyType(dict(keys))
        for sec, name, component in registered:
            if sec == section and component.keys:
                out[f"{section}.{name}"] = MappingProxyType(dict(component.keys))
    _SCHEMA[:] = [identity, registered, MappingProxyType(out)]
    return _SCHEMA[2]


def key_spec(dotted: str) -> Key:
    """The ``Key`` of a dotted ``section.key`` name."""
    sec, _, key = dotted.rpartition(".")
    return schema()[sec][key]


AXES_PREFIX = "sweep.axes."


def _all_keys_text(sch):
    return "; ".join(f"[{s}] " + ", ".join(keys) for s, keys in sch.items())


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")  # |mu| would end the cell


def _toml_value(value) -> str:
    if isinstance(value, Mapping):
        bare = lambda k: k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)
        return "{" + ", ".join(f"{bare(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    return json.dumps(value)  # numbers, strings, lists and booleans are written alike in TOML


def markdown_reference(base: Mapping | None = None) -> str:
    """The table of every section and key (the docs' configuration reference), as Markdown.

    Args:
        base: a config's tables (``configs/scaneagle.toml``'s, the defaults of NOTES section 2)
            whose values are shown for the required keys, which have no default of their own.

    Returns:
        One row per key: its section, name, doc, what it allows (the text its check gives for
        a value it refuses), its default and an example.
    """
    lines = ["| section | key | meaning | allowed | default | example |", "| --- | --- | --- | --- | --- | --- |"]
    refused = object()
    for section, keys in schema().items():
        table = base or {}
        for part in section.split("."):
            table = table.get(part, {}) if isinstance(table, Mapping) else {}
        for key, spec in keys.items():
            if not spec.required:
                default = f"`{_cell(_toml_value(spec.default))}`"
            elif key in table:
                default = f"required; `{_cell(_toml_value(table[key]))}` in scaneagle.toml"
            else:
                default = "required"
            lines.append(f"| `[{section}]` | `{key}` | {_cell(spec.doc)} | {_cell(spec.check(refused))} | {default} "
                         f"| `{_cell(spec.example)}` |")
    return "\n".join(lines)
