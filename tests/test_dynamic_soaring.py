"""``dynamic_soaring`` on Zhao's loop: flown in the loop's own shear from its start, it repeats
the optimum's energy per cycle (zero: the loop is energy-neutral at beta*) within the replay
tolerance of ``test_optimal``; it finds the loop's phase from the measured shear's direction;
below beta* the same loop loses energy; its refusals."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

import uavwind
from uavwind import api, cli

ZHAO = CONFIGS / "zhao.toml"
# An autopilot fast enough for a 25 s loop: tracking at 1.8 /s (K = 20 per normalized time
# of 10.9 s) and actuators that do not bind; the paper's K = 2 is 0.18 /s at Zhao's V_n.
FAST = {"aircraft.cl_rate_per_s": 50.0, "aircraft.bank_rate_deg_per_s": 500.0, "tracking.k_psi": 20.0,
        "tracking.k_gamma": 20.0, "wind.boundary_layer.height_ft": 1000.0}


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    out = tmp_path_factory.mktemp("loop") / "zhao"
    result = api.optimize(ZHAO, {"optimal.nodes": 21}, out=out)
    assert result.converged
    return result, out


def _fly(loop, shear, direction_deg=90.0, **extra):
    result, out = loop
    tr = result.trajectory
    settings = {**FAST, "guidance.strategy": "dynamic_soaring", "guidance.dynamic_soaring.loop": str(out),
                "wind.boundary_layer.shear_per_s": shear, "wind.boundary_layer.direction_deg": direction_deg,
                "simulation.duration_s": 120.0,
                # The loop's start, turned with the wind (the phase is the heading relative to the shear).
                "simulation.heading_deg": (float(tr["heading_deg"][0]) + direction_deg - 90.0) % 360.0, **extra}
    v_ref = api.problem(ZHAO, settings).scales.to_fts(float(api.problem(ZHAO, settings).model.initial.airspeed))
    settings["simulation.initial_airspeed_offset_fts"] = float(tr["airspeed_fts"][0]) - v_ref
    r = uavwind.simulate(ZHAO, settings, record=True)
    t = r.trajectory
    energy = t["h_ft"] + t["airspeed_fts"] ** 2 / (2 * 32.174)
    turns = np.unwrap(np.radians(t["heading_deg"]))
    turns = (turns - turns[0]) / (2 * np.pi)
    crossings = [int(np.argmax(turns >= k)) for k in range(1, int(turns[-1]) + 1)]
    return r, energy, t["time_s"][crossings], energy[crossings] - energy[0]


@pytest.mark.parametrize("direction_deg", [90.0, 0.0])
def test_the_loop_flown_in_its_own_shear_repeats_its_energy_per_cycle(loop, direction_deg):
    result, _ = loop
    r, energy, times, gained = _fly(loop, result.shear_per_s, direction_deg)
    assert len(times) >= 4
    # Each cycle as long as the optimum's (the phase follows the heading, not a clock) ...
    np.testing.assert_allclose(np.diff(np.concatenate([[0.0], times])), result.loop_time_s, rtol=0.03)
    # ... and, once on the loop, back with the energy it started the cycle with: test_optimal's
    # replay tolerance, 2e-3 of the energy height, per cycle.  (The first cycle enters the
    # loop from the glide's flight path, 2.6 deg off the loop's: about -10 ft, measured.)
    assert np.all(np.abs(np.diff(gained)) <= 2e-3 * energy[0]), gained
    assert set(r.health["rate_fraction"].values()) == {0.0}  # the actuators never bind


def test_below_the_least_shear_the_loop_loses_energy(loop):
    result, _ = loop
    _, energy, _, gained = _fly(loop, 0.5 * result.shear_per_s, **{"guidance.dynamic_soaring.engage": 0.0})
    assert np.all(np.diff(gained) < -10 * 2e-3 * energy[0]), gained


def test_below_engage_it_glides_as_the_reference(loop):
    result, out = loop
    base = {**FAST, "guidance.dynamic_soaring.loop": str(out), "wind.boundary_layer.shear_per_s": 0.5 * result.shear_per_s,
            "simulation.duration_s": 40.0}
    soaring = uavwind.simulate(ZHAO, {**base, "guidance.strategy": "dynamic_soaring"})
    reference = uavwind.simulate(ZHAO, {**base, "guidance.strategy": "reference"})
    assert soaring.energy_rate_fts == reference.energy_rate_fts


@pytest.mark.parametrize("override, needle", [
    ({"guidance.dynamic_soaring.loop": "no/such/loop"}, "written by `uavwind optimize"),
    ({"aircraft.cd0": 0.01}, "computed for another aircraft"),
    ({"aircraft.load_factor_max": 4.0}, "load_factor_max above this config's"),  # a looser loop than the envelope
    ({"guidance.dynamic_soaring.update_hz": 3.0}, "update_hz"),
])
def test_bad_loops_and_options_exit_2(loop, override, needle, capsys):
    _, out = loop
    args = ["simulate", str(ZHAO), "--set", "guidance.strategy=dynamic_soaring",
            "--set", f"guidance.dynamic_soaring.loop=\"{out}\""]
    for k, v in override.items():
        args += ["--set", f"{k}={v!r}".replace("'", '"')]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_a_load_factor_limit_keeps_the_follower_inside_the_envelope(loop):
    """Zhao's loop rides its load-factor bound (5, the envelope's) at 10 of its points, and the
    follower overshoots it; with a limit of 4.5 its flight-path command is capped where the
    tracking law would ask for more, and no step exceeds 5."""
    result, _ = loop
    free, _, _, _ = _fly(loop, result.shear_per_s)
    capped, _, _, _ = _fly(loop, result.shear_per_s, **{"guidance.dynamic_soaring.load_factor_limit": 4.5})
    assert free.health["load_factor_fraction"] > 0.01
    assert capped.health["load_factor_fraction"] == 0.0
