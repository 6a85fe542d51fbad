"""The results store: manifest, resume, damaged chunks, config mismatch, faults (local backend).

Every check compares against one uninterrupted sweep of a small 4-chunk grid; a resumed or
repaired directory must hold bit-identical numbers, and only the missing chunks may be
computed again (``attrs["computed_chunks"]``).  These are tests of file logic: the flights
are ``helpers.fake_chunk`` (no compile), except in the tests marked ``real_flights``, whose
sweeps run in a subprocess.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr
from helpers import (  # noqa: F401  (CHUNKS, FAULT, ... shared with test_dask, test_runtime)
    CHUNKS, FAULT, FAULT_SETS, QUICK, TRAJECTORY_NAMES, assert_identical, fake_chunk, fake_sample_flight, manifest)

from uavwind import api, errors, open_sweep
from uavwind.cli import main
from uavwind.montecarlo import executor, runner
from uavwind.results import provenance, store
from uavwind.results.simulation import SWEEP_STORE


def listed(path) -> set[int]:
    return {int(i) for i in manifest(path)["chunks"]}


def _no_flight(*args, **kwargs):
    raise AssertionError("a test of file logic compiled a flight")


@contextlib.contextmanager
def fake_flights():
    """Chunks from ``helpers.fake_chunk``, the sample trajectory from ``fake_sample_flight``."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(executor, "run_chunk", fake_chunk)
        mp.setattr(executor, "_executable", _no_flight)
        mp.setattr(runner, "fly", fake_sample_flight)
        yield


