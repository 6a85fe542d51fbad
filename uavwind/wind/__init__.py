"""Wind field models.  Each returns the wind, its 3x3 spatial gradient and its time rate,
in closed form; a list of models is their sum (``sum_of``).
"""

from uavwind.wind.base import WIND_MODELS, WindModel, WindSample, get, register
from uavwind.wind.composite import sum_of
from uavwind.wind.linear import LinearWind
from uavwind.wind.sinusoidal import SinusoidalSpec, SinusoidalWind
# After the paper's models (the configuration reference lists them in this order).
from uavwind.wind.boundary_layer import BoundaryLayerWind  # noqa: I001
from uavwind.wind.gust import GustSpec, GustWind
from uavwind.wind.turbulence import TurbulenceField, TurbulenceSpec, standard_turbulence

__all__ = [
    "WIND_MODELS",
    "WindModel",
    "WindSample",
    "LinearWind",
    "SinusoidalSpec",
    "SinusoidalWind",
    "BoundaryLayerWind",
    "GustSpec",
    "GustWind",
    "TurbulenceField",
    "TurbulenceSpec",
    "standard_turbulence",
    "get",
    "register",
    "sum_of",
]
