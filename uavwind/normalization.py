"""Dimensional settings <-> normalized parameters.  The only module that converts units.

NOTES section 1: characteristic speed V_n = V_max, gravity g; time scale V_n/g, length
scale V_n^2/g, power scale m g V_n, density rho_bar = rho S V_n^2 / (2 m g), spatial
frequency omega V_n^2 / g, gradients and rates per normalized time (1/s times V_n/g).

``normalize(config)`` turns a validated ``Config`` into a ``Problem``: the normalized
parameter pytree, the static time grid, the chosen wind model, strategy and sensor model
(each component normalizes its own table through ``Scales``), and the scales needed to
report results back in ft, s and hp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import guidance, sensors, wind
from .aircraft import Aircraft, reference_flight_path, v_ref
from .config import Config, component_names, component_table
from .dynamics import FlightState
from .flight import SENSOR_STREAM, Components, Envelope, Model, Schedule
from .guidance.base import GuidanceParams
from .tracking import TrackingGains

GRAVITY_FTS2 = 32.174
FTS_PER_KNOT = 1852.0 / 0.3048 / 3600.0  # the international nautical mile, 1852 m
FT_LBF_PER_S_PER_HP = 550.0

# ISA troposphere (US units): sea-level temperature, lapse rate, density, g/(L R), Earth radius.
_ISA_T0_R = 518.67
_ISA_LAPSE_R_PER_FT = 0.00356616
_ISA_RHO0_SLUG_FT3 = 0.0023769
_ISA_EXPONENT = 4.2559  # g / (L R) - 1
_EARTH_RADIUS_FT = 20_855_531.5


def isa_density(altitude_ft: float) -> float:
    """ISA density [slug/ft^3] at a geometric altitude in the troposphere.

    The geometric altitude is converted to geopotential altitude first (US Standard
    Atmosphere 1976); at 15,000 ft this gives 1.4962e-3 slug/ft^3 (NOTES section 2).
    """
    geopotential = _EARTH_RADIUS_FT * altitude_ft / (_EARTH_RADIUS_FT + altitude_ft)
    theta = 1.0 - _ISA_LAPSE_R_PER_FT * geopotential / _ISA_T0_R
    return _ISA_RHO0_SLUG_FT3 * theta**_ISA_EXPONENT


@dataclass(frozen=True)
class Scales:
    """The normalization of one aircraft: V_n [ft/s], g [ft/s^2], weight m g [lb]."""

    speed_fts: float
    weight_lb: float
    gravity_fts2: float = GRAVITY_FTS2

    @property
    def time_s(self) -> float:
        """V_n / g [s]."""
        return self.speed_fts / self.gravity_fts2

    @property
    def length_ft(self) -> float:
        """V_n^2 / g [ft]."""
        return self.speed_fts**2 / self.gravity_fts2

    @property
    def power_ft_lbf_s(self) -> float:
        """m g V_n [ft lbf / s]."""
        return self.weight_lb * self.speed_fts

    # dimensional -> normalized
    def time(self, seconds):
        return seconds / self.time_s

    def length(self, feet):
        return feet / self.length_ft

    def speed(self, fts):
        return fts / self.speed_fts

    def per_time(self, per_second):
        """Gains, rates and wind gradients dW/dx [1/s] -> per normalized time."""
        return per_second * self.time_s

    def acceleration(self, fts2):
        """dW/dt [ft/s^2] -> normalized (divide by g)."""
        return fts2 / self.gravity_fts2

    @staticmethod
    def knots_to_fts(knots):
        """A speed of a standard's table [kt] -> ft/s (e.g. MIL-F-8785C's W20)."""
        return knots * FTS_PER_KNOT

    @staticmethod
    def angle(degrees: float) -> float:
        """An angle setting [deg] -> radians (headings, bounds, amplitudes)."""
        return math.radians(degrees)

    def frequency(self, rad_per_ft):
        """Spatial frequency [rad/ft] -> per normalized length."""
        return rad_per_ft * self.length_ft

    def density(self, rho_slug_ft3, wing_area_ft2):
        """rho_bar = rho S V_n^2 / (2 m g)."""
        return rho_slug_ft3 * wing_area_ft2 * self.speed_fts**2 / (2.0 * self.weight_lb)

    # normalized -> dimensional
    def to_seconds(self, t):
        return t * self.time_s

    def to_feet(self, x):
        return x * self.length_ft

    def to_fts(self, v):
        return v * self.speed_fts

    def to_hp(self, power):
        return power * self.power_ft_lbf_s / FT_LBF_PER_S_PER_HP

    @staticmethod
    def to_degrees(radians):
        """Angles for reporting (headings, bank, flight path)."""
        return np.degrees(radians)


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
    """

    model: Model
    schedule: Schedule
    components: Components
    dtype: Any
    scales: Scales
    base_seed: int
    config: Config

    @property
    def wind_model(self) -> wind.WindModel:
        return self.components.wind_model

    @property
    def strategy(self) -> guidance.Strategy:
        return self.components.strategy