@pytest.fixture(autouse=True)
def _fake_flights(request):
    if request.node.get_closest_marker("real_flights"):
        yield
    else:
        with fake_flights():
            yield


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted sweep, written to disk."""
    out = tmp_path_factory.mktemp("store") / "full"
    with fake_flights():
        ds = api.sweep(QUICK, FAULT, out=out, progress="quiet")
    return ds, out


@pytest.fixture(scope="module")
def real_reference(tmp_path_factory):
    """The uninterrupted sweep of ``reference``, flown."""
    out = tmp_path_factory.mktemp("store") / "flown"
    return api.sweep(QUICK, FAULT, out=out, progress="quiet", figures=False), out


def copy_of(reference, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(reference[1], out)
    return out


def test_manifest_lists_every_chunk_with_checksums(reference):
    ds, out = reference
    m = manifest(out)
    assert listed(out) == set(range(CHUNKS)) and len(m["layout"]) == CHUNKS
    assert m["config_hash"] == provenance.config_hash(m["config"]) and m["code_hash"] == provenance.code_hash()
    for files in m["chunks"].values():
        assert len(files) == len(ds.data_vars)
        for f, h in files.items():
            assert store._sha256(out / SWEEP_STORE / f) == h
    assert json.loads(ds.attrs["computed_chunks"]) == list(range(CHUNKS))
    assert_identical(open_sweep(out), ds)
    assert open_sweep(out).attrs["complete"] == 1


def test_resume_of_a_finished_sweep_computes_nothing(reference, tmp_path):
    out = copy_of(reference, tmp_path)
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == []
    assert_identical(ds, reference[0])
    # The wall time printed and stored is the first run's: this one computed nothing.
    assert ds.attrs["wall_time_s"] == manifest(out)["wall_time_s"] == reference[0].attrs["wall_time_s"]
    assert manifest(reference[1])["wall_time_s"] == reference[0].attrs["wall_time_s"]


def test_unlisted_chunk_reads_missing_and_is_recomputed(reference, tmp_path):
    out = copy_of(reference, tmp_path)
    m = manifest(out)
    del m["chunks"]["2"]
    (out / store.MANIFEST).write_text(json.dumps(m))
    partial = open_sweep(out)
    assert partial.attrs["complete"] == 0 and partial.attrs["finished_chunks"] == CHUNKS - 1
    assert np.isnan(partial["mean_power"].isel(frequency=2)).all()
    assert (partial["nonfinite_steps"].isel(frequency=2) == -1).all()
    assert np.isfinite(partial["mean_power"].isel(frequency=[0, 1, 3])).all()
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == [2]
    assert_identical(ds, reference[0])
    assert_identical(open_sweep(out), reference[0])


def test_truncated_chunk_file_is_detected_and_recomputed(reference, tmp_path):
    out = copy_of(reference, tmp_path)
    damaged = out / SWEEP_STORE / "mean_power" / "0.1.0.0"
    data = damaged.read_bytes()
    damaged.write_bytes(data[: len(data) // 2])
    # The estimate counts it as work to do (it said "nothing left to compute", then computed it).
    assert api.estimate(QUICK, FAULT, out=out, resume=True).chunks_to_run == 1
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == [1]
    assert_identical(ds, reference[0])
    assert_identical(open_sweep(out), reference[0])


def test_a_truncated_chunk_is_named_when_the_directory_is_read(reference, tmp_path, capsys):
    out = copy_of(reference, tmp_path)
    damaged = out / SWEEP_STORE / "mean_power" / "0.1.0.0"
    damaged.write_bytes(damaged.read_bytes()[:20])
    with pytest.raises(errors.OutputError, match=r"chunk 1 \(results.zarr/mean_power/0.1.0.0\).*--resume"):
        open_sweep(out)
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert "chunk 1" in err and "--resume" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


class _Crash(BaseException):
    """Stands for the process dying (not an error the sweep could handle)."""


def test_crash_between_chunk_files_and_commit_leaves_the_chunk_unlisted(reference, tmp_path, monkeypatch):
    out = tmp_path / "crashed"
    real = store._write_json_atomic
    commits = []

    def crash_at_third_commit(path, obj):
        if path.name == store.MANIFEST and obj.get("chunks") and len(obj["chunks"]) == 3:
            raise _Crash()
        commits.append(1)
        return real(path, obj)

    monkeypatch.setattr(store, "_write_json_atomic", crash_at_third_commit)
    with pytest.raises(_Crash):
        api.sweep(QUICK, FAULT, out=out, progress="quiet")
    monkeypatch.setattr(store, "_write_json_atomic", real)
    assert listed(out) == {0, 1}
    # Chunk 2's files hold its real values, but a reader must not see them: not committed.
    raw = xr.open_zarr(out / SWEEP_STORE, consolidated=False)["mean_power"].isel(frequency=2).values
    assert np.isfinite(raw).all()
    assert np.isnan(open_sweep(out)["mean_power"].isel(frequency=2)).all()
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == [2, 3]
    assert_identical(ds, reference[0])


def test_resume_without_a_manifest_is_refused_and_deletes_nothing(reference, tmp_path, capsys):
    out = copy_of(reference, tmp_path)
    (out / store.MANIFEST).unlink()
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    assert main(["sweep", str(QUICK), "--out", str(out), "--resume", "--quiet"] + FAULT_SETS) == 2
    assert "no manifest.json" in capsys.readouterr().err
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


@pytest.mark.parametrize("text", ["[]", "{not json", '{"format": 99, "chunks": {}}'])
def test_damaged_manifest_is_refused(reference, tmp_path, capsys, text):
    out = copy_of(reference, tmp_path)
    (out / store.MANIFEST).write_text(text)
    assert main(["sweep", str(QUICK), "--out", str(out), "--resume", "--quiet"] + FAULT_SETS) == 2
    assert "manifest" in capsys.readouterr().err


def test_resume_with_another_config_names_the_differing_keys(reference, tmp_path, capsys):
    out = copy_of(reference, tmp_path)
    before = manifest(out)
    sets = [f"{k}={json.dumps(v)}" for k, v in {**FAULT, "sweep.seeds": 3, "guidance.dv_max_fts": 4.0}.items()]
    rc = main(["sweep", str(QUICK), "--out", str(out), "--resume", "--quiet"] + sum((["--set", s] for s in sets), []))
    err = capsys.readouterr().err
    assert rc == 2 and "different config" in err
    assert "sweep.seeds: 2 in the directory, 3 now" in err and "guidance.dv_max_fts: 5.0 in the directory, 4.0 now" in err
    assert manifest(out) == before


def test_resume_across_a_change_of_the_simulation_code_is_refused(reference, tmp_path, monkeypatch):
    out = copy_of(reference, tmp_path)
    monkeypatch.setattr(store, "code_hash", lambda: "0" * 64)
    with pytest.raises(errors.OutputError, match="changed simulation code"):
        api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)


def test_code_hash_covers_every_module_of_the_package(tmp_path, monkeypatch):
    """A change to any module, or a new one, changes the hash: no list of modules to keep."""
    copy = tmp_path / "uavwind"
    shutil.copytree(provenance.PACKAGE_ROOT, copy, ignore=shutil.ignore_patterns("__pycache__", "configs"))
    here = provenance.code_hash()
    monkeypatch.setattr(provenance, "PACKAGE_ROOT", copy)
    assert provenance.code_hash() == here  # the same sources by the same relative paths
    sources = sorted(copy.rglob("*.py"))
    assert {"results/plots.py", "results/variables.py", "guidance/base.py", "wind/sinusoidal.py"} <= {f.relative_to(copy).as_posix() for f in sources}
    seen = {here}
    for f in sources:
        text = f.read_text()
        f.write_text(text + "# changed\n")
        seen.add(provenance.code_hash())
        f.write_text(text)
    assert len(seen) == len(sources) + 1
    assert provenance.code_hash() == here
    (copy / "wind" / "new_model.py").write_text("X = 1\n")
    with_new = provenance.code_hash()
    assert with_new not in seen
    (copy / "notes.txt").write_text("not source")
    assert provenance.code_hash() == with_new  # the Python sources only


def test_a_second_sweep_on_a_directory_in_use_is_refused(reference, tmp_path, capsys):
    out = copy_of(reference, tmp_path)
    before = manifest(out)
    with store.exclusive(out):  # stands for a sweep writing it
        for flag in ("--resume", "--overwrite"):
            assert main(["sweep", str(QUICK), "--out", str(out), flag, "--quiet"] + FAULT_SETS) == 2
            assert "another uavwind sweep is writing" in capsys.readouterr().err
    assert manifest(out) == before
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)  # free again
    assert json.loads(ds.attrs["computed_chunks"]) == []


def test_the_directory_stays_locked_until_its_figures_are_written(tmp_path, monkeypatch):
    """A second sweep (a real second process) started while the first draws its figures is
    refused, and the first's files are all there when it returns."""
    from uavwind.results import plots

    out = tmp_path / "busy"
    real, seen = plots.sweep_figures, {}

    def second_sweep_meanwhile(directory, ds=None):
        cmd = [sys.executable, "-m", "uavwind", "sweep", str(QUICK), "--out", str(out), "--overwrite", "--quiet"] + FAULT_SETS
        seen["second"] = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        return real(directory, ds)

    monkeypatch.setattr(plots, "sweep_figures", second_sweep_meanwhile)
    api.sweep(QUICK, FAULT, out=out, progress="quiet")
    second = seen["second"]
    assert second.returncode == 2 and "another uavwind sweep is writing" in second.stderr, second.stderr
    m = manifest(out)
    assert listed(out) == set(range(CHUNKS)) and m["outputs"] and all((out / o).is_file() for o in m["outputs"])
    assert (out / "summary.csv").is_file() and (out / "trajectory.npz").is_file()


