"""What every wind field returns, and the registry of field models.

A wind model is one module that defines

* its settings: ``keys``, the ``[wind.NAME]`` config table (``settings.Key`` each, with
  defaults), and ``check(table) -> [(key, value, allowed)]`` for rules across its keys;
* ``normalize(table, scales) -> spec``: the dimensional table to a pytree of normalized
  settings (through ``normalization.Scales``, the only place units are converted); a
  model that needs a setting of another section names it in ``reads`` (e.g.
  ``"atmosphere.altitude_ft"``) and finds it in the table under that dotted name;
* ``realize(spec, key) -> params``: draws the random parameters of one realization
  (deterministic fields ignore ``key``);
* ``sample(params, position, time) -> WindSample``: the wind vector, its spatial
  gradient and its partial time derivative at one point, in closed form;

and registers them once: ``register(WindModel("name", ...))``.  Nothing else in uavwind
names a model: the config, the normalization and the sweep find it in ``WIND_MODELS``.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, NamedTuple

import jax
import jax.numpy as jnp

from uavwind.registry import Registry, no_rules
from uavwind.trig import POLY_SINCOS_MAX


def wind_key(base_seed: int, seed_index):
    """The key of realization ``seed_index``: depends on (base seed, index) alone."""
    return jax.random.fold_in(jax.random.key(base_seed), seed_index)


def deterministic(spec, key=None):
    """``realize`` of a field without random parameters: the realization is the spec
    itself, whatever the key."""
    del key
    return spec


def horizontal_unit(angle):
    """The horizontal unit vector at ``angle`` [rad] clockwise from north: (sin a, cos a, 0),
    the convention of headings and of every wind direction here."""
    return jnp.stack([jnp.sin(angle), jnp.cos(angle), jnp.zeros_like(jnp.asarray(angle))])


def stream(key, name: str):
    """The key a model called ``name`` draws its realization from, given the flight's wind key.

    A sum of fields hands every term the flight's key, so that a field is the same
    realization alone and in a sum; drawing from a stream of its own (the key folded with
    a hash of the name) keeps two models' draws from the same key independent.
    """
    return jax.random.fold_in(key, zlib.crc32(name.encode()) & 0x7FFFFFFF)


class WindSample(NamedTuple):
    """The in-situ wind at one point (all normalized, NOTES section 1).

    Attributes:
        velocity: (3,) wind vector (W_x east, W_y north, W_h up) / V_n.
        gradient: (3, 3) spatial gradient, ``gradient[i, j] = dW_i / dx_j`` with
            x = (x, y, h) normalized by V_n^2 / g.
        rate: (3,) partial time derivative dW_i / dt at a fixed point, per normalized time.
    """

    velocity: jnp.ndarray
    gradient: jnp.ndarray
    rate: jnp.ndarray


@dataclass(frozen=True, eq=False)
class WindModel:
    """A named wind-field model (module docstring).  Compared by identity, so it can be a
    static argument of a compiled flight.

    Attributes:
        name: the ``[wind] model`` value.
        realize: ``(spec, key) -> params``.
        sample: ``(params, position, time) -> WindSample``.
        normalize: ``(table, scales) -> spec``.
        keys: the ``[wind.NAME]`` table's keys (``settings.Key``), in the configuration reference's order.
        check: cross-key rules of the table.
        reads: dotted keys of other sections that ``normalize`` and ``check`` read.
        notes: ``(spec, scales) -> [line]``: what a user should know of a normalized spec
            before flying it (printed with a sweep's cost estimate).
        step_cost: ``spec -> float``: a flight's cost per step in this field relative to
            one in the paper's sinusoid (measured, benchmarks/README.md), for the cost
            estimate before any sweep in this field is measured.
        flight_bytes: ``spec -> float``: the memory a flight holds for this field [bytes]
            (its realization and the query's temporaries), for the memory check of a chunk.
    """

    name: str
    realize: Callable[[Any, Any], Any]
    sample: Callable[[Any, jnp.ndarray, jnp.ndarray], WindSample]
    normalize: Callable[[Mapping[str, Any], Any], Any]
    keys: Mapping[str, Any] = field(default_factory=dict)
    check: Callable[[Mapping[str, Any]], list] = no_rules
    reads: tuple = ()
    notes: Callable[[Any, Any], list] = lambda spec, scales: []
    step_cost: Callable[[Any], float] = lambda spec: 1.0
    flight_bytes: Callable[[Any], float] = lambda spec: 0.0


WIND_MODELS: Registry[WindModel] = Registry("wind model")

# The settings a phase check reads (a model lists them in its ``reads``).
PHASE_READS = ("simulation.duration_s", "aircraft.v_max_fts")


def phase_limit(table, wind_fts: float = 0.0) -> tuple[float, float]:
    """``(reach_ft, room)`` for a model's phase check: a bound on the distance a flight gets
    from its start relative to a field moving at up to ``wind_fts`` (twice V_max plus the
    wind, for the whole flight), and the largest phase ``trig.sincos`` reduces accurately
    less one turn.  A model whose phases are k s + ..., |s| <= reach_ft, refuses k reach_ft
    above ``room`` (beyond, the sines are NaN)."""

    reach_ft = (2.0 * table["aircraft.v_max_fts"] + abs(wind_fts)) * table["simulation.duration_s"]
    return reach_ft, POLY_SINCOS_MAX - 2.0 * math.pi


def register(model: WindModel) -> WindModel:
    """Make ``model`` available by name in configs (``[wind] model = NAME``)."""
    return WIND_MODELS.register(model.name, model)


def get(name: str) -> WindModel:
    """The registered wind model called ``name``."""
    return WIND_MODELS.get(name)
