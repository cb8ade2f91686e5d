"""The plant interface every example implements."""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _validate


class AbstractPlant(eqx.Module):
    """A continuous-time plant $\\dot s = f(t, s, u)$ over its full state $s = (x, x_d)$.

    The state is one flat 1-D array holding the modeled states $x$ and the unmodeled states
    $x_d$ (thesis (2.1)–(2.2)). Every number a study may sample or differentiate (Λ,
    Δ-coefficients, unmodeled-mode matrices) is an array field; sizes are static.

    Subclasses implement:
        vector_field(t, state, u) -> d state / dt
        output(state) -> y            measured output (2.1), before sensor noise
        regulated_output(state) -> y_r  the tracked output (2.1), one per command
        modeled_state(state) -> x     the modeled part of the state, the one the observer estimates
    and set the static sizes `n_state`, `n_x`, `n_y`, `n_u`.

    A plant whose methods index and reduce only the *leading* axes of `state` and `u` (and of
    its own leaves), e.g. `state[0]`, `jnp.sum(v, axis=0)`, the helpers of `jaxmrac.ops`,
    never `state[..., 0]`, `@` or a full reduction, also runs on batch-trailing arrays (shape
    `(n_state, N)`, leaves `(*shape, N)` or `(*shape, 1)`) and may set `batch_trailing = True`:
    `jaxmrac.sim.simulate_batch` then runs its batches in that layout, the fast one on CPU
    (docs/performance.md), after checking the methods on two runs at once against one at a
    time, the runs differing in their states, inputs and floating leaves (a clear error if
    they differ).

    `parameters()` names the leaves a study may sample or tune (`ClosedLoop.parameters`);
    `check_values()` checks what their ranges cannot (J symmetric positive definite).

    `command_unit`, `input_unit`, `output_unit` give the units of the command $r$ (and of
    $y_r$ and the tracking error), of $u$ and of the measurement $y$, for axis labels and
    tables (`Study.units`); ``""`` where none is given or the entries mix units.
    """

    #: The methods work on batch-trailing arrays (see above); False: batches use `vmap`.
    batch_trailing: ClassVar[bool] = False
    #: the unit of the command r, the regulated output y_r and the tracking error
    command_unit: ClassVar[str] = ""
    #: the unit of the control input u
    input_unit: ClassVar[str] = ""
    #: the unit of the measured output y (before noise)
    output_unit: ClassVar[str] = ""

    # Static sizes: subclasses define them as `ClassVar[int]` or as `eqx.field(static=True)`.
    n_state: eqx.AbstractVar[int]
    n_x: eqx.AbstractVar[int]
    n_y: eqx.AbstractVar[int]
    n_u: eqx.AbstractVar[int]

    def parameters(self) -> dict:
        """Named leaves, ``{name: jaxmrac.Parameter}`` (none by default)."""
        return {}

    def check_values(self) -> None:
        """Raise a `ValueError` if the leaves' values do not make a plant, beyond each
        parameter's own range (a symmetric positive definite inertia, a stable mode).

        A plant's constructor should call it (the spacecraft's and the UAV's do);
        `ClosedLoop.replace` calls it after setting concrete values, also where other leaves
        are tracers (inside a user's `jit`): return without checking when a leaf is one
        (catch `jax.errors.TracerArrayConversionError` and `ConcretizationTypeError` around
        `np.asarray`). Not called per run of a batch (`make` runs under `vmap` there; its
        runs are checked by each parameter's range). Nothing to check by default."""

    @abc.abstractmethod
    def vector_field(
        self, t: Float[Array, ""], state: Float[Array, " n_state"], u: Float[Array, " n_u"]
    ) -> Float[Array, " n_state"]: ...

    @abc.abstractmethod
    def output(self, state: Float[Array, " n_state"]) -> Float[Array, " n_y"]: ...

    @abc.abstractmethod
    def regulated_output(self, state: Float[Array, " n_state"]) -> Float[Array, " n_r"]: ...

    @abc.abstractmethod
    def modeled_state(self, state: Float[Array, " n_state"]) -> Float[Array, " n_x"]: ...


def input_uncertainty(Lambda) -> Array:
    r"""Validate a control effectiveness $\Lambda$ of (4.1) / (4.55): a `(3,)` vector or a diagonal
    `(3, 3)` matrix, entries > 0 (the spacecraft's and the flexible UAV's)."""
    lam = _validate.float_array(Lambda)
    if lam.shape == (3, 3):
        try:
            off = np.asarray(lam) - np.diag(np.diag(np.asarray(lam)))
            if np.any(off != 0):
                raise ValueError(
                    "Lambda must be diagonal (4.55) (uncertainty in each input's gain); got a "
                    "matrix with off-diagonal entries"
                )
        except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            pass
        lam = jnp.diagonal(lam)
    if lam.shape != (3,):
        raise ValueError(
            f"Lambda must have shape (3,) (its diagonal lambda_i) or be a diagonal (3, 3) "
            f"matrix, got shape {lam.shape}"
        )
    _validate.check("Lambda entries", lam, what="4.1: 0 < lambda_min < lambda_i")
    return lam
