"""Optimal control on uavwind's dynamics: Zhao's least shear of an energy-neutral soaring loop
(published beta* = 0.0636 1/s: Zhao 2004; Darby, Hager & Rao 2011; 0.06359 in yapss's
dynamic_soaring example), the sparse derivatives against finite differences and dense
autodiff, infeasibility below beta*, and the command's refusals."""

from __future__ import annotations

import functools
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS

from uavwind import api, cli, optimal


ZHAO = CONFIGS / "zhao.toml"
BETA_STAR = 0.0636  # 1/s, Zhao (2004)
# The mesh the suite affords (41 points); benchmarks/README.md has the finer meshes.
MESH = {"optimal.nodes": 21}


@pytest.fixture(scope="module")
def zhao():
    return api.optimize(ZHAO, MESH)


def test_zhaos_least_shear_is_reproduced_within_half_a_percent(zhao):
    assert zhao.converged and zhao.status == "Solve_Succeeded"
    assert abs(zhao.shear_per_s - BETA_STAR) / BETA_STAR <= 0.005, zhao.shear_per_s
    assert 23.0 <= zhao.loop_time_s <= 27.0  # "about 25 s"
    assert any(k.startswith("load factor <= 5") for k in zhao.active())  # the load-factor limit is what binds


def test_the_loop_closes_and_is_energy_neutral(zhao):
    tr = zhao.trajectory
    for k in ("x_ft", "y_ft", "h_ft"):
        assert tr[k][0] == pytest.approx(0.0, abs=1e-9) and tr[k][-1] == pytest.approx(0.0, abs=1e-9)
    assert tr["airspeed_fts"][-1] == pytest.approx(tr["airspeed_fts"][0], rel=1e-7)
    assert tr["flight_path_deg"][-1] == pytest.approx(tr["flight_path_deg"][0], abs=1e-6)
    assert tr["heading_deg"][-1] - tr["heading_deg"][0] == pytest.approx(360.0, abs=1e-6)
    # Energy-neutral: the same speed at the same height; the bounds hold everywhere.
    lo, hi = zhao.bounds["load_factor"]
    assert np.all(tr["load_factor"] <= hi + 1e-6) and np.all(tr["lift_coefficient"] >= -1e-9)
    assert np.max(np.abs(tr["bank_deg"])) <= 75.0 + 1e-6 and np.max(tr["airspeed_fts"]) > 200.0  # above glider.toml's V_max


def test_the_optimal_controls_flown_open_loop_by_the_rk4_retrace_the_loop(zhao):
    """The 50 Hz RK4 flight of the optimum's controls (linear between the points) stays
    on the loop over one cycle and returns with the energy it started with."""
    prob = api.problem(ZHAO, MESH)
    sc = prob.scales
    tp, z = zhao.transcribed, zhao.solution.z
    r = optimal.replay(tp, z, sc.time(0.02))
    s, _, g = tp.transcription.unpack(z)
    knots = tp.transcription.times(g[0])
    flown = np.stack([np.interp(knots, r.times, r.states[:, i]) for i in range(6)], axis=1)
    extent = sc.to_feet(np.ptp(s[:, 0]))  # the loop's length, about 1,200 ft
    assert sc.to_feet(np.abs(flown[:, :3] - s[:, :3]).max()) <= 0.05 * extent
    assert sc.to_fts(np.abs(flown[:, 3] - s[:, 3]).max()) <= 0.02 * sc.to_fts(np.ptp(s[:, 3]))
    assert np.degrees(np.abs(flown[:, 4:] - s[:, 4:]).max()) <= 5.0
    energy = r.states[:, 2] + 0.5 * r.states[:, 3] ** 2  # h + V^2 / 2 (normalized energy height)
    assert abs(energy[-1] - energy[0]) <= 2e-3 * energy[0]
    # Not a trivial pass: the same controls a tenth weaker lose the loop.
    weak = z.copy()
    weak[tp.transcription.point_index(np.arange(tp.transcription.points))[:, 7]] *= 0.9  # C_L
    off = optimal.replay(tp, weak, sc.time(0.02))
    assert sc.to_feet(np.abs(off.states[-1, :3] - s[-1, :3]).max()) > 0.05 * extent


GLIDE = {"optimal.problem": "max_gain_loop", "optimal.turn_deg": 0.0, "optimal.closed": False, "optimal.nodes": 5,
         "optimal.altitude_band_ft": [-1000.0, 1000.0], "wind.model": "uniform"}


