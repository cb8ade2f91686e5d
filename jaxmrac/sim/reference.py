"""Reference commands r(t) (held over each controller sample)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._params import Parameter


class Step(eqx.Module):
    """A step $r(t) = r_0$ for $t \\ge 0$ (the thesis' commands: 60° roll, attitude steps)."""

    r0: Float[Array, " m"]

    #: indexes leading axes only (`jaxmrac.ops`): runs in the batch-trailing layout
    batch_trailing: ClassVar[bool] = True

    def __init__(self, r0):
        self.r0 = jnp.atleast_1d(jnp.asarray(r0, dtype=float))

    @property
    def m(self) -> int:
        return self.r0.shape[0]

    def __call__(self, t):
        return self.r0

    def parameters(self) -> dict[str, Parameter]:
        return {"r": Parameter(lambda ref: ref.r0, "real", "the step command")}


class PiecewiseConstant(eqx.Module):
    """$r(t) = v_i$ for $t_i \\le t < t_{i+1}$ (`times` ascending, `times[0] = 0`)."""

    times: Float[Array, " k"]
    values: Float[Array, "k m"]

    batch_trailing: ClassVar[bool] = True

    def __init__(self, times, values):
        self.times = jnp.asarray(times, dtype=float)
        self.values = jnp.atleast_2d(jnp.asarray(values, dtype=float))
        if self.values.shape[0] != self.times.shape[0]:
            raise ValueError(
                f"values must have one row per time: times has {self.times.shape[0]}, "
                f"values has shape {self.values.shape}"
            )

    @property
    def m(self) -> int:
        return self.values.shape[1]

    def parameters(self) -> dict[str, Parameter]:
        return {"r": Parameter(lambda ref: ref.values, "real", "the command levels (k, m)")}

    def __call__(self, t):
        n = self.times.shape[0]
        if n > 64 and self.times.ndim == 1:
            i = jnp.clip(jnp.searchsorted(self.times, t, side="right") - 1, 0, n - 1)
            return self.values[i]
        # a chain of selects (the same value: the last i with times[i] <= t, else values[0]);
        # it also runs on batch-trailing leaves (`jaxmrac.ops`), where searchsorted cannot
        r = self.values[0]
        for i in range(1, n):
            r = jnp.where(t >= self.times[i], self.values[i], r)
        return r
