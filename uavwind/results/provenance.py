"""What a result is tied to: the hash of its resolved config and of the package's sources, and
the comparison of two configs key by key (for the refusal of a resume against another one)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path


def _canonical(value):
    """``value`` with every integer written as a float: ``duration_s = 40`` and ``40.0`` are
    one value (validation keeps integers where integers are required, so nothing merges
    that differs)."""
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_canonical(v) for v in value]
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def config_hash(config_dict: dict) -> str:
    """SHA-256 of the canonical JSON of a resolved config (values, not their spelling)."""
    return hashlib.sha256(json.dumps(_canonical(config_dict), sort_keys=True, separators=(",", ":")).encode()).hexdigest()


# The package, every module of which goes into the code hash: a resume across a change to
# one that decides the numbers would mix two programs' results in one dataset, and a list
# of those modules kept by hand would miss the next one.
PACKAGE_ROOT = Path(__file__).resolve().parent.parent


def code_hash() -> str:
    """SHA-256 of the source of every module of the package (each ``*.py`` under
    ``PACKAGE_ROOT``, by relative path); the runtime settings that can change the numbers
    are recorded and compared on their own (``runtime.numerics``)."""
    h = hashlib.sha256()
    for rel in sorted(f.relative_to(PACKAGE_ROOT).as_posix() for f in PACKAGE_ROOT.rglob("*.py")):
        h.update(rel.encode() + b"\0" + (PACKAGE_ROOT / rel).read_bytes())
    return h.hexdigest()


def differences(a: dict, b: dict, prefix: str = "") -> list[tuple[str, object, object]]:
    """``(dotted key, value in a, value in b)`` of every leaf that differs between two nested
    dicts (``MISSING`` where a side lacks it).  Values compare as numbers: 40 == 40.0."""
    out = []
    for k in sorted(set(a) | set(b)):
        name = f"{prefix}{k}"
        va, vb = a.get(k, MISSING), b.get(k, MISSING)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += differences(va, vb, name + ".")
        elif va != vb:
            out.append((name, va, vb))
    return out


def differing_keys(a: dict, b: dict) -> list[str]:
    """Dotted keys whose values differ between two nested dicts (either side missing counts)."""
    return [name for name, _, _ in differences(a, b)]


MISSING = object()


def config_differences(then: dict, now: dict) -> list[str]:
    """One phrase per key whose resolved value differs: "sweep.seeds: 2 in the directory, 3
    now" (``then`` is the manifest's config, ``now`` this call's; "missing" where a side
    lacks the key)."""
    def show(v):
        return "missing" if v is MISSING else json.dumps(v)

    return [f"{k}: {show(va)} in the directory, {show(vb)} now" for k, va, vb in differences(then, now)]
