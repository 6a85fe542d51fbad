"""The sweep results store: chunked results on disk, a manifest of finished chunks, resume.

A results directory holds ``results.zarr`` (the labelled dataset, zarr chunks = work
chunks) and ``manifest.json``, the store's commit log:

* ``config_hash``: SHA-256 of the resolved config (canonical JSON), and the config itself;
* ``code_hash``, ``versions`` and ``runtime`` (``uavwind.setup()``'s settings in force): a
  resume under others is refused;
* ``chunks``: for every finished work chunk, the SHA-256 of each zarr chunk file it wrote;
* ``outputs``: the figures written beside the dataset (``record_outputs``).

``--overwrite`` deletes only what uavwind wrote: the dataset, the manifest, ``summary.csv``,
``trajectory.npz`` and the files ``outputs`` lists (``contents``).  Anything else in the
directory, or a non-empty directory without a manifest, makes it refuse, naming the files.

``code_hash`` (every module of the package and the XLA flags that can change numbers) and
the package versions are recorded too: a resume across a change of either is refused.

A chunk counts as done only once the manifest lists it.  Each zarr file is written
atomically (zarr's ``LocalStore`` writes to a temporary file and renames it) and the
manifest is replaced atomically after the chunk's files are on disk, so a crash leaves
either a listed, complete chunk or an unlisted one that is recomputed.  ``open_sweep``
masks unlisted chunks, so no reader sees a half-written chunk.  On resume every listed
chunk's files are hashed again; a truncated or altered file makes its chunk unlisted.

The dataset's variables, coordinates and attributes are ``dataset``'s; the store adds only
the zarr chunking (``chunk_encoding``: the zarr chunks are the work chunks).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr
import zarr

from uavwind import runtime
from uavwind.errors import OutputError
from uavwind.results.dataset import chunk_region, sweep_template
from uavwind.results.provenance import code_hash, config_differences, config_hash
from uavwind.results.simulation import SUMMARY_CSV, SWEEP_STORE, TRAJECTORY_NPZ
from uavwind.results.variables import BOUND_VARIABLES, VARIABLES
from uavwind.runtime import versions

MANIFEST = "manifest.json"
FORMAT = 1


# What uavwind writes into a results directory under fixed names (besides the figures,
# which the manifest lists in ``outputs``): the dataset, the manifest and its temporary
# file, the benefit table and the sample flight.
OWN_NAMES = (SWEEP_STORE, MANIFEST, f".{MANIFEST}.tmp", SUMMARY_CSV, TRAJECTORY_NPZ)


# The figures uavwind draws (``plots.sweep_figures``): what a manifest written before the
# ``outputs`` list existed is taken to own in figures/.
_LEGACY_FIGURE = re.compile(r"(benefit(_vs_\w+)?|trajectory)\.(png|pdf)")


def _outputs(path: Path) -> set[str]:
    """The relative paths the manifest of ``path`` lists in ``outputs`` (none if it has no
    readable manifest: then only ``OWN_NAMES`` count as uavwind's; a manifest without the
    list, written before it existed, owns the figures uavwind draws under their names)."""
    try:
        outputs = _read_manifest(path).get("outputs")
    except OutputError:
        return set()
    if outputs is None:
        figures = path / "figures"
        names = [f.name for f in figures.iterdir() if f.is_file()] if figures.is_dir() else []
        return {f"figures/{n}" for n in names if _LEGACY_FIGURE.fullmatch(n)}
    return {o for o in outputs if isinstance(o, str)} if isinstance(outputs, list) else set()


# What zarr (format 2) writes into the dataset's directory: the group's metadata files, and
# one directory per array holding its metadata and chunk files named by block index.
_ZARR_GROUP_FILES = {".zgroup", ".zattrs", ".zmetadata"}
_ZARR_ARRAY_FILES = {".zarray", ".zattrs"}
_ZARR_CHUNK = re.compile(r"\d+(\.\d+)*")


def _zarr_foreign(store: Path, prefix: str) -> list[str]:
    """The relative paths in the dataset directory ``store`` that zarr did not write."""
    foreign = []
    for child in sorted(store.iterdir()):
        rel = prefix + child.name
        if child.is_symlink() or not child.is_dir():
            if child.is_symlink() or child.name not in _ZARR_GROUP_FILES:
                foreign.append(rel)
            continue
        names = {c.name: c for c in child.iterdir()}
        if ".zarray" not in names:
            foreign.append(rel + "/")  # not an array: another sweep's directory, say
            continue
        foreign += [f"{rel}/{n}" + ("/" if c.is_dir() else "") for n, c in sorted(names.items())
                    if c.is_symlink() or not c.is_file() or not (n in _ZARR_ARRAY_FILES or _ZARR_CHUNK.fullmatch(n))]
    return foreign


def contents(path: Path) -> tuple[list[Path], list[str]]:
    """What uavwind wrote in the results directory ``path``, and everything else.

    Returns:
        ``(owned, foreign)``: the entries to delete on overwrite (``OWN_NAMES`` and the
        manifest's ``outputs``, a directory whole when all it holds is uavwind's), and the
        relative paths of every other file or directory ("notes.txt", "figures/mine/",
        "results.zarr/mine.txt": the dataset's directory is uavwind's only where it holds
        nothing but zarr's own files).
    """
    outputs = _outputs(path)

    def walk(directory: Path, prefix: str):
        owned, foreign = [], []
        for child in sorted(directory.iterdir()):
            rel = prefix + child.name
            is_dir = child.is_dir() and not child.is_symlink()
            if not prefix and child.name == SWEEP_STORE and is_dir:
                inside = _zarr_foreign(child, rel + "/")
                owned, foreign = (owned, foreign + inside) if inside else (owned + [child], foreign)
            elif (not prefix and child.name in OWN_NAMES) or rel in outputs:
                owned.append(child)
            elif is_dir and any(o.startswith(rel + "/") for o in outputs):
                sub_owned, sub_foreign = walk(child, rel + "/")
                if sub_foreign:
                    owned, foreign = owned + sub_owned, foreign + sub_foreign
                else:
                    owned.append(child)  # e.g. figures/, holding only uavwind's figures
            else:
                foreign.append(rel + ("/" if is_dir else ""))
        return owned, foreign

    try:
        return walk(path, "")
    except OSError as e:
        raise OutputError(f"{path}: cannot list the directory ({e.strerror or e})") from None


def _refuse_foreign(path: Path, foreign: list[str]) -> None:
    if foreign:
        shown = ", ".join(foreign[:10]) + (f" and {len(foreign) - 10} more" if len(foreign) > 10 else "")
        raise OutputError(
            f"{path}: holds files uavwind did not write ({shown}); --overwrite replaces only its own results. "
            "Move them elsewhere or choose another --out"
        )


def _remove(entries: list[Path]) -> None:
    """Delete ``entries``; the manifest last, so an interrupted deletion leaves a directory
    that still says it is uavwind's."""
    for entry in sorted(entries, key=lambda e: e.name == MANIFEST):
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        elif entry.name != MANIFEST:
            entry.unlink(missing_ok=True)


def _with_outputs(manifest: dict, directory: Path, paths) -> dict:
    # Paths as written (not resolved: figures/ may be a link); none outside the directory.
    rel = {Path(os.path.relpath(p, directory)).as_posix() for p in paths}
    rel = {r for r in rel if not r.startswith("../")}
    return {**manifest, "outputs": sorted(set(manifest.get("outputs", [])) | rel)}


def record_outputs(directory, paths) -> None:
    """Add ``paths`` (files written into the results directory ``directory``, e.g. the
    figures of ``uavwind plot``) to its manifest's ``outputs``, so that ``--overwrite`` may
    replace them.  Nothing is recorded in a directory without a readable manifest, nor in
    one a sweep is writing (``Store.record_outputs`` records a sweep's own)."""
    path = Path(directory)
    try:
        # Under the sweep's lock: a sweep writing the directory rebuilds the manifest at each
        # chunk (and records its figures when it finishes), so a plot drawn meanwhile is not
        # recorded rather than racing it.
        with exclusive(path):
            _write_json_atomic(path / MANIFEST, _with_outputs(_read_manifest(path), path, paths))
    except OutputError:
        return


def _sha256(path: Path, fsync: bool = False) -> str:
    """SHA-256 of a file; with ``fsync``, after forcing it to disk (so the manifest never
    lists data that a power loss could take back)."""
    with open(path, "rb") as f:
        if fsync:
            os.fsync(f.fileno())
        return hashlib.sha256(f.read()).hexdigest()


def _write_json_atomic(path: Path, obj) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)  # the rename itself
    finally:
        os.close(fd)


