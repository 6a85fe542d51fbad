"""Config files: TOML read with ``extends`` resolved (tables merge key by key), the bundled
configs, and ``--set section.key=value`` parsed."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any, Mapping
from uavwind.config.schema import schema
from uavwind.errors import ConfigError

# The bundled configs (a link to the top-level configs/ folder, packaged with the wheel).
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def _merge(base: dict, child: dict, section: str = "") -> dict:
    out = copy.deepcopy(base)
    sch = schema()
    for k, v in child.items():
        spec = sch.get(section, {}).get(k)
        if isinstance(v, dict) and isinstance(out.get(k), dict) and not (spec is not None and spec.table):
            out[k] = _merge(out[k], v, f"{section}.{k}" if section else k)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _flatten_sections(raw: Mapping[str, Any], source: str) -> dict[str, dict]:
    """TOML tables -> {"section" or "section.sub": {key: value}}."""
    out: dict[str, dict] = {}
    sch = schema()

    def walk(prefix, table):
        for k, v in table.items():
            name = f"{prefix}.{k}" if prefix else k
            spec = sch.get(prefix, {}).get(k)
            if isinstance(v, dict) and not (spec is not None and spec.table):
                walk(name, v)
            else:
                if not prefix:
                    raise ConfigError(f"{source}: top-level key {k!r} is not allowed; only 'extends' and sections are")
                out.setdefault(prefix, {})[k] = v

    walk("", raw)
    return out


def _read(path: Path, seen: tuple = ()) -> dict:
    if path in seen:
        raise ConfigError(f"{path}: 'extends' forms a cycle: {' -> '.join(map(str, seen + (path,)))}")
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a config file (a TOML file)") from None
    except OSError as e:  # unreadable: permissions, a device, ...
        raise ConfigError(f"{path}: cannot read the config file ({e.strerror or e})") from None
    except UnicodeDecodeError:  # tomllib decodes the bytes itself
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return _resolve_extends(raw, path.parent, str(path), seen + (path,))


def _resolve_extends(raw: dict, base_dir: Path, source: str, seen: tuple = ()) -> dict:
    raw = dict(raw)
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    if not isinstance(parent, str):
        raise ConfigError(f"{source}: extends = {parent!r}: must be a file name (a string)")
    candidates = [base_dir / parent, CONFIG_DIR / parent]
    path = next((c for c in candidates if c.exists()), candidates[0])
    return _merge(_read(path.resolve(), seen), raw)


def section_origin(path: "str | Path", section: str) -> Path | None:
    """The file of ``path``'s ``extends`` chain whose ``[section]`` table the config uses:
    ``path`` itself if it has one, else the nearest file it extends that has one (its
    parents' keys fill in what a file leaves out); ``None`` if no file has it.  For a
    config that ``load`` accepted."""
    path = Path(path).resolve()
    for _ in range(100):  # load refuses cycles; this bound only guards the loop
        raw = _read_raw(path)
        if section in raw:
            return path
        parent = raw.get("extends")
        if not isinstance(parent, str):
            return None
        candidates = [path.parent / parent, CONFIG_DIR / parent]
        path = next((c for c in candidates if c.exists()), candidates[0]).resolve()
    return None


def _read_raw(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError):
        return {}


class Overrides(dict):
    """``{"section.key": value}`` with the way each was written (``labels``: dotted key ->
    ``"--set simulation.dt_s=0.03"``), so that a message about one quotes what the user wrote."""

    def __init__(self, pairs=(), labels: Mapping[str, str] | None = None):
        super().__init__(pairs)
        self.labels = dict(labels or {})


def parse_assignments(texts) -> Overrides:
    """The ``--set`` options of a command line (``parse_assignment`` each; a later one wins)."""
    out = Overrides()
    for text in texts or ():
        key, value = parse_assignment(text)
        out[key] = value
        out.labels[key] = f"--set {text.strip()}"
    return out


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"section.key=value"`` -> ``("section.key", value)``; the value is read as TOML,
    and as a bare string where it is not valid TOML (``strategy=exact``)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: must be section.key=value")
    key, _, value = text.partition("=")
    key, value = key.strip(), value.strip()
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    return key, parsed
