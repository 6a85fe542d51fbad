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


@pytest.mark.parametrize("value", ["-1", "4294967296", "1000000000000"])
def test_bad_seed_index_exits_2(capsys, value):
    assert cli.main(["simulate", str(CONFIGS / "nowind.toml"), "--seed-index", value]) == 2
    err = capsys.readouterr().err
    assert f"--seed-index {value}: must be an integer >= 0, <= 4294967295" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as e:  # not an integer: argparse's usage error
        cli.main(["simulate", str(CONFIGS / "nowind.toml"), "--seed-index", "1.5"])
    assert e.value.code == 2 and "--seed-index" in capsys.readouterr().err


@pytest.mark.parametrize("seed_index", [-1, 1.5, True, "2", 2**32])
def test_api_seed_index_must_be_a_non_negative_integer(seed_index):
    from uavwind import api
    from uavwind.errors import ConfigError

    with pytest.raises(ConfigError, match="seed_index"):
        api.simulate(CONFIGS / "nowind.toml", seed_index=seed_index)


@pytest.mark.parametrize("args, needle", [
    (["--set", "wind.seed=18446744073709551616"], "<= 9223372036854775807"),
    (["--set", "wind.seed=-1"], ">= 0"),
    (["--set", "sweep.seeds=4294967297"], "<= 4294967296"),  # seed indices up to 2^32 - 1
])
def test_a_base_seed_beyond_the_prngs_range_exits_2(capsys, args, needle):
    assert cli.main(["simulate", str(CONFIGS / "quick.toml")] + args) == 2
    err = capsys.readouterr().err
    assert "seed" in err and needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_check_hessian_seed_beyond_the_prngs_range_exits_2(capsys):
    assert cli.main(["check-hessian", "--seed", "99999999999999999999"]) == 2
    err = capsys.readouterr().err
    assert "--seed 99999999999999999999: must be an integer >= 0, <= 9223372036854775807" in err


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


PLOT_FLIGHT = ["simulate", str(CONFIGS / "nowind.toml"), "--set", "simulation.duration_s=100",
               "--set", "simulation.initial_airspeed_offset_fts=3"]  # the flight of test_plot_writes_png


