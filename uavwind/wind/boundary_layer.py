"""Horizontal wind that grows with height above ground: the boundary layer (shear layer).

    W(r) = U(z) d,    z = z_0 + h

with d the horizontal unit vector the wind blows toward (``direction_deg`` clockwise from
north: d = (sin a, cos a, 0)), h the flight's altitude change (0 at the start) and z_0 the
height above ground at the start.  The speed profile U(z) is one of

* ``linear``: U = beta z, for every z (a global linear field; with d = +x east this is the
  W_x = beta h shear layer of the dynamic-soaring literature, shifted by beta z_0);
* ``power``:  U = W_ref (z / z_ref)^p (p = 1/7: neutral stability over open terrain);
* ``log``:    U = W_ref ln(z / z0) / ln(z_ref / z0) (the MIL-F-8785C wind-shear form, with
  W_ref = W20 at z_ref = 20 ft).

Below the roughness length z0 the power and log profiles are held at their value at
z = z0 (0 for log) with zero gradient, so neither is singular at or below the ground.
The field is steady (zero time rate) and deterministic (the key is ignored); its only
nonzero gradient entries are dW_i/dh = U'(z) d_i, i = x, y.

The three profiles are one branch-free formula, U = beta z + a (z_f / z_ref)^p +
b ln(z_f / z0) with z_f = max(z, z0), whose coefficients (beta, a, b) ``normalize``
sets from the profile; so a sweep may change the profile or any of its settings.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from uavwind.settings import choice, number
from uavwind.wind.base import WindModel, WindSample, deterministic, horizontal_unit, register

PROFILES = ("linear", "power", "log")


class BoundaryLayerWind(NamedTuple):
    """Normalized boundary-layer field (lengths per V_n^2/g, speeds per V_n).

    Attributes:
        direction: (3,) horizontal unit vector d the wind blows toward.
        height: height above ground z_0 at the start of the flight.
        shear: beta of the linear term, per normalized time (0 unless ``linear``).
        power_speed: a = W_ref / V_n of the power term (0 unless ``power``).
        reference_height: z_ref.
        exponent: p.
        log_speed: b = W_ref / (V_n ln(z_ref / z0)) of the log term (0 unless ``log``).
        floor: z0, below which the power and log terms are held.
    """

    direction: jnp.ndarray
    height: jnp.ndarray
    shear: jnp.ndarray
    power_speed: jnp.ndarray
    reference_height: jnp.ndarray
    exponent: jnp.ndarray
    log_speed: jnp.ndarray
    floor: jnp.ndarray


realize = deterministic  # no random parameters


def sample(params: BoundaryLayerWind, position, time) -> WindSample:
    """Wind U(z) d, its gradient (column h only) and its zero rate at ``position`` (3,)."""
    p = params
    z = p.height + position[2]
    above = z > p.floor
    z_f = jnp.where(above, z, p.floor)
    power = p.power_speed * (z_f / p.reference_height) ** p.exponent
    speed = p.shear * z + power + p.log_speed * jnp.log(z_f / p.floor)
    # dU/dz: z_f is constant below the floor, so only the linear term varies there.
    dspeed = p.shear + jnp.where(above, (p.exponent * power + p.log_speed) / z_f, jnp.zeros_like(z))
    zero = jnp.zeros_like(p.direction)
    gradient = jnp.stack([zero, zero, p.direction * dspeed], axis=-1)
    del time  # steady
    return WindSample(p.direction * speed, gradient, jnp.zeros_like(p.direction))


KEYS = {
    "profile": choice('speed profile U(z) in the height above ground z: "linear" (beta z), "power" '
                      '(W_ref (z/z_ref)^p) or "log" (W_ref ln(z/z0)/ln(z_ref/z0))',
                      lambda: list(PROFILES), example='"linear"', default="linear"),
    "direction_deg": number("direction the wind blows toward, clockwise from north (90: along +x, east) [deg]",
                            example="90.0", default=90.0),
    "shear_per_s": number("shear beta = dU/dz of the linear profile [1/s]", 0, example="0.05", default=0.05, dim="shear"),
    "height_ft": number("height above ground at the start of the flight; z = height_ft + h [ft]", 0,
                        example="50.0", default=50.0),
    "reference_speed_fts": number("wind speed W_ref at reference_height_ft, power and log profiles [ft/s]", 0,
                                  example="25.3", default=25.3),
    "reference_height_ft": number("reference height z_ref of the power and log profiles (20 ft: W20 of MIL-F-8785C) [ft]",
                                  0, lo_open=True, example="20.0", default=20.0),
    "exponent": number("exponent p of the power profile (1/7: neutral stability over open terrain)", 0, lo_open=True,
                       example="0.142857", default=0.142857),
    "roughness_ft": number("roughness length z0 of the log profile; below it the power and log profiles are held at "
                           "their value there [ft]", 0, lo_open=True, example="0.1", default=0.1),
}


def check(table) -> list:
    """The floor z0 lies below the reference height for the profiles that use both."""
    if table["profile"] in ("power", "log") and not table["roughness_ft"] < table["reference_height_ft"]:
        return [("roughness_ft", table["roughness_ft"],
                 f"less than reference_height_ft = {table['reference_height_ft']} for the {table['profile']} profile "
                 "(the wind is W_ref at the reference height, and held below the roughness length)")]
    return []


def normalize(table, scales) -> BoundaryLayerWind:
    """The normalized field of the ``[wind.boundary_layer]`` table (NOTES section 1)."""
    profile = table["profile"]
    angle = scales.angle(table["direction_deg"])
    floor = scales.length(table["roughness_ft"])
    reference_height = scales.length(table["reference_height_ft"])
    reference_speed = scales.speed(table["reference_speed_fts"])
    log_speed = reference_speed / math.log(reference_height / floor) if profile == "log" else 0.0
    return BoundaryLayerWind(
        direction=horizontal_unit(angle),
        height=jnp.asarray(scales.length(table["height_ft"])),
        shear=jnp.asarray(scales.per_time(table["shear_per_s"]) if profile == "linear" else 0.0),
        power_speed=jnp.asarray(reference_speed if profile == "power" else 0.0),
        reference_height=jnp.asarray(reference_height),
        exponent=jnp.asarray(float(table["exponent"])),
        log_speed=jnp.asarray(log_speed),
        floor=jnp.asarray(floor),
    )


BOUNDARY_LAYER = register(WindModel("boundary_layer", realize, sample, normalize, KEYS, check))
