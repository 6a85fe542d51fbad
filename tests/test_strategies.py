"""The guidance strategies, called directly and flown in the closed loop.

Direct calls: ``strategy(measured, wind_sample, GuidanceContext(aircraft, params, reference))``
with the default aircraft (configs/scaneagle.toml).  Closed loop: ``uavwind.simulate``.

Expected behaviour comes from NOTES (4.v, 6) and the contract of each strategy in docs/strategies.md:
every step inside the adjustment box and the speed bounds, ``safeguarded`` never raises
the projected power I, ``exact`` minimizes I over the box, singular cases give no NaN and
are flagged.  Expected numbers are derived here, never read from the package's output.
"""

from __future__ import annotations

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uavwind
from uavwind import cli
from uavwind.guidance import STRATEGIES, LevelWind, projected_power
from uavwind.guidance.base import GuidanceContext
from uavwind.model.aircraft import v_min, v_ref
from uavwind.model.dynamics import FlightState
from uavwind.model.sensors import Measurement
from uavwind.simulation.flight import reference_command
from uavwind.wind.base import WindSample

CONFIG = "configs/scaneagle.toml"
SHEAR = "configs/shear.toml"
NOWIND = "configs/nowind.toml"
NAMES = ["reference", "airspeed", "heading", "airspeed+heading", "safeguarded", "exact"]
STEPPING = [n for n in NAMES if n != "reference"]  # the strategies that take a bounded step
SHEAR_A = 0.02  # NOTES 6: W_x = a y, a = 0.02 normalized
V_N_FTS = 134.5  # NOTES 1


def test_registry_holds_the_six_strategies():
    # the paper's four and the two safeguards; other modules (tests) may register more
    assert set(NAMES) <= set(STRATEGIES)


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def model():
    prob = uavwind.problem(CONFIG)
    assert prob.dtype == jnp.float64
    return prob.model


def make_context(model, heading=None, dtype=jnp.float64):
    """GuidanceContext as flight.py builds it, optionally for another initial heading / dtype."""
    if heading is not None:
        model = model._replace(initial=model.initial._replace(heading=jnp.asarray(heading, model.initial.heading.dtype)))
    cast = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), tree)
    return GuidanceContext(cast(model.aircraft), cast(model.guidance), cast(reference_command(model)))


def state(v0, psi0, dtype=jnp.float64):
    v0, psi0 = jnp.asarray(v0, dtype), jnp.asarray(psi0, dtype)
    return FlightState(jnp.zeros(v0.shape + (3,), dtype), v0, psi0, jnp.zeros_like(v0))


def sample(velocity=(0.0, 0.0), gradient=((0.0, 0.0), (0.0, 0.0)), rate=(0.0, 0.0), dtype=jnp.float64):
    """A 3-D WindSample with the given horizontal parts (vertical parts zero)."""
    v = jnp.asarray(velocity, dtype)
    g = jnp.asarray(gradient, dtype)
    r = jnp.asarray(rate, dtype)
    batch = v.shape[:-1]
    return WindSample(
        jnp.zeros(batch + (3,), dtype).at[..., :2].set(v),
        jnp.zeros(batch + (3, 3), dtype).at[..., :2, :2].set(g),
        jnp.zeros(batch + (3,), dtype).at[..., :2].set(r),
    )


def _stateless(strategy):
    """(measured state, wind sample, context) -> (command, events) of a registered strategy."""

    def call(measured, wind, ctx):
        command, _, events = strategy.update(Measurement(measured, wind), strategy.init(ctx), ctx)
        return command, events

    return call


_SINGLE = {n: jax.jit(_stateless(STRATEGIES[n])) for n in NAMES}
_BATCH = {n: jax.jit(jax.vmap(_stateless(STRATEGIES[n]), in_axes=(0, 0, None))) for n in NAMES}


def call(name, measured, wind, ctx, batched=False):
    cmd, ev = (_BATCH if batched else _SINGLE)[name](measured, wind, ctx)
    return jax.device_get(cmd), jax.device_get(ev)


def step_of(cmd, measured):
    return np.stack([np.asarray(cmd.airspeed) - np.asarray(measured.airspeed),
                     np.asarray(cmd.heading) - np.asarray(measured.heading)], -1)


