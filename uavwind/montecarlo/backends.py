"""Where a sweep's chunks run: in this process (``local``) or on a Dask cluster (``dask``).

A backend is a context manager ``backend(*, devices, **options)``; entering it makes the
backend ready (for Dask: connects to the scheduler or starts a ``LocalCluster``, before any
results directory is touched) and gives a function ``run(plan, chunks) -> iterator of
(chunk, arrays)`` that yields every given chunk once, in any order.  Adding a backend is
registering one in ``BACKENDS``.  A chunk is a pure function of (resolved config, chunk index)
(``compute_chunk``) and its random keys come from (base seed, seed index) alone, so every
backend and chunking gives bit-identical numbers.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os

from uavwind import config as config_mod
from uavwind.errors import ConfigError, OptionError
from uavwind.registry import Registry
from uavwind.results.provenance import code_hash, config_hash, differing_keys
from uavwind.runtime import setup, versions
from uavwind.montecarlo import executor
from uavwind.montecarlo.grid import plan


class ChunkFailed(RuntimeError):
    """A chunk could not be computed (worker errors, lost cluster): exit status 1.  The
    chunks already listed in the results directory are kept; ``--resume`` continues."""


@contextlib.contextmanager
def local(*, devices: int | None = None):
    """Run the chunks one after another in this process, each split over the CPU devices."""

    def run(plan, chunks):
        for chunk in chunks:
            yield chunk, executor.run_chunk(plan, chunk, devices)

    yield run


@functools.lru_cache(maxsize=4)
def _plan(config_json: str):
    return plan(config_mod.load(json.loads(config_json)))


def worker_identity() -> dict:
    """What must agree between the client and every worker for bit-identical numbers: the
    simulation code, the package versions and the runtime settings that can change numbers
    (``runtime.numerics``; device and thread counts do not count)."""

    return {"code_hash": code_hash(), "versions": versions(), "runtime": setup().numerics()}


def identity_changes(worker: dict, mine: dict) -> list[str]:
    """What differs between a worker's ``worker_identity()`` and this process's, one phrase
    each: "runtime.x64: worker False, here True"."""

    def at(d, dotted):
        for k in dotted.split("."):
            d = d.get(k) if isinstance(d, dict) else None
        return d

    return [f"{k}: worker {at(worker, k)!r}, here {at(mine, k)!r}" for k in differing_keys(worker, mine)]


def compute_chunk(config_json: str, index: int, devices: int | None = None) -> tuple[dict, dict]:
    """The arrays of chunk ``index`` of the sweep of a resolved config (a Dask task).

    Args:
        config_json: the resolved config as JSON (``Config.to_dict``).
        index: the chunk index in ``plan.chunks``.
        devices: at most this many CPU devices of the worker.

    Returns:
        ``({variable: array shaped like the chunk's block}, worker_identity())``.
    """

    setup()  # the worker's own settings: its XLA_FLAGS (WORKER_ENV: one device, one thread)
    p = _plan(config_json)
    return executor.run_chunk(p, p.chunks[index], devices), worker_identity()


# A worker is one process with one thread and one XLA host device, so N workers on N cores
# do not oversubscribe them; FMA stays off as in this process (see uavwind/runtime.py).  Set
# before the worker's Python starts, so ``setup()`` in the worker finds them in force.
WORKER_ENV = {
    "XLA_FLAGS": "--xla_force_host_platform_device_count=1 --xla_cpu_max_isa=AVX "
                 "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}
CONNECT_TIMEOUT_S = 30.0


def local_cluster(n_workers: int | None = None):
    """A Dask ``LocalCluster`` of single-threaded worker processes (spawned), one per core."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.worker.multiprocessing-method": "spawn"}):
        return LocalCluster(
            n_workers=n_workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            env=WORKER_ENV,
            dashboard_address=None,
            host="127.0.0.1",
        )


def import_distributed():
    """The ``distributed`` module, or a clear error naming the extra to install."""
    try:
        import distributed
    except ImportError:
        raise ConfigError("--backend dask needs Dask distributed: pip install 'uavwind[distributed]'") from None
    return distributed


@contextlib.contextmanager
def dask(*, devices: int | None = None, scheduler: str | None = None, workers: int | None = None):
    """Run the chunks as tasks on a Dask cluster; ``run`` yields them as they finish.

    Args:
        scheduler: address of a running scheduler (``tcp://host:8786``); ``None`` starts a
            ``LocalCluster`` of ``workers`` single-threaded workers (default one per core).
        devices: XLA devices per worker to split a chunk over (default: all the worker has).

    A worker that dies mid-chunk has its task rescheduled by the scheduler (Dask's
    ``distributed.scheduler.allowed-failures`` times).  Results go back to this process,
    which alone writes the store, so workers need no shared filesystem.  A worker whose
    simulation code, package versions or numerics settings differ from this process's is
    refused.
    """
    distributed = import_distributed()
    cluster = None
    try:
        if scheduler is None:
            cluster = local_cluster(workers)
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as e:
                raise ConfigError(f"--scheduler {scheduler}: cannot connect ({e})") from None
        with client:
            yield functools.partial(_run_on, client, distributed, devices=devices)
    finally:
        if cluster is not None:
            cluster.close()


def _run_on(client, distributed, plan, chunks, devices=None):
    config = plan.config.to_dict()
    config_json, tag = json.dumps(config), config_hash(config)[:12]
    mine = worker_identity()
    futures = {}
    for chunk in chunks:
        fut = client.submit(compute_chunk, config_json, chunk.index, devices, key=f"uavwind-chunk-{chunk.index}-{tag}",
                            pure=False)
        futures[fut.key] = (fut, chunk)
    for fut in distributed.as_completed([f for f, _ in futures.values()]):
        chunk = futures[fut.key][1]
        try:
            arrays, identity = fut.result()
        except Exception as e:  # KilledWorker, a worker-side error, a lost scheduler
            raise ChunkFailed(
                f"chunk {chunk.index} failed on the cluster ({type(e).__name__}: {e}); the chunks already "
                "written are kept, rerun with --resume"
            ) from e
        if identity != mine:
            raise ConfigError(
                f"a Dask worker runs other code or settings than this process ({'; '.join(identity_changes(identity, mine))});"
                " its numbers would not match: install the same uavwind and JAX on every worker and start it with the "
                "same XLA_FLAGS"
            )
        fut.release()
        yield chunk, arrays


BACKENDS = Registry("backend")
BACKENDS.register("local", local)
BACKENDS.register("dask", dask)


def get(name: str):
    """The backend context manager called ``name``."""
    if name not in BACKENDS:
        raise OptionError("backend", name, "one of " + ", ".join(map(repr, BACKENDS.names())))
    return BACKENDS.get(name)