@pytest.mark.parametrize("where", ["no/such/dir/x.png", "a_file/x.png"])
def test_unwritable_plot_path_prints_the_flight_then_exits_2(tmp_path, capsys, where):
    (tmp_path / "a_file").write_text("in the way")
    path = tmp_path / where
    rc = cli.main(PLOT_FLIGHT + ["--plot", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2
    assert "mean power" in out and "final airspeed" in out  # the finished flight is kept
    assert str(path) in err and "cannot write the figure" in err and err.count("\n") == 1
    rc = cli.main(PLOT_FLIGHT + ["--json", "--plot", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2 and json.loads(out)["mean_power"] is not None and "cannot write the figure" in err


def test_plot_format_matplotlib_cannot_write_is_refused_before_the_flight(tmp_path, capsys):
    rc = cli.main(PLOT_FLIGHT + ["--plot", str(tmp_path / "x.xyz")])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and ".xyz" in err and ".png" in err and ".pdf" in err
    assert not (tmp_path / "x.xyz").exists()


def test_plot_path_without_a_suffix_names_the_file_written(tmp_path, capsys):
    rc = cli.main(PLOT_FLIGHT + ["--plot", str(tmp_path / "track")])
    out, _ = capsys.readouterr()
    assert rc == 0 and (tmp_path / "track.png").is_file()
    assert f"figure: {tmp_path / 'track.png'}" in out


def _strict(constant):
    raise ValueError(f"{constant} is not JSON")


def test_json_of_a_nonfinite_flight_is_strict_json(capsys):
    rc = cli.main(["simulate", str(CONFIGS / "shear.toml"), "--set", "simulation.duration_s=100",
                   "--set", "wind.linear.rate_fts2=[1e6, 0.0, 0.0]", "--json"])  # the flight of the test above
    out, _ = capsys.readouterr()
    assert rc == 1
    d = json.loads(out, parse_constant=_strict)  # NaN, Infinity, -Infinity: refused
    assert d["health"]["nonfinite_steps"] > 0
    # what went non-finite reads null wherever it is (final state, work)
    assert d["final_state"]["airspeed_fts"] is None and None in d["work"].values()


def _calm(sim):
    return sim("nowind.toml", {"simulation.duration_s": 100.0})


def test_summary_wraps_the_heading_and_never_prints_minus_zero(sim):
    import dataclasses

    r = _calm(sim)
    fs = r.final_state
    cases = [(-90.0, "heading 270.0 deg"), (725.0, "heading 5.0 deg"), (359.97, "heading 0.0 deg"), (-1e-9, "heading 0.0 deg")]
    for heading, text in cases:
        s = dataclasses.replace(r, final_state={**fs, "heading_deg": heading}).summary()
        assert text in s, (heading, s)
    # 1e-6 below the trim power and 0.2 ft lower: both round to zero, printed as +0.00 % and +0 ft
    s = dataclasses.replace(r, mean_power=r.trim_power * (1 - 1e-6), final_state={**fs, "h_ft": -0.2}).summary()
    assert "+0.00 % against the no-wind trim power" in s and "-0.00" not in s
    assert "altitude change +0 ft" in s and "-0 ft" not in s
    s = dataclasses.replace(r, mean_power=r.trim_power * (1 - 1e-3)).summary()
    assert "-0.10 % against" in s  # a real sign stays


def test_simulation_result_repr_is_short_and_the_config_stays_an_attribute(sim):
    import dataclasses

    r = _calm(sim)
    text = repr(r)
    assert len(text) < 200 and "'reference'" in text and "valid" in text and "limits active: 0" in text
    assert f"mean_power={r.mean_power:.6g}" in text and f"energy_corrected_power={r.energy_corrected_power:.6g}" in text
    assert "aircraft" not in text and "versions" not in text  # nothing of the config or the versions dumped
    assert r.config["simulation"]["duration_s"] == 100.0
    health = {**r.health, "nonfinite_steps": 7, "bound_fraction": {**r.health["bound_fraction"], "bank": 0.5}}
    bad = dataclasses.replace(r, mean_power=None, energy_corrected_power=None, health=health)
    text = repr(bad)
    assert "mean_power=None" in text and "non-finite (7 steps)" in text and "limits active: 1" in text
    assert "ENVELOPE" not in text and "ENVELOPE" not in repr(r)
    outside = dataclasses.replace(r, health={**r.health, "outside_envelope": True, "above_vmax_fraction": 0.1})
    assert "OUTSIDE THE ENVELOPE" in repr(outside)


@pytest.mark.parametrize("make, needle", [("missing", "no such directory"), ("empty", "no results.zarr")])
def test_plot_of_what_is_not_a_results_directory_exits_2_as_an_error_of_the_argument(tmp_path, capsys, make, needle):
    d = tmp_path / "nothing"
    if make == "empty":
        d.mkdir()
    assert cli.main(["plot", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("uavwind: error: ") and needle in err and "config" not in err and len(err.strip().splitlines()) == 1


def test_numpy_scalars_from_python_are_their_plain_values():
    import numpy as np

    import uavwind

    cfg = uavwind.load(CONFIGS / "quick.toml", {"sweep.seeds": np.int64(3), "simulation.duration_s": np.float64(40.0),
                                                "sweep.headings_deg": np.array([0.0, 90.0])})
    assert cfg["sweep"]["seeds"] == 3 and type(cfg["sweep"]["seeds"]) is int
    assert cfg["sweep"]["headings_deg"] == [0.0, 90.0] and type(cfg["simulation"]["duration_s"]) is float


def test_a_directory_as_the_plot_file_and_an_empty_out_exit_2_writing_nothing(tmp_path, capsys):
    before = sorted(tmp_path.iterdir())
    assert cli.main(["simulate", str(CONFIGS / "nowind.toml"), "--plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is a directory" in err and len(err.strip().splitlines()) == 1 and sorted(tmp_path.iterdir()) == before
    assert cli.main(["sweep", str(CONFIGS / "quick.toml"), "--out", "", "--dry-run"]) == 2
    assert "--out ''" in capsys.readouterr().err


def test_help_is_plain_text(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and "simulate" in out and "check-hessian" in out
