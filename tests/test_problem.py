"""The dimension-generic one-step problem and its solvers (``guidance.problem``, ``guidance.strategies``).

* A problem over one decision axis is the two-axis problem restricted to that axis: the
  same power, gradient entry and Hessian entry (closed form), bit for bit.
* ``newton_step`` for n = 1, 2, 3 solves h s = -g (against numpy.linalg.solve), reports
  positive definiteness as the eigenvalues do, and refuses singular systems.
* The autodiff path of the problem equals the closed form to round-off.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS

import uavwind
from uavwind.guidance import OneStepProblem
from uavwind.guidance.base import GuidanceContext
from uavwind.guidance.strategies import newton_step
from uavwind.model.dynamics import FlightState
from uavwind.model.sensors import Measurement
from uavwind.simulation.flight import reference_command
from uavwind.wind import WindSample


@pytest.fixture(scope="module")
def context():
    m = uavwind.problem(str(CONFIGS / "scaneagle.toml")).model
    return GuidanceContext(m.aircraft, m.guidance, reference_command(m))


def _measurement(rng):
    v = jnp.zeros(3).at[:2].set(rng.normal(0, 0.1, 2))
    g = jnp.zeros((3, 3)).at[:2, :2].set(rng.normal(0, 0.3, (2, 2)))
    r = jnp.zeros(3).at[:2].set(rng.normal(0, 0.05, 2))
    state = FlightState(jnp.zeros(3), jnp.asarray(0.55 + 0.1 * rng.random()), jnp.asarray(rng.uniform(-3, 3)), jnp.zeros(()))
    return Measurement(state, WindSample(v, g, r))


@pytest.mark.parametrize("axis", [0, 1])
def test_one_axis_problem_is_the_two_axis_problem_restricted(context, axis):
    rng = np.random.default_rng(3 + axis)

    @jax.jit
    def both(meas, t):
        one, two = OneStepProblem(meas, context, (axis,)), OneStepProblem(meas, context, (0, 1))
        u2 = jnp.zeros(2).at[axis].set(t)
        return one.second_order(jnp.stack([t])), two.second_order(u2), one.delta(jnp.stack([t])), two.delta(u2)

    for _ in range(5):
        (i1, g1, h1), (i2, g2, h2), d1, d2 = both(_measurement(rng), jnp.asarray(rng.uniform(-1, 1)))
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_array_equal(i1, i2)
        np.testing.assert_array_equal(g1, g2[axis:axis + 1])
        np.testing.assert_array_equal(h1, h2[axis:axis + 1, axis:axis + 1])


def test_autodiff_second_order_equals_the_closed_form(context):
    rng = np.random.default_rng(11)

    @jax.jit
    def both(meas, u):
        return OneStepProblem(meas, context).second_order(u), OneStepProblem(meas, context, autodiff=True).second_order(u)

    for _ in range(5):
        (i, g, h), (ia, ga, ha) = both(_measurement(rng), jnp.asarray(rng.uniform(-1, 1, 2)))
        np.testing.assert_allclose(i, ia, rtol=1e-13)  # the closed form evaluates I by its own chain
        np.testing.assert_allclose(g, ga, rtol=1e-10, atol=1e-12 * float(np.max(np.abs(ga))))
        np.testing.assert_allclose(h, ha, rtol=1e-10, atol=1e-10 * float(np.max(np.abs(ha))))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_newton_step_solves_and_classifies(n):
    rng = np.random.default_rng(n)
    step_fn = jax.jit(newton_step)
    for trial in range(20):
        a = rng.normal(size=(n, n))
        h = a @ a.T + (0.1 if trial % 2 else -1.5) * np.eye(n)  # half of them indefinite (n > 1) or negative
        g = rng.normal(size=n)
        step, ok, pd = step_fn(jnp.asarray(g), jnp.asarray(h))
        assert bool(ok)
        np.testing.assert_allclose(step, np.linalg.solve(h, -g), rtol=1e-9, atol=1e-12)
        assert bool(pd) == bool(np.all(np.linalg.eigvalsh(h) > 0))
    singular = np.outer(np.arange(1.0, n + 1), np.arange(1.0, n + 1)) if n > 1 else np.zeros((1, 1))
    step, ok, _ = step_fn(jnp.ones(n), jnp.asarray(singular))
    assert not bool(ok) and np.all(np.asarray(step) == 0.0)
