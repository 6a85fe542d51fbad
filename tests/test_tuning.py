"""``uavwind tune``: a fit that lowers its training objective, a tuned config that reproduces
the held-out score flight by flight and refuses its own training seeds, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomllib
from conftest import CONFIGS
from scipy import stats

import uavwind
from uavwind import cli

HEADINGS = [0.0, 180.0]
SETTINGS = {"simulation.duration_s": 40.0, "guidance.strategy": "gust_soaring", "sweep.headings_deg": HEADINGS}
CONFIG = CONFIGS / "vertical_gust.toml"


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "tuned.toml"
    result = uavwind.tune(str(CONFIG), SETTINGS, out=out, gains=["lift_gain", "lift_rate_gain"], train_seeds=2,
                          test_seeds=3, evaluations=12)
    return result, out


def test_the_fit_lowers_the_training_objective(tuned):
    result, _ = tuned
    assert result.evaluations <= 12 and result.objective < result.objective_start
    assert result.start == {"lift_gain": 0.0, "lift_rate_gain": 0.0}  # the defaults: the reference flight
    # Zero gains fly the reference (bit for bit in one program: test_gust_soaring), so the
    # relative objective starts at 1, to the last bits two compiled programs may differ by.
    assert result.objective_start == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(result.objective, result.train.strategy_measure / result.train.reference_measure,
                               rtol=1e-12)
    assert result.train.mean > 0.0 and result.history[-1][1] == pytest.approx(result.objective, rel=1e-12)


def test_the_tuned_config_reproduces_the_held_out_score(tuned):
    result, out = tuned
    text = out.read_text()
    assert text.startswith("# written by uavwind tune") and "held out" in text
    data = tomllib.loads(text)
    table = data["guidance"]["gust_soaring"]
    assert table["fitted_seed"] == 0 and table["fitted_seeds"] == 2 and data["wind"]["seed"] == 1
    assert table["lift_gain"] == result.gains["lift_gain"]
    # Each held-out flight flown from the file, against the reference: the same per-seed
    # benefits and Student-t interval as the tuner reported.
    per_seed = []
    for seed in range(3):
        power = [[uavwind.simulate(str(out), {"guidance.strategy": s, "simulation.heading_deg": h}, seed_index=seed)
                  .energy_corrected_power for h in HEADINGS] for s in ("gust_soaring", "reference")]
        per_seed.append(100.0 * (np.mean(power[1]) - np.mean(power[0])) / np.mean(power[1]))
    half = stats.t.ppf(0.975, 2) * np.std(per_seed, ddof=1) / math.sqrt(3)
    np.testing.assert_allclose([result.test.mean, result.test.ci_high], [np.mean(per_seed), np.mean(per_seed) + half],
                               rtol=1e-9)


def test_the_tuned_config_refuses_its_training_seeds(tuned, capsys):
    _, out = tuned
    assert cli.main(["simulate", str(out), "--set", "wind.seed=0"]) == 2
    err = capsys.readouterr().err
    assert "fitted_seed = 0" in err and "held-out" in err and "Traceback" not in err


@pytest.mark.parametrize("args, needle", [
    (["--train-seeds", "0"], "train_seeds = 0"),
    (["--test-seeds", "1"], "test_seeds = 1"),
    (["--gains", "lift_gain,wing_span"], "unknown wing_span"),
    (["--gains", "mean_s"], "not linear in it"),
    (["--test-seed", "0"], "test_seed = 0"),
    (["--set", "guidance.strategy=reference"], "no gains to tune"),
    (["--step", "0"], "step = 0"),
])
def test_bad_input_exits_2_before_any_flight(args, needle, capsys, tmp_path):
    argv = ["tune", str(CONFIG), "--set", "guidance.strategy=gust_soaring", "--out", str(tmp_path / "t.toml"), *args]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_an_existing_out_file_is_refused_and_kept(capsys, tmp_path):
    existing = tmp_path / "t.toml"
    existing.write_text("keep = 1\n")
    assert cli.main(["tune", str(CONFIG), "--set", "guidance.strategy=gust_soaring", "--out", str(existing)]) == 2
    assert "exists" in capsys.readouterr().err and existing.read_text() == "keep = 1\n"


def test_over_axes_trains_and_scores_on_every_value_of_the_axis():
    lengths = [1000.0, 3000.0]
    result = uavwind.tune(str(CONFIG), {**SETTINGS, "sweep.axes": {"wind.gust.length_ft": lengths}},
                          gains=["lift_gain"], train_seeds=2, test_seeds=2, evaluations=4, over_axes=True)
    assert result.objective_start == pytest.approx(1.0, rel=1e-12) and result.objective < 1.0
    assert result.train.headings == len(lengths) * len(HEADINGS)  # each value's headings pooled per seed
    # Without the flag, the configured value alone.
    one = uavwind.tune(str(CONFIG), {**SETTINGS, "sweep.axes": {"wind.gust.length_ft": lengths}}, gains=["lift_gain"],
                       train_seeds=2, test_seeds=2, evaluations=1)
    assert one.train.headings == len(HEADINGS)
