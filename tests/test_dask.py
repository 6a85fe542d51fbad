"""The Dask backend on loopback: bit-identical to the local backend, and survives a worker kill.

Needs the ``distributed`` extra (installed in CI: ``pip install -e '.[test,distributed]'``).
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from conftest import CONFIGS  # noqa: E402
from helpers import FAULT, assert_identical  # noqa: E402

from uavwind import api
from uavwind.montecarlo import backends

QUICK = CONFIGS / "quick.toml"


@pytest.fixture(scope="module")
def quick_local():
    """The FAULT grid (2 strategies x 4 frequencies x 2 seeds x 12 headings, 200 s), local, in
    chunks of 1 frequency (test_store's flown reference: its program is compiled already)."""
    return api.sweep(QUICK, FAULT, progress="quiet")


# The Dask sweeps below, in chunks of 2 frequencies: the workers of the first compile their
# program, those of the second load it from the persistent compilation cache.
IN_PAIRS = {**FAULT, "sweep.values_per_chunk": 2}


@pytest.fixture(scope="module")
def cluster():
    """A 2-worker LocalCluster built as the backend builds its own."""
    with backends.local_cluster(2) as c:
        yield c


def test_local_cluster_matches_local_backend_bit_for_bit_in_other_chunks(quick_local, tmp_path):
    # The backend's own LocalCluster (no scheduler address), 2 workers, results on disk, and
    # chunks of 2 frequencies against the local sweep's 1 (one sweep for both claims: each
    # Dask sweep starts fresh worker processes, the suite's most expensive step).
    ds = api.sweep(QUICK, IN_PAIRS, backend="dask", workers=2, out=tmp_path / "dask", progress="quiet", figures=False)
    assert ds.attrs["backend"] == "dask" and ds.attrs["chunks"] == 2  # 4 frequencies in blocks of 2
    assert quick_local.attrs["chunks"] == 4
    assert_identical(ds, quick_local)
    from uavwind import open_sweep

    assert_identical(open_sweep(tmp_path / "dask"), quick_local)


def test_workers_have_one_device_and_no_fma(cluster):
    def devices_and_flags():
        import jax

        return len(jax.devices()), os.environ.get("XLA_FLAGS", "")

    with distributed.Client(cluster) as client:
        seen = client.run(devices_and_flags)
    assert len(seen) == 2
    for n, flags in seen.values():
        assert n == 1 and "--xla_cpu_max_isa=AVX" in flags


def test_worker_killed_mid_chunk_is_retried(cluster, quick_local):
    expected = quick_local
    client = distributed.Client(cluster)
    pids = client.run(os.getpid)
    killed = {}

    def kill_a_busy_worker():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            for addr, keys in client.processing().items():
                if any(str(k).startswith("uavwind-chunk") for k in keys) and addr in pids:
                    time.sleep(0.3)  # let it get into the chunk
                    os.kill(pids[addr], signal.SIGKILL)
                    killed[addr] = list(keys)
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    try:
        ds = api.sweep(QUICK, IN_PAIRS, backend="dask", scheduler=cluster.scheduler_address, progress="quiet")
    finally:
        killer.join()
        client.close()
    assert killed, "no worker was killed: the test needs a kill while a chunk runs"
    assert_identical(ds, expected)
    assert np.isfinite(ds["mean_power"]).all()


def test_unreachable_scheduler_is_refused_before_old_results_are_replaced(monkeypatch, tmp_path, capsys):
    from uavwind.cli import main

    out = tmp_path / "old"
    out.mkdir()
    (out / "manifest.json").write_text("{}")  # stands for an earlier results directory
    monkeypatch.setattr(backends, "CONNECT_TIMEOUT_S", 2.0)
    rc = main(["sweep", str(QUICK), "--out", str(out), "--overwrite", "--quiet", "--backend", "dask",
               "--scheduler", "tcp://127.0.0.1:1"])
    assert rc == 2 and "cannot connect" in capsys.readouterr().err
    assert (out / "manifest.json").read_text() == "{}"