def test_overwrite_and_resume_are_exclusive(tmp_path):
    with pytest.raises(errors.OutputError, match="choose one"):
        api.sweep(QUICK, FAULT, out=tmp_path / "x", resume=True, overwrite=True, progress="quiet")


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES])
def test_write_failure_stops_cleanly_and_keeps_finished_chunks(reference, tmp_path, monkeypatch, capsys, code):
    """A full disk or lost permission at the third chunk: exit 2, a message, chunks 0-1 intact."""
    out = tmp_path / "faulty"
    real = xr.Dataset.to_zarr
    writes = []

    def failing(self, *args, **kwargs):
        if kwargs.get("region") is not None:
            writes.append(1)
            if len(writes) == 3:
                raise OSError(code, os.strerror(code))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(xr.Dataset, "to_zarr", failing)
    rc = main(["sweep", str(QUICK), "--out", str(out), "--quiet"] + FAULT_SETS)
    err = capsys.readouterr().err
    assert rc == 2 and os.strerror(code) in err and "2 chunks listed" in err and "--resume" in err
    assert listed(out) == {0, 1}
    monkeypatch.setattr(xr.Dataset, "to_zarr", real)
    partial = open_sweep(out)
    for name in partial.data_vars:
        assert np.array_equal(partial[name].isel(frequency=[0, 1]).values, reference[0][name].isel(frequency=[0, 1]).values,
                              equal_nan=True)
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == [2, 3]
    assert_identical(ds, reference[0])


