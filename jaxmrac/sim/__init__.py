"""Simulation: the closed-loop system, sensors, integrators, `simulate` and its results."""

from .batch import simulate_batch as simulate_batch
from .integrators import rk4_step as rk4_step
from .reference import PiecewiseConstant as PiecewiseConstant
from .reference import Step as Step
from .sensors import BandLimitedWhiteNoise as BandLimitedWhiteNoise
from .simulate import Metrics as Metrics
from .simulate import SimulationResult as SimulationResult
from .simulate import simulate as simulate
from .system import ClosedLoop as ClosedLoop
from .system import astype as astype

__all__ = [
    "ClosedLoop",
    "Step",
    "PiecewiseConstant",
    "BandLimitedWhiteNoise",
    "simulate",
    "simulate_batch",
    "SimulationResult",
    "Metrics",
    "rk4_step",
    "astype",
]
