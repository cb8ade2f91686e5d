r"""Gradient tuning of the adaptive law's gains through the simulation (optax).

    result = jm.tuning.tune(jm.scenarios.wing_rock(mu=85.0), ("gamma", "mu"), t_final=30.0,
                            samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)}, n=32,
                            steps=100)
    print(result)            # the tuned values and the held-out report
    result.plot("tuning.png")

`Cost` builds the per-run cost (tracking, effort, control rate, overshoot, noise, a barrier)
and its aggregate (mean or CVaR); stopped runs keep it continuous (`jaxmrac.tuning._costs`).
Constraints are parameterisations (`Log`, `Softplus`, `Interval`, `BelowMuBar`, `Affine`).
A `Design` tunes a value that sets parameters through a differentiable design (the observer
speed-up κ: `jaxmrac.scenarios.wing_rock_observer_speed`). `random_search` is the black-box
baseline at a given budget of forward runs. `evaluate` (and `Evaluator`, compiled once) reports
systems on `tune`'s held-out runs, or any fixed set, side by side. `docs/tuning.md` has the equations and the measured
comparison with random search and Optuna.
"""

from ._constraints import Affine as Affine
from ._constraints import BelowMuBar as BelowMuBar
from ._constraints import Constraint as Constraint
from ._constraints import Interval as Interval
from ._constraints import Log as Log
from ._constraints import Softplus as Softplus
from ._costs import Cost as Cost
from ._costs import cvar as cvar
from ._designs import Design as Design
from ._evaluate import Evaluator as Evaluator
from ._evaluate import evaluate as evaluate
from ._tune import TuneResult as TuneResult
from ._tune import format_report as format_report
from ._tune import mu_bar_of as mu_bar_of
from ._tune import random_search as random_search
from ._tune import tune as tune

__all__ = [
    "tune",
    "TuneResult",
    "format_report",
    "evaluate",
    "Evaluator",
    "Cost",
    "cvar",
    "Design",
    "mu_bar_of",
    "random_search",
    "Constraint",
    "Log",
    "Softplus",
    "Interval",
    "BelowMuBar",
    "Affine",
]