@jax.jit
def _power(delta, measured, wind, ctx):
    return projected_power(delta, measured.airspeed, measured.heading, LevelWind.of(wind), ctx.aircraft,
                           ctx.params.update_interval)


_power_batch = jax.jit(jax.vmap(_power, in_axes=(0, 0, 0, None)))


N_CASES = 400  # one batch size, so each strategy's vmapped compile is shared by the tests


def random_cases(model, n, seed, max_gradient=0.3):
    """n random measured states (some at V_min / V_max) and linear-field wind samples."""
    rng = np.random.default_rng(seed)
    ac, gp = model.aircraft, model.guidance
    c = 2.0 / float(gp.update_interval)
    vmin, vmax = float(v_min(ac)), float(ac.v_max)
    v0 = rng.uniform(vmin, vmax, n)
    m = n // 8
    v0[:m] = vmin + rng.uniform(0.0, 0.5, m) * float(gp.dv_max)  # box cut by V_min
    v0[m:2 * m] = vmax - rng.uniform(0.0, 0.5, m) * float(gp.dv_max)  # box cut by V_max
    v0[2 * m] = vmin
    v0[2 * m + 1] = vmax
    psi0 = rng.uniform(-np.pi, np.pi, n)
    velocity = rng.uniform(-0.3, 0.3, (n, 2))
    mag = c * max_gradient * 10.0 ** rng.uniform(-3.0, 0.0, n)
    gradient = mag[:, None, None] * rng.normal(size=(n, 2, 2)) / 2.0
    gradient[::5] = 0.0  # uniform-wind share
    rate = 0.05 * rng.normal(size=(n, 2))
    return state(v0, psi0), sample(velocity, gradient, rate)


def box(model, v0):
    """The allowed adjustment box, written out from the contract in docs/strategies.md."""
    ac, gp = model.aircraft, model.guidance
    dv, dpsi = float(gp.dv_max), float(gp.dpsi_max)
    v0 = np.asarray(v0)
    lo_v = np.clip(float(v_min(ac)) - v0, -dv, dv)
    hi_v = np.clip(float(ac.v_max) - v0, -dv, dv)
    return lo_v, hi_v, dpsi


# -------------------------------------------------------------- 4. strategies, direct calls


@pytest.mark.parametrize("name", NAMES)
def test_uniform_wind_at_v_ref_no_change(model, name):
    """NOTES 6: in a uniform wind I does not depend on heading and V_ref minimizes it."""
    rng = np.random.default_rng(1)
    vr = float(v_ref(model.aircraft))
    for _ in range(6):
        psi0 = rng.uniform(-np.pi, np.pi)
        wind = sample(velocity=rng.uniform(-0.3, 0.3, 2))
        ctx = make_context(model, heading=psi0)
        cmd, ev = call(name, state(vr, psi0), wind, ctx)
        assert abs(float(cmd.airspeed) - vr) <= 1e-12
        assert abs(float(cmd.heading) - psi0) <= 1e-12
        assert float(cmd.flight_path) == 0.0
        assert not bool(ev.singular_projection)


