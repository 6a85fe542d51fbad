"""The optimum flown open loop: its controls interpolated as the transcription reads them
(linear between the points for trapezoidal collocation; for Hermite-Simpson the quadratic
through each interval's node, midpoint and node, whose mean over the interval is Simpson's
rule: a midpoint's control is free there, and where it alternates with its nodes' along a
direction that leaves the defects unchanged, a linear interpolant would fly another mean
power), repeated every period, integrated by the flights' RK4
(``model.dynamics.rk4_step``) at a fixed step.  Open-loop soaring is unstable (a loop's errors grow from cycle to cycle), so
this checks the transcription over a cycle or a few, not a strategy."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavwind.model.dynamics import rk4_step
from uavwind.optimal.collocation import STATE


class Replay(NamedTuple):
    """States of the open-loop flight (normalized), at ``times``.

    Attributes:
        times: (steps + 1,) normalized time from 0.
        states: (steps + 1, 6) x, y, h, V, Psi, gamma.
        step: the RK4 step (normalized): the period divided into a whole number of steps.
        controls: (steps + 1, 3) P, C_L, mu as interpolated at ``times``.
    """

    times: np.ndarray
    states: np.ndarray
    step: float
    controls: np.ndarray


def replay(transcribed, z, dt: float, cycles: int = 1) -> Replay:
    """Fly the controls of ``z`` (a ``problems.Transcribed``'s solution) from its initial
    state for ``cycles`` periods with RK4 steps of about ``dt`` (normalized)."""
    tr = transcribed.transcription
    s, c, g = (np.asarray(a, float) for a in tr.unpack(np.asarray(z, float)))
    period = float(g[0])
    per_cycle = max(1, int(round(period / dt)))
    h = period / per_cycle
    knots = jnp.asarray(tr.times(period))
    controls = jnp.asarray(c)
    rhs, globals_, p = transcribed.rhs, jnp.asarray(g), transcribed.parameters

    intervals = tr.nodes - 1

    def control(t):
        # The end of a cycle is its last point, not the next cycle's first (t = period, 2 period, ...).
        phase = jnp.where((t > 0) & (jnp.mod(t, period) == 0), period, jnp.mod(t, period))
        if tr.stride == 1:
            return jax.vmap(lambda column: jnp.interp(phase, knots, column), in_axes=1)(controls)
        # Lagrange's quadratic on the interval's node, midpoint and node (at 0, 1/2, 1).
        u = phase / period * intervals
        k = jnp.clip(jnp.floor(u), 0, intervals - 1).astype(jnp.int32)
        x = u - k
        weights = jnp.stack([2 * (x - 0.5) * (x - 1), -4 * x * (x - 1), 2 * x * (x - 0.5)])
        return weights @ jax.lax.dynamic_slice_in_dim(controls, 2 * k, 3)

    def field(y, t, stage, first):
        return rhs(y, control(t), t, globals_, p), first

    def step(y, k):
        t = k * h
        y_next, _ = rk4_step(field, y, t, h, jnp.zeros(()))
        return y_next, y_next

    run = jax.jit(lambda y0: jax.lax.scan(step, y0, jnp.arange(per_cycle * cycles, dtype=y0.dtype))[1])
    states = np.concatenate([s[:1, :STATE], np.asarray(run(jnp.asarray(s[0, :STATE])))])
    times = np.arange(per_cycle * cycles + 1) * h
    return Replay(times, states, h, np.asarray(jax.vmap(control)(jnp.asarray(times))))
