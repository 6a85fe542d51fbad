"""Discrete and sinusoidal gusts: a frozen field that varies along one horizontal direction.

    W(r) = A f(s),    s = n . r - s_0

with A the gust velocity at full strength (any direction, vertical included), n the
horizontal unit vector of the front (``front_direction_deg`` clockwise from north:
n = (sin a, cos a, 0)), s_0 the start distance and d the gust length.  Shapes f:

* ``one_minus_cosine``: the discrete gust of MIL-F-8785C: f = 0 for s < 0,
  (1 - cos(pi s / d)) / 2 for 0 <= s <= d, 1 beyond (rises over d and holds);
* ``pulse``: the full 1-cosine, (1 - cos(pi s / d)) / 2 for 0 <= s <= 2 d and 0 outside
  (up over d, down over d);
* ``sinusoidal``: f = sin(2 pi s / d + phi), phi uniform in [0, 2 pi) per realization:
  the sinusoidal (vertical) gust of the gust-soaring literature, d its wavelength.

Both 1-cosine shapes are C1 (f' = 0 at their ends), and the pieces are ``jnp.where``
selections, so the closed-form gradient dW_i/dx_j = A_i f'(s) n_j is exact everywhere and
the field vmaps.  The field is frozen: zero time rate.  The shape is an index among
``SHAPES`` in the spec (a leaf like any other), so a sweep may change it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from uavwind.numerics import dot
from uavwind.settings import choice, number, vector
from uavwind.trig import sincos
from uavwind.wind.base import PHASE_READS, WindModel, WindSample, horizontal_unit, phase_limit, register, stream

NAME = "gust"
SHAPES = ("one_minus_cosine", "pulse", "sinusoidal")
ONE_MINUS_COSINE, PULSE, SINUSOIDAL = range(len(SHAPES))


class GustSpec(NamedTuple):
    """Normalized settings (lengths per V_n^2/g, speeds per V_n).

    Attributes:
        amplitude: (3,) gust velocity A at full strength.
        direction: (3,) horizontal unit vector n of the front.
        length: gust length d (1-cosine shapes) or wavelength (sinusoidal).
        start: s_0, where the 1-cosine shapes begin along n.
        shape: index of the shape in ``SHAPES``.
    """

    amplitude: jnp.ndarray
    direction: jnp.ndarray
    length: jnp.ndarray
    start: jnp.ndarray
    shape: jnp.ndarray


class GustWind(NamedTuple):
    """One realization: the spec plus the sinusoid's phase phi (unused by the 1-cosine shapes)."""

    amplitude: jnp.ndarray
    direction: jnp.ndarray
    length: jnp.ndarray
    start: jnp.ndarray
    shape: jnp.ndarray
    phase: jnp.ndarray


def realize(spec: GustSpec, key) -> GustWind:
    """Draw the sinusoid's phase from the model's own stream of ``key``."""
    dtype = jnp.result_type(spec.length)
    # Drawn in float64 whatever the run dtype, so float32 and float64 fly the same realization.
    u = jax.random.uniform(stream(key, NAME), (), dtype=jnp.float64).astype(dtype)
    return GustWind(*spec, phase=2.0 * jnp.pi * u)


def shape_function(params: GustWind, s):
    """(f(s), f'(s)) of the realization's shape at distance ``s`` along the front."""
    p = params
    theta = jnp.pi * s / p.length
    sines, cosines = sincos(jnp.stack([theta, 2.0 * theta + p.phase]))
    rise = 0.5 * (1.0 - cosines[0])
    drise = 0.5 * jnp.pi / p.length * sines[0]
    zero, one = jnp.zeros_like(s), jnp.ones_like(s)
    started = s >= 0.0
    # one_minus_cosine: 0, rise over [0, d], then 1.
    rising = started & (s <= p.length)
    step, dstep = jnp.where(rising, rise, jnp.where(started, one, zero)), jnp.where(rising, drise, zero)
    # pulse: rise over [0, 2 d], 0 outside.
    inside = started & (s <= 2.0 * p.length)
    pulse, dpulse = jnp.where(inside, rise, zero), jnp.where(inside, drise, zero)
    wave, dwave = sines[1], 2.0 * jnp.pi / p.length * cosines[1]
    f = jnp.where(p.shape == SINUSOIDAL, wave, jnp.where(p.shape == PULSE, pulse, step))
    df = jnp.where(p.shape == SINUSOIDAL, dwave, jnp.where(p.shape == PULSE, dpulse, dstep))
    return f, df


def sample(params: GustWind, position, time) -> WindSample:
    """Wind A f(s), gradient A f'(s) n^T and zero rate at ``position`` (3,)."""
    del time  # frozen
    p = params
    f, df = shape_function(p, dot(p.direction, position) - p.start)
    gradient = (p.amplitude * df)[:, None] * p.direction[None, :]
    return WindSample(p.amplitude * f, gradient, jnp.zeros_like(p.amplitude))


KEYS = {
    "shape": choice('gust shape f: "one_minus_cosine" (MIL-F-8785C discrete gust: rises over length_ft and holds), '
                    '"pulse" (up over length_ft, down over the next) or "sinusoidal" (wavelength length_ft, phase '
                    "uniform per seed)", lambda: list(SHAPES), example='"sinusoidal"', default="sinusoidal"),
    "amplitude_fts": vector("gust velocity at full strength (x east, y north, h up) [ft/s]", 3,
                            example="[0.0, 0.0, 10.0]", default=[0.0, 0.0, 10.0]),
    "front_direction_deg": number("direction n along which the gust varies, clockwise from north [deg]",
                                  example="0.0", default=0.0),
    "length_ft": number("gust length d of the 1-cosine shapes, wavelength of the sinusoid [ft]", 0, lo_open=True,
                        example="500.0", default=500.0, dim="gust_length"),
    "start_ft": number("where the 1-cosine shapes begin, as distance along n from the start point [ft]",
                       example="300.0", default=300.0),
}


def check(table) -> list:
    """The phases pi s / d and 2 pi s / d + phi stay inside ``trig.sincos``'s range for the
    whole flight (s = n . r - s_0)."""
    reach_ft, room = phase_limit(table, math.hypot(*table["amplitude_fts"]))
    d = table["length_ft"]
    if 2.0 * math.pi * (reach_ft + abs(table["start_ft"])) / d >= room:
        return [("length_ft", d, f"at least {2.0 * math.pi * (reach_ft + abs(table['start_ft'])) / room:.3g} ft for a "
                 f"{table['simulation.duration_s']:g} s flight (the phases of shorter gusts leave the range of the "
                 "polynomial sine, |phase| < 2^19 pi)")]
    return []


def normalize(table, scales) -> GustSpec:
    """The normalized spec of the ``[wind.gust]`` table (NOTES section 1)."""
    angle = scales.angle(table["front_direction_deg"])
    return GustSpec(
        amplitude=jnp.asarray(scales.speed(jnp.asarray(table["amplitude_fts"], float))),
        direction=horizontal_unit(angle),
        length=jnp.asarray(scales.length(table["length_ft"])),
        start=jnp.asarray(scales.length(table["start_ft"])),
        shape=jnp.asarray(float(SHAPES.index(table["shape"]))),
    )


GUST = register(WindModel(NAME, realize, sample, normalize, KEYS, check, reads=PHASE_READS))
