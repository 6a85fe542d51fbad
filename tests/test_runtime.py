"""``uavwind.setup()``: importing changes nothing, a JAX started with other settings is
refused (API and CLI), one started with the same settings is accepted, setup is idempotent,
and ``--resume`` refuses a results directory recorded under other numerics settings.

The "fresh process" cases run ``sys.executable`` without ``XLA_FLAGS`` and with this
checkout first on ``PYTHONPATH``; none of them flies (the error, or setup, comes first).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys

import jax
import pytest
from conftest import CONFIGS, REPO
from helpers import FAULT, FAULT_SETS, QUICK, manifest

import uavwind
from uavwind import api, runtime
from uavwind.cli import main
from uavwind.results import store
from uavwind.runtime import versions
from uavwind.montecarlo import backends

CORES = os.cpu_count() or 1
NOWIND = str(CONFIGS / "nowind.toml")


def fresh(code: str, xla_flags: str | None = None) -> subprocess.CompletedProcess:
    """Run ``code`` in a new Python with ``XLA_FLAGS`` unset (or set to ``xla_flags``)."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, timeout=180)


IMPORT_EVERYTHING = """
import json, os, pkgutil, importlib
import jax
from jax._src import xla_bridge
before = {k: repr(v) for k, v in jax.config.values.items()}
import uavwind
for m in pkgutil.walk_packages(uavwind.__path__, "uavwind."):
    if m.name != "uavwind.__main__":  # runs the CLI
        importlib.import_module(m.name)
after = {k: repr(v) for k, v in jax.config.values.items()}
print(json.dumps({"xla_flags": os.environ.get("XLA_FLAGS"), "config_changed": sorted(k for k in after if after[k] != before.get(k)),
                  "started": xla_bridge.backends_are_initialized(), "modules": len(list(pkgutil.walk_packages(uavwind.__path__)))}))
"""


@pytest.mark.parametrize("xla_flags", [None, "--xla_cpu_enable_fast_math=false"])
def test_importing_every_module_changes_nothing(xla_flags):
    proc = fresh(IMPORT_EVERYTHING, xla_flags)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    assert seen["xla_flags"] == xla_flags  # unset stays unset
    assert seen["config_changed"] == []  # jax_enable_x64, the cache directory, ...
    assert seen["started"] is False
    assert seen["modules"] > 10


def test_setup_in_a_fresh_process_sets_the_defaults():
    proc = fresh("import json, os, jax, uavwind; s = uavwind.setup(); "
                 "print(json.dumps([s.to_dict(), os.environ['XLA_FLAGS'], len(jax.devices()), jax.config.jax_enable_x64]))")
    assert proc.returncode == 0, proc.stderr
    settings, env_flags, n, x64 = json.loads(proc.stdout)
    assert env_flags == settings["xla_flags"] == f"--xla_force_host_platform_device_count={CORES} --xla_cpu_max_isa=AVX"
    assert settings["host_devices"] == n == CORES and settings["x64"] is True and x64 is True
    assert settings["platform"] == "cpu" and settings["jax"] == jax.__version__


def _assert_names_the_difference(message: str):
    if CORES > 1:
        assert f"with 1 CPU device, not {CORES} (one per core)" in message
    assert "without --xla_cpu_max_isa=AVX" in message
    assert "call uavwind.setup() before using JAX" in message
    assert f"XLA_FLAGS='--xla_force_host_platform_device_count={CORES} --xla_cpu_max_isa=AVX'" in message


def test_jax_started_before_setup_is_refused_by_the_api():
    proc = fresh("import jax; jax.devices()\nimport uavwind\n"
                 "try:\n    uavwind.simulate(%r, {'simulation.duration_s': 4})\n"
                 "except uavwind.SetupError as e:\n    print(e)\n" % NOWIND)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("JAX started before uavwind.setup()")
    _assert_names_the_difference(proc.stdout)