def _writable(path: Path) -> bool:
    probe = path
    while not probe.exists():
        probe = probe.parent
    return os.access(probe, os.W_OK | os.X_OK)


@dataclass
class Store:
    """An open results directory of one plan.

    Attributes:
        path: the results directory.
        plan: the ``grid.Plan`` it holds.
        done: indices of the chunks listed in the manifest (verified).
        recomputed: indices of chunks that were listed but failed verification.
    """

    path: Path
    plan: object
    done: set = field(default_factory=set)
    recomputed: list = field(default_factory=list)
    _manifest: dict = field(default_factory=dict)

    @property
    def zarr_path(self) -> Path:
        return self.path / SWEEP_STORE

    def chunk_files(self, chunk) -> list[str]:
        """The zarr chunk files (relative to the store) that one work chunk writes."""
        # zarr v2 keys: "<variable>/<block index per dimension, '.'-separated>".
        return [
            f"{name}/" + ".".join(str((chunk.slices[d][0] if d in chunk.slices else 0) // size) for d, size in zip(dims, sizes))
            for name, (dims, sizes) in _layout(self.plan).items()
        ]

    @property
    def previous_wall_time_s(self) -> float:
        """Wall time spent on this directory by earlier, interrupted calls [s]."""
        return float(self._manifest.get("wall_time_s", 0.0))

    def write_chunk(self, chunk, part, wall_time_s: float) -> None:
        """Write one chunk's region, then list it in the manifest (the commit).

        ``wall_time_s``: total wall time spent on this directory so far, every call included.
        """
        try:
            part.to_zarr(self.zarr_path, region=chunk_region(self.plan, chunk), consolidated=False, write_empty_chunks=True)
            files = {f: _sha256(self.zarr_path / f, fsync=True) for f in self.chunk_files(chunk)}
            manifest = {**self._manifest, "chunks": {**self._manifest["chunks"], str(chunk.index): files},
                        "wall_time_s": wall_time_s}
            _write_json_atomic(self.path / MANIFEST, manifest)
            self._manifest = manifest  # only once the commit is on disk
        except OSError as e:
            raise OutputError(
                f"{self.path}: writing chunk {chunk.index} failed ({e.strerror or e}); "
                f"the {len(self._manifest['chunks'])} chunks listed in {MANIFEST} are intact; "
                "free space or fix permissions, then rerun with --resume"
            ) from None
        self.done.add(chunk.index)

    def set_attrs(self, attrs: dict) -> None:
        """Set the dataset's attributes; ``wall_time_s`` also in the manifest (what a resume adds to)."""
        zarr.open_group(str(self.zarr_path), mode="a").attrs.update(attrs)
        if "wall_time_s" in attrs and attrs["wall_time_s"] != self._manifest.get("wall_time_s"):
            manifest = {**self._manifest, "wall_time_s": attrs["wall_time_s"]}
            _write_json_atomic(self.path / MANIFEST, manifest)
            self._manifest = manifest

    def write_summary(self, table) -> None:
        """``summary.csv``: ``table`` (a pandas DataFrame, ``metrics.summary_table``)."""
        table.to_csv(self.path / SUMMARY_CSV, index=False)

    def write_sample_trajectory(self, arrays: dict, meta: dict) -> None:
        """``trajectory.npz``: the sample flight's per-sample ``arrays`` and its grid point ``meta``."""
        np.savez_compressed(self.path / TRAJECTORY_NPZ, meta=np.array(json.dumps(meta)), **arrays)

    def record_outputs(self, paths) -> None:
        """List ``paths`` (the figures this sweep drew) in the manifest's ``outputs``."""
        manifest = _with_outputs(self._manifest, self.path, paths)
        _write_json_atomic(self.path / MANIFEST, manifest)
        self._manifest = manifest

    def load_done(self, template) -> None:
        """Copy the finished chunks' values from disk into ``template`` (in place)."""

        if not self.done:
            return
        try:
            with xr.open_zarr(self.zarr_path, consolidated=False) as ds:
                for chunk in self.plan.chunks:
                    if chunk.index in self.done:
                        region = chunk_region(self.plan, chunk)
                        for name in template.data_vars:
                            sel = {d: region[d] for d in template[name].dims if d in region}
                            template[name][sel] = ds[name][sel].values
        except OSError as e:
            raise OutputError(f"{self.path}: cannot read the finished chunks ({e.strerror or e})") from None


def chunk_encoding(plan, ds) -> dict:
    """The zarr encoding of a plan's dataset ``ds``: one zarr chunk per work chunk."""
    block = dict(zip(plan.dims, plan.chunk_shape(plan.chunks[0])))
    return {name: {"chunks": tuple(block.get(d, ds.sizes[d]) for d in ds[name].dims)} for name in plan.variables}


def _layout(plan) -> dict:
    """name -> (dims, chunk sizes) of the store's variables."""
    template = sweep_template(plan)
    enc = chunk_encoding(plan, template)
    return {name: (template[name].dims, enc[name]["chunks"]) for name in enc}


def prepare(out, plan, *, overwrite: bool = False, resume: bool = False) -> Path:
    """Check that ``out`` can take this plan's results, before anything is simulated.

    Raises ``OutputError`` for an existing directory without ``overwrite``/``resume``, a
    non-empty directory without a manifest, ``overwrite`` of a directory holding files
    uavwind did not write (naming them), ``resume`` of a directory that holds no sweep, an
    unwritable one, or (``resume``) a manifest of another config, naming each differing key
    with both values.
    """
    path = Path(out)
    if overwrite and resume:
        raise OutputError("--overwrite and --resume: choose one (overwrite discards the finished chunks)")
    # Not inside another sweep's directory: its --overwrite would delete this one.
    for parent in path.absolute().parents:
        if (parent / MANIFEST).is_file():
            raise OutputError(f"{path}: is inside {parent}, the results directory of another sweep; "
                              "choose an --out outside it")
    if resume and not path.exists():
        raise OutputError(f"{path}: --resume, but there is no such directory; check the path, or drop --resume to start a sweep")
    if path.exists():
        if not path.is_dir():
            raise OutputError(f"{path}: exists and is not a directory")
        has_manifest = (path / MANIFEST).exists()
        try:
            empty = not any(path.iterdir())
        except OSError as e:
            raise OutputError(f"{path}: cannot list the directory ({e.strerror or e})") from None
        if resume and not has_manifest:
            what = ("there is no manifest.json, so no chunk can be verified (written before uavwind had manifests)"
                    if (path / SWEEP_STORE).exists() else "it holds no sweep (no manifest.json)")
            raise OutputError(f"{path}: --resume, but {what}; choose another --out, or empty it and drop --resume")
        if not empty and not has_manifest:
            raise OutputError(
                f"{path}: exists, is not empty and is not a uavwind results directory (no manifest.json); "
                "refusing to write into it: choose another --out"
            )
        if has_manifest and not (overwrite or resume):
            raise OutputError(f"{path}: output directory exists; pass --overwrite to replace it or --resume to finish it")
        if overwrite:
            _refuse_foreign(path, contents(path)[1])
        if resume:
            manifest = _read_manifest(path)
            mine = plan.config.to_dict()
            changed = config_differences(manifest.get("config", {}), mine)  # values, not their spelling
            if changed:
                raise OutputError(
                    f"{path}: --resume with a different config ({'; '.join(changed)}). "
                    "Resume with the original config, or pass --overwrite to start again"
                )
            then, now = manifest.get("versions", {}), versions()
            changed = [f"{k} {then.get(k)} -> {now.get(k)}" for k in sorted(set(then) | set(now)) if then.get(k) != now.get(k)]
            if changed:
                raise OutputError(
                    f"{path}: --resume with other package versions ({', '.join(changed)}); its finished chunks "
                    "would mix with new ones. Resume with the versions that started it, or pass --overwrite"
                )
            if manifest.get("code_hash") != code_hash():
                raise OutputError(
                    f"{path}: --resume with a changed simulation code (uavwind {manifest.get('versions', {}).get('uavwind')} "
                    "with other sources of the modules that decide the numbers); its finished chunks would mix with "
                    "new ones. Resume with the code that started it, or pass --overwrite to start again"
                )
            changed = runtime.numerics_changes(manifest.get("runtime", {}), runtime.setup().to_dict())
            if changed:
                raise OutputError(
                    f"{path}: --resume under other runtime settings ({'; '.join(changed)}); its finished chunks would "
                    "mix with new ones. Resume under the settings that started it (XLA_FLAGS), or pass --overwrite"
                )
    if not _writable(path) or (path.exists() and not os.access(path, os.W_OK | os.X_OK)):
        raise OutputError(f"{path}: not writable")
    return path


@contextlib.contextmanager
def exclusive(path: Path):
    """Hold an exclusive lock on the results directory ``path`` (created if missing) while
    a sweep writes it, so that two sweeps never write one directory at once."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDONLY)
    except OSError as e:
        raise OutputError(f"{path}: cannot create or open the results directory ({e.strerror or e})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(f"{path}: another uavwind sweep is writing this directory; wait for it or use another --out") from None
        yield path
    finally:
        os.close(fd)  # releases the lock


def _read_manifest(path: Path) -> dict:
    try:
        manifest = json.loads((path / MANIFEST).read_text())
    except (OSError, ValueError) as e:
        raise OutputError(f"{path / MANIFEST}: unreadable manifest ({e}); pass --overwrite to start again") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or not isinstance(manifest.get("chunks"), dict):
        raise OutputError(f"{path / MANIFEST}: not a uavwind manifest of format {FORMAT}; pass --overwrite to start again")
    return manifest


def open_store(path: Path, plan, template, *, resume: bool) -> Store:
    """Create the results directory (or reopen it with ``resume``) for ``plan``.

    A fresh directory gets an empty manifest and then the empty dataset (``template``: its
    metadata and fill values); what uavwind wrote there before is deleted first, after
    checking that nothing else is there (``contents``).  A resumed one keeps the chunks
    whose files still hash as the manifest says; the others are dropped from the manifest,
    to be recomputed.  A resume of a directory without a finished chunk starts it afresh
    (an interruption before the first commit may have left the dataset half-written).
    """
    store = Store(path, plan)
    manifest = _read_manifest(path) if resume and (path / MANIFEST).exists() else None
    if manifest is not None and manifest["chunks"] and store.zarr_path.exists():
        valid = {}
        for chunk in plan.chunks:
            files = manifest["chunks"].get(str(chunk.index))
            if files is None:
                continue
            expected = set(store.chunk_files(chunk))
            if set(files) == expected and not _damaged_files(path, chunk.index, files):
                valid[str(chunk.index)] = files
            else:
                store.recomputed.append(chunk.index)
        manifest["chunks"] = valid
        store._manifest = manifest
        store.done = {int(i) for i in valid}
        try:
            _write_json_atomic(path / MANIFEST, manifest)
        except OSError as e:
            raise OutputError(f"{path}: cannot update {MANIFEST} ({e.strerror or e})") from None
        return store
    # Checked again under the sweep's lock, and all of it before anything is deleted.
    owned, foreign = contents(path)
    if not resume:
        _refuse_foreign(path, foreign)
    try:
        # Empty the directory, not replace it: the sweep's lock (``exclusive``) is on it.
        # The new manifest replaces the old one (never a moment without one), then the dataset.
        cfg = plan.config.to_dict()
        store._manifest = {"format": FORMAT, "config_hash": config_hash(cfg), "config": cfg,
                           "code_hash": code_hash(), "runtime": runtime.setup().to_dict(), "versions": versions(),
                           "layout": [{d: list(sl) for d, sl in c.slices.items()} for c in plan.chunks],
                           "chunks": {}}
        # The new manifest (no finished chunk; the old figures still listed) before anything
        # is deleted: an interruption never leaves an old manifest over a half-deleted dataset.
        _write_json_atomic(path / MANIFEST, {**store._manifest, "outputs": sorted(_outputs(path))})
        _remove(owned)
        _write_json_atomic(path / MANIFEST, store._manifest)
        template.to_zarr(store.zarr_path, mode="w", encoding=chunk_encoding(plan, template),
                         consolidated=False, zarr_format=2, write_empty_chunks=True)
    except OSError as e:
        raise OutputError(f"{path}: cannot create the results directory ({e.strerror or e})") from None
    return store


def read_manifest(directory) -> dict | None:
    """The manifest of a results directory, or ``None`` if it has none (written before
    uavwind had manifests)."""
    path = Path(directory)
    return _read_manifest(path) if (path / MANIFEST).exists() else None


FILLS = {name: v.fill for name, v in {**VARIABLES, **BOUND_VARIABLES}.items()}


def mask_unfinished(ds, manifest: dict | None):
    """``ds`` with the chunks ``manifest`` does not list set to missing values.

    Read the manifest *before* the data: a chunk listed then is complete on disk and never
    rewritten, whatever a running sweep does meanwhile.  Adds ``attrs["finished_chunks"]``
    and ``attrs["complete"]``; without a manifest ``ds`` is returned unchanged.
    """
    if manifest is None:
        return ds
    listed = {int(i) for i in manifest["chunks"]}
    layout = manifest["layout"]
    for i, slices in enumerate(layout):
        if i in listed:
            continue
        region = {d: slice(*sl) for d, sl in slices.items()}
        for name, var in ds.data_vars.items():
            ds[name][{d: r for d, r in region.items() if d in var.dims}] = FILLS.get(name, np.nan)  # a strategy's output: float
    ds.attrs["finished_chunks"] = len(listed)
    ds.attrs["complete"] = int(len(listed) == len(layout))
    return ds


def intact_chunks(directory, manifest: dict) -> set[int]:
    """The chunks ``manifest`` lists whose files all match their checksums (what a resume
    of ``directory`` keeps; the others it computes again)."""
    return {int(i) for i, files in manifest["chunks"].items() if not _damaged_files(Path(directory), i, files)}


def _damaged_files(directory: Path, index, files: dict) -> list[str]:
    """The files of chunk ``index`` (``{file: sha256}`` as its manifest lists them) that are
    missing or differ from their checksum."""
    zarr_path = Path(directory) / SWEEP_STORE
    try:
        return [f for f, h in files.items() if not (zarr_path / f).is_file() or _sha256(zarr_path / f) != h]
    except OSError as e:
        raise OutputError(f"{directory}: cannot read chunk {index} to verify it ({e.strerror or e})") from None


def open_sweep(directory):
    """The sweep dataset of a results directory (loaded into memory), with its attributes.

    Chunks that the manifest does not list as finished (an interrupted sweep) read as
    missing values; ``attrs["complete"]`` says whether every chunk is there.
    """

    path = Path(directory) / SWEEP_STORE
    if not Path(directory).is_dir():
        raise FileNotFoundError(f"{directory}: no such directory")
    if not path.exists():
        raise FileNotFoundError(f"{directory}: no {SWEEP_STORE}; is this a uavwind sweep results directory?")
    manifest = read_manifest(directory)  # first: see mask_unfinished
    if manifest is not None:  # a damaged chunk is named, not left to the decompressor's error
        damaged = {int(i): bad for i, files in manifest["chunks"].items() if (bad := _damaged_files(directory, i, files))}
        if damaged:
            shown = "; ".join(f"chunk {i} ({', '.join(f'{SWEEP_STORE}/{f}' for f in bad[:3])})" for i, bad in sorted(damaged.items()))
            raise OutputError(f"{directory}: damaged or truncated files fail their checksum: {shown}; "
                              "`uavwind sweep CONFIG --out DIR --resume` recomputes those chunks")
    with xr.open_zarr(path, consolidated=False) as ds:
        return mask_unfinished(ds.load(), manifest)
