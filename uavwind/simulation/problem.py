"""A validated config normalized into a ``Problem``: everything one flight needs.

Each component normalizes its own table through ``model.normalization.Scales`` (the only
unit conversion): the wind model its ``[wind.NAME]`` table, the sensor model its
``[sensors.NAME]``, every strategy the config flies its ``[guidance.NAME]`` (its static
options configure it, its numeric options become ``Model.strategies[name]``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavwind import guidance, wind
from uavwind.wind.base import wind_key  # noqa: F401  (the realizations' key, here beside sensor_key)
from uavwind.config.validation import Config, component_names, component_table, flown_strategies
from uavwind.errors import ConfigError
from uavwind.guidance.base import GuidanceParams
from uavwind.model import sensors
from uavwind.model.aircraft import Aircraft, reference_flight_path, unpowered, v_ref
from uavwind.model.dynamics import FlightState
from uavwind.model.normalization import Scales, isa_density
from uavwind.model.tracking import TrackingGains
from uavwind.simulation.flight import SENSOR_STREAM, Components, Envelope, Model, Schedule


@dataclass(frozen=True)
class Problem:
    """Everything one flight needs, normalized.

    Attributes:
        model: the parameter pytree (wind holds the *spec*; it is realized from a key).
        schedule: the static time grid.
        components: the wind model, the configured strategy and the sensor model (static).
        dtype: the floating dtype of every leaf.
        scales: the normalization, for reporting.
        base_seed: base seed of the wind realizations and sensor errors (``[wind] seed``).
        config: the resolved config it came from.
        strategies: ``{name: configured strategy}`` of every strategy the config flies
            (``[guidance] strategy`` and ``[sweep] strategies``).
    """

    model: Model
    schedule: Schedule
    components: Components
    dtype: Any
    scales: Scales
    base_seed: int
    config: Config
    strategies: Any = None

    @property
    def wind_model(self) -> wind.WindModel:
        return self.components.wind_model

    @property
    def strategy(self) -> guidance.Strategy:
        return self.components.strategy


def _frozen(value):
    """A hashable stand-in for a TOML value (tables and arrays as sorted tuples; a scalar with
    its type, so 1, 1.0 and True are told apart)."""
    if isinstance(value, Mapping):
        return tuple(sorted((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return type(value).__name__, value


def _read_only(tree):
    """``tree`` with its NumPy leaves made read-only: cached results are shared by every
    Problem normalized from equal tables, so none may be written in place."""
    for leaf in jax.tree_util.tree_leaves(tree):
        if isinstance(leaf, np.ndarray):
            leaf.setflags(write=False)
    return tree


def _memo(fn):
    """``fn(component, table, scales, *rest)`` computed once per distinct input.

    A sweep normalizes its config once per value of every axis, and each value changes one
    key: the parts of the problem whose tables it leaves alone come from here (components
    normalize pure functions of their table). Keyed by the component's identity, so a
    component registered again under the same name is normalized afresh.
    """
    cache: dict = {}

    def call(component, table, *rest):
        key = (id(component), _frozen(table), *rest)
        hit = cache.get(key)
        if hit is None or hit[0] is not component:
            if len(cache) >= 256:
                cache.clear()
            hit = cache[key] = (component, _read_only(fn(component, table, *rest)))
        return hit[1]

    return call


_normalized = _memo(lambda component, table, scales: component.normalize(table, scales))
_configured = _memo(lambda component, table, scales: component.configure(table, scales))


def _component(kind: str, registry, cfg: Config, scales: Scales):
    """(component, normalized parameters) of the ``[kind] model`` chosen in ``cfg``; a list
    of wind models is their sum (``wind.sum_of``)."""
    chosen = [registry.get(name) for name in component_names(cfg.data, kind)]
    tables = [component_table(cfg.data, kind, c) for c in chosen]
    if len(chosen) == 1:
        return chosen[0], _normalized(chosen[0], tables[0], scales)
    combined = wind.sum_of(tuple(chosen))
    return combined, _normalized(combined, tables, scales)


def _aircraft(table: Mapping, altitude_ft: float, scales: Scales, dtype) -> tuple[Aircraft, Any, Any]:
    """(aircraft, V_ref, gamma_ref) of an ``[aircraft]`` table, as NumPy leaves."""
    a = table
    rho = isa_density(altitude_ft)
    aircraft = Aircraft(
        rho_bar=scales.density(rho, a["wing_area_ft2"]),
        cd0=a["cd0"],
        k=a["k"],
        cl_min=a["cl_min"],
        cl_max=a["cl_max"],
        bank_max=scales.angle(a["bank_max_deg"]),
        power_min=a["power_min"],
        power_max=a["power_max"],
        v_max=scales.speed(a["v_max_fts"]),
        # NOTES 4.i: rates from the dimensional figures, per normalized time.
        power_rate=scales.per_time(a["power_rate_frac_per_s"] * a["power_max"]),
        cl_rate=scales.per_time(a["cl_rate_per_s"]),
        bank_rate=scales.per_time(scales.angle(a["bank_rate_deg_per_s"])),
    )
    aircraft = jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), aircraft)
    # 0 unless P_max cannot hold level flight
    return aircraft, np.asarray(v_ref(aircraft), dtype), np.asarray(reference_flight_path(aircraft), dtype)


_aircraft_memo = _memo(lambda cls, table, *rest: _aircraft(table, *rest))


def normalize(cfg: Config) -> Problem:
    """Build the normalized ``Problem`` of a validated config."""
    a, trk, gd, sim = cfg["aircraft"], cfg["tracking"], cfg["guidance"], cfg["simulation"]
    scales = Scales(speed_fts=float(a["v_max_fts"]), weight_lb=float(a["weight_lb"]))
    dtype = jnp.dtype(sim["dtype"])
    aircraft, airspeed, flight_path = _aircraft_memo(Aircraft, a, float(cfg["atmosphere"]["altitude_ft"]), scales, dtype)
    gains = TrackingGains(trk["k_v"], trk["k_psi"], trk["k_gamma"])
    params = GuidanceParams(
        update_interval=scales.time(gd["update_s"]),
        dv_max=scales.speed(gd["dv_max_fts"]),
        dpsi_max=scales.angle(gd["dpsi_max_deg"]),
        dgamma_max=scales.angle(gd["dgamma_max_deg"]),
        altitude_band=np.asarray([scales.length(h) for h in gd["altitude_band_ft"]]),
    )
    def cast(tree):
        # NumPy leaves: a jnp.asarray per leaf dispatches an XLA convert each (about 20 ms
        # per normalize, paid per value of every sweep axis); jit takes them as they are.
        return jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), tree)

    initial = cast(FlightState(
        position=np.zeros(3),
        airspeed=airspeed + scales.speed(sim["initial_airspeed_offset_fts"]),
        heading=scales.angle(sim["heading_deg"]),
        flight_path=flight_path,
    ))
    wind_model, wind_spec = _component("wind", wind.WIND_MODELS, cfg, scales)
    sensor_model, sensor_params = _component("sensors", sensors.SENSORS, cfg, scales)
    envelope = Envelope(a["load_factor_max"], scales.length(sim["envelope_altitude_ft"]))
    tables = {name: component_table(cfg.data, "guidance", guidance.get(name)) for name in flown_strategies(cfg.data)}
    strategies = {name: _configured(guidance.get(name), table, scales) for name, table in tables.items()}
    # Only the strategies that have numeric options: the pytree's structure (and so what a
    # compiled flight is keyed by) does not change with the strategies beside them.
    options = {name: _normalized(guidance.get(name), table, scales) for name, table in tables.items()}
    options = {name: o for name, o in options.items() if jax.tree_util.tree_leaves(o)}
    model = Model(aircraft, cast(gains), cast(params), cast(wind_spec), initial, cast(sensor_params), cast(envelope),
                  cast(options))
    steps_per_update = round(gd["update_s"] / sim["dt_s"])
    schedule = Schedule(
        dt=float(scales.time(sim["dt_s"])),
        steps_per_update=int(steps_per_update),
        updates=int(round(sim["duration_s"] / gd["update_s"])),
        samples_per_update=_samples_per_update(cfg, sensor_model, strategies),
    )
    components = Components(wind_model, strategies[gd["strategy"]], sensor_model, sim["flight"],
                            unpowered=unpowered(a), cancel_wind_rates=bool(trk["cancel_wind_rates"]))
    return Problem(model, schedule, components, dtype, scales, int(cfg["wind"]["seed"]), cfg, strategies)


def _samples_per_update(cfg: Config, sensor_model, strategies) -> int:
    """Samples of a stateful sensor model per guidance interval (1 for a stateless one): at
    least as many as, and a whole multiple of, the updates of every strategy flown (its
    ``check`` has made it a whole number that divides the interval's RK4 steps)."""
    if not sensor_model.stateful:
        return 1
    table = component_table(cfg.data, "sensors", sensor_model)
    update_s = cfg["guidance"]["update_s"]
    samples = int(round(update_s * sensor_model.rate_hz(table)))
    for name, strategy in strategies.items():
        per = strategy.updates_per_interval
        if samples % per:
            raise ConfigError(
                f"{cfg.where('sensors.' + sensor_model.name, 'rate_hz')}: [sensors.{sensor_model.name}] rate_hz = "
                f"{samples / update_s:g}: must be a whole multiple of strategy {name!r}'s update rate "
                f"({per / update_s:g} Hz): the estimator samples at every update of the strategy and between them"
            )
    return samples


def sensor_key(base_seed: int, seed_index):
    """The sensor-error key of seed index ``seed_index`` (what ``flight.run`` derives)."""
    return jax.random.fold_in(wind_key(base_seed, seed_index), SENSOR_STREAM)
