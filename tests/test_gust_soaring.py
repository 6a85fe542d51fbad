"""The gust-soaring feedback: the reference at zero gains, the closed form of its harvest in
a sinusoidal vertical gust, and its options' rules.

The closed form (``guidance/gust_soaring.py``'s docstring, derived here again): with the law
Delta C_L = K_w g / V + K_r w' / V (g the high-passed gust) and the flight-path gain f the
flight path obeys gamma' = -K_gamma (1 - f) gamma + rho_bar V Delta C_L, so for w = A sin(omega t) the flight path is
gamma = Im(G A e^{i omega t}) with

    G = rho_bar (K_w H_f + i omega K_r) e^{-i omega dt_u / 2} / (i omega + K_gamma (1 - f)),

H_f the discrete first-order high-pass of the mean filter at the update interval dt_u and
e^{-i omega dt_u/2} the command's hold over an update.  The gust does the work
W_h - V sin(gamma) W_h' on the aircraft; over the flight, beside the reference (gamma = 0,
the same path to second order), its mean is -V <gamma w'> = -(V/2) A^2 omega Im(G).
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from conftest import CONFIGS
from helpers import assert_refused

import uavwind
from uavwind.errors import ConfigError
from uavwind.simulation import flight
from uavwind.simulation.problem import wind_key

GUST = CONFIGS / "vertical_gust.toml"
A_FTS, LENGTH_FT = 0.25, 1000.0  # a small gust: the closed form is second order in A


def _config(strategy, duration_s=1200.0, **options):
    return {"extends": str(GUST), "simulation": {"duration_s": duration_s},
            "wind.gust": {"amplitude_fts": [0.0, 0.0, A_FTS], "length_ft": LENGTH_FT},
            "guidance": {"strategy": strategy}, "guidance.gust_soaring": options}


def _fly(cfg):
    prob = uavwind.problem(cfg)
    summary = flight.run_compiled(prob.model, wind_key(prob.base_seed, 0), prob.components, prob.schedule, False)
    return prob, jax.device_get(summary)


def _gust_power(summary, prob):
    """Mean power the gust gives the aircraft, (int W_h dt - int V W_V' dt) / t_f (normalized)."""
    return (float(summary.work.updraft) - float(summary.work.wind)) / prob.schedule.duration


@pytest.fixture(scope="module")
def reference():
    return _fly(_config("reference"))


def test_zero_gains_fly_the_reference_bit_for_bit(reference):
    _, ref = reference
    for hz in (10.0, 50.0):
        _, zero = _fly(_config("gust_soaring", update_hz=hz))
        for a, b in zip(jax.tree_util.tree_leaves((ref.final, ref.work, ref.mean_power, ref.energy_corrected_power)),
                        jax.tree_util.tree_leaves((zero.final, zero.work, zero.mean_power, zero.energy_corrected_power))):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("options", [
    {"lift_gain": 2.0, "update_hz": 50.0},
    {"lift_gain": 2.0, "update_hz": 10.0},
    {"lift_rate_gain": 2.0, "update_hz": 50.0},
    {"lift_gain": 2.0, "lift_rate_gain": -1.0, "mean_s": 5.0, "update_hz": 50.0},
    {"lift_gain": -2.0, "update_hz": 50.0},
    {"lift_gain": 2.0, "flight_path_gain": 0.5, "update_hz": 50.0},
])
def test_harvest_in_a_sinusoidal_vertical_gust_matches_the_closed_form(reference, options):
    prob, summary = _fly(_config("gust_soaring", **options))
    _, ref = reference
    simulated = _gust_power(summary, prob) - _gust_power(ref, prob)
    # The closed form from the settings (module docstring), in normalized units.
    sc = prob.scales
    v = float(prob.model.initial.airspeed)
    omega = 2.0 * np.pi * v / sc.length(LENGTH_FT)  # straight and level: ground speed V
    amplitude = sc.speed(A_FTS)
    k_gamma = float(prob.model.gains.k_gamma)
    rho_bar = float(prob.model.aircraft.rho_bar)
    update = sc.time(1.0 / options["update_hz"])
    weight = 1.0 - np.exp(-1.0 / (options["update_hz"] * options.get("mean_s", 20.0)))
    z = np.exp(1j * omega * update)
    high_pass = (1.0 - weight) * (1.0 - 1.0 / z) / (1.0 - (1.0 - weight) / z)
    k_w, k_r = options.get("lift_gain", 0.0), sc.time(options.get("lift_rate_gain", 0.0))
    k_return = k_gamma * (1.0 - options.get("flight_path_gain", 0.0))  # the flight path's return rate
    g = rho_bar * (k_w * high_pass + 1j * omega * k_r) * np.exp(-0.5j * omega * update) / (1j * omega + k_return)
    expected = -0.5 * v * amplitude**2 * omega * g.imag
    # What the closed form leaves out: the third order in A (+-0.25 % here, +-1 % at 1 ft/s)
    # and the start's transient (the flight path from 0, the mean from the first sample:
    # -0.9 % of a 600 s flight, -0.45 % of this 1200 s one), measured at lift_gain +-2.
    np.testing.assert_allclose(simulated, expected, rtol=1e-2)
    if k_r == 0.0:  # lift in phase with the updraft harvests; against it, it pays
        assert np.sign(simulated) == np.sign(k_w)


@pytest.mark.parametrize("override, key", [
    ({"guidance.gust_soaring.update_hz": 7.0}, "update_hz"),       # 1/7 s is not a multiple of dt
    ({"guidance.gust_soaring.update_hz": 5.0}, "update_hz"),       # slower than 10 Hz
    ({"guidance.gust_soaring.mean_s": 0.0}, "mean_s"),
    ({"guidance.gust_soaring.lift_gain": "big"}, "lift_gain"),
    ({"guidance.gust_soaring.fitted_seed": 0, "guidance.gust_soaring.fitted_seeds": 4}, "fitted_seed"),
    ({"simulation.flight": "level"}, "flight"),
])
def test_bad_options_are_refused(override, key, capsys):
    assert_refused(GUST, {"guidance.strategy": "gust_soaring", **override}, key, capsys)


def test_gains_fitted_on_other_seeds_are_accepted():
    cfg = uavwind.load(str(GUST), {"guidance.strategy": "gust_soaring", "guidance.gust_soaring.fitted_seed": 7,
                                   "guidance.gust_soaring.fitted_seeds": 4})
    assert cfg["guidance.gust_soaring"]["fitted_seed"] == 7
    with pytest.raises(ConfigError, match="held-out"):
        uavwind.load(str(GUST), {"guidance.strategy": "gust_soaring", "wind.seed": 7,
                                 "guidance.gust_soaring.fitted_seed": 7, "guidance.gust_soaring.fitted_seeds": 4})