def _component(kind: str, registry, cfg: Config, scales: Scales):
    """(component, normalized parameters) of the ``[kind] model`` chosen in ``cfg``; a list
    of wind models is their sum (``wind.sum_of``)."""
    chosen = [registry.get(name) for name in component_names(cfg.data, kind)]
    tables = [component_table(cfg.data, kind, c) for c in chosen]
    if len(chosen) == 1:
        return chosen[0], chosen[0].normalize(tables[0], scales)
    combined = wind.sum_of(tuple(chosen))
    return combined, combined.normalize(tables, scales)


def normalize(cfg: Config) -> Problem:
    """Build the normalized ``Problem`` of a validated config."""
    a, trk, gd, sim = cfg["aircraft"], cfg["tracking"], cfg["guidance"], cfg["simulation"]
    scales = Scales(speed_fts=float(a["v_max_fts"]), weight_lb=float(a["weight_lb"]))
    dtype = jnp.dtype(sim["dtype"])
    rho = isa_density(float(cfg["atmosphere"]["altitude_ft"]))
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
    gains = TrackingGains(trk["k_v"], trk["k_psi"], trk["k_gamma"])
    params = GuidanceParams(
        update_interval=scales.time(gd["update_s"]),
        dv_max=scales.speed(gd["dv_max_fts"]),
        dpsi_max=scales.angle(gd["dpsi_max_deg"]),
        dgamma_max=scales.angle(gd["dgamma_max_deg"]),
        altitude_band=jnp.asarray([scales.length(h) for h in gd["altitude_band_ft"]]),
    )
    cast = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), tree)
    aircraft = cast(aircraft)
    initial = FlightState(
        position=jnp.zeros(3, dtype),
        airspeed=v_ref(aircraft) + jnp.asarray(scales.speed(sim["initial_airspeed_offset_fts"]), dtype),
        heading=jnp.asarray(scales.angle(sim["heading_deg"]), dtype),
        flight_path=reference_flight_path(aircraft),  # 0 unless P_max cannot hold level flight
    )
    wind_model, wind_spec = _component("wind", wind.WIND_MODELS, cfg, scales)
    sensor_model, sensor_params = _component("sensors", sensors.SENSORS, cfg, scales)
    envelope = Envelope(a["load_factor_max"], scales.length(sim["envelope_altitude_ft"]))
    model = Model(aircraft, cast(gains), cast(params), cast(wind_spec), initial, cast(sensor_params), cast(envelope))
    steps_per_update = round(gd["update_s"] / sim["dt_s"])
    schedule = Schedule(
        dt=float(scales.time(sim["dt_s"])),
        steps_per_update=int(steps_per_update),
        updates=int(round(sim["duration_s"] / gd["update_s"])),
    )
    components = Components(wind_model, guidance.build(gd["strategy"], gd), sensor_model, sim["flight"],
                            unpowered=a["power_max"] == a["power_min"])
    return Problem(model, schedule, components, dtype, scales, int(cfg["wind"]["seed"]), cfg)


def wind_key(base_seed: int, seed_index):
    """The key of realization ``seed_index``: depends on (base seed, index) alone."""
    return jax.random.fold_in(jax.random.key(base_seed), seed_index)


def sensor_key(base_seed: int, seed_index):
    """The sensor-error key of seed index ``seed_index`` (what ``flight.run`` derives)."""
    return jax.random.fold_in(wind_key(base_seed, seed_index), SENSOR_STREAM)
