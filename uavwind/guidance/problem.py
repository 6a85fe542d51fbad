"""The one-step problem of an update: choose the command adjustment that minimizes the
projected power I over the allowed box (NOTES section 3).

The adjustment is delta = (dV, dPsi) in level flight and (dV, dPsi, dgamma) in 3-D
(``DECISIONS``); a strategy decides over a subset of it, its ``axes`` (airspeed only:
``(0,)``; both: ``(0, 1)``; with the flight-path angle: ``(0, 1, 2)``), and the other
coordinates are held at zero.  Axes without gamma pose the paper's level-flight problem
(``projected_power``: the 2-D I, gamma commanded at the reference's); axes with gamma pose
the 3-D one (``projected_power_3d``), whose box in dgamma is bounded by ``dgamma_max`` and
by the altitude band.  Solvers work in box-scaled coordinates u = delta[axes] / scale[axes],
which makes the small linear systems well conditioned whatever the units.  The problem
offers the decision vector's box, ``power(u)`` and ``second_order(u)``: the closed form
(``second_order.derivatives``, ``projected_power_3d.derivatives_3d``) as the fast path,
``jax.grad``/``jax.hessian`` of ``power`` with ``autodiff`` (the same numbers to round-off).

The altitude band is a constraint of the problem, not a clip of its answer: the projected
climb over Delta t, by the trapezoid rule on h' = V sin(gamma) + W_h with V held at V0 and
the wind at its in-situ value and rate, (Delta t / 2)(V0 sin gamma0 + V0 sin gamma* + 2 W_h0
+ W_ht Delta t), is kept inside the band, which bounds sin gamma* (so the box stays a box;
the held airspeed and the neglected vertical gradient make it approximate by O(dV) and
O(G Delta t)).

The final command clips the whole delta, held coordinates included, to the adjustment box
and the speed bounds (``command``): a flight below V_min is commanded back above it by
every strategy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavwind.guidance.base import GuidanceContext, GuidanceEvents
from uavwind.guidance.projected_power import LevelWind, projected_power, projection_is_singular
from uavwind.guidance.projected_power_3d import derivatives_3d, projected_power_3d, projection_is_singular_3d
from uavwind.guidance.second_order import derivatives
from uavwind.model.aircraft import v_min
from uavwind.model.sensors import Measurement
from uavwind.model.tracking import Command

DECISIONS = ("airspeed", "heading", "gamma")
GAMMA = DECISIONS.index("gamma")  # a problem whose axes include it is the 3-D one


class OneStepProblem:
    """The one-step problem at one update (module docstring).

    Args:
        measurement: the measured state and wind sample.
        context: aircraft, guidance settings and reference command.
        axes: the decision coordinates (indices into ``DECISIONS``), a static tuple; with
            gamma (2) the problem is the 3-D one.
        autodiff: second-order terms by jax.grad/jax.hessian instead of the closed form.
        energy: (3-D) minimize the energy-corrected projected power J instead of the
            paper's I (``projected_power_3d``).
    """

    def __init__(self, measurement: Measurement, context: GuidanceContext, axes=(0, 1), autodiff: bool = False,
                 energy: bool = False):
        self.state = measurement.state
        self.v0, self.psi0 = measurement.state.airspeed, measurement.state.heading
        self.ctx = context
        self.axes = tuple(axes)
        self.autodiff = autodiff
        self.spatial = GAMMA in self.axes
        self.energy = energy
        p, ac = context.params, context.aircraft
        dims = len(DECISIONS) if self.spatial else 2
        self.full_scale = jnp.stack([p.dv_max, p.dpsi_max, p.dgamma_max][:dims])
        # The allowed dV keeps V_c in [V_min, V_max] (collapses to a bound when V0 is far out).
        lower = [jnp.clip(v_min(ac) - self.v0, -p.dv_max, p.dv_max), -p.dpsi_max]
        upper = [jnp.clip(ac.v_max - self.v0, -p.dv_max, p.dv_max), p.dpsi_max]
        if self.spatial:
            self.wind = measurement.wind
            low, high = self._band_flight_path(p)
            lower.append(jnp.clip(low - self.state.flight_path, -p.dgamma_max, p.dgamma_max))
            upper.append(jnp.clip(high - self.state.flight_path, -p.dgamma_max, p.dgamma_max))
            self.singular_projection = projection_is_singular_3d(self.wind, p.update_interval)
        else:
            self.wind = LevelWind.of(measurement.wind)
            self.singular_projection = projection_is_singular(self.wind, p.update_interval)
        self.lower, self.upper = jnp.stack(lower), jnp.stack(upper)

    def _band_flight_path(self, p):
        """The gamma* range whose projected climb keeps h inside the altitude band (module docstring)."""
        dt, v0 = p.update_interval, self.v0
        h0, w_h, rate_h = self.state.position[2], self.wind.velocity[2], self.wind.rate[2]
        fixed = v0 * jnp.sin(self.state.flight_path) + 2.0 * w_h + rate_h * dt
        sine = lambda h: jnp.clip((2.0 * (h - h0) / dt - fixed) / v0, -1.0, 1.0)
        return jnp.arcsin(sine(p.altitude_band[0])), jnp.arcsin(sine(p.altitude_band[1]))

    @property
    def size(self) -> int:
        """The dimension n of the decision vector u."""
        return len(self.axes)

    @property
    def dtype(self):
        return jnp.result_type(self.v0)

    def _restrict(self, full):
        """The decision coordinates of a full (len(DECISIONS),) vector."""
        return jnp.stack([full[i] for i in self.axes])

    @property
    def scale(self):
        return self._restrict(self.full_scale)

    @property
    def inverse_scale(self):
        """1 / scale, for u = delta * (1 / scale).  Not delta / scale: in a vmapped program of
        several trajectories XLA rewrites a division by an unbatched scale as a product with
        its reciprocal, and in a program of one it does not, so u's bounds (and whether a step
        on a bound was counted as clipped) depended on the batch size."""
        return 1.0 / self.scale

    @property
    def bounds(self):
        """(lo, hi): the box of u."""
        return self._restrict(self.lower) * self.inverse_scale, self._restrict(self.upper) * self.inverse_scale

    def zero(self):
        return jnp.zeros(self.size, self.dtype)

    def delta(self, u):
        """The full adjustment (dV, dPsi) or (dV, dPsi, dgamma) of u (held coordinates 0)."""
        zero = jnp.zeros((), self.dtype)
        return jnp.stack([u[self.axes.index(i)] * self.full_scale[i] if i in self.axes else zero
                          for i in range(self.full_scale.shape[0])])

    def clip(self, delta):
        """``delta`` clipped to the adjustment box and the speed bounds."""
        return jnp.clip(delta, self.lower, self.upper)

    def clip_u(self, u):
        """u projected onto the box (through the full delta, as the command is)."""
        return self._restrict(self.clip(self.delta(u))) * self.inverse_scale

    def power(self, u):
        """The projected power I at u (Eq. minPbar3 at t0 + Delta t)."""
        p = self.ctx.params
        if self.spatial:
            return projected_power_3d(self.delta(u), self.state, self.wind, self.ctx.aircraft, p.update_interval, self.energy)
        return projected_power(self.delta(u), self.v0, self.psi0, self.wind, self.ctx.aircraft, p.update_interval)

    def second_order(self, u):
        """(I, gradient, Hessian) with respect to u: the closed form, or autodiff."""
        if self.autodiff:
            return self.power(u), jax.grad(self.power)(u), jax.hessian(self.power)(u)
        p = self.ctx.params
        if self.spatial:
            so = derivatives_3d(self.delta(u), self.state, self.wind, self.ctx.aircraft, p.update_interval, self.energy)
        else:
            so = derivatives(self.delta(u), self.v0, self.psi0, self.wind, self.ctx.aircraft, p.update_interval)
        # Chain rule on the scaling, then the decision coordinates' entries.
        g = so.gradient * self.full_scale
        h = so.hessian * jnp.outer(self.full_scale, self.full_scale)
        return so.value, self._restrict(g), jnp.stack([self._restrict(h[i]) for i in self.axes])

    def command(self, delta, not_positive_definite, fallback):
        """The clipped command for ``delta`` and the update's events.

        A non-finite ``delta`` or a singular projection keeps the current command (counted
        as a fallback).
        """
        finite = jnp.all(jnp.isfinite(delta))
        delta = jnp.where(finite & ~self.singular_projection, delta, jnp.zeros_like(delta))
        fallback = fallback | ~finite | self.singular_projection
        clipped = self.clip(delta)
        was_clipped = jnp.any(clipped != delta)
        # Level-flight strategies command the reference's gamma (0, or a glider's steady glide).
        gamma = self.state.flight_path + clipped[2] if self.spatial else self.ctx.reference.flight_path
        command = Command(self.v0 + clipped[0], self.psi0 + clipped[1], gamma)
        events = GuidanceEvents(
            not_positive_definite=jnp.asarray(not_positive_definite),
            clipped=was_clipped,
            fallback=jnp.asarray(fallback),
            singular_projection=self.singular_projection,
        )
        return command, events
