"""Where a turbulence wind query's time goes: the production kernel against the alternatives
it replaced, timed side by side in one run (benchmarks/README.md, issue #13).

    python benchmarks/turbulence_cost.py [--modes 256] [--batch 1024] [--rounds 15]

Each variant returns the same WindSample (wind, 3x3 gradient, time rate) of a realization
per point, vmapped over ``batch`` points each in its own realization, as a sweep's flights
are; the variants are timed in turn, round after round, and each time is the median of its
rounds (a shared machine's slow spells hit every variant alike).  Variants:

* ``production``: ``wind.turbulence.sample`` (polynomial sincos, the sums over the modes
  as dot products: issue #16);
* ``the same written out``: the benchmark's copy of it (checked bit for bit), which the
  variants below change one part of;
* ``pairwise sums``: the sums by pairwise halving with the gradient terms c_n k_n^T formed
  per mode (issue #13's kernel);
* ``libm sincos``, ``pairwise, libm``: those two with libm's sine and cosine, held like
  ``trig.sincos`` (before issue #16);
* ``no trigonometry``: production with sin and cos replaced by arithmetic (not a wind: the
  floor the rest of the kernel sets).
Measured before (issue #13) and dropped: c_n k_n^T stored once per realization (no faster
than forming it; the realization 2.3x the size).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import uavwind
from uavwind import config
from uavwind.numerics import dot, matvec
from uavwind.simulation import problem
from uavwind.trig import held, sincos
from uavwind.wind import turbulence as T
from uavwind.wind.base import WindSample

# libm's sine and cosine, held once per element like trig.sincos (what it ran before issue #16).
libm_sincos = held(lambda x: (jnp.sin(x), jnp.cos(x)), lambda primals, out, tangents: (out[1] * tangents[0], -out[0] * tangents[0]))


def _pairwise(terms):
    """The sum over the leading axis by pairwise halving, in a fixed order (what the
    field's sums were before issue #16)."""
    while terms.shape[0] > 1:
        n, half = terms.shape[0], terms.shape[0] // 2
        head = terms[:half] + terms[half:2 * half]
        terms = head if n % 2 == 0 else jnp.concatenate([head, terms[2 * half:]])
    return terms[0]


def kernel(trig, sums):
    """The field's query with sines and cosines ``trig`` and the sums over the modes
    ``"dot"`` (production) or ``"pairwise"`` (c_n k_n^T formed, then halved)."""
    def sample(params, position, t):
        p = params
        carried = position - p.advection * t
        theta = dot(p.wavevector, carried) + p.phase
        s, c = trig(theta)
        if sums == "dot":
            velocity = p.mean_velocity + jnp.matmul(c, p.amplitude, precision=jax.lax.Precision.HIGHEST)
            gradient = -jnp.matmul((p.amplitude * s[:, None]).T, p.wavevector, precision=jax.lax.Precision.HIGHEST)
        else:
            velocity = p.mean_velocity + _pairwise(p.amplitude * c[:, None])
            outer = (p.amplitude[:, :, None] * p.wavevector[:, None, :]).reshape(-1, 9)
            gradient = -_pairwise(outer * s[:, None]).reshape(3, 3)
        return WindSample(velocity, gradient, -matvec(gradient, p.advection))

    return sample


VARIANTS = {
    "production": T.sample,
    "the same written out": kernel(sincos, "dot"),
    "pairwise sums": kernel(sincos, "pairwise"),
    "libm sincos": kernel(libm_sincos, "dot"),
    "pairwise, libm": kernel(libm_sincos, "pairwise"),
    "no trigonometry": kernel(lambda x: (x, 1.0 - x), "dot"),
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", type=int, default=256)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args(argv)
    uavwind.setup(devices=1)
    cfg = config.load(config.CONFIG_DIR / "turbulence.toml", {"wind.turbulence.modes": args.modes})
    spec = problem.normalize(cfg).model.wind
    keys = jax.vmap(lambda i: problem.wind_key(0, i))(jnp.arange(args.batch))
    fields = jax.jit(jax.vmap(lambda k: T.realize(spec, k)))(keys)
    params = fields
    rng = np.random.default_rng(0)
    points = jnp.asarray(rng.uniform(-200.0, 200.0, (args.batch, 3)))
    times = jnp.asarray(rng.uniform(0.0, 100.0, args.batch))
    calls = {name: jax.jit(jax.vmap(fn)) for name, fn in VARIANTS.items()}
    reference = jax.block_until_ready(calls["production"](params, points, times))
    for name, f in calls.items():
        out = jax.block_until_ready(f(params, points, times))
        if name == "the same written out":  # the benchmark's copy is the production kernel
            for a, b in zip(out, reference):
                np.testing.assert_array_equal(a, b)
        if name != "no trigonometry":  # every wind variant computes the same field (to round-off)
            for a, b in zip(out, reference):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(b))))
    spent = {name: [] for name in calls}
    for _ in range(args.rounds):
        for name, f in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(f(params, points, times))
            spent[name].append(time.perf_counter() - start)
    base = np.median(spent["production"])
    print(f"{args.modes} modes, batch {args.batch}, one device, median of {args.rounds} interleaved rounds")
    print(f"{'variant':18s} {'queries/s':>10s} {'ns/mode':>8s} {'time / production':>18s}")
    for name, ts in spent.items():
        t = float(np.median(ts))
        print(f"{name:18s} {args.batch / t:10.3g} {t / args.batch / args.modes * 1e9:8.1f} {t / base:18.2f}")


if __name__ == "__main__":
    main()
