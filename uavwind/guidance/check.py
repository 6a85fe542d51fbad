"""Autodiff check of the closed-form T1 and T2 (``uavwind check-hessian``).

Level flight: draws random measured states, adjustments and wind samples and compares
``second_order.derivatives`` with ``jax.grad`` / ``jax.hessian`` of ``projected_power``.
The samples cover, in equal shares: uniform wind; linear fields with random gradients
(magnitudes log-uniform up to c = 2/Delta t); the sinusoidal field at random points,
frequencies 1e-4..1e-1 rad/ft; and gradients with Q_level close to zero (down to 1e-4 c^2).

3-D: the same for ``projected_power_3d.derivatives_3d`` against autodiff of
``projected_power_3d``, both objectives (I and the energy-corrected J), with gamma0 in
+-20 deg and dgamma in its box; in equal shares: uniform wind with a vertical component;
linear fields with a full random 3 x 3 gradient (vertical gradients included) and rate;
von Karman turbulence (sigma 10 ft/s, L 1,750 ft, 64 modes, 80 ft to 1e5 ft) at random
points; and gradients with Q = det(c I - G) close to zero.

Relative error of a sample: max |closed - autodiff| / max |autodiff| over the entries.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from uavwind.guidance.projected_power import LevelWind, projected_power, q_level
from uavwind.guidance.projected_power_3d import derivatives_3d, projected_power_3d, projection_is_singular_3d
from uavwind.guidance.second_order import derivatives
from uavwind.model.aircraft import v_min
from uavwind.model.dynamics import FlightState
from uavwind.wind import sinusoidal, turbulence
from uavwind.wind.base import WindSample


# Jitted: drawn op by op, the samples took longer (8 s each) than the comparison.
@partial(jax.jit, static_argnames=("n", "scales"))
def _samples(key, n, aircraft, params, scales):
    """n random (delta, V0, Psi0, LevelWind) with the four shares described above."""
    dtype = jnp.result_type(aircraft.rho_bar)
    ks = jax.random.split(key, 12)
    u = lambda k, shape=(n,), lo=0.0, hi=1.0: jax.random.uniform(k, shape, dtype, lo, hi)
    c = 2.0 / params.update_interval
    v0 = u(ks[0], lo=v_min(aircraft), hi=aircraft.v_max)
    psi0 = u(ks[1], lo=-jnp.pi, hi=jnp.pi)
    at_zero = jnp.arange(n) % 2 == 0
    delta = jnp.stack([u(ks[2], lo=-1, hi=1) * params.dv_max, u(ks[3], lo=-1, hi=1) * params.dpsi_max], -1)
    delta = jnp.where(at_zero[:, None], 0.0, delta)
    kind = (jnp.arange(n) // 2) % 4  # 0 uniform, 1 linear, 2 sinusoidal, 3 near-singular
    velocity = u(ks[4], (n, 2), -0.3, 0.3)
    magnitude = c * 10.0 ** u(ks[5], lo=-3.0, hi=0.0)
    g_lin = magnitude[:, None, None] * jax.random.normal(ks[6], (n, 2, 2), dtype) / 2.0
    rate_lin = 0.05 * jax.random.normal(ks[7], (n, 2), dtype)
    # Near-singular: G = c (1 - eps) I + small rotation part, so Q = (c eps)^2 + ... -> 0.
    eps = 10.0 ** u(ks[8], lo=-2.0, hi=-0.5)
    skew = 0.01 * c * jax.random.normal(ks[9], (n,), dtype)
    eye = jnp.eye(2, dtype=dtype)
    rot = jnp.array([[0.0, 1.0], [-1.0, 0.0]], dtype)
    g_sing = c * (1.0 - eps)[:, None, None] * eye + skew[:, None, None] * rot

    def sinusoidal_sample(k):
        k1, k2, k3 = jax.random.split(k, 3)
        spec = sinusoidal.SinusoidalSpec(
            jnp.asarray(0.07, dtype), jnp.asarray(0.22, dtype), jnp.asarray(0.3, dtype),
            jnp.asarray(0.35, dtype), scales.frequency(10.0 ** jax.random.uniform(k2, (), dtype, -4.0, -1.0)),
            jnp.asarray(0.1, dtype),
        )
        params_ = sinusoidal.realize(spec, k1)
        pos = jax.random.uniform(k3, (4,), dtype, -50.0, 50.0)
        s = sinusoidal.sample(params_, pos[:3].at[2].set(0.0), pos[3])
        return LevelWind.of(s)

    w_sin = jax.vmap(sinusoidal_sample)(jax.random.split(ks[10], n))
    zeros2, zeros22 = jnp.zeros((n, 2), dtype), jnp.zeros((n, 2, 2), dtype)
    sel = lambda *xs: jnp.select([kind[:, None, None] == i if xs[0].ndim == 3 else kind[:, None] == i for i in range(4)], xs)
    wind = LevelWind(
        velocity=sel(velocity, velocity, w_sin.velocity, velocity),
        gradient=sel(zeros22, g_lin, w_sin.gradient, g_sing),
        rate=sel(zeros2, rate_lin, w_sin.rate, rate_lin),
    )
    return delta, v0, psi0, wind, kind


def _relative(a, b):
    scale = jnp.max(jnp.abs(b), axis=tuple(range(1, b.ndim)))
    err = jnp.max(jnp.abs(a - b), axis=tuple(range(1, b.ndim)))
    return err, err / jnp.where(scale > 0, scale, 1.0)


@jax.jit
def _compare(delta, v0, psi0, wind, aircraft, params):
    dt = params.update_interval

    def one(d, v, p, w):
        closed = derivatives(d, v, p, w, aircraft, dt)
        f = lambda x: projected_power(x, v, p, w, aircraft, dt)
        return closed.gradient, closed.hessian, jax.grad(f)(d), jax.hessian(f)(d), q_level(w, dt)

    return jax.vmap(one)(delta, v0, psi0, wind)


KIND_NAMES = ("uniform", "linear", "sinusoidal", "near_singular")
KIND_NAMES_3D = ("uniform", "linear", "turbulence", "near_singular")


def _turbulence_spec(scales, dtype):
    """The turbulence of the samples: the model's defaults with sigma 10 ft/s, L 1,750 ft, 64 modes."""
    table = {**{k: key.default for k, key in turbulence.KEYS.items()}, "sigma_fts": 10.0, "length_scale_ft": 1750.0,
             "modes": 64, "mean_direction_deg": 90.0}
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), turbulence.normalize(table, scales))


