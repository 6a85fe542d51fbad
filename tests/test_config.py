"""Config files: bad input is one clear message with exit status 2; inheritance; overrides."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIGS, REPO

from uavwind import cli, config
from uavwind.config.files import parse_assignment
from uavwind.config.schema import schema
from uavwind.config.validation import load
from uavwind.errors import ConfigError

BASE = CONFIGS / "scaneagle.toml"


def _write(tmp_path: Path, name: str, body: str, extends: Path | str | None = BASE) -> Path:
    path = tmp_path / name
    head = f'extends = "{extends}"\n' if extends is not None else ""
    path.write_text(head + body)
    return path


def _run_cli(capsys, *argv):
    rc = cli.main(["simulate", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def _allowed_wind_models():
    from uavwind.wind import WIND_MODELS

    return sorted(WIND_MODELS)


def _allowed_strategies():
    from uavwind.guidance import STRATEGIES

    return sorted(STRATEGIES)


# (id, file body, substrings the message must contain: key, value, what is allowed)
BAD_CONFIGS = [
    ("unknown-section", "[bogus]\nx = 1\n", ["bogus", "unknown section", "allowed", "aircraft", "wind.sinusoidal"]),
    ("unknown-key", "[aircraft]\nwingspan_ft = 10.2\n", ["[aircraft]", "wingspan_ft", "allowed", "weight_lb", "cl_max"]),
    ("wrong-type", '[aircraft]\nweight_lb = "heavy"\n', ["[aircraft]", "weight_lb", "'heavy'", "a number > 0"]),
    ("wrong-type-bool", "[simulation]\ndt_s = true\n", ["[simulation]", "dt_s", "True", "a number > 0"]),
    ("weight-zero", "[aircraft]\nweight_lb = 0.0\n", ["weight_lb", "= 0.0", "> 0"]),
    ("weight-nan", "[aircraft]\nweight_lb = nan\n", ["weight_lb", "nan", "> 0"]),
    ("weight-negative", "[aircraft]\nweight_lb = -44.0\n", ["weight_lb", "-44.0", "> 0"]),
    ("cl-max-below-min", "[aircraft]\ncl_max = 0.4\ncl_min = 0.5\n", ["cl_max", "0.4", "greater than cl_min", "0.5"]),
    ("cl-max-equal-min", "[aircraft]\ncl_max = 0.5\ncl_min = 0.5\n", ["cl_max", "0.5", "greater than cl_min"]),
    ("dt-zero", "[simulation]\ndt_s = 0.0\n", ["[simulation]", "dt_s", "0.0", "> 0"]),
    ("dt-negative", "[simulation]\ndt_s = -0.02\n", ["dt_s", "-0.02", "> 0"]),
    ("update-not-multiple", "[guidance]\nupdate_s = 4.01\n", ["update_s", "4.01", "whole multiple", "dt_s", "0.02"]),
    ("power-min-above-max", "[aircraft]\npower_min = 0.2\n", ["power_min", "0.2", "power_max", "0.1"]),
    ("negative-duration", "[simulation]\nduration_s = -10.0\n", ["[simulation]", "duration_s", "-10.0", "> 0"]),
    ("duration-not-multiple", "[simulation]\nduration_s = 10.0\n", ["duration_s", "10.0", "whole multiple", "update_s"]),
    ("bank-over-90", "[aircraft]\nbank_max_deg = 90.0\n", ["bank_max_deg", "90.0", "< 90"]),
    ("vector-length", "[wind.uniform]\nvelocity_fts = [1.0, 2.0]\n", ["[wind.uniform]", "velocity_fts", "[1.0, 2.0]", "a list of 3 numbers"]),
    ("seed-float", "[wind]\nseed = 1.5\n", ["seed", "1.5", "an integer"]),
    ("seed-moved", "[wind.sinusoidal]\nseed = 1\n", ["[wind.sinusoidal] seed", "moved to [wind] seed"]),
    ("frequencies-moved", "[sweep]\nfrequencies_rad_per_ft = [0.01]\n", ["frequencies_rad_per_ft", "moved to [sweep] axes"]),
    ("axis-unknown-key", '[sweep]\naxes = {"wind.sinusoidal.nope" = [1.0]}\n', ["axes", "wind.sinusoidal.nope"]),
    ("axis-bad-value", '[sweep]\naxes = {"wind.sinusoidal.eps_m" = [0.1, -1.0]}\n', ["wind.sinusoidal.eps_m", ">= 0", "-1.0"]),
    ("axis-duplicates", '[sweep]\naxes = {"wind.sinusoidal.eps_m" = [0.1, 0.1]}\n', ["wind.sinusoidal.eps_m", "distinct"]),
    ("exact-grid", "[guidance]\nstrategy = \"exact\"\n[guidance.exact]\ngrid = [9]\n", ["[guidance.exact] grid", "2 integers"]),
    ("moved-key", "[guidance]\nexact_grid = [9, 25]\n", ["[guidance] exact_grid", "moved to [guidance.exact] grid"]),
    ("unknown-wind-model", '[wind]\nmodel = "tornado"\n', ["[wind]", "model", "'tornado'", "one of", *(f"'{m}'" for m in ["linear", "none", "sinusoidal", "uniform"])]),
    ("unknown-strategy", '[guidance]\nstrategy = "magic"\n', ["[guidance]", "strategy", "'magic'", "one of", "'reference'"]),
    ("top-level-key", "duration_s = 10.0\n", ["duration_s", "not allowed", "extends"]),
    ("heading-360", "[sweep]\nheadings_deg = [0.0, 360.0]\n", ["headings_deg", "360.0", "[0, 360)"]),
    ("heading-negative", "[sweep]\nheadings_deg = [-90.0, 0.0]\n", ["headings_deg", "-90.0", "[0, 360)"]),
    ("heading-duplicate", "[sweep]\nheadings_deg = [0.0, 90.0, 90]\n", ["headings_deg", "distinct"]),
    ("heading-range-past-360", "[sweep]\nheadings_deg = {start = 0.0, stop = 361.0, step = 60.0}\n",
     ["headings_deg", "361.0", "[0, 360)"]),
    ("heading-range-negative", "[sweep]\nheadings_deg = {start = -10.0, stop = 350.0, step = 10.0}\n",
     ["headings_deg", "-10.0", "[0, 360)"]),
    ("absurd-duration", "[simulation]\nduration_s = 1e12\n",
     ["duration_s", "1000000000000.0", "5e+13 steps", "max_steps = 10000000", "raise max_steps"]),
    ("max-steps-zero", "[simulation]\nmax_steps = 0\n", ["max_steps", "an integer >= 1"]),
]


@pytest.mark.parametrize("body, needles", [c[1:] for c in BAD_CONFIGS], ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_exits_2_with_clear_message(tmp_path, capsys, body, needles):
    path = _write(tmp_path, "bad.toml", body)
    rc, out, err = _run_cli(capsys, path)
    assert rc == 2
    assert out == ""
    assert str(path) in err  # the file
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"
    assert err.count("\n") == 1  # one message


def test_unknown_choice_messages_list_every_registered_name(tmp_path, capsys):
    rc, _, err = _run_cli(capsys, _write(tmp_path, "w.toml", '[wind]\nmodel = "tornado"\n'))
    assert rc == 2
    for name in _allowed_wind_models():
        assert repr(name) in err
    rc, _, err = _run_cli(capsys, _write(tmp_path, "s.toml", '[guidance]\nstrategy = "magic"\n'))
    assert rc == 2
    for name in _allowed_strategies():
        assert repr(name) in err


def test_missing_file(tmp_path, capsys):
    path = tmp_path / "nowhere.toml"
    rc, out, err = _run_cli(capsys, path)
    assert rc == 2 and out == ""
    assert "nowhere.toml" in err and "no such config file" in err


def test_missing_parent_file(tmp_path, capsys):
    path = _write(tmp_path, "child.toml", "[aircraft]\nweight_lb = 40.0\n", extends="no_such_parent.toml")
    rc, _, err = _run_cli(capsys, path)
    assert rc == 2
    assert "no_such_parent.toml" in err and "no such config file" in err


def test_invalid_toml(tmp_path, capsys):
    path = _write(tmp_path, "broken.toml", "[aircraft\nweight_lb = 44.0\n")
    rc, out, err = _run_cli(capsys, path)
    assert rc == 2 and out == ""
    assert "broken.toml" in err and "not valid TOML" in err and "line 2" in err


def test_directory_unreadable_or_binary_config_is_one_message(tmp_path, capsys, monkeypatch):
    rc, out, err = _run_cli(capsys, tmp_path)  # a directory
    assert rc == 2 and out == "" and str(tmp_path) in err and "is a directory" in err
    assert err.count("\n") == 1  # one line, no traceback
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe[aircraft]\n")
    rc, out, err = _run_cli(capsys, binary)
    assert rc == 2 and "binary.toml" in err and "not valid TOML" in err and "UTF-8" in err
    unreadable = _write(tmp_path, "locked.toml", "")

    def denied(path, *args, **kwargs):  # a file of another user (chmod does not bind root, who runs CI)
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(config.files, "open", denied, raising=False)
    rc, out, err = _run_cli(capsys, unreadable)
    assert rc == 2 and "locked.toml" in err and "cannot read" in err and "Permission denied" in err


def test_extends_cycle(tmp_path, capsys):
    a = tmp_path / "a.toml"
    b = tmp_path / "b.toml"
    a.write_text('extends = "b.toml"\n')
    b.write_text('extends = "a.toml"\n')
    rc, _, err = _run_cli(capsys, a)
    assert rc == 2 and "cycle" in err


@pytest.mark.parametrize(
    "assignment, needles",
    [
        ("simulation.bogus=1", ["--set simulation.bogus", "no such key", "[simulation] duration_s", "heading_deg"]),
        ("nosection.key=1", ["--set nosection.key", "no such key", "[aircraft]"]),
        ("simulation=1", ["--set simulation", "no such key"]),
        ("bogus", ["--set 'bogus'", "section.key=value"]),
        ("simulation.dt_s=-1", ["[simulation]", "dt_s", "-1", "> 0"]),
        ("guidance.strategy=magic", ["strategy", "'magic'", "'reference'"]),
    ],
)
def test_bad_set_exits_2(capsys, assignment, needles):
    rc, out, err = _run_cli(capsys, CONFIGS / "nowind.toml", "--set", assignment)
    assert rc == 2 and out == ""
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"


@pytest.mark.parametrize(
    "assignment, start",
    [
        # The value came from --set: the message quotes the option, not the file.
        ("simulation.dt_s=-1", "--set simulation.dt_s=-1 (on "),
        # A rule between keys broken by an override: the file's key, with the option named.
        ("simulation.dt_s=0.03", "nowind.toml with --set simulation.dt_s=0.03: [guidance] update_s = 4.0"),
    ],
)
def test_a_bad_value_from_set_is_reported_as_the_option(capsys, assignment, start):
    rc, _, err = _run_cli(capsys, CONFIGS / "nowind.toml", "--set", assignment)
    assert rc == 2 and start in err.splitlines()[0], err


def test_python_overrides_are_reported_as_written_not_as_set():
    with pytest.raises(ConfigError) as e:
        config.load(CONFIGS / "nowind.toml", {"simulation.dt_s": -1})
    assert "overrides['simulation.dt_s'] = -1 (on " in str(e.value) and "--set" not in str(e.value)
    with pytest.raises(ConfigError) as e:
        config.load(CONFIGS / "nowind.toml", simulation={"dt_s": 0.03})
    assert "with simulation={'dt_s': 0.03}: [guidance] update_s" in str(e.value)
    with pytest.raises(ConfigError) as e:
        config.load(CONFIGS / "nowind.toml", {"simulation.bogus": 1})
    assert "overrides['simulation.bogus'] = 1: no such key" in str(e.value) and "--set" not in str(e.value)
    with pytest.raises(ConfigError) as e:  # a value the file holds is the file's
        config.load({"extends": "nowind.toml", "simulation": {"dt_s": -1.0}}, {"simulation.duration_s": 40})
    assert str(e.value).startswith("<dict>: [simulation] dt_s = -1.0")  # checked before the overrides apply


def test_bad_config_through_installed_entry_point(tmp_path):
    """The one subprocess test: ``python -m uavwind`` exits with status 2 and one message."""
    path = _write(tmp_path, "bad.toml", "[aircraft]\nweight_lb = -1.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "uavwind", "simulate", str(path)], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert str(path) in proc.stderr and "weight_lb" in proc.stderr and "-1.0" in proc.stderr and "> 0" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_config_error_is_raised_before_any_computation(tmp_path):
    with pytest.raises(ConfigError, match=r"power_min = 0.2: must be at most power_max"):
        load(_write(tmp_path, "p.toml", "[aircraft]\npower_min = 0.2\n"))


# ---------------------------------------------------------------- inheritance


def test_extends_overrides_one_key_and_inherits_the_rest(tmp_path):
    base = load(BASE)
    child = load(_write(tmp_path, "child.toml", "[aircraft]\nweight_lb = 50.0\n"))
    assert child["aircraft"]["weight_lb"] == 50.0
    assert base["aircraft"]["weight_lb"] == 44.0
    for section in base.data:
        for key in base[section]:
            if (section, key) != ("aircraft", "weight_lb"):
                assert child[section][key] == base[section][key], (section, key)


def test_extends_chain_relative_to_the_file(tmp_path):
    _write(tmp_path, "middle.toml", "[aircraft]\nweight_lb = 50.0\ncd0 = 0.03\n")
    sub = tmp_path / "sub"
    sub.mkdir()
    leaf = _write(sub, "leaf.toml", "[aircraft]\ncd0 = 0.025\n[simulation]\nheading_deg = 90.0\n", extends="../middle.toml")
    cfg = load(leaf)
    assert cfg["aircraft"]["weight_lb"] == 50.0  # from middle
    assert cfg["aircraft"]["cd0"] == 0.025  # leaf wins
    assert cfg["simulation"]["heading_deg"] == 90.0
    assert cfg["aircraft"]["k"] == 0.045  # from scaneagle
    assert cfg.source == str(leaf)


def test_shipped_configs_inherit_from_scaneagle():
    base = load(BASE)
    nowind = load(CONFIGS / "nowind.toml")
    shear = load(CONFIGS / "shear.toml")
    assert nowind["wind"]["model"] == "none" and shear["wind"]["model"] == "linear"
    assert shear["wind.linear"]["gradient_per_s"][0][1] == 4.784e-3
    assert nowind["aircraft"] == base["aircraft"] and shear["simulation"] == base["simulation"]


def test_extends_of_a_dict_config():
    cfg = load({"extends": str(BASE), "simulation": {"duration_s": 40.0}})
    assert cfg["simulation"]["duration_s"] == 40.0 and cfg["simulation"]["dt_s"] == 0.02


# ---------------------------------------------------------------- overrides and --set parsing


@pytest.mark.parametrize(
    "text, expected",
    [
        ("simulation.heading_deg=135", ("simulation.heading_deg", 135)),
        ("simulation.duration_s=40.5", ("simulation.duration_s", 40.5)),
        ("wind.sinusoidal.frequency_rad_per_ft=2e-3", ("wind.sinusoidal.frequency_rad_per_ft", 0.002)),
        ("aircraft.power_min=-0.0", ("aircraft.power_min", 0.0)),
        ("guidance.strategy=reference", ("guidance.strategy", "reference")),
        ('guidance.strategy="reference"', ("guidance.strategy", "reference")),
        ("simulation.dtype=float32", ("simulation.dtype", "float32")),
        ("wind.model=none", ("wind.model", "none")),
        (" wind.linear.rate_fts2 = [1, 0, 0.5] ", ("wind.linear.rate_fts2", [1, 0, 0.5])),
        ("wind.seed=7", ("wind.seed", 7)),
    ],
)
def test_parse_assignment(text, expected):
    key, value = parse_assignment(text)
    assert (key, value) == expected
    assert type(value) is type(expected[1])


def test_overrides_apply_and_validate():
    cfg = load(CONFIGS / "nowind.toml", dict([parse_assignment("simulation.heading_deg=135"), parse_assignment("guidance.strategy=reference")]))
    assert cfg["simulation"]["heading_deg"] == 135 and cfg["guidance"]["strategy"] == "reference"
    cfg = load(CONFIGS / "nowind.toml", wind__linear={"rate_fts2": [1.0, 2.0, 3.0]}, simulation={"dt_s": 0.04})
    assert cfg["wind.linear"]["rate_fts2"] == [1.0, 2.0, 3.0] and cfg["simulation"]["dt_s"] == 0.04
    with pytest.raises(ConfigError, match="update_s"):
        load(CONFIGS / "nowind.toml", simulation={"dt_s": 0.03})
    # overrides never mutate the base
    assert load(CONFIGS / "nowind.toml")["simulation"]["dt_s"] == 0.02


def test_headings_and_step_budget_that_are_allowed():
    sweep = schema()["sweep"]["headings_deg"]
    assert sweep.check([0.0, 359.5]) is None and sweep.check({"start": 0.0, "stop": 360.0, "step": 5.0}) is None
    assert sweep.check({"start": 0.0, "stop": 365.0, "step": 100.0}) is None  # 0, 100, 200, 300
    # A 111 h flight, in waves long enough that its phases stay in the sine's range.
    long = {"simulation.duration_s": 400_000.0, "wind.sinusoidal.frequency_rad_per_ft": 1e-3}
    assert load(CONFIGS / "quick.toml", {**long, "simulation.max_steps": 20_000_000})["simulation"]["max_steps"] == 20_000_000
    with pytest.raises(ConfigError, match="max_steps"):
        load(CONFIGS / "quick.toml", long)  # 2e7 steps: above the default budget


def test_config_round_trips_through_to_dict():
    cfg = load(CONFIGS / "shear.toml")
    again = config.validate(cfg.to_dict(), "copy")
    assert again.data == cfg.data


# ---------------------------------------------------------------- the configuration reference


def test_the_configuration_reference_documents_every_key():
    """The docs' configuration reference (``markdown_reference``, which docs/hooks/generate.py
    appends to docs/configuration.md) has one row per key of the schema, each with a doc and
    an example; the generator is what the docs build runs."""
    from uavwind.config import markdown_reference

    base = {"aircraft": {"weight_lb": 44.0}}
    rows = re.findall(r"^\| `\[(.+?)\]` \| `(.+?)` \| (.*?) \| (.*?) \| (.*?) \| `(.*)` \|$", markdown_reference(base), re.M)
    expected = [(section, key) for section, keys in schema().items() for key in keys]
    assert [row[:2] for row in rows] == expected
    assert [f"{s}.{k}" for s, k, doc, allowed, _, example in rows if not doc.strip() or not allowed or not example.strip()] == []
    cells = {f"{s}.{k}": (allowed, default) for s, k, _, allowed, default, _ in rows}
    # what validation allows, its default, and a required key's value in the base config
    assert cells["aircraft.weight_lb"] == ("a number > 0", "required; `44.0` in scaneagle.toml")
    assert cells["aircraft.cd0"][1] == "required"
    assert cells["sensors.model"][0].startswith("one of ") and "'exact'" in cells["sensors.model"][0]
    assert cells["sensors.model"][1] == '`"exact"`'
    generator = (REPO / "docs/hooks/generate.py").read_text()
    assert "markdown_reference(" in generator and '"configuration.md"' in generator


@pytest.mark.parametrize("flag", ["--dry-run", "--quiet"])
def test_a_vector_key_as_an_axis_exits_2_before_anything_is_written(tmp_path, capsys, flag):
    out = tmp_path / "out"
    rc = cli.main(["sweep", str(CONFIGS / "shear.toml"), "--out", str(out), flag,
                   "--set", "sweep.axes.wind.linear.velocity_fts=[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]"])
    err = capsys.readouterr().err
    assert rc == 2 and "wind.linear.velocity_fts" in err and "not an axis" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_a_maximum_airspeed_below_the_minimum_power_speed_exits_2(capsys):
    """V_max = 30 ft/s is below the default aircraft's V_ref (NOTES 2, from the closed form
    here): refused, with V_ref in the message (it flew at 215 ft/s, power 0, "-100 %")."""
    from conftest import WEIGHT_LB, WING_AREA_FT2, closed_form_v_ref, isa_density_si

    altitude = load(CONFIGS / "nowind.toml")["atmosphere"]["altitude_ft"]
    rho_bar = isa_density_si(altitude) * WING_AREA_FT2 * 30.0**2 / (2 * WEIGHT_LB)  # NOTES 1 with V_n = 30 ft/s
    v_ref_fts = closed_form_v_ref(rho_bar) * 30.0
    rc, out, err = _run_cli(capsys, CONFIGS / "nowind.toml", "--set", "aircraft.v_max_fts=30")
    assert rc == 2 and out == "" and "v_max_fts" in err and f"V_ref = {v_ref_fts:.1f} ft/s" in err


def test_the_gust_soaring_aircraft_has_the_rates_its_comment_derives():
    """configs/gust_soaring.toml: bank rate PX4's FW_R_RMAX (70 deg/s); C_L rate PX4's
    FW_P_RMAX (60 deg/s) times the lifting-line slope 2 pi / (1 + 2 / AR) of a 10 ft span on
    the config's own wing area, to 2 % (the file rounds it); everything else scaneagle.toml's."""
    fast, paper = config.load(CONFIGS / "gust_soaring.toml"), config.load(CONFIGS / "scaneagle.toml")
    a = fast["aircraft"]
    aspect = 10.0 ** 2 / a["wing_area_ft2"]
    assert a["bank_rate_deg_per_s"] == 70.0
    assert a["cl_rate_per_s"] == pytest.approx(2 * math.pi / (1 + 2 / aspect) * math.radians(60.0), rel=0.02)
    changed = {(s, k) for s in paper.to_dict() for k in paper[s] if fast[s][k] != paper[s][k]}
    assert changed == {("aircraft", "cl_rate_per_s"), ("aircraft", "bank_rate_deg_per_s")}
