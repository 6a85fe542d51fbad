"""Guidance: the projected power, its closed-form derivatives, the one-step problem and the strategies."""

from .base import (
    STRATEGIES,
    GuidanceContext,
    GuidanceEvents,
    GuidanceParams,
    Stateless,
    Strategy,
    build,
    get,
    option_keys,
    register,
)
from . import strategies  # noqa: E402,F401  (registers the strategies)
from . import horizon  # noqa: E402,F401  (registers the planners)
from .problem import DECISIONS, OneStepProblem  # noqa: E402
from .projected_power import LevelWind, projected_power  # noqa: E402
from .second_order import SecondOrder, derivatives  # noqa: E402

__all__ = [
    "DECISIONS",
    "STRATEGIES",
    "GuidanceContext",
    "GuidanceEvents",
    "GuidanceParams",
    "LevelWind",
    "OneStepProblem",
    "SecondOrder",
    "Stateless",
    "Strategy",
    "build",
    "derivatives",
    "get",
    "option_keys",
    "projected_power",
    "register",
]