def _least_sink_fts(cfg) -> float:
    """The least sink rate of steady straight gliding, from the steady equations alone:
    L = W cos(gamma), D = -W sin(gamma), so sin(gamma) = -(q S C_D0 / W) - K W cos^2(gamma) / (q S)
    with q = rho V^2 / 2, solved for gamma at each V, and -V sin(gamma) minimized over V."""
    from scipy.optimize import brentq, minimize_scalar

    from uavwind.model.normalization import isa_density

    a = cfg["aircraft"]
    rho, w, area = isa_density(cfg["atmosphere"]["altitude_ft"]), a["weight_lb"], a["wing_area_ft2"]

    def sink(v):
        qs = 0.5 * rho * v * v * area
        gamma = brentq(lambda g: math.sin(g) + qs * a["cd0"] / w + a["k"] * w * math.cos(g) ** 2 / qs, -1.5, 0.0,
                       xtol=1e-15)
        return -v * math.sin(gamma)

    return minimize_scalar(sink, bounds=(30.0, 150.0), method="bounded", options={"xatol": 1e-10}).fun


def test_in_still_air_the_best_periodic_glide_is_the_least_sink_and_a_uniform_wind_changes_nothing():
    calm = api.optimize(ZHAO, {**GLIDE, "wind.uniform.velocity_fts": [0.0, 0.0, 0.0]})
    assert calm.converged
    sink = -calm.gain_ft / calm.loop_time_s
    assert sink == pytest.approx(_least_sink_fts(calm.config), rel=1e-6)
    # Galilean: the air-relative problem is the same in any uniform wind.
    windy = api.optimize(ZHAO, {**GLIDE, "wind.uniform.velocity_fts": [15.0, -10.0, 0.0]})
    assert windy.converged and windy.gain_ft / windy.loop_time_s == pytest.approx(-sink, rel=1e-7)
    np.testing.assert_allclose(windy.trajectory["airspeed_fts"], calm.trajectory["airspeed_fts"], rtol=1e-6)


def test_the_energy_a_window_offers_is_no_worse_than_trim_and_its_replay_agrees():
    """window_energy in still air, ending in the flight condition it began in: trim flight
    is feasible, so the optimum's mean energy-corrected power is at most the trim power;
    and the RK4 replay of its controls measures the same power (the mesh resolves it)."""
    from uavwind.model.aircraft import trim_power

    ov = {"optimal.problem": "window_energy", "wind.model": "none", "optimal.nodes": 31,
          "optimal.altitude_band_ft": [-1000.0, 1000.0]}
    r = api.optimize(CONFIGS / "scaneagle.toml", ov)
    assert r.converged
    prob = api.problem(CONFIGS / "scaneagle.toml", ov)
    trim = float(trim_power(prob.model.aircraft))
    assert r.energy_corrected_power <= trim * (1 + 1e-6)
    tp, z = r.transcribed, r.solution.z
    rep = optimal.replay(tp, z, prob.scales.time(0.02))
    s, c, g = tp.transcription.unpack(z)
    power = np.interp(rep.times, tp.transcription.times(g[0]), c[:, 0])
    v, gamma, t = rep.states[:, 3], rep.states[:, 5], rep.times
    mean = lambda y: np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / t[-1]
    flown = mean(power) - mean(v * np.sin(gamma)) - 0.5 * (v[-1] ** 2 - v[0] ** 2) / t[-1]  # flight.py's measure
    assert flown == pytest.approx(r.energy_corrected_power, rel=5e-3)


@functools.lru_cache(maxsize=None)  # each compiled once, for both tests below
def _small(method):
    """A 5-node transcription of Zhao's problem and a random point near its guess."""
    prob = api.problem(ZHAO, {"optimal.nodes": 5, "optimal.method": method})
    tp = optimal.min_shear_loop(prob)
    rng = np.random.default_rng(0)
    z = tp.z0 + 0.05 * rng.standard_normal(tp.nlp.n)
    return tp, z, rng


@pytest.mark.parametrize("method", optimal.METHODS)
def test_sparse_jacobian_and_hessian_equal_finite_differences(method):
    tp, z, _ = _small(method)
    rng = np.random.default_rng(1)
    nlp, p = tp.nlp, tp.parameters
    sigma, lam = 0.7, rng.standard_normal(nlp.m)
    eps = 1e-6
    fd_jac = np.stack([(np.asarray(nlp.constraints(z + eps * e, p)) - np.asarray(nlp.constraints(z - eps * e, p)))
                       / (2 * eps) for e in np.eye(nlp.n)], axis=1)
    jac = nlp.dense_jacobian(z, p)
    np.testing.assert_allclose(jac, fd_jac, atol=1e-6 * max(1.0, np.abs(fd_jac).max()))

    def lagrangian_gradient(x):
        return sigma * np.asarray(nlp.gradient(x, p)) + nlp.dense_jacobian(x, p).T @ lam

    fd_hess = np.stack([(lagrangian_gradient(z + eps * e) - lagrangian_gradient(z - eps * e)) / (2 * eps)
                        for e in np.eye(nlp.n)], axis=1)
    hess = nlp.dense_hessian(z, sigma, lam, p)
    np.testing.assert_allclose(hess, fd_hess, atol=1e-5 * max(1.0, np.abs(fd_hess).max()))


