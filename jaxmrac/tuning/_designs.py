r"""`Design`: a tuned quantity that is not a parameter of the loop but sets some of its
parameters through a differentiable design.

The observer speed-up $\kappa$ of thesis §2.4 is the example: the loop has no parameter
``kappa``, but its observer gain is $L(\kappa)$, the Ackermann gain placing the observer poles
at $\kappa\,\mathrm{eig}(A_m)$ (`jaxmrac.design.observer_gain_kappa_jax`); tuning κ tunes $L$
along that one-parameter family, and μ̄(L(κ)) of (2.24) moves with it (`BelowMuBar` follows).
A scenario that supports it gives the design (`jaxmrac.scenarios.wing_rock_observer_speed`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax.numpy as jnp

from .. import _validate

RANGES = ("positive", "real")


@dataclasses.dataclass(frozen=True)
class Design:
    r"""A tuned value `name` that sets loop parameters by ``sets(value) -> {parameter: value}``.

    Attributes:
        name: what the tuned value is called (in `TuneResult.values`, the history and the
            report); it must not be a parameter of the system.
        value: the starting value, the one the system was designed with (`tune` checks that
            ``sets(value)`` gives the system's own values).
        sets: value -> ``{name of system.parameters(): value}``, traceable by JAX (the
            gradient of the cost flows through it).
        range: ``"positive"`` (the default constraint is `Log`) or ``"real"`` (`Affine`).
    """

    name: str
    value: float
    sets: Callable
    range: str = "positive"

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"Design name must be an identifier, got {self.name!r}")
        if not callable(self.sets):
            raise ValueError(f"Design {self.name!r}: sets must be a function value -> dict")
        if self.range not in RANGES:
            raise ValueError(f"Design {self.name!r}: range must be one of {RANGES}")
        # (a real scalar: a string or a bool is refused, though float() would take it)
        _validate.number(f"Design {self.name!r}: value", self.value, self.range,
                         what="the starting value, a scalar")  # fmt: skip

    def parameters(self, value) -> dict:
        """``sets(value)`` checked to be a non-empty dict of arrays."""
        out = self.sets(jnp.asarray(value, dtype=float))
        if not isinstance(out, dict) or not out:
            raise ValueError(
                f"Design {self.name!r}: sets(value) must return a non-empty dict "
                f"{{parameter name: value}}, got {type(out).__name__}"
            )
        return {k: jnp.asarray(v) for k, v in out.items()}
