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

import uavwind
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

    ov = STILL
    r = api.optimize(CONFIGS / "scaneagle.toml", ov)
    assert r.converged
    prob = api.problem(CONFIGS / "scaneagle.toml", ov)
    trim = float(trim_power(prob.model.aircraft))
    assert r.energy_corrected_power <= trim * (1 + 1e-6)
    tp, z = r.transcribed, r.solution.z
    rep = optimal.replay(tp, z, prob.scales.time(0.02))
    s, c, g = tp.transcription.unpack(z)
    power = rep.controls[:, 0]  # as flown: Hermite-Simpson's quadratic between node, midpoint and node
    v, gamma, t = rep.states[:, 3], rep.states[:, 5], rep.times
    mean = lambda y: np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / t[-1]
    flown = mean(power) - mean(v * np.sin(gamma)) - 0.5 * (v[-1] ** 2 - v[0] ** 2) / t[-1]  # flight.py's measure
    assert flown == pytest.approx(r.energy_corrected_power, rel=5e-3)
    # The replay's controls are the optimum's at its first and last points (the end of the
    # window is its last point, not the first again).
    np.testing.assert_allclose(rep.controls[[0, -1]], c[[0, -1]], rtol=1e-12, atol=1e-12)


STILL = {"optimal.problem": "window_energy", "wind.model": "none", "optimal.nodes": 31,
         "optimal.altitude_band_ft": [-1000.0, 1000.0]}  # the window test's NLP, compiled once for the tests below


def test_a_steady_level_turn_at_a_given_bank_needs_the_closed_form_power():
    """Airspeed, bank and flight path held (V = V0, mu = 25 deg, gamma = 0; at the last
    point V and gamma by the window's steady end): the power and lift at every point are
    those of the steady level turn, C_L = 1/(rho_bar V^2 cos mu) and P = rho_bar V^3 C_D0 +
    K / (rho_bar V cos^2 mu), and the heading turns at tan(mu) / V (normalized units),
    derived here from the force balance, not the code."""
    prob = api.problem(CONFIGS / "scaneagle.toml", {**STILL, "optimal.heading_range_deg": [-1000.0, 1000.0]})
    tp = optimal.PROBLEMS["window_energy"](prob)  # the minute turns 687 deg
    tr = tp.transcription
    mu = math.radians(25.0)
    lbz, ubz = tp.lbz.copy(), tp.ubz.copy()
    v0 = tp.lbz[3]
    at = tr.point_index(np.arange(tr.points))
    for column, value in ((3, v0), (5, 0.0)):  # V, gamma (the last point's: the terminal rows)
        lbz[at[:-1, column]] = ubz[at[:-1, column]] = value
    lbz[at[:, 8]] = ubz[at[:, 8]] = mu  # bank
    solution = optimal.solve(tp.nlp, np.clip(tp.z0, lbz, ubz), lbz, ubz, tp.lbg, tp.ubg, tp.parameters)
    assert solution.success
    s, c, g = tr.unpack(solution.z)
    a = prob.model.aircraft
    rho, cd0, k = float(a.rho_bar), float(a.cd0), float(a.k)
    lift = 1.0 / (rho * v0 ** 2 * math.cos(mu))
    power = rho * v0 ** 3 * cd0 + k / (rho * v0 * math.cos(mu) ** 2)
    # With the states held, Hermite-Simpson leaves a midpoint's control free to differ from
    # its nodes' (V' = a at the nodes and -a/2 at the midpoint closes both defects); P enters
    # V' and the objective linearly, so it may alternate along that flat direction (here by
    # 4.6 %) with its Simpson mean fixed.  C_L agrees at every point to 1e-5, both means to 1e-8.
    w = tr.mean_weights()
    np.testing.assert_allclose(c[:, 1], lift, rtol=1e-5)
    assert w @ c[:, 1] == pytest.approx(lift, rel=1e-8) and w @ c[:, 0] == pytest.approx(power, rel=1e-8)
    np.testing.assert_allclose(s[:, 4] - s[0, 4], math.tan(mu) / v0 * tr.times(g[0]), rtol=1e-8, atol=1e-10)
    assert solution.objective == pytest.approx(power, rel=1e-8)


