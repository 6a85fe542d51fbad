"""``uavwind simulate``: JSON output, the figure, exit statuses of good and non-finite flights."""

from __future__ import annotations

import json
import math

import pytest

from conftest import CONFIGS, V_N_FTS, closed_form_level_power, closed_form_v_ref
from uavwind import cli

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_simulate_shear_json(capsys):
    rc = cli.main(["simulate", str(CONFIGS / "shear.toml"), "--set", "simulation.heading_deg=135", "--json"])
    out, err = capsys.readouterr()
    assert rc == 0
    d = json.loads(out)
    for key in ("mean_power", "mean_power_hp", "final_state", "health"):
        assert key in d
    # NOTES 6: 0.035552 at 135 deg
    assert d["mean_power"] == pytest.approx(0.03555, abs=1e-4)
    assert d["mean_power"] == pytest.approx(0.035552, abs=1e-5)
    assert d["mean_power_hp"] == pytest.approx(d["mean_power"] * 44.0 * V_N_FTS / 550.0, rel=1e-12)
    assert d["config"]["simulation"]["heading_deg"] == 135
    assert d["config"]["simulation"]["duration_s"] == 1200.0
    assert d["health"]["nonfinite_steps"] == 0 and d["health"]["steps"] == 60000
    fs = d["final_state"]
    for key in ("x_ft", "y_ft", "h_ft", "airspeed_fts", "heading_deg", "flight_path_deg"):
        assert key in fs
    assert d["trim_power"] == pytest.approx(0.038666, abs=5e-7)
    # heading held at 135 deg for 1200 s at V_ref = 75.06 ft/s: y = V cos(Psi) t, and the
    # shear W_x = a y drifts x by a V cos(Psi) t^2 / 2 (a = 4.784e-3 1/s)
    v, psi, t = 75.06, math.radians(135), 1200.0
    assert fs["heading_deg"] == pytest.approx(135.0, abs=1e-6)
    assert fs["y_ft"] == pytest.approx(v * math.cos(psi) * t, rel=1e-3)
    assert fs["x_ft"] == pytest.approx(v * math.sin(psi) * t + 4.784e-3 * v * math.cos(psi) * t**2 / 2, rel=1e-3)


def test_simulate_text_summary(capsys):
    rc = cli.main(["simulate", str(CONFIGS / "shear.toml"), "--set", "simulation.heading_deg=135"])
    out, _ = capsys.readouterr()
    assert rc == 0
    assert "mean power 0.03555" in out
    assert "limits active: none" in out
    # -8.05 % against trim: (0.035552 - 0.038666) / 0.038666
    assert "-8.05 %" in out


def test_plot_writes_png(tmp_path, capsys):
    png = tmp_path / "out.png"
    rc = cli.main(
        [
            "simulate",
            str(CONFIGS / "nowind.toml"),
            "--set",
            "simulation.duration_s=100",
            "--set",
            "simulation.initial_airspeed_offset_fts=3",
            "--plot",
            str(png),
        ]
    )
    out, _ = capsys.readouterr()
    assert rc == 0
    assert f"figure: {png}" in out
    data = png.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 10_000  # a real figure, not an empty canvas


def test_nonfinite_flight_exits_1_with_null_mean(capsys):
    rc = cli.main(
        [
            "simulate",
            str(CONFIGS / "shear.toml"),
            "--set",
            "simulation.duration_s=100",
            "--set",
            "wind.linear.rate_fts2=[1e6, 0.0, 0.0]",
            "--json",
        ]
    )
    out, _ = capsys.readouterr()
    assert rc == 1
    d = json.loads(out)
    assert d["mean_power"] is None and d["mean_power_hp"] is None
    assert d["health"]["nonfinite_steps"] > 0


def test_json_of_calm_flight_is_trim(capsys):
    rc = cli.main(["simulate", str(CONFIGS / "nowind.toml"), "--set", "simulation.duration_s=100", "--json"])
    out, _ = capsys.readouterr()
    assert rc == 0
    d = json.loads(out)
    from uavwind import api

    rho_bar = float(api.problem(str(CONFIGS / "nowind.toml")).model.aircraft.rho_bar)
    p0 = closed_form_level_power(rho_bar, closed_form_v_ref(rho_bar))
    assert d["mean_power"] == pytest.approx(p0, rel=1e-9)
    assert math.isfinite(d["mean_power_hp"])
    assert set(d["versions"]) >= {"uavwind", "jax", "numpy"}


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["simulate"])
    assert e.value.code == 2
    assert "config" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli.main(["fly", str(CONFIGS / "nowind.toml")])
    assert e.value.code == 2


def test_bad_seed_index_exits_2(capsys):
    assert cli.main(["simulate", str(CONFIGS / "nowind.toml"), "--seed-index", "-1"]) == 2
    assert "seed_index -1: must be an integer >= 0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # not an integer: argparse's usage error
        cli.main(["simulate", str(CONFIGS / "nowind.toml"), "--seed-index", "1.5"])
    assert e.value.code == 2 and "--seed-index" in capsys.readouterr().err


@pytest.mark.parametrize("seed_index", [-1, 1.5, True, "2"])
def test_api_seed_index_must_be_a_non_negative_integer(seed_index):
    from uavwind import api
    from uavwind.config import ConfigError

    with pytest.raises(ConfigError, match="seed_index"):
        api.simulate(CONFIGS / "nowind.toml", seed_index=seed_index)


def test_seed_index_picks_the_wind_realization(capsys):
    from uavwind import api

    sets = ["--set", "simulation.duration_s=40", "--json"]
    rc = cli.main(["simulate", str(CONFIGS / "quick.toml"), "--seed-index", "1"] + sets)
    one = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert one["mean_power"] == api.simulate(CONFIGS / "quick.toml", {"simulation.duration_s": 40}, seed_index=1).mean_power
    assert one["mean_power"] != api.simulate(CONFIGS / "quick.toml", {"simulation.duration_s": 40}).mean_power


@pytest.mark.parametrize("tolerance", ["0", "-1e-10", "nan"])
def test_check_hessian_tolerance_must_be_positive(capsys, tolerance):
    assert cli.main(["check-hessian", "--samples", "2", f"--tolerance={tolerance}"]) == 2
    err = capsys.readouterr().err
    assert "--tolerance" in err and "> 0" in err
