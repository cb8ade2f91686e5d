"""jaxmrac: output-feedback adaptive control in the presence of unmodeled dynamics, in JAX.

Implements the method of Chandramohan (2016): an observer-based linear controller augmented by
an adaptive element whose basis takes a tapped delay line of past outputs and inputs, with the
σ–μ weight-update law bounded by a parameter-dependent Riccati equation.

    import jaxmrac as jm
    system = jm.scenarios.wing_rock()
    res = jm.simulate(system, 30.0)
"""

from . import control as control
from . import design as design
from . import montecarlo as montecarlo
from . import ops as ops
from . import plants as plants
from . import plotting as plotting
from . import scenarios as scenarios
from . import sim as sim
from . import tuning as tuning
from ._errors import NoSolutionError as NoSolutionError
from ._params import Parameter as Parameter
from ._xla import configure_cpu as configure_cpu
from ._xla import enable_compilation_cache as enable_compilation_cache
from .sim import ClosedLoop as ClosedLoop
from .sim import SimulationResult as SimulationResult
from .sim import compile_batch as compile_batch
from .sim import simulate as simulate
from .sim import simulate_batch as simulate_batch

__version__ = "0.1.0"

__all__ = [
    "control",
    "design",
    "montecarlo",
    "plotting",
    "ops",
    "plants",
    "scenarios",
    "sim",
    "tuning",
    "simulate",
    "simulate_batch",
    "compile_batch",
    "configure_cpu",
    "enable_compilation_cache",
    "ClosedLoop",
    "SimulationResult",
    "NoSolutionError",
    "Parameter",
]