def test_jax_started_before_setup_is_refused_by_the_cli_with_one_line_and_exit_2():
    argv = ["simulate", NOWIND, "--set", "simulation.duration_s=4"]
    proc = fresh(f"import jax; jax.devices(); import sys; from uavwind import cli; sys.exit(cli.main({argv!r}))")
    assert proc.returncode == 2
    assert proc.stdout == "" and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavwind: error: JAX started before uavwind.setup()")
    _assert_names_the_difference(lines[0])


def test_jax_started_first_with_the_same_flags_is_accepted():
    flags = f"--xla_force_host_platform_device_count={CORES} --xla_cpu_max_isa=AVX"
    proc = fresh("import json, jax; jax.devices(); import uavwind; p = uavwind.problem(%r); "
                 "print(json.dumps([uavwind.setup().to_dict(), str(p.model.aircraft.rho_bar.dtype)]))" % NOWIND, flags)
    assert proc.returncode == 0, proc.stderr
    settings, dtype = json.loads(proc.stdout)
    assert settings["xla_flags"] == flags and settings["host_devices"] == CORES and settings["x64"] is True
    assert dtype == "float64"


def test_setup_is_idempotent_and_returns_the_settings_in_force():
    s = uavwind.setup()  # conftest made the first call
    assert uavwind.setup() is s and uavwind.setup(s.host_devices) is s
    assert s.xla_flags == os.environ["XLA_FLAGS"] and "--xla_cpu_max_isa" in s.xla_flags
    assert s.host_devices == len(jax.devices("cpu")) and s.platform == jax.default_backend()
    assert s.x64 is True and jax.config.jax_enable_x64
    assert {"jax": s.jax, "jaxlib": s.jaxlib}.items() <= versions().items()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.x64 = False
    with pytest.raises(uavwind.SetupError, match="already runs with"):
        uavwind.setup(s.host_devices + 1)
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(uavwind.SetupError, match="jax_enable_x64 was turned off"):
            uavwind.setup()
    finally:
        jax.config.update("jax_enable_x64", True)
    assert uavwind.setup() is s


def test_flags_that_xla_flags_names_win_and_a_contradiction_is_refused():
    flags, n = runtime.wanted_flags("--xla_cpu_max_isa=AVX2", None, 4)
    assert flags == "--xla_cpu_max_isa=AVX2 --xla_force_host_platform_device_count=4" and n == 4
    assert runtime.wanted_flags("--xla_force_host_platform_device_count=1", None, 4)[1] == 1
    assert runtime.wanted_flags("", 3, 4)[1] == 3
    with pytest.raises(uavwind.SetupError, match="drop one of them"):
        runtime.wanted_flags("--xla_force_host_platform_device_count=1", 2, 4)
    # What is compared once JAX has started: the device count in force, every other flag by name.
    assert runtime.mismatch(flags, 4, flags, 4, "one per core") == []
    assert runtime.mismatch("", 1, flags, 4, "one per core") == ["with 1 CPU device, not 4 (one per core)",
                                                                 "without --xla_cpu_max_isa=AVX2"]


def test_thread_and_device_flags_do_not_count_as_numerics():
    a = {"xla_flags": "--xla_force_host_platform_device_count=2 --xla_cpu_max_isa=AVX", "x64": True, "platform": "cpu"}
    b = {**a, "xla_flags": "--xla_cpu_max_isa=AVX --xla_force_host_platform_device_count=1 "
                           "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1", "host_devices": 1}
    assert runtime.numerics(a) == runtime.numerics(b) and runtime.numerics_changes(a, b) == []
    assert runtime.numerics_changes({**a, "x64": False}, a) == ["x64 False -> True"]
    assert runtime.numerics_changes({}, a)[0] == "xla_flags not recorded -> '--xla_cpu_max_isa=AVX'"


def test_a_dask_worker_with_other_settings_is_named():
    mine = backends.worker_identity()
    assert mine["runtime"] == uavwind.setup().numerics()
    worker = {**mine, "runtime": {**mine["runtime"], "x64": False}}
    assert backends.identity_changes(worker, mine) == ["runtime.x64: worker False, here True"]