@pytest.mark.parametrize("method", optimal.METHODS)
def test_the_sparsity_patterns_cover_every_nonzero_of_dense_autodiff(method):
    tp, _, _ = _small(method)
    rng = np.random.default_rng(2)
    nlp, p = tp.nlp, tp.parameters
    jac_mask = np.zeros((nlp.m, nlp.n), bool)
    jac_mask[nlp.jacobian_pattern.rows, nlp.jacobian_pattern.cols] = True
    hess_mask = np.zeros((nlp.n, nlp.n), bool)
    hess_mask[nlp.hessian_pattern.rows, nlp.hessian_pattern.cols] = True
    hess_mask |= hess_mask.T
    lagrangian = jax.jit(jax.hessian(lambda x, lam: 0.7 * nlp.objective(x, p) + jnp.dot(lam, nlp.constraints(x, p))))
    dense_jac = jax.jit(jax.jacfwd(lambda x: nlp.constraints(x, p)))
    for _ in range(3):  # random points, random multipliers
        z = tp.z0 + 0.2 * rng.standard_normal(nlp.n)
        lam = rng.standard_normal(nlp.m)
        assert not np.any((np.asarray(dense_jac(z)) != 0) & ~jac_mask)
        assert not np.any((np.asarray(lagrangian(z, lam)) != 0) & ~hess_mask)
    # And the pattern is the transcription's blocks, far from dense.
    assert len(nlp.jacobian_pattern.rows) < 0.5 * nlp.m * nlp.n


def test_an_energy_neutral_loop_below_the_least_shear_is_infeasible_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "below"
    rc = cli.main(["optimize", str(ZHAO), "--set", "optimal.nodes=21", "--set", "optimal.shear_max_per_s=0.05",
                   "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 1 and "Infeasible_Problem_Detected" in captured.out + captured.err
    assert "nothing was written" in captured.err and not out.exists()


def test_optimize_writes_the_labelled_optimum(zhao, tmp_path):
    import xarray as xr

    from uavwind.results import optimum, plots

    paths = optimum.write(zhao, tmp_path / "zhao", plots.optimum_figure)
    assert all(p.exists() for p in paths)
    ds = xr.open_zarr(tmp_path / "zhao" / optimum.OPTIMUM_ZARR, consolidated=False)
    assert ds["airspeed_fts"].attrs["units"] == "ft/s" and ds["load_factor"].attrs["units"] == "1"
    np.testing.assert_array_equal(ds["h_ft"].values, zhao.trajectory["h_ft"])
    saved = json.loads((tmp_path / "zhao" / optimum.OPTIMUM_JSON).read_text())
    assert saved["shear_per_s"] == zhao.shear_per_s and saved["config"]["optimal"]["nodes"] == 21
    with pytest.raises(optimum.OutputError, match="not an empty directory"):
        optimum.write(zhao, tmp_path / "zhao", plots.optimum_figure)


@pytest.mark.parametrize("overrides, needle", [
    ({"wind.model": "sinusoidal"}, "needs the linear shear layer"),
    ({"optimal.nodes": 2}, "[optimal] nodes"),
    ({"optimal.loop_time_s": [30.0, 10.0]}, "lowest < highest"),
    ({"optimal.method": "euler"}, "hermite_simpson"),
])
def test_bad_optimal_input_is_one_message_with_exit_2(overrides, needle, capsys):
    sets = sum((["--set", f"{k}={json.dumps(v)}"] for k, v in overrides.items()), [])
    rc = cli.main(["optimize", str(ZHAO), *sets])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err


def test_an_occupied_out_directory_is_refused_before_the_solve(tmp_path, capsys, monkeypatch):
    (tmp_path / "mine.txt").write_text("keep")
    monkeypatch.setattr(optimal, "solve", lambda *a, **k: pytest.fail("solved before refusing --out"))
    rc = cli.main(["optimize", str(ZHAO), "--out", str(tmp_path)])
    assert rc == 2 and "not an empty directory" in capsys.readouterr().err
    assert (tmp_path / "mine.txt").read_text() == "keep"
