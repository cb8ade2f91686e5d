"""Reference commands r(t) (held over each controller sample)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _validate
from .._params import Parameter


class Step(eqx.Module):
    """A step $r(t) = r_0$ for $t \\ge 0$ (the thesis' commands: 60° roll, attitude steps)."""

    r0: Float[Array, " m"]

    #: indexes leading axes only (`jaxmrac.ops`): runs in the batch-trailing layout
    batch_trailing: ClassVar[bool] = True

    def __init__(self, r0):
        self.r0 = _validate.float_array(r0, 1)

    @property
    def m(self) -> int:
        return self.r0.shape[0]

    def __call__(self, t):
        return self.r0

    def parameters(self) -> dict[str, Parameter]:
        return {"r": Parameter(lambda ref: ref.r0, "real", "the step command")}


class PiecewiseConstant(eqx.Module):
    """$r(t) = v_i$ for $t_i \\le t < t_{i+1}$ (`times` strictly ascending, `times[0] = 0`).

    The loop evaluates it at the sample times $t_k = k\\,\\Delta t$: a switch at $t_i$ takes
    effect at the sample whose time is $t_i$ up to rounding (8 units in the last place of
    $t_i$: in float32, $k\\,\\Delta t$ falls just below a grid-aligned $t_i$ for about a
    quarter of them, and the switch came one sample late)."""

    times: Float[Array, " k"]
    values: Float[Array, "k m"]

    batch_trailing: ClassVar[bool] = True

    def __init__(self, times, values):
        for name, x in (("times", times), ("values", values)):
            _validate.numeric(name, x)
        self.times = _validate.float_array(times)
        self.values = _validate.float_array(values, 2)
        if self.times.ndim != 1 or self.times.shape[0] == 0:
            raise ValueError(f"times must be a non-empty 1-D array, got shape {self.times.shape}")
        if self.values.shape[0] != self.times.shape[0]:
            raise ValueError(
                f"values must have one row per time: times has {self.times.shape[0]}, "
                f"values has shape {self.values.shape}"
            )
        t = _validate.check("times", self.times, "nonnegative", what="the switching times (s)")
        if t is not None:  # (concrete)
            if t[0] != 0:
                raise ValueError(
                    f"times[0] must be 0 (the first level holds from t = 0), got {t[0]}"
                )
            if np.any(np.diff(t) <= 0):
                raise ValueError(f"times must be strictly ascending, got {t.tolist()}")

    @property
    def m(self) -> int:
        return self.values.shape[1]

    def parameters(self) -> dict[str, Parameter]:
        return {"r": Parameter(lambda ref: ref.values, "real", "the command levels (k, m)")}

    def __call__(self, t):
        n = self.times.shape[0]
        # the switching times less their rounding (see the class): a sample time k dt that
        # rounds to just below t_i is at t_i
        times = self.times * (1 - 8 * jnp.finfo(self.times.dtype).eps)
        if n > 64 and self.times.ndim == 1:
            i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, n - 1)
            return self.values[i]
        # a chain of selects (the same value: the last i with times[i] <= t, else values[0]);
        # it also runs on batch-trailing leaves (`jaxmrac.ops`), where searchsorted cannot
        r = self.values[0]
        for i in range(1, n):
            r = jnp.where(t >= times[i], self.values[i], r)
        return r
