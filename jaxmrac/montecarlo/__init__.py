"""Monte Carlo robustness studies: named samplers, chunked runs with progress, a store that
survives a kill, and summaries (`run`, `Study`, `open_study`).

    study = jm.montecarlo.run(jm.scenarios.spacecraft(4, noise=True),
                              {"Lambda": jm.montecarlo.uniform(0.5, 1.5)}, 60.0, n=1024,
                              store="lambda_study")
    print(study.summary())
    df = study.to_pandas()
"""

from ._samplers import Sampler as Sampler
from ._samplers import grid as grid
from ._samplers import latin_hypercube as latin_hypercube
from ._samplers import loguniform as loguniform
from ._samplers import normal as normal
from ._samplers import sobol as sobol
from ._samplers import truncnormal as truncnormal
from ._samplers import uniform as uniform
from ._store import open_study as open_study
from ._study import METRICS as METRICS
from ._study import Comparison as Comparison
from ._study import Study as Study
from ._study import Summary as Summary
from ._study import compare as compare
from ._study import quantile as quantile
from ._study import run as run
from ._study import run_keys as run_keys
from ._study import wilson as wilson

__all__ = [
    "run",
    "compare",
    "Comparison",
    "Study",
    "Summary",
    "open_study",
    "run_keys",
    "wilson",
    "METRICS",
    "Sampler",
    "uniform",
    "loguniform",
    "normal",
    "truncnormal",
    "latin_hypercube",
    "sobol",
    "grid",
]
