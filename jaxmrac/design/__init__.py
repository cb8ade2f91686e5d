"""Linear design and analysis toolbox (thesis §2.2–2.3, §4.3).

Everything here runs once, before a simulation, in float64 NumPy/SciPy — except the JAX
versions of the Riccati solve (`solve_pdre_jax`, `mu_bar_jax`), which are differentiable.
"""

from ._bounds import theorem_431_c as theorem_431_c
from ._bounds import ultimate_bounds as ultimate_bounds
from ._linear import lqe as lqe
from ._linear import lqr as lqr
from ._linear import lyap as lyap
from ._linear import observer_gain as observer_gain
from ._linear import observer_gain_kappa as observer_gain_kappa
from ._linear import place as place
from ._pdre import mu_bar as mu_bar
from ._pdre import optimal_output_map as optimal_output_map
from ._pdre import solve_pdre as solve_pdre
from ._pdre_jax import mu_bar_jax as mu_bar_jax
from ._pdre_jax import observer_gain_kappa_jax as observer_gain_kappa_jax
from ._pdre_jax import pdre_residual as pdre_residual
from ._pdre_jax import solve_pdre_jax as solve_pdre_jax

__all__ = [
    "lqr",
    "lqe",
    "place",
    "observer_gain",
    "observer_gain_kappa",
    "lyap",
    "solve_pdre",
    "mu_bar",
    "optimal_output_map",
    "ultimate_bounds",
    "theorem_431_c",
    "solve_pdre_jax",
    "mu_bar_jax",
    "observer_gain_kappa_jax",
    "pdre_residual",
]