# ---------------------------------------------------------------- resume under other settings

@pytest.fixture(scope="module")
def one_chunk(tmp_path_factory):
    """The FAULT sweep (test_dask's and test_store's program, compiled once per session), no figures."""
    out = tmp_path_factory.mktemp("runtime") / "fault"
    api.sweep(QUICK, FAULT, out=out, progress="quiet", figures=False)
    return out


def test_manifest_records_the_settings_in_force(one_chunk):
    m = manifest(one_chunk)
    assert m["runtime"] == uavwind.setup().to_dict() and "xla_flags" not in m


@pytest.mark.parametrize("entry, value, needle", [
    ("xla_flags", "--xla_force_host_platform_device_count=2 --xla_cpu_max_isa=AVX2", "xla_flags '--xla_cpu_max_isa=AVX2' -> '"),
    ("x64", False, "x64 False -> True"),
])
def test_resume_under_other_numerics_settings_is_refused(one_chunk, tmp_path, capsys, entry, value, needle):
    out = tmp_path / "copy"
    shutil.copytree(one_chunk, out)
    m = manifest(out)
    m["runtime"][entry] = value
    (out / store.MANIFEST).write_text(json.dumps(m))
    assert main(["sweep", str(QUICK), "--out", str(out), "--resume", "--quiet"] + FAULT_SETS) == 2
    err = capsys.readouterr().err
    assert "other runtime settings" in err and needle in err and len(err.strip().splitlines()) == 1
    assert manifest(out) == m  # nothing written


def test_resume_under_other_device_and_thread_flags_is_accepted(one_chunk, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(one_chunk, out)
    m = manifest(out)
    m["runtime"].update(host_devices=1, xla_flags="--xla_force_host_platform_device_count=1 --xla_cpu_max_isa=AVX "
                                                  "--xla_cpu_multi_thread_eigen=false")
    (out / store.MANIFEST).write_text(json.dumps(m))
    ds = api.sweep(QUICK, FAULT, out=out, resume=True, progress="quiet", figures=False)
    assert json.loads(ds.attrs["computed_chunks"]) == []


def test_a_program_loaded_from_the_compilation_cache_records_no_compile_time(tmp_path):
    """Two processes sweep one small grid with one compilation cache: the first compiles
    (its first chunk's extra time is the compile), the second loads the program, and its
    record keeps the first's compile time rather than its own near-zero one."""
    from uavwind.montecarlo import cost

    env = {**os.environ, "UAVWIND_CACHE_DIR": str(tmp_path / "cache")}
    sets = {"sweep.strategies": ["reference"], "sweep.headings_deg": [0.0],
            "sweep.axes.wind.sinusoidal.frequency_rad_per_ft": [1e-3, 2e-2], "sweep.seeds": 1,
            "sweep.values_per_chunk": 1, "simulation.duration_s": 40.0}
    cmd = [sys.executable, "-m", "uavwind", "sweep", str(QUICK), "--quiet", "--no-figures"] + sum((["--set", f"{k}={json.dumps(v)}"] for k, v in sets.items()), [])
    entries = []
    for run in ("cold", "warm"):
        subprocess.run(cmd + ["--out", str(tmp_path / run)], env=env, check=True, capture_output=True, timeout=300)
        record = json.loads((tmp_path / "cache" / cost.RECORD).read_text())
        (entry,) = [e for key, es in record.items() for e in es]
        entries.append(entry)
    cold, warm = entries
    assert cold["compile_s"] > 0.5  # a real compile (some seconds)
    assert warm["compile_s"] == cold["compile_s"] and warm["date"] == cold["date"]


def test_jax_platforms_without_the_cpu_exits_2_with_one_line(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cuda", "UAVWIND_CACHE_DIR": ""}
    r = subprocess.run([sys.executable, "-m", "uavwind", "simulate", str(CONFIGS / "nowind.toml")], env=env,
                       capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "JAX_PLATFORMS='cuda'" in lines[0] and "Traceback" not in r.stderr
