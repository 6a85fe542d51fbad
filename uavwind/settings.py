"""Config keys: what a setting accepts, its default and its documentation.

The building blocks of every config table (``config.CORE`` and the tables that wind models,
sensor models and strategies declare).  A module of its own so that components can declare
their keys without importing ``config``, which looks the components up.  ``Output``
declares a per-trajectory result of a component in the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

_REQUIRED = object()


class Output(NamedTuple):
    """A per-trajectory output a component declares (a strategy, a sensor model), computed
    from its final state.

    Attributes:
        units: CF units of the values ("1" for numbers and counts).
        long_name: what the values are.
        take: ``(params, state) -> scalar``: the value of one flight (normalized), from the
            component's normalized parameters and its state after the flight.
        dimensional: ``(scales, value) -> value`` in ``units`` (``model.normalization.Scales``;
            None: ``take`` is in ``units`` already).
    """

    units: str
    long_name: str
    take: Callable[[Any, Any], Any]
    dimensional: Callable[[Any, Any], Any] | None = None


@dataclass(frozen=True)
class Key:
    """One config key.

    Attributes:
        check: returns ``None`` for an allowed value, else the text of what is allowed.
        doc: one line for the configuration reference (docs/configuration.md).
        example: the value shown in that table.
        table: the value may be a TOML table (not a sub-section).
        default: the value a config that omits the key gets; keys without one are required.
        dim: the result dimension's name when the key is a sweep axis (default: the dotted key).
    """

    check: Callable[[Any], str | None]
    doc: str
    example: str = ""
    table: bool = False
    default: Any = _REQUIRED
    dim: str | None = None

    @property
    def required(self) -> bool:
        return self.default is _REQUIRED


def is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def number(doc, lo=None, hi=None, lo_open=False, hi_open=False, example="", **options):
    def check(v):
        allowed = "a number"
        if lo is not None:
            allowed += f" {'>' if lo_open else '>='} {lo}"
        if hi is not None:
            allowed += f"{',' if lo is not None else ''} {'<' if hi_open else '<='} {hi}"
        if not is_number(v) or not math.isfinite(v):
            return allowed
        if lo is not None and (v < lo or (lo_open and v == lo)):
            return allowed
        if hi is not None and (v > hi or (hi_open and v == hi)):
            return allowed
        return None

    return Key(check, doc, example, **options)


# The PRNG's range: a base seed is a signed 64-bit integer (``jax.random.key``), a
# realization's index an unsigned 32-bit one (``jax.random.fold_in``).
SEED_MAX = 2**63 - 1
SEED_INDEX_MAX = 2**32 - 1


def integer(doc, lo=None, example="", hi=None, **options):
    def check(v):
        if not isinstance(v, int) or isinstance(v, bool) or (lo is not None and v < lo) or (hi is not None and v > hi):
            return "an integer" + (f" >= {lo}" if lo is not None else "") + (f", <= {hi}" if hi is not None else "")
        return None

    return Key(check, doc, example, **options)


def boolean(doc, example="", **options):
    def check(v):
        return None if isinstance(v, bool) else "true or false"

    return Key(check, doc, example, **options)


def choice(doc, names: Callable[[], list[str]], example="", **options):
    """One of ``names()`` (a function, so that components registered later are allowed)."""

    def check(v):
        opts = names()
        if v not in opts:
            return "one of " + ", ".join(repr(o) for o in opts)
        return None

    return Key(check, doc, example, **options)


def vector(doc, n, example="", **options):
    def check(v):
        if not isinstance(v, list) or len(v) != n or not all(is_number(x) and math.isfinite(x) for x in v):
            return f"a list of {n} numbers"
        return None

    return Key(check, doc, example, **options)


def integers(doc, lo=1, example="", **options):
    """A non-empty list of integers >= ``lo``."""

    def check(v):
        ok = isinstance(v, list) and v and all(isinstance(x, int) and not isinstance(x, bool) and x >= lo for x in v)
        return None if ok else f"a non-empty list of integers >= {lo}"

    return Key(check, doc, example, **options)


def matrix(doc, n, example="", **options):
    def check(v):
        ok = isinstance(v, list) and len(v) == n
        ok = ok and all(isinstance(r, list) and len(r) == n and all(is_number(x) and math.isfinite(x) for x in r) for r in v)
        return None if ok else f"a {n}x{n} list of lists of numbers"

    return Key(check, doc, example, **options)


def names(doc, options: Callable[[], list[str]], example="", **settings):
    """One of ``options()``, or a non-empty list of distinct ones (a combination, e.g. wind
    fields summed)."""

    def check(v):
        opts = options()
        listed = v if isinstance(v, list) else [v]
        ok = listed and all(isinstance(x, str) and x in opts for x in listed) and len(set(listed)) == len(listed)
        return None if ok else "one of " + ", ".join(repr(o) for o in opts) + ", or a non-empty list of distinct ones"

    return Key(check, doc, example, **settings)


def number_or(word: str, doc, lo=None, lo_open=False, example="", **settings):
    """A number (``>= lo``, or ``> lo`` with ``lo_open``), or the string ``word``: a setting
    whose default is derived from others (``"standard"``: from a table of a standard)."""
    numeric = number(doc, lo, lo_open=lo_open).check

    def check(v):
        if v == word:
            return None
        bad = numeric(v)
        return None if bad is None else f'{bad}, or "{word}"'

    return Key(check, doc, example, **settings)
