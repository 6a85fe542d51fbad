"""Direct transcription of the point-mass equations by collocation on a uniform mesh.

The decision vector z holds, point by point, the state (x, y, h, V, Psi, gamma: the
``FlightState`` order, normalized) and the controls (P, C_L, mu: the ``Controls`` order),
then the free globals: the duration T first, then the problem's parameters (e.g. the
shear beta).  A mesh of ``nodes`` nodes has ``nodes - 1`` intervals of length h = T /
(nodes - 1):

* ``trapezoidal``: the points are the nodes; per interval
  s_{k+1} - s_k - h/2 (f_k + f_{k+1}) = 0 (second order).
* ``hermite_simpson`` (separated form): the points are the nodes and the interval
  midpoints, interleaved (point 2k is node k, 2k+1 the midpoint of interval k); per interval
  the Hermite interpolant's midpoint, s_m - (s_k + s_{k+1})/2 - h/8 (f_k - f_{k+1}) = 0, and
  Simpson's rule, s_{k+1} - s_k - h/6 (f_k + 4 f_m + f_{k+1}) = 0 (fourth order).

(Betts, *Practical Methods for Optimal Control Using Nonlinear Programming*, 2nd ed., 4.5.)
The right-hand side f is the caller's (``problems`` builds it from ``model.dynamics``:
the same equations the flights integrate); its controls are piecewise linear between the
points, as the replay interpolates them.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

from uavwind.model.dynamics import FlightState
from uavwind.optimal.sparse import Block

STATE = 6  # x, y, h, V, Psi, gamma


def flight_state(s) -> FlightState:
    """The ``FlightState`` of a state vector (..., 6) of the transcription's layout."""
    return FlightState(s[..., 0:3], s[..., 3], s[..., 4], s[..., 5])


def state_vector(state: FlightState):
    """The state vector (..., 6) of a ``FlightState`` (its fields may carry leading axes)."""
    return jnp.concatenate([jnp.asarray(state.position),
                            jnp.stack([state.airspeed, state.heading, state.flight_path], axis=-1)], axis=-1)
CONTROL = 3  # P, C_L, mu
METHODS = ("trapezoidal", "hermite_simpson")


class Transcription(NamedTuple):
    """The layout of z (module docstring).

    Attributes:
        method: one of ``METHODS``.
        nodes: mesh nodes (at least 2).
        globals: free global values, the duration T first.
    """

    method: str
    nodes: int
    globals: int = 1

    @property
    def points(self) -> int:
        """Collocation points: the nodes, and for Hermite-Simpson the midpoints."""
        return self.nodes if self.method == "trapezoidal" else 2 * self.nodes - 1

    @property
    def per_point(self) -> int:
        return STATE + CONTROL

    @property
    def n(self) -> int:
        """Length of z."""
        return self.points * self.per_point + self.globals

    @property
    def stride(self) -> int:
        """Points per interval step (1: trapezoidal, 2: Hermite-Simpson)."""
        return 1 if self.method == "trapezoidal" else 2

    def point_index(self, j) -> np.ndarray:
        """(..., per_point) positions of point(s) ``j`` in z."""
        return np.asarray(j)[..., None] * self.per_point + np.arange(self.per_point)

    def global_index(self) -> np.ndarray:
        return np.arange(self.points * self.per_point, self.n)

    def interval_index(self) -> np.ndarray:
        """(intervals, local) positions of each interval's points, then the globals."""
        starts = np.arange(self.nodes - 1) * self.stride
        points = starts[:, None] + np.arange(self.stride + 1)
        local = self.point_index(points).reshape(self.nodes - 1, -1)
        return np.concatenate([local, np.broadcast_to(self.global_index(), (self.nodes - 1, self.globals))], axis=1)

    def times(self, duration) -> np.ndarray:
        """(points,) times of the points from 0 to ``duration``."""
        return np.linspace(0.0, 1.0, self.points) * duration

    def mean_weights(self) -> np.ndarray:
        """(points,) weights of the mean over the duration by the transcription's own
        quadrature (the trapezoid, or Simpson on the interleaved nodes and midpoints),
        summing to 1."""
        if self.stride == 1:
            return np.r_[0.5, np.ones(self.points - 2), 0.5] / (self.nodes - 1)
        return np.r_[1.0, np.tile([4.0, 2.0], self.nodes - 1)[:-1], 1.0] / (6.0 * (self.nodes - 1))

    def unpack(self, z):
        """``(states (points, 6), controls (points, 3), globals (globals,))`` of z."""
        z = jnp.asarray(z) if not isinstance(z, np.ndarray) else z
        grid = z[: self.points * self.per_point].reshape(self.points, self.per_point)
        return grid[:, :STATE], grid[:, STATE:], z[self.points * self.per_point:]

    def pack(self, states, controls, globals_) -> np.ndarray:
        grid = np.concatenate([np.asarray(states, float), np.asarray(controls, float)], axis=1)
        return np.concatenate([grid.ravel(), np.asarray(globals_, float)])

    def defects(self, rhs: Callable) -> Block:
        """The collocation defects of ``rhs(state (6,), controls (3,), t, globals, p) -> (6,)``,
        one block per interval (``STATE`` rows; twice that for Hermite-Simpson), each block's
        data its interval number k (its start time is k h)."""
        per, stride, intervals = self.per_point, self.stride, self.nodes - 1

        def defect(u, data, p):
            pts = u[: (stride + 1) * per].reshape(stride + 1, per)
            g = u[(stride + 1) * per:]
            s, c = pts[:, :STATE], pts[:, STATE:]
            h = g[0] / intervals
            t0 = data[0] * h
            if stride == 1:
                f0, f1 = rhs(s[0], c[0], t0, g, p), rhs(s[1], c[1], t0 + h, g, p)
                return s[1] - s[0] - 0.5 * h * (f0 + f1)
            f0, fm, f1 = rhs(s[0], c[0], t0, g, p), rhs(s[1], c[1], t0 + 0.5 * h, g, p), rhs(s[2], c[2], t0 + h, g, p)
            midpoint = s[1] - 0.5 * (s[0] + s[2]) - h / 8.0 * (f0 - f1)
            simpson = s[2] - s[0] - h / 6.0 * (f0 + 4.0 * fm + f1)
            return jnp.concatenate([midpoint, simpson])

        return Block(defect, self.interval_index(), np.arange(intervals, dtype=float)[:, None])

    def at_points(self, function: Callable) -> Block:
        """``function(state (6,), controls (3,), p) -> (m,)`` at every point (path constraints)."""
        return Block(lambda u, data, p: function(u[:STATE], u[STATE:], p), self.point_index(np.arange(self.points)))
