"""The projected power I(dV, dPsi) and its closed-form gradient T1 and Hessian T2.

* The closed form of ``second_order.derivatives`` against jax.grad / jax.hessian (through
  ``guidance.check.check_hessian``, the ``check-hessian`` CLI and an own sample set).
* The closed form against central finite differences of ``projected_power`` (no autodiff).
* The projected power against closed forms derived by hand from NOTES section 3 in winds
  where the projection can be solved on paper (no wind, uniform, shear, divergence, rate).

Expected numbers come from NOTES (sections 2, 3, 6) or from the derivations written here.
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
from uavwind.guidance import LevelWind, derivatives, projected_power
from uavwind.guidance.check import check_hessian
from uavwind.model.aircraft import v_min, v_ref

CONFIG = "configs/scaneagle.toml"

# NOTES section 2 / 6.
P0_TRIM = 0.038666
SHEAR_A = 0.02


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def problem():
    prob = uavwind.problem(CONFIG)
    assert prob.dtype == jnp.float64
    return prob


@pytest.fixture(scope="module")
def aircraft(problem):
    return problem.model.aircraft


@pytest.fixture(scope="module")
def dt(problem):
    return problem.model.guidance.update_interval


def level_wind(velocity=(0.0, 0.0), gradient=((0.0, 0.0), (0.0, 0.0)), rate=(0.0, 0.0)):
    return LevelWind(
        jnp.asarray(velocity, jnp.float64), jnp.asarray(gradient, jnp.float64), jnp.asarray(rate, jnp.float64)
    )


def p0(aircraft, v):
    """No-wind level power rho_bar V^3 C_D0 + K/(rho_bar V), written out (NOTES 2)."""
    rho, cd0, k = float(aircraft.rho_bar), float(aircraft.cd0), float(aircraft.k)
    return rho * v**3 * cd0 + k / (rho * v)


_I = jax.jit(projected_power)
_D = jax.jit(derivatives)


def power(delta, v0, psi0, wind, aircraft, dt):
    return float(_I(jnp.asarray(delta, jnp.float64), jnp.asarray(v0, jnp.float64), jnp.asarray(psi0, jnp.float64), wind, aircraft, dt))


# --------------------------------------------------------------- 1. autodiff comparison


@pytest.mark.parametrize("seed", [0, 3])
def test_check_hessian_matches_autodiff(problem, seed):
    report = check_hessian(problem, samples=1000, seed=seed)
    assert report["samples"] == 1000
    assert report["dtype"] == "float64"
    assert report["max_rel_error_t1"] < 1e-10, report["worst_t1"]
    assert report["max_rel_error_t2"] < 1e-10, report["worst_t2"]
    # The near-singular share really approached Q_level -> 0 (down to 1e-4 c^2 by design).
    assert 0.0 < report["min_abs_q_over_c2"] < 1e-2
    # Two different computations (chain rule vs autodiff) differ by round-off somewhere: an
    # error of exactly zero would mean the check compared a result with itself.
    assert report["max_abs_error_t1"] > 0.0 or report["max_abs_error_t2"] > 0.0
    # 3-D: the closed form on jets against autodiff, both objectives, vertical wind and gradients included.
    assert report["max_rel_error_t1_3d"] < 1e-10 and report["max_rel_error_t2_3d"] < 1e-10
    assert report["max_abs_error_t1_3d"] > 0.0 or report["max_abs_error_t2_3d"] > 0.0


def _own_samples(n, aircraft, params, seed=11):
    """n random (delta, V0, Psi0, wind) drawn here, independently of check.py."""
    rng = np.random.default_rng(seed)
    c = 2.0 / float(params.update_interval)
    vmin, vmax = float(v_min(aircraft)), float(aircraft.v_max)
    dv, dpsi = float(params.dv_max), float(params.dpsi_max)
    v0 = rng.uniform(vmin, vmax, n)
    psi0 = rng.uniform(-np.pi, np.pi, n)
    delta = np.stack([rng.uniform(-dv, dv, n), rng.uniform(-dpsi, dpsi, n)], -1)
    delta[::3] = 0.0  # the paper evaluates at delta = 0
    velocity = rng.uniform(-0.3, 0.3, (n, 2))
    rate = rng.normal(0.0, 0.05, (n, 2))
    gradient = np.zeros((n, 2, 2))
    kind = np.arange(n) % 4
    # 1: random gradients, magnitude log-uniform up to 0.5 c.
    mag = c * 10.0 ** rng.uniform(-4.0, np.log10(0.5), n)
    g_rand = mag[:, None, None] * rng.normal(size=(n, 2, 2))
    # 2: the shear of NOTES 6 plus small perturbations.
    g_shear = np.zeros((n, 2, 2))
    g_shear[:, 0, 1] = SHEAR_A
    g_shear += 1e-3 * rng.normal(size=(n, 2, 2))
    # 3: close to c I (Q_level down to ~1e-6 c^2, just above the singular threshold).
    eps = 10.0 ** rng.uniform(-2.9, -1.0, n)
    g_sing = c * (1.0 - eps)[:, None, None] * np.eye(2)
    gradient = np.where((kind == 1)[:, None, None], g_rand, gradient)
    gradient = np.where((kind == 2)[:, None, None], g_shear, gradient)
    gradient = np.where((kind == 3)[:, None, None], g_sing, gradient)
    rate = np.where((kind == 0)[:, None], 0.0, rate)
    wind = LevelWind(jnp.asarray(velocity), jnp.asarray(gradient), jnp.asarray(rate))
    return jnp.asarray(delta), jnp.asarray(v0), jnp.asarray(psi0), wind, c


def test_closed_form_matches_autodiff_own_samples(problem):
    aircraft, params = problem.model.aircraft, problem.model.guidance
    dt = params.update_interval
    delta, v0, psi0, wind, c = _own_samples(1200, aircraft, params)

    @jax.jit
    def compare(d, v, p, w):
        f = lambda x: projected_power(x, v, p, w, aircraft, dt)
        so = derivatives(d, v, p, w, aircraft, dt)
        return so.value, so.gradient, so.hessian, f(d), jax.grad(f)(d), jax.hessian(f)(d)

    value, t1, t2, value_ad, t1_ad, t2_ad = jax.vmap(compare)(delta, v0, psi0, wind)
    value, t1, t2, value_ad, t1_ad, t2_ad = map(np.asarray, (value, t1, t2, value_ad, t1_ad, t2_ad))
    assert np.all(np.isfinite(t2_ad))
    rel = lambda a, b: np.max(np.abs(a - b).reshape(len(a), -1), 1) / np.max(np.abs(b).reshape(len(b), -1), 1)
    np.testing.assert_allclose(value, value_ad, rtol=1e-13, atol=0)
    assert np.max(rel(t1, t1_ad)) < 1e-10
    assert np.max(rel(t2, t2_ad)) < 1e-10
    # Sanity of the sample set: the Hessians are far from trivial (both signs of curvature).
    assert np.any(np.linalg.det(t2_ad) < 0) and np.any(np.linalg.det(t2_ad) > 0)


def test_cli_check_hessian_json(capsys):
    # 1000 samples: the shapes of test_check_hessian_matches_autodiff, so the compiled check is shared.
    rc = cli.main(["check-hessian", "--samples", "1000", "--json"])
    out = capsys.readouterr().out
    report = json.loads(out)
    assert rc == 0
    assert report["samples"] == 1000
    assert report["max_rel_error_t1"] < 1e-10
    assert report["max_rel_error_t2"] < 1e-10
    assert report["max_rel_error_t1_3d"] < 1e-10
    assert report["max_rel_error_t2_3d"] < 1e-10
    assert report["passed"] is True


@pytest.mark.parametrize("bad", ["max_rel_error_t2", "max_rel_error_t2_3d"])
def test_cli_check_hessian_nonfinite_error_fails_and_prints_strict_json(capsys, monkeypatch, bad):
    """A NaN error (T2's, compared after T1's; level or 3-D) fails the check, and --json prints null for it."""
    from uavwind.guidance import check

    fake = {"samples": 1, "seed": 0, "dtype": "float64", "min_abs_q_over_c2": 1.0,
            "max_abs_error_t1": 0.0, "max_rel_error_t1": 1e-16, "max_abs_error_t2": 0.0,
            "max_rel_error_t2": 1e-16, "worst_t1": {"kind": "linear"}, "worst_t2": {"kind": "linear"},
            "max_abs_error_t1_3d": 0.0, "max_rel_error_t1_3d": 1e-16, "max_abs_error_t2_3d": 0.0, "max_rel_error_t2_3d": 1e-16,
            "singular_projections_3d": 0}
    fake[bad] = float("nan")
    monkeypatch.setattr(check, "check_hessian", lambda prob, samples, seed: dict(fake))

    def strict(constant):
        raise ValueError(f"{constant} is not JSON")

    rc = cli.main(["check-hessian", "--samples", "1", "--json"])
    report = json.loads(capsys.readouterr().out, parse_constant=strict)
    assert rc == 1 and report["passed"] is False and report[bad] is None


def test_cli_check_hessian_fails_below_round_off(capsys):
    rc = cli.main(["check-hessian", "--samples", "1000", "--tolerance", "1e-30", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert rc != 0
    assert report["passed"] is False


# ------------------------------------------------------- 2. finite differences (no JAX AD)

FD_STATES = [
    # (delta, V0, Psi0, velocity, gradient, rate)
    ((0.0, 0.0), 0.5581, 0.35, (0.0, 0.0), ((0.0, SHEAR_A), (0.0, 0.0)), (0.0, 0.0)),
    ((0.01, -0.2), 0.62, 2.1, (0.05, -0.1), ((0.03, -0.02), (0.015, -0.04)), (0.01, -0.02)),
    ((-0.02, 0.4), 0.9, -1.3, (-0.2, 0.1), ((-0.2, 0.3), (0.25, 0.1)), (0.03, 0.05)),
    ((0.0, 0.0), 0.52, -2.8, (0.1, 0.2), ((0.5, 0.0), (0.0, -0.3)), (0.0, 0.0)),
    ((0.03, -0.5), 0.75, 0.9, (0.0, 0.0), ((1.8, 0.1), (-0.1, 1.7)), (-0.04, 0.02)),  # Q_level small
    ((0.0, 0.1), 0.58, 1.2, (0.15, -0.05), ((0.0, 0.0), (0.0, 0.0)), (0.0, 0.0)),  # uniform
]


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))


@pytest.mark.parametrize("state", FD_STATES, ids=[f"s{i}" for i in range(len(FD_STATES))])
def test_derivatives_match_finite_differences(aircraft, dt, state):
    delta, v0, psi0, vel, grad, rate = state
    wind = level_wind(vel, grad, rate)
    d0 = np.asarray(delta, np.float64)
    f = lambda d: power(d, v0, psi0, wind, aircraft, dt)
    so = _D(jnp.asarray(d0), jnp.asarray(v0), jnp.asarray(psi0), wind, aircraft, dt)
    t1, t2 = np.asarray(so.gradient), np.asarray(so.hessian)
    assert float(so.value) == pytest.approx(f(d0), rel=1e-14)
    e = np.eye(2)

    # T1: central differences of I, step 1e-5 (truncation ~ h^2 I''' / 6 ~ 1e-11, round-off
    # ~ eps I / h ~ 1e-12, both far below 1e-6 |T1|).
    h1 = 1e-5
    fd1 = np.array([(f(d0 + h1 * e[i]) - f(d0 - h1 * e[i])) / (2 * h1) for i in range(2)])
    assert _rel(t1, fd1) < 1e-6

    # T2 (a): central differences of the closed-form gradient, step 1e-4.
    h2 = 1e-4
    grad_at = lambda d: np.asarray(_D(jnp.asarray(d), jnp.asarray(v0), jnp.asarray(psi0), wind, aircraft, dt).gradient)
    fd2a = np.stack([(grad_at(d0 + h2 * e[j]) - grad_at(d0 - h2 * e[j])) / (2 * h2) for j in range(2)], 1)
    assert _rel(t2, fd2a) < 1e-6

    # T2 (b): second differences of I itself, step 1e-4 (round-off ~ eps I / h^2 ~ 1e-10).
    fd2b = np.empty((2, 2))
    for i in range(2):
        fd2b[i, i] = (f(d0 + h2 * e[i]) - 2 * f(d0) + f(d0 - h2 * e[i])) / h2**2
    fd2b[0, 1] = fd2b[1, 0] = (
        f(d0 + h2 * (e[0] + e[1])) - f(d0 + h2 * (e[0] - e[1])) - f(d0 - h2 * (e[0] - e[1])) + f(d0 - h2 * (e[0] + e[1]))
    ) / (4 * h2**2)
    assert _rel(t2, fd2b) < 1e-6
    np.testing.assert_allclose(t2, t2.T, rtol=0, atol=1e-14 * np.max(np.abs(t2)))


# ------------------------------------------------------------- 3. physics of the projection


def test_trim_power_matches_notes(aircraft, dt):
    """NOTES 2: P0 = 0.038666 at V_ref = 0.5581 in calm air."""
    vr = float(v_ref(aircraft))
    assert vr == pytest.approx(0.5581, abs=1e-4)
    assert power((0.0, 0.0), vr, 0.3, level_wind(), aircraft, dt) == pytest.approx(P0_TRIM, abs=1e-6)


@pytest.mark.parametrize("dv", [-0.03, 0.0, 0.02])
@pytest.mark.parametrize("v0", [0.51, 0.5581, 0.8, 0.97])
def test_no_wind_power_is_level_power(aircraft, dt, v0, dv):
    for dpsi in (-0.5, 0.0, 0.2, 0.52):
        for psi0 in (0.0, 1.0, -2.5):
            got = power((dv, dpsi), v0, psi0, level_wind(), aircraft, dt)
            assert got == pytest.approx(p0(aircraft, v0 + dv), rel=1e-14)


def test_uniform_wind_power_independent_of_heading_and_wind(aircraft, dt):
    rng = np.random.default_rng(5)
    for _ in range(40):
        v0 = rng.uniform(0.51, 1.0)
        psi0 = rng.uniform(-np.pi, np.pi)
        delta = (rng.uniform(-0.037, 0.037), rng.uniform(-0.52, 0.52))
        wind = level_wind(velocity=rng.uniform(-0.4, 0.4, 2))
        got = power(delta, v0, psi0, wind, aircraft, dt)
        assert got == pytest.approx(p0(aircraft, v0 + delta[0]), rel=1e-14)


@pytest.mark.parametrize("update_interval", [0.25, "config", 4.0])
@pytest.mark.parametrize("wx0", [0.0, 0.12])
def test_shear_power_closed_form(aircraft, dt, update_interval, wx0):
    """W_x = a y, gradient [[0, a], [0, 0]].

    By hand from NOTES 3: Q_level = c^2, dy = B2 / c, W1 = (W_x0 + a dy, 0), so the ground
    velocity's y component is w = V* cos Psi* (W_y stays 0), R_x = a w, R_y = 0 and
    W_V' = a V* sin Psi* cos Psi*.  Hence I(delta) = P0(V*) + a V*^2 sin Psi* cos Psi*
    *exactly*: the O(a^2 dt) terms of the trapezoid projection enter only through W1_x,
    which R does not see.  The tolerance is therefore round-off, for any Delta t and any
    W_x0 (the sample taken at some y0 != 0).
    """
    h = dt if update_interval == "config" else jnp.asarray(update_interval, jnp.float64)
    wind = level_wind(velocity=(wx0, 0.0), gradient=((0.0, SHEAR_A), (0.0, 0.0)))
    for psi_deg in (0.0, 20.0, 45.0, 100.0, 135.0, 200.0, 315.0):
        for v0 in (0.5581, 0.7):
            for delta in ((0.0, 0.0), (0.03, -0.4), (-0.02, 0.5)):
                psi0 = math.radians(psi_deg)
                v, psi = v0 + delta[0], psi0 + delta[1]
                expected = p0(aircraft, v) + SHEAR_A * v**2 * math.sin(psi) * math.cos(psi)
                got = power(delta, v0, psi0, wind, aircraft, h)
                assert got == pytest.approx(expected, rel=1e-13, abs=1e-15)


def test_shear_power_notes_values(aircraft, dt):
    """NOTES 6: P0 + a V_ref^2 sin cos = 0.035552 at 135 deg and 0.041781 at 45 deg."""
    wind = level_wind(gradient=((0.0, SHEAR_A), (0.0, 0.0)))
    vr = float(v_ref(aircraft))
    assert power((0.0, 0.0), vr, math.radians(135.0), wind, aircraft, dt) == pytest.approx(0.035552, abs=2e-6)
    assert power((0.0, 0.0), vr, math.radians(45.0), wind, aircraft, dt) == pytest.approx(0.041781, abs=2e-6)
    assert power((0.0, 0.0), vr, 0.0, wind, aircraft, dt) == pytest.approx(P0_TRIM, abs=1e-6)


@pytest.mark.parametrize("a", [0.02, -0.1, 0.5])
def test_divergent_wind_power_closed_form(aircraft, dt, a):
    """W_x = a x, gradient [[a, 0], [0, 0]]: the projection's correction is visible here.

    By hand: Q_level = (c - a) c, dx = B1 / (c - a), B1 = 2 (V s + W_x0) at delta = 0, so the
    projected ground speed east is u = (V s + W_x0)(c + a)/(c - a), R = (a u, 0) and
    I(0) = P0(V) + a V s (V s + W_x0) (c + a)/(c - a), s = sin Psi.
    """
    c = 2.0 / float(dt)
    for wx0 in (0.0, 0.1):
        wind = level_wind(velocity=(wx0, -0.05), gradient=((a, 0.0), (0.0, 0.0)))
        for psi0 in (0.3, 1.4, -2.0):
            for v0 in (0.55, 0.9):
                s = math.sin(psi0)
                expected = p0(aircraft, v0) + a * v0 * s * (v0 * s + wx0) * (c + a) / (c - a)
                got = power((0.0, 0.0), v0, psi0, wind, aircraft, dt)
                assert got == pytest.approx(expected, rel=1e-13, abs=1e-15)


def test_time_rate_power_closed_form(aircraft, dt):
    """No gradient, dW/dt = (W_xt, W_yt): W_V' = W_xt sin Psi* + W_yt cos Psi* at V*."""
    wind = level_wind(velocity=(0.1, 0.2), rate=(0.03, -0.07))
    for delta in ((0.0, 0.0), (0.02, 0.3)):
        for psi0 in (0.0, 2.0):
            v0 = 0.6
            v, psi = v0 + delta[0], psi0 + delta[1]
            expected = p0(aircraft, v) + v * (0.03 * math.sin(psi) - 0.07 * math.cos(psi))
            assert power(delta, v0, psi0, wind, aircraft, dt) == pytest.approx(expected, rel=1e-13)
