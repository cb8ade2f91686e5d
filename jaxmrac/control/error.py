r"""The error signal that drives the weight-update law.

- `OutputError`: $\tilde y = M(y - C\hat x)$ (2.17), the thesis' output error (the observer
  plays the reference model);
- `StateError`: $e = B^TP_m(x - x_m)$ with the plant's modeled state $x$ and the reference
  model's $x_m$, the error of the classical state-feedback MRAC used as a comparison;
- `FilteredError`: either of them through `order` cascaded first-order filters
  $\tau\dot{\tilde y}_f = -\tilde y_f + \tilde y$ (3.2), the law of Chapter 3 against sensor
  noise.

Each is an `init`/`step` pair: `step(d, state, inputs)` returns `(state, e, e_law)`, the error
$e$ as measured at sample $k$ and the one the law uses (the same without a filter); `d` is the
result of `discretise(dt)`. `inputs` is the `AdaptiveInputs` of the sample (its `y`, `y_hat`,
`state` and `x_m`).

**Discretisation of the filter.** $\tilde y_{f,k} = a\tilde y_{f,k-1} + (1 - a)\tilde y_k$,
$a = e^{-\Delta t/\tau}$: the exact discretisation of (3.2) with $\tilde y$ held at $\tilde y_k$
over the preceding interval (one sample ahead of a causal ZOH), chosen so that $\tau \to 0$
recovers the unfiltered law exactly. A cascade of `order` sections is not the exact
discretisation of $1/(\tau s + 1)^n$.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import _validate
from ..ops import matvec


class NoState(NamedTuple):
    """An unfiltered error carries nothing."""


class FilterState(NamedTuple):
    r"""The filter cascade's outputs $\tilde y_f$, one row per section: shape `(order, m)`."""

    y_f: Array


class OutputError(eqx.Module):
    r"""$\tilde y = M(y - \hat y)$, $\hat y = C\hat x$ (2.17).

    Arguments:
        M: the output map, shape `(m, p)` ($M_0$ of (2.29) or the identity).
    """

    #: indexes and reduces leading axes only (`jaxmrac.ops`): runs batch-trailing
    batch_trailing: ClassVar[bool] = True

    M: Float[Array, "m p"]

    def __init__(self, M):
        self.M = _validate.float_array(M, 2)
        _validate.check("M", self.M, "real", what="the output map of (2.17)")

    @property
    def m(self) -> int:
        return self.M.shape[0]

    def init(self, dtype=float) -> NoState:
        return NoState()

    def discretise(self, dt: float):
        return None

    def step(self, d, state: NoState, inputs):
        e = matvec(self.M, inputs.y - inputs.y_hat)
        return state, e, e


class StateError(eqx.Module):
    r"""$e = E(x - x_m)$ with $E = B^TP_m$ (classical state-feedback MRAC).

    Arguments:
        error_map: $E = B^TP_m$, shape `(m, n_x)`.
    """

    #: indexes and reduces leading axes only (`jaxmrac.ops`): runs batch-trailing
    batch_trailing: ClassVar[bool] = True

    error_map: Float[Array, "m n_x"]

    def __init__(self, error_map):
        self.error_map = _validate.float_array(error_map, 2)

    @property
    def m(self) -> int:
        return self.error_map.shape[0]

    def init(self, dtype=float) -> NoState:
        return NoState()

    def discretise(self, dt: float):
        return None

    def step(self, d, state: NoState, inputs):
        e = matvec(self.error_map, inputs.state - inputs.x_m)
        return state, e, e


class FilteredError(eqx.Module):
    r"""`error` through `order` cascaded sections $\tau\dot{\tilde y}_f = -\tilde y_f +
    \tilde y$ (3.2) (module docstring for the discretisation).

    Arguments:
        error: the `OutputError` (or `StateError`, or a user's signal) to filter; it is
            stepped without a state of its own (``NoState()``), so it must be stateless.
        tau: the time constant τ > 0 of (3.2).
        order: the number of cascaded first-order sections (higher-order filtering, §3.3).
    """

    #: indexes and reduces leading axes only (`jaxmrac.ops`): runs batch-trailing
    batch_trailing: ClassVar[bool] = True

    error: OutputError | StateError
    tau: Float[Array, ""]
    order: int = eqx.field(static=True)

    def __init__(self, error, tau, order: int = 1):
        order = _validate.positive_int("order (the filter sections)", order)
        _validate.check("tau", tau, what="the filter time constant of (3.2)")
        self.error = error
        self.tau = _validate.float_array(tau)
        self.order = order

    @property
    def m(self) -> int:
        return self.error.m

    def init(self, dtype=float) -> FilterState:
        return FilterState(jnp.zeros((self.order, self.m), dtype))

    def discretise(self, dt: float):
        r"""The section's pole $a = e^{-\Delta t/\tau}$."""
        return jnp.exp(-dt / self.tau)

    def step(self, a, state: FilterState, inputs):
        _, e, _ = self.error.step(None, NoState(), inputs)
        stages, inp = [], e
        for i in range(self.order):
            out = a * state.y_f[i] + (1.0 - a) * inp
            stages.append(out)
            inp = out
        return FilterState(jnp.stack(stages)), e, inp
