# %% [markdown]
# # Checking a Hessian by autodiff
#
# The paper's guidance takes one second-order step on the projected power I(dV, dPsi): it
# needs the gradient T1 and the Hessian T2, which uavwind writes out in closed form by the
# chain rule (`uavwind/guidance/second_order.py`).  This tutorial checks them against
# `jax.grad` and `jax.hessian`, then writes a projected power of its own, with its own closed
# form, and checks that too, in float64 and float32 with tolerances that scale with the
# dtype.  (Executed each time the documentation is built.)

# %%
import jax
import jax.numpy as jnp
import numpy as np

import uavwind
from uavwind.guidance.projected_power import LevelWind, projected_power
from uavwind.guidance.second_order import derivatives

problem = uavwind.problem(uavwind.config.CONFIG_DIR / "quick.toml")  # sets float64 up
aircraft, dt = problem.model.aircraft, problem.model.guidance.update_interval
print(f"Delta t = {float(dt):.4f} (normalized; {float(problem.scales.time_s) * float(dt):.1f} s)")

# %% [markdown]
# ## The paper's I at one state
#
# A measured airspeed and heading, a wind with a random horizontal gradient and rate (all
# normalized), and an adjustment inside the box.

# %%
rng = np.random.default_rng(0)
wind = LevelWind(velocity=jnp.asarray(rng.normal(0, 0.05, 2)),
                 gradient=jnp.asarray(rng.normal(0, 0.05, (2, 2))),
                 rate=jnp.asarray(rng.normal(0, 0.01, 2)))
v0, psi0, delta = jnp.asarray(0.55), jnp.asarray(0.7), jnp.asarray([0.02, -0.1])

closed = derivatives(delta, v0, psi0, wind, aircraft, dt)
power = lambda d: projected_power(d, v0, psi0, wind, aircraft, dt)
print("T1 closed form:", np.asarray(closed.gradient), " autodiff:", np.asarray(jax.grad(power)(delta)))
print("T2 closed form:\n", np.asarray(closed.hessian), "\nautodiff:\n", np.asarray(jax.hessian(power)(delta)))


def relative_error(a, b):
    return float(jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b)))


assert relative_error(closed.hessian, jax.hessian(power)(delta)) < 1e-10

# %% [markdown]
# `uavwind check-hessian` does the same over 1,000 random states (uniform, linear and
# sinusoidal fields, and gradients where the position projection is nearly singular), for the
# level and the 3-D projected powers, and prints the largest errors;
# `uavwind.guidance.check.check_hessian(problem)` is the same from Python.

# %% [markdown]
# ## A projected power of your own
#
# Suppose your guidance should also pay for the airspeed it gains: in normalized units the
# specific energy is E = h + V^2/2 and power is dE/dt, so accelerating from V0 to V0 + dV over
# Delta t costs ((V0 + dV)^2 - V0^2) / (2 Delta t).  The new objective and its closed-form
# derivatives, written from the paper's:
#
# J = I + ((V0 + dV)^2 - V0^2) / (2 Delta t),
# dJ = dI + ((V0 + dV) / Delta t, 0),
# d^2J = d^2I + [[1 / Delta t, 0], [0, 0]].

# %%
def accelerating_power(delta, airspeed, heading, wind, aircraft, dt):
    v = airspeed + delta[0]
    return projected_power(delta, airspeed, heading, wind, aircraft, dt) + (v**2 - airspeed**2) / (2.0 * dt)


def accelerating_derivatives(delta, airspeed, heading, wind, aircraft, dt):
    base = derivatives(delta, airspeed, heading, wind, aircraft, dt)
    v = airspeed + delta[0]
    gradient = base.gradient + jnp.stack([v / dt, jnp.zeros_like(v)])
    hessian = base.hessian.at[0, 0].add(1.0 / dt)
    return gradient, hessian


# %% [markdown]
# Checked over many random states at once (`vmap`), in both dtypes.  The tolerance is a
# multiple of the dtype's machine epsilon: a closed form that is right agrees with autodiff to
# rounding; one with a wrong term misses by order one.

# %%
def check(dtype, n=500, seed=2):
    k = jax.random.split(jax.random.key(seed), 6)
    cast = lambda x: jnp.asarray(x, dtype)
    v = cast(jax.random.uniform(k[0], (n,), minval=0.4, maxval=0.9))
    psi = cast(jax.random.uniform(k[1], (n,), minval=-np.pi, maxval=np.pi))
    d = cast(jax.random.uniform(k[2], (n, 2), minval=-0.1, maxval=0.1))
    w = LevelWind(cast(0.05 * jax.random.normal(k[3], (n, 2))), cast(0.05 * jax.random.normal(k[4], (n, 2, 2))),
                  cast(0.01 * jax.random.normal(k[5], (n, 2))))
    ac = jax.tree_util.tree_map(cast, aircraft)

    def one(d, v, psi, w):
        g, h = accelerating_derivatives(d, v, psi, w, ac, cast(dt))
        f = lambda x: accelerating_power(x, v, psi, w, ac, cast(dt))
        return g, h, jax.grad(f)(d), jax.hessian(f)(d)

    g, h, g_ad, h_ad = jax.jit(jax.vmap(one))(d, v, psi, w)
    err = lambda a, b: float(jnp.max(jnp.abs(a - b) / jnp.max(jnp.abs(b), axis=tuple(range(1, b.ndim)), keepdims=True)))
    return err(g, g_ad), err(h, h_ad)


for dtype in (jnp.float64, jnp.float32):
    tolerance = 100 * float(jnp.finfo(dtype).eps)
    e1, e2 = check(dtype)
    print(f"{jnp.dtype(dtype).name}: T1 {e1:.1e}, T2 {e2:.1e} (tolerance {tolerance:.0e})")
    assert e1 < tolerance and e2 < tolerance

# %% [markdown]
# And a closed form with one wrong term (the 1/Delta t forgotten in the Hessian) fails the same
# check by far more than any rounding:

# %%
v, psi, d = v0, psi0, delta
_, wrong = accelerating_derivatives(d, v, psi, wind, aircraft, dt)
wrong = wrong.at[0, 0].add(-1.0 / dt)
print(f"relative error of the wrong Hessian: "
      f"{relative_error(wrong, jax.hessian(lambda x: accelerating_power(x, v, psi, wind, aircraft, dt))(d)):.2f}")
