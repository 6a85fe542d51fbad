"""The velocity-guidance strategies of the paper, and two that expose its weaknesses.

Each is a solver of the one-step problem (``problem.OneStepProblem``) over its decision
axes, written once for n = 1, 2 or 3 decision coordinates, and registered by name with its
options as fields, set from its own ``[guidance.NAME]`` table (``autodiff``, ``objective``;
``exact`` and ``exact_3d`` also ``grid``, ``iterations`` and, in 3-D, ``grid_gamma``).

* ``airspeed`` (B_1), ``heading`` (B_2), ``airspeed+heading`` (B_3, Scenario-1): the
  paper's single shot (T2^T T2)^-1 T2^T (-T1), which for a non-singular T2 is the Newton
  step -T2^-1 T1 (NOTES 4.v); solved directly, never by forming T2^T T2 (that squares the
  condition number).  A singular T2 or projection gives no change (counted).  These go to
  the nearest stationary point of the quadratic model: a maximum as readily as a minimum.
* ``safeguarded``: the Newton step where T2 is positive definite and the step lowers I;
  otherwise the best of a steepest-descent step to the box boundary and its halvings
  (1, 1/2, 1/4, 1/8), evaluated on I itself; otherwise no change.  It never raises I.
* ``exact``: the minimizer of I over the box by a grid (9 x 25 by default) refined by 8
  iterations of projected (active-set), Levenberg-damped, backtracked Newton; the oracle of
  the one-step problem.
* In 3-D (the paper's B_4, which it derives and never flies): ``airspeed+heading+gamma``
  (the single shot with the 3 x 3 T2), ``safeguarded_3d`` and ``exact_3d`` (a 9 x 25 x 7
  grid), over (dV, dPsi, dgamma) with the 3-D projected power, |dgamma| <= dgamma_max and
  the altitude band as bounds (``problem``).  ``objective = "energy"`` in its table makes any
  of them minimize the energy-corrected projected power instead of the paper's I.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp

from uavwind.guidance.base import Strategy, register
from uavwind.guidance.linalg import determinant_adjugate, frobenius2
from uavwind.guidance.problem import DECISIONS, GAMMA, OneStepProblem
from uavwind.numerics import ordered_sum
from uavwind.settings import boolean, choice, integer, integers

# A system is treated as singular below this determinant relative to |T2|_F^n (n = 1, 2, 3):
# 1e-6 per dimension, so a 2x2 system is singular below 1e-12 |T2|_F^2.
SINGULAR_T2 = {1: 1e-6, 2: 1e-12, 3: 1e-18}


def _singular_threshold(scale2, n):
    """SINGULAR_T2[n] |h|_F^n from |h|_F^2."""
    if n == 1:
        return SINGULAR_T2[1] * jnp.sqrt(scale2)
    if n == 2:
        return SINGULAR_T2[2] * scale2
    return SINGULAR_T2[3] * scale2 * jnp.sqrt(scale2)


def newton_step(g, h):
    """-h^-1 g with a relative-determinant singularity test.  Returns (step, ok, positive definite)."""
    n = g.shape[0]
    det, adj = determinant_adjugate(h)
    ok = jnp.abs(det) > _singular_threshold(frobenius2(h), n)
    safe = jnp.where(ok, det, 1.0)
    adj_g = g if n == 1 else jnp.stack([ordered_sum([adj[i, j] * g[j] for j in range(n)]) for i in range(n)])
    step = -adj_g / safe
    # Sylvester's criterion: every leading principal minor positive.
    minors = [h[0, 0]] + ([h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]] if n == 3 else []) + ([det] if n > 1 else [])
    pd = minors[0] > 0
    for m in minors[1:]:
        pd = pd & (m > 0)
    return jnp.where(ok, step, 0.0), ok, pd


def _min_eigenvalue(h):
    """The smallest eigenvalue of a symmetric n x n h (closed form for n <= 2)."""
    n = h.shape[0]
    if n == 1:
        return h[0, 0]
    if n == 2:
        tr, det = h[0, 0] + h[1, 1], h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]
        return 0.5 * tr - jnp.sqrt(jnp.maximum(0.25 * tr**2 - det, 0.0))
    return jnp.linalg.eigvalsh(h)[0]


def _axes_of(name: str) -> tuple:
    return tuple(DECISIONS.index(a) for a in name.split("+"))


AUTODIFF = boolean(
    "T1/T2 by jax.grad/jax.hessian instead of the closed form (same numbers to round-off; for benchmarks)",
    example="false", default=False,
)
OBJECTIVES = ("power", "energy")
OBJECTIVE = choice(
    '"power" minimizes the paper\'s projected power I; "energy" the energy-corrected J = I - '
    "d/dt(V^2/2 + h), which no descent lowers (in the level-flight problem the two coincide)",
    lambda: list(OBJECTIVES), example='"power"', default="power",
)


@dataclass(frozen=True)
class OneStep(Strategy):
    """A solver of the one-step problem over ``axes`` (the base of the strategies below).

    Attributes:
        axes: decision coordinates (indices into ``DECISIONS``; with gamma, 3-D).
        autodiff: second-order terms by autodiff (its table's ``autodiff``).
        objective: ``"power"`` (the paper's I) or ``"energy"`` (its table's ``objective``).
    """

    axes: tuple = (0, 1)
    autodiff: bool = False
    objective: str = "power"
    STATIC: ClassVar = {"autodiff": ("autodiff", AUTODIFF), "objective": ("objective", OBJECTIVE)}

    @property
    def commands_flight_path(self) -> bool:
        return GAMMA in self.axes

    def problem(self, measurement, context) -> OneStepProblem:
        return OneStepProblem(measurement, context, self.axes, self.autodiff, self.objective == "energy")


@dataclass(frozen=True)
class SingleShot(OneStep):
    """The paper's single second-order step over ``axes`` (Newton's step; NOTES 4.v).  B_1,
    B_2 and B_3 of the paper are its airspeed, heading and both-axes instances, B_4 (the
    paper's 3 x 3 T2, which it derives but never flies) ``airspeed+heading+gamma``."""

    def update(self, measurement, state, context):
        prob = self.problem(measurement, context)
        _, g, h = prob.second_order(prob.zero())
        u, ok, pd = newton_step(g, h)
        return _out(prob.command(prob.delta(u), ~pd, ~ok), state)


def _out(command_events, state):
    """(command, state, events) from ``OneStepProblem.command``'s (command, events)."""
    command, events = command_events
    return command, state, events


register("airspeed", SingleShot(_axes_of("airspeed")))
register("heading", SingleShot(_axes_of("heading")))
register("airspeed+heading", SingleShot(_axes_of("airspeed+heading")))
register("airspeed+heading+gamma", SingleShot(_axes_of("airspeed+heading+gamma")))


_DESCENT_FRACTIONS = (1.0, 0.5, 0.25, 0.125)


@dataclass(frozen=True)
class Safeguarded(OneStep):
    """The paper's step where it is a descent to a minimum of the model, else a bounded descent."""

    def update(self, measurement, state, context):
        prob = self.problem(measurement, context)
        zero = prob.zero()
        i0, g, h = prob.second_order(zero)
        u_newton, ok, pd = newton_step(g, h)
        u_newton = prob.clip_u(u_newton)
        # "Lowers I" up to round-off: at a minimum the Newton step is ~0 and I(step) == I(0) +- 1 ulp.
        slack = 8.0 * jnp.finfo(jnp.result_type(i0)).eps * jnp.abs(i0)
        newton_ok = ok & pd & (prob.power(u_newton) <= i0 + slack)
        # Steepest descent in u to the box boundary (largest component reaches its bound), then halvings.
        gmax = jnp.max(jnp.abs(g))
        direction = -g / jnp.where(gmax > 0, gmax, 1.0)
        candidates = jnp.stack([prob.clip_u(f * direction) for f in _DESCENT_FRACTIONS])
        values = jax.vmap(prob.power)(candidates)
        best = jnp.argmin(values)
        descent_ok = values[best] < i0
        u = jnp.where(newton_ok, u_newton, jnp.where(descent_ok, candidates[best], zero))
        return _out(prob.command(prob.delta(u), ~pd, ~newton_ok), state)


register("safeguarded", Safeguarded(_axes_of("airspeed+heading")))
register("safeguarded_3d", Safeguarded(_axes_of("airspeed+heading+gamma")))


_BACKTRACK = (1.0, 0.5, 0.25, 0.125)
GRID_GAMMA = integer("grid points in dgamma of the initial search", 2, example="7", default=7)
TIE = 1e-12  # relative: grid points within this of the best count as ties -> smallest adjustment


@dataclass(frozen=True)
class Exact(OneStep):
    """The minimizer of I over the allowed box (the oracle of the one-step problem).

    Attributes:
        axes, autodiff, objective: as ``OneStep``.
        grid: grid points per level-flight decision coordinate over its box (``grid``).
        grid_gamma: grid points in dgamma of the 3-D instance (``grid_gamma``).
        iterations: projected-Newton refinements (``iterations``).
    """

    grid: tuple = (9, 25)
    grid_gamma: int = 7
    iterations: int = 8
    STATIC: ClassVar = {
        "grid": ("grid", integers("grid points per level-flight decision coordinate (dV, dPsi) of the initial search", 2,
                                  example="[9, 25]", default=[9, 25])),
        "iterations": ("iterations", integer("projected-Newton refinements of the best grid point", 0,
                                             example="8", default=8)),
        **OneStep.STATIC,
    }

    @property
    def static(self):
        return {**self.STATIC, "grid_gamma": ("grid_gamma", GRID_GAMMA)} if self.commands_flight_path else self.STATIC

    def check(self, table):
        n = len([a for a in self.axes if a != GAMMA])
        grid = table["grid"]
        return [] if len(grid) == n else [("grid", grid, f"a list of {n} integers >= 2, one per decision coordinate")]

    def update(self, measurement, state, context):
        prob = self.problem(measurement, context)
        dtype, n = prob.dtype, prob.size
        lo, hi = prob.bounds
        counts = self.grid + ((self.grid_gamma,) if self.commands_flight_path else ())
        points = [jnp.linspace(-1.0, 1.0, k, dtype=dtype) for k in counts]
        grid = jnp.stack(jnp.meshgrid(*points, indexing="ij"), -1).reshape(-1, n)
        grid = jnp.clip(grid, lo, hi)
        values = jax.vmap(prob.power)(grid)
        values = jnp.where(jnp.isfinite(values), values, jnp.inf)
        best = jnp.min(values)
        ties = values <= best + TIE * jnp.abs(best)
        u0 = grid[jnp.argmin(jnp.where(ties, ordered_sum([grid[:, i] ** 2 for i in range(n)]), jnp.inf))]
        eye = jnp.eye(n, dtype=dtype)

        def refine(u, _):
            i, g, h = prob.second_order(u)
            # Projected Newton: coordinates at a bound with the gradient pushing outward are held;
            # on the free ones a Levenberg-damped Newton step (h + lam I, lam just above the most
            # negative eigenvalue) is backtracked on I itself and projected onto the box.
            held = ((u <= lo) & (g > 0)) | ((u >= hi) & (g < 0))
            free = ~held
            hf = jnp.where(free[:, None] & free[None, :], h, eye)
            gf = jnp.where(free, g, 0.0)
            lam = jnp.maximum(0.0, 1e-8 - _min_eigenvalue(hf)) + 1e-12 * jnp.sqrt(frobenius2(hf))
            step, ok, _ = newton_step(gf, hf + lam * eye)
            trials = jnp.stack([jnp.clip(u + f * step, lo, hi) for f in _BACKTRACK])
            values = jax.vmap(prob.power)(trials)
            values = jnp.where(jnp.isfinite(values), values, jnp.inf)
            k = jnp.argmin(values)
            # Accept only gains above round-off, so last-bit noise never decides the path.
            better = ok & (values[k] < i - 64.0 * jnp.finfo(dtype).eps * jnp.abs(i))
            return jnp.where(better, trials[k], u), None

        u, _ = jax.lax.scan(refine, u0, None, length=self.iterations)
        # No finite I anywhere on the grid (a non-finite wind sample): keep the command, count it.
        fallback = ~jnp.isfinite(best) | ~jnp.isfinite(prob.power(u))
        return _out(prob.command(prob.delta(u), jnp.asarray(False), fallback), state)


register("exact", Exact(_axes_of("airspeed+heading")))
register("exact_3d", Exact(_axes_of("airspeed+heading+gamma")))