def test_reference_command_is_v_ref_at_initial_heading(model):
    measured, wind = random_cases(model, N_CASES, seed=2)
    ctx = make_context(model, heading=0.7)
    cmd, ev = call("reference", measured, wind, ctx, batched=True)
    np.testing.assert_allclose(cmd.airspeed, float(v_ref(model.aircraft)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(cmd.heading, 0.7, rtol=0, atol=1e-15)
    assert not any(np.any(np.asarray(e)) for e in ev)


@pytest.mark.parametrize("name", STEPPING)
def test_step_respects_box_and_speed_bounds(model, name):
    measured, wind = random_cases(model, N_CASES, seed=3)
    ctx = make_context(model)
    cmd, ev = call(name, measured, wind, ctx, batched=True)
    d = step_of(cmd, measured)
    assert np.all(np.isfinite(d))
    gp, ac = model.guidance, model.aircraft
    rnd = 1e-15  # one ulp of the subtraction V_c - V0
    assert np.all(np.abs(d[:, 0]) <= float(gp.dv_max) + rnd)
    assert np.all(np.abs(d[:, 1]) <= float(gp.dpsi_max) + 1e-15)
    assert np.all(np.asarray(cmd.airspeed) >= float(v_min(ac)) - rnd)
    assert np.all(np.asarray(cmd.airspeed) <= float(ac.v_max) + rnd)
    # The bounds were really exercised: some steps sit on the box (else the test is idle).
    if name != "heading":
        lo_v, hi_v, _ = box(model, measured.airspeed)
        on_bound = (np.abs(d[:, 0] - lo_v) < 1e-12) | (np.abs(d[:, 0] - hi_v) < 1e-12)
        assert np.sum(on_bound) >= 20
    # "clipped" is flagged when, and only when, the nominal step was cut; at least it is never
    # flagged for a step strictly inside the box.
    lo_v, hi_v, dpsi = box(model, measured.airspeed)
    inside = (d[:, 0] > lo_v + 1e-12) & (d[:, 0] < hi_v - 1e-12) & (np.abs(d[:, 1]) < dpsi - 1e-12)
    assert not np.any(np.asarray(ev.clipped) & inside)


def test_safeguarded_never_raises_projected_power(model):
    measured, wind = random_cases(model, N_CASES, seed=4)
    ctx = make_context(model)
    cmd, _ = call("safeguarded", measured, wind, ctx, batched=True)
    d = jnp.asarray(step_of(cmd, measured))
    i_safe = np.asarray(_power_batch(d, measured, wind, ctx))
    i_zero = np.asarray(_power_batch(jnp.zeros_like(d), measured, wind, ctx))
    slack = 16 * np.finfo(np.float64).eps * np.abs(i_zero)
    assert np.all(i_safe <= i_zero + slack), float(np.max(i_safe - i_zero))
    # ... and it is not the do-nothing strategy: it lowers I in most samples.
    assert np.mean(i_safe < i_zero - 1e-9) > 0.5
    # The test set contains cases where the paper's single shot raises I (what the safeguard is for).
    cmd_paper, _ = call("airspeed+heading", measured, wind, ctx, batched=True)
    i_paper = np.asarray(_power_batch(jnp.asarray(step_of(cmd_paper, measured)), measured, wind, ctx))
    assert np.sum(i_paper > i_zero + 1e-9) >= 10


# Tolerance on "exact is the minimum": round-off of I (~1e-17) is all that is due; 1e-10 is
# generous and still far below the differences between strategies (~1e-5).
EXACT_TOL = 1e-10


@pytest.fixture(scope="module")
def exact_cases(model):
    measured, wind = random_cases(model, N_CASES, seed=6)
    ctx = make_context(model)
    powers = {}
    for name in STEPPING:
        cmd, _ = call(name, measured, wind, ctx, batched=True)
        powers[name] = np.asarray(_power_batch(jnp.asarray(step_of(cmd, measured)), measured, wind, ctx))
    return measured, wind, ctx, powers


@pytest.mark.parametrize("other", [n for n in STEPPING if n != "exact"])
def test_exact_not_worse_than_other_strategies(exact_cases, other):
    _, _, _, powers = exact_cases
    gap = powers["exact"] - powers[other]
    worst = int(np.argmax(gap))
    assert np.all(gap <= EXACT_TOL), f"{np.sum(gap > EXACT_TOL)} states; worst {gap[worst]:.3e} at {worst}"


def test_exact_not_worse_than_brute_force_grid(model, exact_cases):
    measured, wind, ctx, powers = exact_cases
    lo_v, hi_v, dpsi = box(model, measured.airspeed)
    t = jnp.linspace(0.0, 1.0, 101)

    @jax.jit
    def grid_min(lo, hi, m, w):
        dv = lo + (hi - lo) * t
        dp = -dpsi + 2 * dpsi * t
        grid = jnp.stack(jnp.meshgrid(dv, dp, indexing="ij"), -1).reshape(-1, 2)
        return jnp.min(jax.vmap(lambda d: _power(d, m, w, ctx))(grid))

    brute = np.asarray(jax.vmap(grid_min)(jnp.asarray(lo_v), jnp.asarray(hi_v), measured, wind))
    gap = powers["exact"] - brute
    worst = int(np.argmax(gap))
    assert np.all(gap <= EXACT_TOL), (
        f"exact is above the 101x101 grid minimum in {np.sum(gap > EXACT_TOL)} of {len(gap)} states; "
        f"worst {gap[worst]:.3e} (state {worst})"
    )


def _shear_optimum(model, psi_star):
    """argmin over V of P0(V) + a V^2 sin(psi*) cos(psi*): root of 3 rho C_D0 V^4 + 2 a sc V^3 - K/rho."""
    ac = model.aircraft
    rho, cd0, k = float(ac.rho_bar), float(ac.cd0), float(ac.k)
    sc = math.sin(psi_star) * math.cos(psi_star)
    roots = np.roots([3 * rho * cd0, 2 * SHEAR_A * sc, 0.0, 0.0, -k / rho])
    v = float(max(r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0))
    return v, rho * cd0 * v**3 + k / (rho * v) + SHEAR_A * v**2 * sc


@pytest.mark.parametrize("psi0_deg", [20.0, 200.0])
def test_exact_shear_optimum_closed_form(model, psi0_deg):
    """W_x = a y at V_ref, Psi0 = 20 deg: I = P0(V*) + (a V*^2 / 2) sin(2 Psi*) (test_guidance).

    Over the box Psi* in [-10, 50] deg, sin(2 Psi*) is smallest at Psi* = -10 deg whatever V*,
    so the minimizer is Psi* = Psi0 - dpsi_max and V* solves dI/dV = 0 there (inside the box).
    """
    gp = model.guidance
    vr = float(v_ref(model.aircraft))
    psi0 = math.radians(psi0_deg)
    psi_star = psi0 - float(gp.dpsi_max)
    v_opt, i_opt = _shear_optimum(model, psi_star)
    assert abs(v_opt - vr) < float(gp.dv_max)  # the optimum is inside the dV range
    wind = sample(gradient=((0.0, SHEAR_A), (0.0, 0.0)))
    cmd, ev = call("exact", state(vr, psi0), wind, make_context(model))
    got = float(_power(jnp.asarray(step_of(cmd, state(vr, psi0))), state(vr, psi0), wind, make_context(model)))
    assert float(cmd.heading) == pytest.approx(psi_star, abs=1e-9)
    assert got <= i_opt + EXACT_TOL, f"I(exact) - I_min = {got - i_opt:.3e}"
    assert float(cmd.airspeed) == pytest.approx(v_opt, abs=1e-6), (
        f"exact V_c = {float(cmd.airspeed) * V_N_FTS:.4f} ft/s, optimum {v_opt * V_N_FTS:.4f} ft/s"
    )


def test_shear_step_directions(model):
    """NOTES 4.v: at 20 deg in W_x = a y, I ~ a V^2 sin cos has its maximum at 45 deg.

    The paper's Newton steps (heading, airspeed+heading) turn toward 45 deg (dPsi > 0);
    safeguarded and exact turn away, toward the minimum at -45 = 315 deg (dPsi < 0).
    """
    vr = float(v_ref(model.aircraft))
    measured = state(vr, math.radians(20.0))
    wind = sample(gradient=((0.0, SHEAR_A), (0.0, 0.0)))
    ctx = make_context(model)
    dpsi = {n: float(step_of(call(n, measured, wind, ctx)[0], measured)[1]) for n in STEPPING}
    assert dpsi["heading"] > 0.0 and dpsi["airspeed+heading"] > 0.0
    assert dpsi["safeguarded"] < 0.0 and dpsi["exact"] < 0.0
    assert dpsi["airspeed"] == 0.0


@pytest.mark.parametrize("v0_offset", [-0.02, 0.0, 0.03])
def test_heading_singular_in_uniform_wind(model, v0_offset):
    """Uniform wind: I is flat in Psi, so T2's heading curvature is exactly zero."""
    v0 = float(v_ref(model.aircraft)) + v0_offset
    measured = state(v0, 1.1)
    wind = sample(velocity=(0.2, -0.1))
    ctx = make_context(model)
    cmd, ev = call("heading", measured, wind, ctx)
    assert step_of(cmd, measured).tolist() == [0.0, 0.0]
    assert bool(ev.fallback) and bool(ev.not_positive_definite)
    assert not bool(ev.singular_projection)
    cmd, ev = call("airspeed+heading", measured, wind, ctx)
    d = step_of(cmd, measured)
    assert np.all(np.isfinite(d)) and d[1] == 0.0
    assert bool(ev.fallback)
    # The safeguard still moves the airspeed toward V_ref when off it (a descent on I).
    cmd, ev = call("safeguarded", measured, wind, ctx)
    d = step_of(cmd, measured)
    assert d[1] == 0.0
    if v0_offset != 0.0:
        assert np.sign(d[0]) == -np.sign(v0_offset)
    else:
        assert abs(d[0]) <= 1e-12


@pytest.mark.parametrize("name", STEPPING)
@pytest.mark.parametrize("eps", [0.0, 1e-4])
def test_singular_projection_keeps_command(model, name, eps):
    """Gradient (1 - eps) c I with c = 2 / Delta t: Q_level = (c eps)^2 <= 1e-8 c^2."""
    c = 2.0 / float(model.guidance.update_interval)
    measured = state(0.6, 0.4)
    wind = sample(velocity=(0.1, -0.2), gradient=((c * (1 - eps), 0.0), (0.0, c * (1 - eps))), rate=(0.01, 0.0))
    cmd, ev = call(name, measured, wind, make_context(model))
    assert step_of(cmd, measured).tolist() == [0.0, 0.0]
    assert bool(ev.singular_projection) and bool(ev.fallback)


@pytest.mark.parametrize("name", STEPPING)
def test_regular_projection_not_flagged(model, name):
    """Q_level = 1e-2 c^2 (gradient 0.9 c I) is well conditioned: no singular_projection."""
    c = 2.0 / float(model.guidance.update_interval)
    measured = state(0.6, 0.4)
    wind = sample(velocity=(0.1, -0.2), gradient=((0.9 * c, 0.0), (0.0, 0.9 * c)))
    cmd, ev = call(name, measured, wind, make_context(model))
    assert np.all(np.isfinite(step_of(cmd, measured)))
    assert not bool(ev.singular_projection)


HUGE = [
    ((0.1, -0.2), ((1e6, -3e5), (2e5, 1e6)), (0.0, 0.0)),
    ((0.1, -0.2), ((0.0, 1e6), (0.0, 0.0)), (0.0, 0.0)),
    ((0.0, 0.0), ((-1e6, 0.0), (0.0, 1e6)), (1e6, -1e6)),
]


@pytest.mark.parametrize("name", STEPPING)
def test_huge_gradients_finite_and_bounded(model, name):
    ctx = make_context(model)
    gp = model.guidance
    for vel, grad, rate in HUGE:
        for v0, psi0 in ((0.5581, 0.0), (0.52, 2.0), (0.99, -1.0)):
            measured, wind = state(v0, psi0), sample(vel, grad, rate)
            cmd, ev = call(name, measured, wind, ctx)
            d = step_of(cmd, measured)
            assert np.all(np.isfinite(d))
            assert abs(d[0]) <= float(gp.dv_max) + 1e-15 and abs(d[1]) <= float(gp.dpsi_max) + 1e-15
            assert float(v_min(model.aircraft)) - 1e-15 <= float(cmd.airspeed) <= 1.0 + 1e-15
            if name == "safeguarded":
                i0 = float(_power(jnp.zeros(2), measured, wind, ctx))
                assert float(_power(jnp.asarray(d), measured, wind, ctx)) <= i0 + 16e-16 * abs(i0)


NONFINITE = {
    "nan_velocity": ((math.nan, -0.2), ((0.0, 0.02), (0.0, 0.0)), (0.0, 0.0)),
    "inf_velocity": ((math.inf, 0.0), ((0.0, 0.0), (0.0, 0.0)), (0.0, 0.0)),
    "nan_gradient": ((0.1, -0.2), ((0.0, math.nan), (0.0, 0.0)), (0.0, 0.0)),
    "inf_gradient": ((0.1, -0.2), ((math.inf, 0.0), (0.0, 0.0)), (0.0, 0.0)),
    "nan_rate": ((0.1, -0.2), ((0.0, 0.02), (0.0, 0.0)), (math.nan, 0.0)),
}


@pytest.mark.parametrize("name", STEPPING)
@pytest.mark.parametrize("case", list(NONFINITE))
def test_nonfinite_wind_keeps_command_and_is_counted(model, name, case):
    """docs/strategies.md: non-finite values never produce a NaN; the update keeps the current command
    and the event is counted in health.guidance_events."""
    vel, grad, rate = NONFINITE[case]
    measured = state(0.6, 0.4)
    cmd, ev = call(name, measured, sample(vel, grad, rate), make_context(model))
    assert step_of(cmd, measured).tolist() == [0.0, 0.0]
    assert any(bool(e) for e in ev), f"{name} in {case}: no event flagged {ev}"


# ---------------------------------------------------------------- 5. jit / vmap / dtypes

HEADINGS_DEG = 10.0 + 45.0 * np.arange(8)


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32], ids=["float64", "float32"])
@pytest.mark.parametrize("name", NAMES)
def test_vmap_over_headings_matches_loop(model, name, dtype):
    ctx = make_context(model, heading=0.3, dtype=dtype)
    psi = np.radians(HEADINGS_DEG)
    v0 = np.full(8, 0.6)
    wind1 = dict(velocity=(0.05, -0.1), gradient=((0.01, SHEAR_A), (-0.005, 0.003)), rate=(0.002, -0.001))
    winds = sample(np.tile(wind1["velocity"], (8, 1)), np.tile(wind1["gradient"], (8, 1, 1)),
                   np.tile(wind1["rate"], (8, 1)), dtype=dtype)
    cmd, ev = call(name, state(v0, psi, dtype), winds, ctx, batched=True)
    assert cmd.airspeed.dtype == dtype and cmd.heading.dtype == dtype
    assert np.all(np.isfinite(cmd.airspeed)) and np.all(np.isfinite(cmd.heading))
    # float64: round-off.  float32: the minimizers of a flat I move by ~sqrt(eps32) in u,
    # i.e. ~1e-4 of the box (5e-4 ft/s, 5e-3 deg).
    tol_v, tol_psi = (1e-12, 1e-12) if dtype == jnp.float64 else (1e-5, 1e-4)
    for i in range(8):
        one, ev1 = call(name, state(v0[i], psi[i], dtype), sample(**wind1, dtype=dtype), ctx)
        assert abs(float(one.airspeed) - float(cmd.airspeed[i])) <= tol_v
        assert abs(float(one.heading) - float(cmd.heading[i])) <= tol_psi
        for e_batch, e_one in zip(ev, ev1):
            assert bool(e_batch[i]) == bool(e_one)


