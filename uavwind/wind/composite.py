"""Sums of wind fields: ``[wind] model = ["boundary_layer", "turbulence"]``.

The wind of a sum is the sum of the terms' winds, and since differentiation is linear its
gradient and time rate are the sums of theirs, each term's in closed form.  Every term
realizes itself from the flight's key, so a field is the same realization alone and in a
sum (comparing a sum with one of its terms is a paired comparison); the models drawn from
``base.stream`` (all but the paper's sinusoid, which draws from the key itself) have
streams of their own, so no two terms share draws.  Each term keeps its own settings: a
turbulence term brings its own mean wind (``mean_speed_fts``) and is carried with it.
"""

from __future__ import annotations

import functools

from uavwind.numerics import ordered_sum
from uavwind.wind.base import WindModel, WindSample


@functools.lru_cache(maxsize=None)
def sum_of(models: tuple) -> WindModel:
    """The field ``models[0] + models[1] + ...`` as one ``WindModel``.

    Its spec and parameters are tuples of the terms'; its ``normalize`` takes the tuple of
    the terms' tables.  Cached, so the same terms give the same (identical) model: a
    compiled flight, whose components are static, is reused.
    """
    if len(models) < 2:
        raise ValueError("a sum of wind fields needs at least two terms")

    def realize(specs, key):
        return tuple(m.realize(s, key) for m, s in zip(models, specs))

    def sample(params, position, time) -> WindSample:
        samples = [m.sample(p, position, time) for m, p in zip(models, params)]
        return WindSample(*(ordered_sum([getattr(s, f) for s in samples]) for f in WindSample._fields))

    def normalize(tables, scales):
        return tuple(m.normalize(t, scales) for m, t in zip(models, tables))

    def notes(specs, scales):
        return [line for m, s in zip(models, specs) for line in m.notes(s, scales)]

    def step_cost(specs):  # each term's query beyond the flight's own step (cost 1)
        return 1.0 + sum(m.step_cost(s) - 1.0 for m, s in zip(models, specs))

    def flight_bytes(specs):
        return sum(m.flight_bytes(s) for m, s in zip(models, specs))

    return WindModel(" + ".join(m.name for m in models), realize, sample, normalize, notes=notes, step_cost=step_cost,
                     flight_bytes=flight_bytes)
