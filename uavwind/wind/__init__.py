"""Wind field models.  Each returns the wind, its 3x3 spatial gradient and its time rate.

Spectral (Dryden / von Karman random-Fourier-mode) turbulence will be one more module here
with the same two functions, registered by name.
"""

from .base import WIND_MODELS, WindModel, WindSample, get, register
from .linear import LinearWind
from .sinusoidal import SinusoidalSpec, SinusoidalWind
from .boundary_layer import BoundaryLayerWind  # after the paper's models: their README rows come first
from .gust import GustSpec, GustWind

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
    "get",
    "register",
]
