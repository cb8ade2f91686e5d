"""Simulation: the closed-loop system, `simulate`, batches, metrics, sensors and integrators.

One private kernel (`jaxmrac.sim._kernel`) owns the loop; `simulate` runs one closed loop,
`compile_batch` a compiled runner of chunks of runs, `simulate_batch` a whole batch.
`docs/architecture.md` has the picture.
"""

from . import metrics as metrics
from ._batch import BatchRunner as BatchRunner
from ._batch import compile_batch as compile_batch
from ._batch import simulate_batch as simulate_batch
from ._simulate import SimulationResult as SimulationResult
from ._simulate import simulate as simulate
from .integrators import rk4_step as rk4_step
from .metrics import Metrics as Metrics
from .reference import PiecewiseConstant as PiecewiseConstant
from .reference import Step as Step
from .sensors import BandLimitedWhiteNoise as BandLimitedWhiteNoise
from .signals import SaveAt as SaveAt
from .signals import Signals as Signals
from .status import Status as Status
from .system import ClosedLoop as ClosedLoop
from .system import astype as astype

__all__ = [
    "ClosedLoop",
    "Step",
    "PiecewiseConstant",
    "BandLimitedWhiteNoise",
    "simulate",
    "simulate_batch",
    "compile_batch",
    "BatchRunner",
    "SimulationResult",
    "Signals",
    "SaveAt",
    "Status",
    "Metrics",
    "metrics",
    "rk4_step",
    "astype",
]
