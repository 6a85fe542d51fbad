"""Guidance: the projected power, its closed-form derivatives, the one-step problem and the strategies."""

from uavwind.guidance.base import (
    STRATEGIES,
    GuidanceContext,
    GuidanceEvents,
    GuidanceParams,
    Output,
    Stateless,
    Strategy,
    get,
    register,
)
from uavwind.guidance import strategies  # noqa: F401,I001  (registers the strategies)
from uavwind.guidance import horizon  # noqa: F401  (registers the planners)
from uavwind.guidance import gust_soaring  # noqa: F401  (registers the gust-soaring feedback)
from uavwind.guidance import dynamic_soaring  # noqa: F401  (registers the loop follower)
from uavwind.guidance.problem import DECISIONS, OneStepProblem
from uavwind.guidance.projected_power import LevelWind, projected_power
from uavwind.guidance.second_order import SecondOrder, derivatives

__all__ = [
    "DECISIONS",
    "STRATEGIES",
    "GuidanceContext",
    "GuidanceEvents",
    "GuidanceParams",
    "Output",
    "LevelWind",
    "OneStepProblem",
    "SecondOrder",
    "Stateless",
    "Strategy",
    "derivatives",
    "get",
    "projected_power",
    "register",
]
