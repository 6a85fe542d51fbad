"""Closed-loop dynamic soaring: fly an optimal periodic loop by following its path.

Bird & Langelaan close the loop on dynamic soaring: plan the loop, follow it with feedback,
re-plan with the estimated shear.  ``dynamic_soaring`` follows a loop that ``uavwind
optimize`` computed for the same aircraft (``[guidance.dynamic_soaring] loop``: the
``--out`` directory of a ``min_shear_loop`` or ``max_gain_loop`` solve; Zhao's loop of
``configs/zhao.toml`` with the flown aircraft's settings, or inside a margin of its V_max
and load factor: the follower overshoots the loop's bounds slightly).  The loop's heading turns one full
circle monotonically, so the heading itself is the loop's phase: at every update the
strategy looks up, at the measured heading, the loop's airspeed V_L, flight path gamma_L and
their schedule's rates Psi_L', gamma_L', and commands

    V_c = V_L,   Psi_c = Psi + Psi_L' / K_Psi,   gamma_c = gamma_L + gamma_L' / K_gamma

so the tracking law's first-order channels (Psi' = -K_Psi (Psi - Psi_c), gamma' = -K_gamma
(gamma - gamma_c): ``tracking``) turn at the loop's rate and converge on its flight path
(their error decays as e' = -K e); the unpowered flight-path channel's airspeed term
(sin gamma_t = sin gamma_c + K_V (V - V_c)) is the energy feedback: short of the loop's speed
the glider dives for it, above it climbs.  Each cycle is re-planned on the measurement: the
phase is the measured heading relative to the measured shear's direction (the wind's
gradient with height, dW/dh), so a loop computed for a layer blowing east is flown into
the layer as it blows (the measured dW/dh low-passed with time constant ``shear_s``: in
turbulence the gradient's fluctuations exceed a soaring shear); in a linear layer the loop's altitude does not matter (the dynamics
see only the gradient), so no altitude is tracked.

Below ``engage`` times the loop's shear (measured |dW/dh|) the strategy flies the reference
(the minimum-sink glide): a loop below its least shear loses energy every cycle.

Departure from Bird & Langelaan: the loop is computed before the flight, once, for the
configured shear (IPOPT does not run inside a compiled flight), and re-anchored each update
rather than re-solved each cycle.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, NamedTuple

import jax.numpy as jnp
import numpy as np

from uavwind.errors import ConfigError
from uavwind.filenames import OPTIMUM_JSON, OPTIMUM_ZARR
import uavwind.guidance.rate as rate
from uavwind.guidance.base import GuidanceEvents, register
from uavwind.model.dynamics import attitude, wind_rates
from uavwind.model.tracking import demands
from uavwind.settings import Key, number

TABLE_POINTS = 720  # the loop's schedule, tabulated per half degree of its heading
# What shapes a loop (the optimum has no rate limits): these must be the flown config's ...
LOOP_KEYS = ("aircraft.weight_lb", "aircraft.wing_area_ft2", "aircraft.cd0", "aircraft.k", "aircraft.cl_min",
             "aircraft.cl_max", "aircraft.bank_max_deg", "aircraft.power_min", "aircraft.power_max",
             "atmosphere.altitude_ft")
# ... and these upper bounds no looser than the flown envelope's: a loop solved inside a
# margin (a lower V_max or load factor) is flown with room for the follower's overshoot.
LOOP_BOUNDS = ("aircraft.v_max_fts", "aircraft.load_factor_max")
UPDATE_HZ = rate.update_hz("dynamic_soaring", 50.0)


def _path(v):
    return None if isinstance(v, str) and v.strip() else "a directory written by `uavwind optimize --out` (a string)"


LOOP = Key(_path, "dynamic_soaring: the loop to fly, the --out directory of `uavwind optimize` for this aircraft "
           "(e.g. configs/zhao.toml's min_shear_loop)", example='"results/zhao_loop"', default="results/zhao_loop")
SHEAR_S = number("dynamic_soaring: time constant of the low-pass filter on the measured shear dW/dh [s] (turbulence's "
                 "gradients are larger than a soaring shear)", 0, lo_open=True, example="10.0", default=10.0)
LOAD_FACTOR_LIMIT = number("dynamic_soaring: the load factor its commands may ask of the tracking law (0: no limit); "
                           "the flight-path command is capped where the loop and the gusts would ask for more", 0,
                           example="0.0", default=0.0)
ENGAGE = number("dynamic_soaring: fly the loop where the measured shear |dW/dh| is at least this fraction of the "
                "loop's, else the reference glide", 0, example="1.0", default=1.0)


class LoopSchedule(NamedTuple):
    """The loop tabulated against its heading phase (normalized; each (TABLE_POINTS,)).

    Attributes:
        phase: heading relative to the loop's first, in [0, 2 pi).
        airspeed, flight_path: V_L, gamma_L.
        heading_rate, flight_path_rate: Psi_L', gamma_L' (per normalized time).
        start_heading: the loop's first heading [rad].
        sign: +1 for a loop turning clockwise (heading increasing), -1 otherwise.
        direction: the direction of the loop's shear dW/dh [rad, clockwise from north].
        shear: the loop's |dW/dh| (per normalized time).
        engage: the ``engage`` fraction.
        shear_weight: the shear filter's weight per update, 1 - exp(-1 / (update_hz shear_s)).
        load_factor_limit: the ``load_factor_limit`` (0: none).
    """

    phase: jnp.ndarray
    airspeed: jnp.ndarray
    flight_path: jnp.ndarray
    heading_rate: jnp.ndarray
    flight_path_rate: jnp.ndarray
    start_heading: jnp.ndarray
    sign: jnp.ndarray
    direction: jnp.ndarray
    shear: jnp.ndarray
    engage: jnp.ndarray
    shear_weight: jnp.ndarray
    load_factor_limit: jnp.ndarray


class ShearEstimate(NamedTuple):
    """The filtered horizontal shear (dW_x/dh, dW_y/dh) and whether it has been started."""

    shear: jnp.ndarray
    started: jnp.ndarray


def _read_loop(path: str) -> tuple[dict, dict]:
    """(trajectory arrays, the solve's config) of an ``uavwind optimize --out`` directory."""
    import xarray as xr  # the results stack, only where a loop is read

    where = Path(path)
    if not (where / OPTIMUM_JSON).is_file() or not (where / OPTIMUM_ZARR).is_dir():
        raise ConfigError(f"[guidance.dynamic_soaring] loop = {path!r}: must be a directory written by "
                          f"`uavwind optimize CONFIG --out DIR` (with {OPTIMUM_JSON} and {OPTIMUM_ZARR}); none is there")
    meta = json.loads((where / OPTIMUM_JSON).read_text())
    ds = xr.open_zarr(where / OPTIMUM_ZARR, consolidated=False)
    return {k: np.asarray(ds[k].values, float) for k in ("airspeed_fts", "heading_deg", "flight_path_deg")} | {
        "time_s": np.asarray(ds["time"].values, float)}, meta


def schedule(trajectory: dict, scales, points: int = TABLE_POINTS) -> tuple[np.ndarray, ...]:
    """(phase, V_L, gamma_L, Psi_L', gamma_L', first heading), normalized, of a loop's
    trajectory (dimensional arrays: time_s, airspeed_fts, heading_deg, flight_path_deg):
    periodic cubic splines in time (the heading less its steady turn), their derivatives,
    resampled at ``points`` equal steps of the heading phase."""
    from scipy.interpolate import CubicSpline

    t = scales.time(trajectory["time_s"])
    psi = np.radians(trajectory["heading_deg"])
    period, turn = t[-1] - t[0], psi[-1] - psi[0]
    if not abs(abs(turn) - 2 * math.pi) < 1e-3 or not np.all(np.diff(psi) * np.sign(turn) > 0):
        raise ConfigError("[guidance.dynamic_soaring] loop: its heading must turn one full circle monotonically "
                          f"(it turns {math.degrees(turn):.1f} deg)")
    steady = turn / period
    spline = {k: CubicSpline(t - t[0], v, bc_type="periodic") for k, v in (
        ("airspeed", scales.speed(trajectory["airspeed_fts"])), ("flight_path", np.radians(trajectory["flight_path_deg"])),
        ("heading", psi - psi[0] - steady * (t - t[0])))}
    fine = np.linspace(0.0, period, 20 * points + 1)
    phase_fine = np.abs(spline["heading"](fine) + steady * fine)  # monotone from 0 to 2 pi
    phase = np.linspace(0.0, 2 * math.pi, points, endpoint=False)
    at = np.interp(phase, phase_fine, fine)
    heading_rate = spline["heading"](at, 1) + steady
    return (phase, spline["airspeed"](at), spline["flight_path"](at), heading_rate, spline["flight_path"](at, 1),
            psi[0])


@dataclass(frozen=True)
class DynamicSoaring(rate.Fast):
    """The loop follower (module docstring).

    Attributes:
        loop: the loop's directory (``loop``).
        per_interval: updates per guidance interval (``update_hz``).
    """

    loop: str = "results/zhao_loop"
    per_interval: int = 200
    STATIC: ClassVar = {"loop": ("loop", LOOP), "update_hz": ("per_interval", UPDATE_HZ)}
    OPTIONS: ClassVar = {"engage": ENGAGE, "shear_s": SHEAR_S, "load_factor_limit": LOAD_FACTOR_LIMIT}
    reads: ClassVar = (*rate.READS, *LOOP_KEYS, *LOOP_BOUNDS)

    @property
    def commands_flight_path(self) -> bool:
        return True

    def normalize(self, table, scales):
        trajectory, meta = _read_loop(table["loop"])
        loop_cfg = meta["config"]
        of_loop = lambda k: loop_cfg.get(k.split(".")[0], {}).get(k.split(".")[1])
        differ = [k for k in LOOP_KEYS if of_loop(k) != table[k]]
        looser = [k for k in LOOP_BOUNDS if not (isinstance(of_loop(k), (int, float)) and of_loop(k) <= table[k])]
        if differ or looser:
            what = [f"{', '.join(differ)} differ" for _ in differ[:1]] + [f"{', '.join(looser)} above this config's"
                                                                           for _ in looser[:1]]
            raise ConfigError(f"[guidance.dynamic_soaring] loop = {table['loop']!r}: computed for another aircraft "
                              f"({'; '.join(what)}); solve it with this config's [aircraft] and [atmosphere] (V_max and "
                              "the load factor may be lower)")
        if loop_cfg["wind"]["model"] != "boundary_layer" or loop_cfg["wind.boundary_layer"]["profile"] != "linear":
            raise ConfigError(f"[guidance.dynamic_soaring] loop = {table['loop']!r}: not a loop of the linear shear "
                              "layer ([wind] model = \"boundary_layer\", profile = \"linear\")")
        layer = loop_cfg["wind.boundary_layer"]
        shear = meta.get("shear_per_s") or layer["shear_per_s"]
        phase, v, gamma, psi_rate, gamma_rate, start = schedule(trajectory, scales)
        return LoopSchedule(phase, v, gamma, psi_rate, gamma_rate, start, np.sign(psi_rate[0]),
                            math.radians(layer["direction_deg"]), scales.per_time(shear), table["engage"],
                            -math.expm1(-1.0 / (table["update_hz"] * table["shear_s"])), table["load_factor_limit"])

    def init(self, context):
        return ShearEstimate(jnp.zeros(2, context.reference.airspeed.dtype), jnp.asarray(False))

    def update(self, measurement, state, context):
        o, ref, gains = context.options, context.reference, context.loop.gains
        flight, gradient = measurement.state, measurement.wind.gradient
        sample = gradient[:2, 2]  # dW/dh
        sample = jnp.where(jnp.isfinite(sample), sample, state.shear)
        estimate = jnp.where(state.started, state.shear + o.shear_weight * (sample - state.shear), sample)
        shear_x, shear_y = estimate[0], estimate[1]
        shear = jnp.hypot(shear_x, shear_y)
        direction = jnp.arctan2(shear_x, shear_y)
        phase = jnp.mod(o.sign * (flight.heading - (direction - o.direction) - o.start_heading), 2 * jnp.pi)
        at = lambda column: jnp.interp(phase, o.phase, column, period=2 * jnp.pi)
        command = ref._replace(
            airspeed=at(o.airspeed),
            heading=flight.heading + at(o.heading_rate) / gains.k_psi,
            flight_path=at(o.flight_path) + at(o.flight_path_rate) / gains.k_gamma,
        )
        command = command._replace(flight_path=jnp.where(o.load_factor_limit > 0, jnp.minimum(
            command.flight_path, self._flight_path_cap(flight, measurement.wind, command, context)), command.flight_path))
        engaged = shear >= o.engage * o.shear
        ok = jnp.all(jnp.isfinite(jnp.stack(list(command))))
        use = engaged & ok
        command = type(command)(*(jnp.where(use, c, r) for c, r in zip(command, ref)))
        return command, ShearEstimate(estimate, jnp.asarray(True)), GuidanceEvents.none()._replace(fallback=engaged & ~ok)


    @staticmethod
    def _flight_path_cap(flight, wind, command, context):
        """The largest gamma_c whose tracking-law lift stays within ``load_factor_limit``: the law
        asks for n = sqrt(lateral^2 + vertical^2) (``tracking.demands``), lateral fixed by the
        heading command and vertical linear in the tracked gamma_t (slope V K_gamma); for a
        glider gamma_t = asin(sin(gamma_c) + K_V (V - V_c)) is inverted (measured state and wind)."""
        loop, limit = context.loop, context.options.load_factor_limit
        angles = attitude(flight.heading, flight.flight_path)
        rates = wind_rates(flight, wind, angles)
        lateral, vertical, target = demands(flight, command, rates, loop.gains, angles.cos_flight_path, loop.unpowered)
        allowed = jnp.sqrt(jnp.maximum(limit**2 - lateral**2, 0.0))
        v = flight.airspeed
        target = target + (allowed - vertical) / (v * loop.gains.k_gamma)
        if loop.unpowered:
            sin_c = jnp.sin(jnp.clip(target, -0.5 * jnp.pi, 0.5 * jnp.pi)) - loop.gains.k_v * (v - command.airspeed)
            return jnp.arcsin(jnp.clip(sin_c, -1.0, 1.0))
        return target


register("dynamic_soaring", DynamicSoaring())
