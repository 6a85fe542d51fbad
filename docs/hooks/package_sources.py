"""The package's public modules, read from its sources (nothing is imported): what the API
reference documents (``generate.py``) and what the build checks it for (``check_reference.py``)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "uavwind"


def public_modules():
    """``(dotted name, source path)`` of every module without a leading underscore in its name
    (a package by its ``__init__.py``), in path order."""
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if not any(p.startswith("_") for p in parts):
            yield ".".join(parts), path