@pytest.mark.parametrize("name", ["safeguarded", "exact"])
def test_batch_of_one_gives_the_bits_and_events_of_the_batch(model, name):
    """A sweep's programs vmap a strategy over batches of different sizes (chunking, devices):
    each case alone gives the command bits and events it gets in the batch.  The box-cut cases
    of ``random_cases`` put steps on a speed bound, where the last bit of u's bound decided
    whether the step counted as clipped (and, for ``safeguarded``, a command's last bit):
    XLA turned delta / scale into delta * (1 / scale) in batches of several, not in one."""
    measured, wind = random_cases(model, N_CASES, seed=4)
    ctx = make_context(model)
    cmd, ev = call(name, measured, wind, ctx, batched=True)
    take = lambda tree, i: jax.tree_util.tree_map(lambda x: x[i], tree)
    for i in range(N_CASES):
        one, ev1 = call(name, take(measured, i), take(wind, i), ctx)
        assert (float(one.airspeed), float(one.heading)) == (float(cmd.airspeed[i]), float(cmd.heading[i])), i
        assert [bool(e) for e in ev1] == [bool(e[i]) for e in ev], i
    # The speed bounds were exercised: some steps sit on them.
    lo_v, hi_v, _ = box(model, measured.airspeed)
    d = step_of(cmd, measured)[:, 0]
    assert np.sum((np.abs(d - lo_v) < 1e-12) | (np.abs(d - hi_v) < 1e-12)) >= 20