@pytest.mark.real_flights
def test_sigkill_then_resume_is_identical_and_recomputes_only_missing_chunks(real_reference, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "uavwind", "sweep", str(QUICK), "--out", str(out)] + FAULT_SETS
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        for line in proc.stderr:  # not a terminal: one line per finished chunk
            if line.startswith(f"chunk 1/{CHUNKS}"):
                proc.send_signal(signal.SIGKILL)
                break
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    done = listed(out)
    assert 1 <= len(done) < CHUNKS, f"kill landed after {len(done)} chunks; the test needs an interrupted sweep"
    time.sleep(0.1)
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert sorted(json.loads(ds.attrs["computed_chunks"])) == sorted(set(range(CHUNKS)) - done)
    assert_identical(ds, real_reference[0])
    assert_identical(open_sweep(out), real_reference[0])


# ------------------------------------------------------------------ data safety (issue 12)


def _tree(path) -> dict:
    """{relative path: bytes (None for a directory)} of everything under ``path``."""
    return {p.relative_to(path).as_posix(): (None if p.is_dir() else p.read_bytes()) for p in sorted(path.rglob("*"))}


def test_contents_tells_uavwind_files_from_the_users(tmp_path):
    d = tmp_path / "res"
    (d / SWEEP_STORE / "mean_power").mkdir(parents=True)
    for f in (".zgroup", "mean_power/.zarray", "mean_power/0.0"):  # zarr's own files: a group and an array
        (d / SWEEP_STORE / f).write_text("x")
    (d / "figures" / "mine").mkdir(parents=True)
    for f in ("summary.csv", "trajectory.npz", "figures/benefit.png", "figures/mine/plot.png", "notes.txt"):
        (d / f).write_text("x")
    (d / store.MANIFEST).write_text(json.dumps({"format": 1, "chunks": {}, "outputs": ["figures/benefit.png"]}))
    owned, foreign = store.contents(d)
    assert foreign == ["figures/mine/", "notes.txt"]
    assert sorted(p.relative_to(d).as_posix() for p in owned) == [
        "figures/benefit.png", store.MANIFEST, SWEEP_STORE, "summary.csv", "trajectory.npz"]
    shutil.rmtree(d / "figures" / "mine")
    (d / "notes.txt").unlink()
    owned, foreign = store.contents(d)
    assert foreign == [] and "figures" in {p.name for p in owned}  # only uavwind's figures: the folder is its own


def test_a_manifest_from_before_the_outputs_list_owns_the_figures_uavwind_draws(tmp_path):
    d = tmp_path / "old"
    (d / "figures").mkdir(parents=True)
    for f in ("figures/benefit_vs_frequency.png", "figures/benefit_vs_heading.pdf", "figures/trajectory.png", "figures/mine.png"):
        (d / f).write_text("x")
    (d / store.MANIFEST).write_text(json.dumps({"format": 1, "chunks": {}}))  # no "outputs": an older uavwind
    owned, foreign = store.contents(d)
    assert foreign == ["figures/mine.png"]
    assert {p.relative_to(d).as_posix() for p in owned} >= {
        "figures/benefit_vs_frequency.png", "figures/benefit_vs_heading.pdf", "figures/trajectory.png"}


def test_record_outputs_through_a_linked_figures_folder_and_never_beside_a_writing_sweep(tmp_path):
    d, elsewhere = tmp_path / "res", tmp_path / "elsewhere"
    d.mkdir()
    elsewhere.mkdir()
    (d / "figures").symlink_to(elsewhere)
    (d / store.MANIFEST).write_text(json.dumps({"format": 1, "chunks": {}}))
    store.record_outputs(d, [d / "figures" / "a.png", tmp_path / "outside.png"])  # no ValueError
    assert manifest(d)["outputs"] == ["figures/a.png"]
    with store.exclusive(d):  # a sweep holds the directory: nothing is recorded, nothing raised
        store.record_outputs(d, [d / "figures" / "b.png"])
    assert manifest(d)["outputs"] == ["figures/a.png"]


