"""Strategies that update faster than the paper's guidance interval: their ``update_hz`` key
and their base class ``Fast``.

A strategy with ``updates_per_interval`` > 1 (``Strategy``) is updated that many times per
``[guidance] update_s``; its rate is its own ``[guidance.NAME] update_hz``, whose period must
be a whole number of RK4 steps and divide the interval (``check``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from uavwind.guidance.base import Strategy
from uavwind.settings import Key, number

READS = ("guidance.update_s", "simulation.dt_s")
SLOWEST_HZ = 10.0  # the gust's timescale: a strategy acting on gusts updates at least this often


def update_hz(name: str, default: float) -> Key:
    """The ``update_hz`` key of strategy ``name``."""
    return number(f"{name}: update rate [Hz]; 1 / update_hz a whole multiple of [simulation] dt_s dividing "
                  f"[guidance] update_s, at least {SLOWEST_HZ:g} Hz", 0, lo_open=True, example=f"{default:g}",
                  default=default)


def _ratios(table) -> tuple[float, float]:
    """(RK4 steps per update, updates per guidance interval), unrounded."""
    period_s = 1.0 / table["update_hz"]
    return period_s / table["simulation.dt_s"], table["guidance.update_s"] / period_s


def _whole(x) -> bool:
    return abs(x - round(x)) <= 1e-9 * max(1.0, abs(x)) and round(x) >= 1


def updates_per_interval(table) -> int:
    """Updates per guidance interval of a checked table (its ``update_hz`` and ``READS``)."""
    return int(round(_ratios(table)[1]))


def check(table) -> list:
    """``[(key, value, allowed)]`` of the ``update_hz`` rules."""
    steps, per = _ratios(table)
    if not (_whole(steps) and _whole(per)):
        return [("update_hz", table["update_hz"],
                 f"a rate whose period 1 / update_hz is a whole multiple of [simulation] dt_s = "
                 f"{table['simulation.dt_s']:g} s and divides [guidance] update_s = {table['guidance.update_s']:g} s "
                 f"(e.g. {1.0 / table['simulation.dt_s']:g} Hz, every step)")]
    if table["update_hz"] < SLOWEST_HZ * (1.0 - 1e-12):
        return [("update_hz", table["update_hz"], f"at least {SLOWEST_HZ:g} Hz: the law acts at the gust's timescale")]
    return []


@dataclass(frozen=True)
class Fast(Strategy):
    """A strategy updated ``update_hz`` times a second: its ``STATIC`` maps ``update_hz`` to
    the field ``per_interval``, which ``configure`` sets to the updates per interval.

    Attributes:
        per_interval: updates per guidance interval.
    """

    per_interval: int = 1

    @property
    def updates_per_interval(self) -> int:
        return self.per_interval

    def configure(self, table, scales):
        return dataclasses.replace(super().configure(table, scales), per_interval=updates_per_interval(table))

    def check(self, table):
        return check(table)