# ------------------------------------------------------------------------ 6. closed loop

_FLIGHTS: dict = {}


def fly(config, **overrides):
    """``uavwind.simulate(config, overrides)``, computed once per module."""
    key = (config, tuple(sorted(overrides.items())))
    if key not in _FLIGHTS:
        _FLIGHTS[key] = uavwind.simulate(config, dict(overrides))
    return _FLIGHTS[key]


def shear_flight(strategy, heading_deg):
    return fly(SHEAR, **{"guidance.strategy": strategy, "simulation.heading_deg": heading_deg})


def heading_mod(result):
    return result.final_state["heading_deg"] % 360.0


def angle_distance(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_shear_config_is_notes_shear():
    g = uavwind.problem(SHEAR).model.wind.gradient
    assert float(g[0, 1]) == pytest.approx(SHEAR_A, rel=1e-3)
    assert float(jnp.sum(jnp.abs(g))) == pytest.approx(float(g[0, 1]), rel=1e-12)


def test_airspeed_strategy_converges_to_v_ref_in_calm_air():
    r = fly(NOWIND, **{"guidance.strategy": "airspeed", "simulation.initial_airspeed_offset_fts": 5.0,
                       "simulation.duration_s": 200.0})
    assert r.valid
    vref_fts = float(v_ref(uavwind.problem(NOWIND).model.aircraft)) * V_N_FTS
    assert vref_fts == pytest.approx(0.5581 * V_N_FTS, abs=0.02)  # NOTES 2: 75.1 ft/s
    assert abs(r.final_state["airspeed_fts"] - vref_fts) <= 0.05
    # It started 5 ft/s off: the guidance, not the initial state, brought it there.
    assert r.config["simulation"]["initial_airspeed_offset_fts"] == 5.0


def test_paper_step_turns_to_the_maximum_of_power():
    """NOTES 4.v: started at 20 deg, airspeed+heading ends at 45 deg, the most expensive heading."""
    r = shear_flight("airspeed+heading", 20.0)
    ref = shear_flight("reference", 20.0)
    assert r.valid and ref.valid
    assert angle_distance(heading_mod(r), 45.0) <= 1.0
    assert r.mean_power > ref.mean_power
    # Reference at 20 deg: P0 + a V_ref^2 sin(20) cos(20) (NOTES 6), steady after transients.
    vr = 0.5581
    assert ref.mean_power == pytest.approx(0.038666 + SHEAR_A * vr**2 * math.sin(math.radians(20)) * math.cos(math.radians(20)), abs=2e-5)


@pytest.mark.parametrize("name", ["safeguarded", "exact"])
def test_safeguards_turn_to_the_minimum_of_power(name):
    r = shear_flight(name, 20.0)
    assert r.valid
    final = heading_mod(r)
    assert min(angle_distance(final, 135.0), angle_distance(final, 315.0)) <= 2.0, final
    # NOTES 6: steady power at 135/315 deg is 0.035552 = 8.1 % below trim; over 1200 s with
    # the turn included, at least 7 % below.
    assert r.trim_power == pytest.approx(0.038666, abs=1e-6)
    assert r.mean_power <= 0.93 * r.trim_power


@pytest.mark.parametrize("name", NAMES)
def test_no_nan_at_singular_heading(name):
    """Started at 0 deg in the shear: d^2 I/dPsi^2 = -2 a V^2 sin(2 Psi) = 0 (NOTES 4.v)."""
    r = shear_flight(name, 0.0)
    assert r.mean_power is not None and math.isfinite(r.mean_power)
    assert r.health["nonfinite_steps"] == 0
    if name == "heading":
        # The heading-only step has zero curvature at 0 deg and never leaves it: every update
        # is a singular fallback.
        assert r.health["guidance_events"]["fallback"] == r.health["guidance_updates"]
        assert angle_distance(heading_mod(r), 0.0) <= 1e-6


def test_cli_simulate_safeguarded_shear(capsys):
    rc = cli.main(["simulate", SHEAR, "--set", "guidance.strategy=safeguarded", "--set", "simulation.heading_deg=20", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert out["mean_power"] is not None and out["mean_power"] <= 0.0360
    assert out["health"]["nonfinite_steps"] == 0


def test_unknown_strategy_is_a_config_error(capsys):
    rc = cli.main(["simulate", SHEAR, "--set", "guidance.strategy=steepest"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "steepest" in err and "strategy" in err
    for name in NAMES:  # every allowed name, quoted as a whole (not as part of another name)
        assert repr(name) in err or f'"{name}"' in err, name
    with pytest.raises(uavwind.ConfigError, match="airspeed\\+heading"):
        uavwind.simulate(SHEAR, {"guidance.strategy": "steepest"})