def test_sweep_records_its_figures_in_the_manifest(reference):
    _, out = reference
    outputs = manifest(out)["outputs"]
    assert outputs and all(o.startswith("figures/") for o in outputs)
    assert {p.relative_to(out).as_posix() for p in (out / "figures").iterdir()} == set(outputs)


def test_overwrite_refuses_a_directory_holding_the_users_files_and_deletes_nothing(reference, tmp_path, capsys):
    out = copy_of(reference, tmp_path)
    (out / "notes.txt").write_text("my notes")
    (out / "figures" / "mine").mkdir()
    (out / "figures" / "mine" / "sketch.png").write_bytes(b"mine")
    before = _tree(out)
    assert main(["sweep", str(QUICK), "--out", str(out), "--overwrite", "--quiet"] + FAULT_SETS) == 2
    err = capsys.readouterr().err
    assert "notes.txt" in err and "figures/mine/" in err and "did not write" in err and len(err.strip().splitlines()) == 1
    assert _tree(out) == before


@pytest.mark.parametrize("mine", ["results.zarr/mine.txt", "results.zarr/mean_power/notes.txt", "results.zarr/sub/"])
def test_overwrite_refuses_files_of_the_users_inside_the_dataset_and_deletes_nothing(reference, tmp_path, capsys, mine):
    out = copy_of(reference, tmp_path)
    target = out / mine
    if mine.endswith("/"):
        target.mkdir()
        (target / "kept.txt").write_text("mine")
    else:
        target.write_text("mine")
    before = _tree(out)
    assert main(["sweep", str(QUICK), "--out", str(out), "--overwrite", "--quiet"] + FAULT_SETS) == 2
    err = capsys.readouterr().err
    assert mine in err and "did not write" in err and len(err.strip().splitlines()) == 1
    assert _tree(out) == before


@pytest.mark.parametrize("inside", ["results.zarr/sub", "sub", "figures/sub/deeper"])
def test_a_sweep_inside_another_sweeps_directory_is_refused(reference, tmp_path, capsys, inside):
    out = copy_of(reference, tmp_path)
    before = _tree(out)
    assert main(["sweep", str(QUICK), "--out", str(out / inside), "--quiet"] + FAULT_SETS) == 2
    err = capsys.readouterr().err
    assert f"is inside {out}" in err and "another sweep" in err and len(err.strip().splitlines()) == 1
    assert _tree(out) == before


def test_overwrite_replaces_what_uavwind_wrote(reference, tmp_path, monkeypatch):
    out = copy_of(reference, tmp_path)
    (out / "figures" / "benefit_vs_frequency.png").write_bytes(b"stale")  # listed in outputs: uavwind's
    m = manifest(out)
    m["outputs"].append("figures/old_figure.png")  # a figure an earlier version wrote
    (out / store.MANIFEST).write_text(json.dumps(m))
    (out / "figures" / "old_figure.png").write_bytes(b"old")
    removed = []
    real = store._remove
    monkeypatch.setattr(store, "_remove", lambda entries: (removed.extend(entries), real(entries)))
    ds = api.sweep(QUICK, FAULT, out=out, overwrite=True, progress="quiet")
    assert json.loads(ds.attrs["computed_chunks"]) == list(range(CHUNKS))
    assert {p.name for p in removed} == {SWEEP_STORE, store.MANIFEST, "summary.csv", "trajectory.npz", "figures"}
    assert not (out / "figures" / "old_figure.png").exists()
    assert (out / "figures" / "benefit_vs_frequency.png").read_bytes() != b"stale"
    assert_identical(open_sweep(out), reference[0])


def test_overwrite_of_a_non_empty_directory_without_a_manifest_is_refused(reference, tmp_path, capsys):
    out = copy_of(reference, tmp_path)
    (out / store.MANIFEST).unlink()  # e.g. a dataset copied here by hand: whose files are these?
    before = _tree(out)
    assert main(["sweep", str(QUICK), "--out", str(out), "--overwrite", "--quiet"] + FAULT_SETS) == 2
    assert "no manifest.json" in capsys.readouterr().err
    assert _tree(out) == before


