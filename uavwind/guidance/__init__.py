"""Guidance: the projected power, its closed-form derivatives, the one-step problem and the strategies."""

from uavwind.guidance.base import (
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
from uavwind.guidance import strategies  # noqa: F401,I001  (registers the strategies)
from uavwind.guidance import horizon  # noqa: F401  (registers the planners)
from uavwind.guidance.problem import DECISIONS, OneStepProblem
from uavwind.guidance.projected_power import LevelWind, projected_power
from uavwind.guidance.second_order import SecondOrder, derivatives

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
