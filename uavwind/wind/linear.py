"""Uniform and linear wind fields (NOTES section 5).

linear: W(r, t) = W_0 + G r + Wdot t, constant gradient G and rate Wdot, the paper's local
(constant-gradient) assumption made global.  ``uniform`` is the G = 0, Wdot = 0 case and
``none`` additionally has W_0 = 0; all three are this one field, with fewer settings.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from uavwind.numerics import matvec
from uavwind.settings import matrix, vector
from uavwind.wind.base import WindModel, WindSample, deterministic, register


class LinearWind(NamedTuple):
    """Normalized linear field: ``velocity`` (3,), ``gradient`` (3, 3) dW_i/dx_j, ``rate`` (3,)."""

    velocity: jnp.ndarray
    gradient: jnp.ndarray
    rate: jnp.ndarray


realize = deterministic  # no random parameters


def sample(params: LinearWind, position, time) -> WindSample:
    """W = W_0 + G r + Wdot t with its (constant) gradient and rate."""
    velocity = params.velocity + matvec(params.gradient, position) + params.rate * time
    return WindSample(velocity, params.gradient, params.rate)


def _spec(velocity_fts=(0.0, 0.0, 0.0), gradient_per_s=None, rate_fts2=None, *, scales) -> LinearWind:
    """The normalized field of dimensional W_0 [ft/s], G [1/s] and Wdot [ft/s^2] (zero if omitted)."""
    velocity = jnp.asarray(scales.speed(jnp.asarray(velocity_fts, float)))
    gradient = jnp.zeros((3, 3)) if gradient_per_s is None else scales.per_time(jnp.asarray(gradient_per_s, float))
    rate = jnp.zeros(3) if rate_fts2 is None else scales.acceleration(jnp.asarray(rate_fts2, float))
    return LinearWind(velocity, gradient, rate)


_VELOCITY = "velocity_fts"
LINEAR = register(WindModel(
    "linear", realize, sample, lambda table, scales: _spec(**table, scales=scales),
    keys={
        _VELOCITY: vector("wind at the origin at t = 0 [ft/s]", 3, example="[0.0, 0.0, 0.0]", default=[0.0, 0.0, 0.0]),
        "gradient_per_s": matrix("gradient dW_i/dx_j, rows i = (x, y, h) [1/s]", 3, example="[[0,4.784e-3,0],[0,0,0],[0,0,0]]",
                                 default=[[0.0] * 3 for _ in range(3)]),
        "rate_fts2": vector("time rate dW/dt at a fixed point [ft/s^2]", 3, example="[0.0, 0.0, 0.0]", default=[0.0, 0.0, 0.0]),
    },
))
UNIFORM = register(WindModel(
    "uniform", realize, sample, lambda table, scales: _spec(table[_VELOCITY], scales=scales),
    keys={_VELOCITY: vector("constant wind (W_x east, W_y north, W_h up) [ft/s]", 3, example="[0.0, 20.0, 0.0]",
                            default=[0.0, 20.0, 0.0])},
))
NONE = register(WindModel("none", realize, sample, lambda table, scales: _spec(scales=scales)))