@pytest.mark.parametrize("make", ["missing", "empty"])
def test_resume_of_a_directory_without_a_sweep_is_refused(tmp_path, capsys, make):
    out = tmp_path / "typo"
    if make == "empty":
        out.mkdir()
    assert main(["sweep", str(QUICK), "--out", str(out), "--resume", "--quiet"] + FAULT_SETS) == 2
    err = capsys.readouterr().err
    assert str(out) in err and ("no such directory" if make == "missing" else "holds no sweep") in err
    assert out.exists() == (make == "empty") and not (out.exists() and any(out.iterdir()))


def test_reproduce_paper_resumes_only_directories_that_exist(tmp_path):
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location("reproduce_paper", REPO / "experiments" / "reproduce_paper.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    (tmp_path / "started").mkdir()
    (tmp_path / "started" / store.MANIFEST).write_text("{}")
    (tmp_path / "empty").mkdir()
    assert script.keep(tmp_path / "started", True) == {"resume": True}
    assert script.keep(tmp_path / "first", True) == {"resume": False}  # a first run under --resume starts it
    assert script.keep(tmp_path / "empty", True) == {"resume": False}
    assert script.keep(tmp_path / "started", False) == {"overwrite": True}


def _script(name):
    import importlib.util

    from conftest import REPO

    spec = importlib.util.spec_from_file_location(name, REPO / "experiments" / f"{name}.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def test_the_realistic_wind_section_is_written_in_place_and_kept_by_the_paper_report(tmp_path):
    rw, paper = _script("realistic_wind"), _script("reproduce_paper")
    report = tmp_path / "REPORT.md"
    report.write_text("# Reproduction report\n\n## Why\n\nw\n\n## Health\n\nh\n")
    rw.write_section(report, ["## Realistic wind", "", "first"])
    text = report.read_text()
    assert text.index("## Why") < text.index("## Realistic wind") < text.index("first") < text.index("## Health")
    rw.write_section(report, ["## Realistic wind", "", "second"])  # replaced, not added
    text = report.read_text()
    assert text.count("## Realistic wind") == 1 and "first" not in text and "second" in text and "h\n" in text
    # reproduce_paper.py rewrites the report from its own sweeps and carries this section over verbatim.
    assert paper.kept_sections(report) == "## Realistic wind\n\nsecond\n"
    assert paper.kept_sections(tmp_path / "none.md") == ""


def test_resume_compares_values_not_their_spelling(reference, tmp_path):
    out = copy_of(reference, tmp_path)
    assert manifest(out)["config"]["simulation"]["duration_s"] == 200.0
    ds = api.sweep(QUICK, {**FAULT, "simulation.duration_s": 200}, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == []
    assert provenance.config_hash({"a": {"b": 200}}) == provenance.config_hash({"a": {"b": 200.0}})
    assert provenance.config_hash({"a": {"b": True}}) != provenance.config_hash({"a": {"b": 1.0}})


def test_ctrl_c_in_the_run_loop_prints_the_resume_command_and_exits_130(reference, tmp_path, monkeypatch, capsys):
    out = tmp_path / "interrupted"
    real = store.Store.write_chunk

    def interrupt_at_third(self, chunk, part, wall_time_s):
        if len(self.done) == 2:
            raise KeyboardInterrupt
        return real(self, chunk, part, wall_time_s)

    monkeypatch.setattr(store.Store, "write_chunk", interrupt_at_third)
    assert main(["sweep", str(QUICK), "--out", str(out), "--quiet", "--no-figures"] + FAULT_SETS) == 130
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    prefix = "uavwind: interrupted; finish the sweep with: "
    assert err.startswith(prefix)
    cmd = shlex.split(err.strip()[len(prefix):])
    assert cmd[:2] == ["uavwind", "sweep"] and "--resume" in cmd and cmd[cmd.index("--out") + 1] == str(out)
    assert "--no-figures" in cmd  # as started: the finished sweep draws no figures either
    assert listed(out) == {0, 1}
    monkeypatch.setattr(store.Store, "write_chunk", real)
    assert main(cmd[1:]) == 0  # the printed command finishes it
    assert listed(out) == set(range(CHUNKS)) and not (out / "figures").exists()
    assert_identical(open_sweep(out), reference[0])


@pytest.mark.real_flights
def test_sigint_during_compile_exits_at_once_with_one_line(tmp_path):
    out = tmp_path / "sigint"
    env = {**os.environ, "UAVWIND_CACHE_DIR": ""}  # no cached program: the first chunk compiles
    cmd = [sys.executable, "-m", "uavwind", "sweep", str(QUICK), "--out", str(out)] + FAULT_SETS
    # SIGINT's default action in the child, whatever this process inherited: a suite started
    # as a background job of a non-interactive shell has SIGINT ignored, and so would the child.
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 120
        while not (out / store.MANIFEST).exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.05)  # the manifest is written just before the first chunk compiles
        proc.send_signal(signal.SIGINT)
        sent = time.time()
        _, err = proc.communicate(timeout=30)
        waited = time.time() - sent
    finally:
        proc.kill()
        proc.wait(timeout=60)
    assert proc.returncode == 130, err
    assert listed(out) == set(), "the signal landed after the first chunk; the test needs it during compile"
    lines = err.strip().splitlines()  # the cost printed before the compile, then one line
    assert waited < 5.0 and "Traceback" not in err and [i for i, x in enumerate(lines) if "interrupted" in x] == [len(lines) - 1], err
    assert lines[-1].startswith("uavwind: interrupted; finish the sweep with: uavwind sweep") and lines[-1].endswith("--resume")


def _unfinished(tmp_path):
    """A results directory as a sweep leaves it before its first commit (no simulation)."""
    from uavwind import config
    from uavwind.results import dataset
    from uavwind.montecarlo import grid

    # a frequency axis drawn on a log scale (max / min >= 100), where an empty panel used to fail
    log_axis = {"sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [1e-4, 1e-3, 1e-2, 1e-1]}
    plan = grid.plan(config.load(QUICK, {**FAULT, **log_axis}))
    out = tmp_path / "unfinished"
    out.mkdir()
    s = store.open_store(out, plan, dataset.sweep_template(plan), resume=False)
    return plan, out, s


def test_plot_of_a_sweep_without_a_finished_chunk_exits_2(tmp_path, capsys):
    _, out, _ = _unfinished(tmp_path)
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "no chunk" in err and "--resume" in err and err.count("\n") == 1


def test_figures_of_a_sweep_in_which_every_flight_went_nonfinite(tmp_path, capsys):
    """Every chunk finished, every value missing (each flight non-finite): every figure is drawn."""
    from uavwind.results import dataset
    from uavwind.results.simulation import TRAJECTORY_NPZ

    plan, out, s = _unfinished(tmp_path)
    template = dataset.sweep_template(plan)  # every variable at its fill value
    for chunk in plan.chunks:
        region = dataset.chunk_region(plan, chunk)
        part = dataset.chunk_dataset(plan, chunk, {n: template[n].isel(region).values for n in template.data_vars})
        s.write_chunk(chunk, part, 0.0)
    meta = {"strategy": "airspeed+heading", "seed": 0, "wind.sinusoidal.frequency_rad_per_ft": 0.05,
            "simulation.heading_deg": 0.0, "wind": "sinusoidal", "mean_power": None}
    np.savez_compressed(out / TRAJECTORY_NPZ, meta=np.array(json.dumps(meta)),
                        **{n: np.arange(20.0) if n == "time_s" else np.full(20, np.nan) for n in TRAJECTORY_NAMES})
    assert np.isnan(open_sweep(out)["mean_power"]).all() and open_sweep(out).attrs["complete"] == 1
    assert main(["plot", str(out)]) == 0
    for stem in ("benefit_vs_frequency", "benefit_vs_heading", "trajectory"):
        assert (out / "figures" / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", stem


def test_dataset_config_is_available_parsed(tmp_path):
    import uavwind
    from uavwind.results import dataset
    from uavwind.runtime import versions

    plan, out, _ = _unfinished(tmp_path)
    for ds in (dataset.sweep_template(plan), open_sweep(out)):
        assert ds.uavwind.config == uavwind.sweep_config(ds) == plan.config.to_dict()
        assert ds.uavwind.config["sweep"]["seeds"] == FAULT["sweep.seeds"]
        assert ds.uavwind.versions == uavwind.sweep_versions(ds) == versions()
    with pytest.raises(KeyError, match="not a uavwind sweep dataset"):
        xr.Dataset().uavwind.config