BOUND = {"wind.model": "none", "simulation.duration_s": 60.0, "sweep.strategies": ["reference", "airspeed"],
         "sweep.headings_deg": [0.0, 180.0], "sweep.seeds": 2, "sweep.axes": {"aircraft.cd0": [0.02, 0.025]},
         "optimal.altitude_band_ft": [-1000.0, 1000.0], "bound.seeds": 1, "bound.headings_deg": [0.0],
         "bound.node_spacing_s": 2.0, "bound.starts_deg": [0.0]}  # 31 nodes: the NLP of the tests above


def test_a_sweep_carries_the_optimum_at_its_subset_and_the_fraction_captured(tmp_path):
    """[bound] on one seed and one heading of a 2 x 2 x 2 grid: the optimum is a variable of
    results.zarr without a strategy dimension, computed for each axis value's own aircraft
    (more drag, more power), never above the reference flight from the same start, and
    missing (converged -1) off the subset; summary.csv lists it and the fraction captured."""
    import pandas as pd

    ds = api.sweep(CONFIGS / "quick.toml", BOUND, out=tmp_path / "b", figures=False, progress="quiet")
    optimum = ds["optimum_energy_corrected_power"]
    assert "strategy" not in optimum.dims and optimum.dims[-2:] == ("seed", "heading")
    assert optimum.attrs["units"] == "1"
    inside = dict(seed=0, heading=0)
    assert (ds["optimum_converged"].isel(**inside) == 1).all()
    assert (ds["optimum_converged"].isel(seed=1) == -1).all() and (ds["optimum_converged"].isel(heading=1) == -1).all()
    assert np.isnan(optimum.isel(seed=1)).all() and np.isnan(optimum.isel(heading=1)).all()
    low, high = optimum.isel(**inside).values
    reference = ds["energy_corrected_power"].sel(strategy="reference").isel(**inside).values
    assert low < high and np.all(optimum.isel(**inside).values <= reference * (1 + 1e-9))
    disk = uavwind.open_sweep(tmp_path / "b")
    np.testing.assert_array_equal(disk["optimum_energy_corrected_power"].values, optimum.values)
    table = pd.read_csv(tmp_path / "b" / "summary.csv")
    rows = table[(table.strategy == "optimum") & (table.measure == "energy_corrected_power")]
    assert len(rows) == 2 * 2 and (rows.n_seeds == 1).all()  # 2 cd0 values x 2 references
    assert {"captured_pct", "captured_ci_low_pct", "captured_ci_high_pct"} <= set(table.columns)
    # The optimum's own benefit, from its definition: (P0 - P*) / P0 at the one point.
    in_wind = rows[rows.reference == "in_wind"].benefit_pct.values
    np.testing.assert_allclose(in_wind, np.round(100 * (reference - optimum.isel(**inside).values) / reference, 3),
                               atol=1e-9)


@pytest.mark.parametrize("overrides, needle", [
    ({"bound.seeds": 3}, "at most [sweep] seeds = 2"),
    ({"bound.headings_deg": [90.0]}, "not among the sweep's values"),
    ({"bound.values": {"wind.sinusoidal.frequency_rad_per_ft": [0.001]}}, "not a [sweep] axis"),
    ({"sweep.axes": {"bound.node_spacing_s": [1.0, 2.0]}}, "an axis of the optimum's own settings"),
])
def test_a_bound_off_the_grid_is_one_message_with_exit_2(overrides, needle, tmp_path, capsys):
    sets = sum((["--set", f"{k}={json.dumps(v) if not isinstance(v, dict) else _toml_table(v)}"]
                for k, v in {**BOUND, **overrides}.items()), [])
    out = tmp_path / "r"
    rc = cli.main(["sweep", str(CONFIGS / "quick.toml"), *sets, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def _toml_table(table: dict) -> str:
    return "{" + ", ".join(f'"{k}" = {json.dumps(v)}' for k, v in table.items()) + "}"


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


def test_a_bound_without_casadi_is_refused_before_any_flight(tmp_path, capsys, monkeypatch):
    from uavwind.errors import SetupError
    from uavwind.optimal import ipopt

    def missing():
        raise SetupError("optimal control needs casadi (it carries IPOPT): pip install 'uavwind[optimal]'")

    monkeypatch.setattr(ipopt, "_casadi", missing)
    out = tmp_path / "r"
    rc = cli.main(["sweep", str(CONFIGS / "quick.toml"), "--set", "bound.seeds=1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "needs casadi" in err and len(err.strip().splitlines()) == 1 and not out.exists()