@partial(jax.jit, static_argnames=("n",))
def _samples_3d(key, n, aircraft, params, spec):
    """n random (delta, FlightState, WindSample, kind) in 3-D, the four shares of the module
    docstring; ``spec`` the turbulence's (``_turbulence_spec``)."""
    dtype = jnp.result_type(aircraft.rho_bar)
    ks = jax.random.split(key, 14)
    u = lambda k, shape=(n,), lo=0.0, hi=1.0: jax.random.uniform(k, shape, dtype, lo, hi)
    c = 2.0 / params.update_interval
    state = FlightState(
        position=jnp.zeros((n, 3), dtype),
        airspeed=u(ks[0], lo=v_min(aircraft), hi=aircraft.v_max),
        heading=u(ks[1], lo=-jnp.pi, hi=jnp.pi),
        flight_path=u(ks[2], lo=-1.0, hi=1.0) * (20.0 * jnp.pi / 180.0),
    )
    box = jnp.stack([params.dv_max, params.dpsi_max, params.dgamma_max])
    delta = u(ks[3], (n, 3), -1.0, 1.0) * box
    delta = jnp.where((jnp.arange(n) % 2 == 0)[:, None], 0.0, delta)
    kind = (jnp.arange(n) // 2) % 4
    velocity = u(ks[4], (n, 3), -0.3, 0.3)
    magnitude = c * 10.0 ** u(ks[5], lo=-3.0, hi=0.0)
    g_lin = magnitude[:, None, None] * jax.random.normal(ks[6], (n, 3, 3), dtype) / 3.0
    rate_lin = 0.05 * jax.random.normal(ks[7], (n, 3), dtype)
    eps = 10.0 ** u(ks[8], lo=-2.0, hi=-0.5)
    skew = 0.01 * c * jax.random.normal(ks[9], (n, 3), dtype)
    cross = jnp.zeros((n, 3, 3), dtype).at[:, 0, 1].set(skew[:, 2]).at[:, 1, 0].set(-skew[:, 2]).at[:, 0, 2].set(
        -skew[:, 1]).at[:, 2, 0].set(skew[:, 1]).at[:, 1, 2].set(skew[:, 0]).at[:, 2, 1].set(-skew[:, 0])
    g_sing = c * (1.0 - eps)[:, None, None] * jnp.eye(3, dtype=dtype) + cross
    field = turbulence.realize(spec, ks[10])
    points = u(ks[11], (n, 4), -200.0, 200.0)
    w_turb = jax.vmap(lambda x: turbulence.sample(field, x[:3], x[3]))(points)
    zeros3, zeros33 = jnp.zeros((n, 3), dtype), jnp.zeros((n, 3, 3), dtype)
    sel = lambda *xs: jnp.select([(kind == i).reshape((n,) + (1,) * (xs[0].ndim - 1)) for i in range(4)], xs)
    wind = WindSample(
        velocity=sel(velocity, velocity, w_turb.velocity, velocity),
        gradient=sel(zeros33, g_lin, w_turb.gradient, g_sing),
        rate=sel(zeros3, rate_lin, w_turb.rate, rate_lin),
    )
    return delta, state, wind, kind


@jax.jit
def _compare_3d(delta, state, wind, aircraft, params):
    dt = params.update_interval

    def one(d, st, w):
        out = []
        for energy in (False, True):
            closed = derivatives_3d(d, st, w, aircraft, dt, energy)
            f = lambda x: projected_power_3d(x, st, w, aircraft, dt, energy)
            out.append((closed.gradient, closed.hessian, jax.grad(f)(d), jax.hessian(f)(d)))
        return out, projection_is_singular_3d(w, dt)

    return jax.vmap(one)(delta, state, wind)


def check_hessian_3d(problem, samples: int = 1000, seed: int = 0) -> dict:
    """Largest errors of the closed-form 3-D T1/T2 against autodiff (both objectives).

    Returns:
        A dict with ``max_abs_error_t1_3d``, ``max_rel_error_t1_3d``, ``max_abs_error_t2_3d``,
        ``max_rel_error_t2_3d`` and ``singular_projections_3d`` (samples whose projection
        was void, where both sides use the guarded Q).
    """
    model = problem.model
    aircraft, params = model.aircraft, model.guidance
    spec = _turbulence_spec(problem.scales, jnp.result_type(aircraft.rho_bar))
    delta, state, wind, kind = _samples_3d(jax.random.fold_in(jax.random.key(seed), 3), samples, aircraft, params, spec)
    pairs, singular = _compare_3d(delta, state, wind, aircraft, params)
    errors = {}
    for g, h, g_ad, h_ad in pairs:
        for name, (a, b) in {"t1": (g, g_ad), "t2": (h, h_ad)}.items():
            abs_, rel = _relative(a, b)
            errors[f"max_abs_error_{name}_3d"] = max(errors.get(f"max_abs_error_{name}_3d", 0.0), float(jnp.max(abs_)))
            errors[f"max_rel_error_{name}_3d"] = max(errors.get(f"max_rel_error_{name}_3d", 0.0), float(jnp.max(rel)))
    return {**errors, "singular_projections_3d": int(jnp.sum(singular))}


def check_hessian(problem, samples: int = 1000, seed: int = 0) -> dict:
    """Largest errors of the closed-form T1/T2 against autodiff over random samples.

    Args:
        problem: a ``problem.Problem`` (aircraft and guidance settings; float64 advised).
        samples: number of random samples.
        seed: PRNG seed.

    Returns:
        A dict with ``max_abs_error_t1``, ``max_rel_error_t1``, ``max_abs_error_t2``,
        ``max_rel_error_t2``, ``samples``, ``min_abs_q_over_c2``, ``worst_t1``/``worst_t2`` (the
        state of the largest relative error of T1 and of T2), and the 3-D keys of
        ``check_hessian_3d`` (``max_rel_error_t1_3d``, ``max_rel_error_t2_3d``, ...).
    """
    model = problem.model
    aircraft, params = model.aircraft, model.guidance
    delta, v0, psi0, wind, kind = _samples(jax.random.key(seed), samples, aircraft, params, problem.scales)
    g, h, g_ad, h_ad, q = _compare(delta, v0, psi0, wind, aircraft, params)
    abs1, rel1 = _relative(g, g_ad)
    abs2, rel2 = _relative(h, h_ad)
    c2 = (2.0 / params.update_interval) ** 2

    def state(i):
        i = int(i)
        return {
            "kind": KIND_NAMES[int(kind[i])],
            "delta": np.asarray(delta[i]).tolist(),
            "airspeed": float(v0[i]),
            "heading": float(psi0[i]),
            "wind_velocity": np.asarray(wind.velocity[i]).tolist(),
            "wind_gradient": np.asarray(wind.gradient[i]).tolist(),
            "wind_rate": np.asarray(wind.rate[i]).tolist(),
            "q_over_c2": float(q[i] / c2),
        }

    return {
        "samples": samples,
        "seed": seed,
        "dtype": str(jnp.result_type(v0)),
        "max_abs_error_t1": float(jnp.max(abs1)),
        "max_rel_error_t1": float(jnp.max(rel1)),
        "max_abs_error_t2": float(jnp.max(abs2)),
        "max_rel_error_t2": float(jnp.max(rel2)),
        "min_abs_q_over_c2": float(jnp.min(jnp.abs(q)) / c2),
        "worst_t1": state(jnp.argmax(rel1)),
        "worst_t2": state(jnp.argmax(rel2)),
        **check_hessian_3d(problem, samples, seed),
    }
