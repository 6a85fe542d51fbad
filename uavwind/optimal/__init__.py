"""Optimal control on uavwind's own dynamics: direct transcription (``collocation``) into a
sparse NLP (``sparse``), solved by IPOPT (``ipopt``); the problems in ``problems``."""

from uavwind.optimal.bound import FlightBound, flight_bound
from uavwind.optimal.collocation import METHODS, Transcription
from uavwind.optimal.ipopt import Solution, solve
from uavwind.optimal.problems import PROBLEMS, Transcribed, min_shear_loop
from uavwind.optimal.replay import Replay, replay
from uavwind.optimal.sparse import Block, SparseNLP

__all__ = ["METHODS", "PROBLEMS", "Block", "FlightBound", "flight_bound", "Replay", "Solution", "SparseNLP", "Transcribed", "Transcription",
           "min_shear_loop", "replay", "solve"]
