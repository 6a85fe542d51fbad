"""Where a flight step's time goes: each component of the closed loop timed alone, on the
states a real flight reaches, side by side in one run (benchmarks/README.md, issue #16).

    python benchmarks/components.py [--batch 864] [--repeats 200] [--rounds 9] [--dtype float64]

The batch is the bench workload's flights (reference strategy, sinusoidal wind at 1e-4 to
5e-2 rad/ft, 72 headings x 2 seeds; ``--batch`` of them, on one device, the share of one
core in the two-device bench), flown 40 s so the states and the wind are a flight's.  Each
component is jitted, vmapped over the batch, and evaluated ``repeats`` times in a
``fori_loop`` whose carry feeds a trace of its output back into its inputs but the flight's
parameters (so XLA can neither hoist nor drop it; what depends on the parameters alone it
may hoist, as it may out of a flight's step loop); its time is the median over ``rounds`` interleaved rounds, in
ns per trajectory, i.e. per evaluation of one flight.  A flight step is one RK4 step = 4
stages; a stage is the wind sample, the attitude's sines and cosines, the wind rates, the
tracking laws, the derivatives and the work rates (``closed_loop.vector_field``).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import uavwind
from benchmarks import bench
from uavwind.model import closed_loop, dynamics, tracking
from uavwind.simulation import flight
from uavwind.simulation.problem import wind_key
from uavwind.montecarlo import grid


def _nudge(args, out):
    """``args`` with 1e-300 x (a sum of ``out``'s leaves) added to every float leaf: a data
    dependence XLA cannot fold or hoist, of no numerical effect."""
    trace = sum(jnp.sum(leaf).astype(jnp.float64) for leaf in jax.tree_util.tree_leaves(out)
                if jnp.issubdtype(leaf.dtype, jnp.floating))
    return jax.tree_util.tree_map(
        lambda leaf: leaf + (1e-300 * trace).astype(leaf.dtype) if jnp.issubdtype(leaf.dtype, jnp.floating) else leaf,
        args)


def _repeated(fn, repeats, fixed):
    """``fn(*args)`` vmapped, then evaluated ``repeats`` times with its output fed back into
    every argument but those at positions ``fixed`` (the flight's parameters, which are
    constant in a flight's step loop too, so XLA may hoist what depends on them alone)."""
    batched = jax.vmap(fn)

    @jax.jit
    def run(args):
        def body(_, a):
            fed = _nudge(tuple(x for i, x in enumerate(a) if i not in fixed), batched(*a))
            it = iter(fed)
            return tuple(x if i in fixed else next(it) for i, x in enumerate(a))

        return jax.lax.fori_loop(0, repeats, body, args)

    return run


def components(plan, batch: int):
    """``{name: (fn, args)}``: each component at the batch's flight states after 40 s."""
    prob = plan.problem
    comps, dt = plan.components[0], prob.schedule.dt  # the reference strategy's flight
    guided = plan.components[plan.strategies.index("airspeed+heading")]
    # The first ``batch`` trajectories of the reference strategy, their parameters as the
    # sweep builds them.
    indices = grid._chunk_indices(plan, plan.chunks[0]).reshape(len(plan.strategies), -1, len(plan.dims))[0, :batch]
    leaf_ids, axis_leaves = grid.axis_arrays(plan)
    idx = jnp.asarray(indices)
    models = jax.vmap(lambda i: grid.trajectory_model(prob.model, axis_leaves, leaf_ids, i))(idx)
    keys = jax.vmap(lambda i: wind_key(prob.base_seed, i[-2]))(idx)

    @jax.jit
    @jax.vmap
    def flown(model, key):
        model, state, sensor_key = flight.start(model, key, comps, dt)
        def interval(c, _):
            c = flight.guide(c, model, comps, dt, sensor_key)
            return jax.lax.scan(lambda s, __: (flight.step(s, model, comps, dt)[0], None), c, None,
                                length=prob.schedule.steps_per_update)[0], None
        state, _ = jax.lax.scan(interval, state, None, length=10)
        return model, state, sensor_key

    models, states, sensor_keys = flown(models, keys)
    t = states.step * dt

    def loop_of(model):
        return flight._loop(model, comps)

    def wind(model, r, tt):
        return comps.wind_model.sample(model.wind, r, tt)

    def attitude(s):
        return dynamics.attitude(s.heading, s.flight_path)

    def rates(s, w):
        return dynamics.wind_rates(s, w, dynamics.attitude(s.heading, s.flight_path))

    def controls(s, cmd, w, model, actuators):
        a = dynamics.attitude(s.heading, s.flight_path)
        r = dynamics.wind_rates(s, w, a)
        return tracking.controls(s, cmd, r, model.aircraft, model.gains, actuators, dt, comps.flight == "level",
                                 comps.unpowered, a)

    def derivatives(s, u, w, model):
        a = dynamics.attitude(s.heading, s.flight_path)
        return dynamics.derivatives(s, u, w, dynamics.wind_rates(s, w, a), model.aircraft, comps.flight == "level", a)

    def stage(st, model, tt):
        return closed_loop.vector_field(loop_of(model), st.command, (st.flight, st.work), tt, st.actuators, dt)

    def rk4(st, model, tt):
        return closed_loop.advance(loop_of(model), st.command, st.flight, st.work, st.actuators, tt, dt)

    def step(st, model):
        return flight.step(st, model, comps, dt)

    def guide(st, model, key):
        # The paper's airspeed+heading step from the reference flight's state (its strategy
        # state is the reference's: () for both).
        return flight.guide(st, model, guided, dt, key)

    def nothing(st, model, tt):
        return st.flight.airspeed

    w = jax.jit(jax.vmap(wind))(models, states.flight.position, t)
    applied = states.actuators
    return {
        "the loop alone (feeding back the state and time)": (nothing, (states, models, t)),
        "wind sample (sinusoid)": (wind, (models, states.flight.position, t)),
        "attitude (sin, cos of heading, flight path)": (attitude, (states.flight,)),
        "wind rates (incl. attitude)": (rates, (states.flight, w)),
        "tracking laws (incl. attitude, rates)": (controls, (states.flight, states.command, w, models, applied)),
        "derivatives (incl. attitude, rates)": (derivatives, (states.flight, applied, w, models)),
        "one RK stage (closed_loop.vector_field)": (stage, (states, models, t)),
        "one RK4 step (closed_loop.advance)": (rk4, (states, models, t)),
        "one flight step (flight.step: RK4 + health)": (step, (states, models)),
        "guidance update (airspeed+heading), per call": (guide, (states, models, sensor_keys)),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=864)
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--dtype", default="float64", choices=("float64", "float32"))
    args = ap.parse_args(argv)
    uavwind.setup(devices=1)
    plan = bench._workload(False, **{"simulation.dtype": args.dtype, "simulation.duration_s": 40.0})
    parts = components(plan, args.batch)
    calls = {name: (_repeated(fn, args.repeats, {i for i, x in enumerate(a) if isinstance(x, flight.Model)}), a)
             for name, (fn, a) in parts.items()}
    for run, a in calls.values():
        jax.block_until_ready(run(a))
    spent = {name: [] for name in calls}
    for _ in range(args.rounds):
        for name, (run, a) in calls.items():
            start = time.perf_counter()
            jax.block_until_ready(run(a))
            spent[name].append(time.perf_counter() - start)
    print(f"{args.dtype}, batch {args.batch}, one device, {args.repeats} evaluations per call, "
          f"median of {args.rounds} interleaved rounds")
    print(f"{'component':55s} {'ns per trajectory':>18s}")
    for name, ts in spent.items():
        ns = float(np.median(ts)) / args.repeats / args.batch * 1e9
        print(f"{name:55s} {ns:18.1f}")
    print(f"(a guidance update every {plan.problem.schedule.steps_per_update} steps)")


if __name__ == "__main__":
    main()
