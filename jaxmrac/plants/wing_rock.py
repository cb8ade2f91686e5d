r"""Wing rock with matched unmodeled dynamics (thesis §2.4, (2.65)–(2.71)).

State $s = (\phi, \dot\phi, x_{d,1}, x_{d,2})$:

$$\dot x_1 = x_2,\qquad
  \dot x_2 = \Delta(x) + d_0 u + [0\ 1]\,x_d,\qquad
  \dot x_d = F x_d + G x,\qquad y = \phi,$$

$$\Delta(x) = b_0 + b_1\phi + b_2\dot\phi + b_3|\phi|\dot\phi + b_4|\dot\phi|\dot\phi + b_5\phi^3
  \quad (2.68).$$

The uncertainty switch multiplies $\Delta$ and the unmodeled coupling by array leaves
(`delta_gain`, `xd_gain` in {0, 1}), so a study may vmap over them too.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _validate
from .._params import Parameter
from ..ops import matvec
from ._base import AbstractPlant

#: (2.68): b0 … b5
B_COEFFS = (0.0, -0.2789, 0.2274, -0.9368, 0.1432, 0.3218)
#: (2.70)
F_MATRIX = ((0.0, 1.0), (-0.0004, -0.0320))
G_MATRIX = ((0.0, 0.0), (0.0, 1.0))


class WingRock(AbstractPlant):
    """Wing-rock roll dynamics (2.67)–(2.71) with unmodeled dynamics (2.69)–(2.70).

    Arguments:
        b: aerodynamic coefficients $b_0 … b_5$ of (2.68), shape `(6,)`.
        d0: control effectiveness $d_0$ (the thesis' $K_x$ implies $d_0 = 1$).
        F, G: unmodeled-dynamics matrices of (2.69)–(2.70).
        delta_gain: 1 to include $\\Delta(x)$, 0 for the nominal linear model.
        xd_gain: 1 to couple the unmodeled states into $\\dot\\phi$, 0 to decouple them.
    """

    b: Float[Array, 6]
    d0: Float[Array, ""]
    F: Float[Array, "2 2"]
    G: Float[Array, "2 2"]
    delta_gain: Float[Array, ""]
    xd_gain: Float[Array, ""]

    n_state: ClassVar[int] = 4
    n_x: ClassVar[int] = 2
    n_y: ClassVar[int] = 1
    n_u: ClassVar[int] = 1
    batch_trailing: ClassVar[bool] = True
    #: units (`AbstractPlant`): the roll angle φ is the command, the measurement and y_r; the
    #: aileron deflection u is in radians (2.65)
    command_unit: ClassVar[str] = "rad"
    input_unit: ClassVar[str] = "rad"
    output_unit: ClassVar[str] = "rad"

    def __init__(self, b=B_COEFFS, d0=1.0, F=F_MATRIX, G=G_MATRIX, delta_gain=1.0, xd_gain=1.0):
        self.b = _validate.float_array(b)
        self.d0 = _validate.float_array(d0)
        self.F = _validate.float_array(F)
        self.G = _validate.float_array(G)
        self.delta_gain = _validate.float_array(delta_gain)
        self.xd_gain = _validate.float_array(xd_gain)
        for name, shape in (("b", (6,)), ("F", (2, 2)), ("G", (2, 2))):
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"{name} must have shape {shape}, got {got}")

    def parameters(self) -> dict[str, Parameter]:
        """``b``, ``d0`` (also ``Lambda``, the control effectiveness), ``F``, ``G``,
        ``delta_gain``, ``xd_gain``."""
        d0 = Parameter(lambda p: p.d0, "positive", "control effectiveness d0 (2.67)",
                       unit="1/s²")  # fmt: skip
        return {
            "b": Parameter(lambda p: p.b, "real", "Δ-coefficients b0..b5 (2.68)"),
            "d0": d0,
            "Lambda": d0,
            "F": Parameter(lambda p: p.F, "real", "unmodeled dynamics F (2.70)"),
            "G": Parameter(lambda p: p.G, "real", "unmodeled coupling G (2.70)"),
            "delta_gain": Parameter(lambda p: p.delta_gain, "real", "scale of Δ(x)", unit="–"),
            "xd_gain": Parameter(
                lambda p: p.xd_gain, "real", "scale of the x_d coupling", unit="–"
            ),  # fmt: skip
        }

    def delta(self, x):
        """$\\Delta(x)$ of (2.68)."""
        phi, p = x[0], x[1]
        b = self.b
        return (
            b[0]
            + b[1] * phi
            + b[2] * p
            + b[3] * jnp.abs(phi) * p
            + b[4] * jnp.abs(p) * p
            + b[5] * phi**3
        )

    def vector_field(self, t, state, u):
        x, xd = state[:2], state[2:]
        p_dot = self.delta_gain * self.delta(x) + self.d0 * u[0] + self.xd_gain * xd[1]
        # written out (not `@`): on XLA:CPU each 2×2 dot is its own unfused loop inside the
        # time loop; as multiply-adds they fuse with the rest of the step (docs/performance.md)
        xd_dot = matvec(self.F, xd) + matvec(self.G, x)
        return jnp.concatenate([jnp.stack([x[1], p_dot]), xd_dot])

    def output(self, state):
        return state[:1]

    def regulated_output(self, state):
        return state[:1]

    def modeled_state(self, state):
        return state[:2]

    @staticmethod
    def nominal_model():
        """$(A, B, C)$ of the nominal design: $\\Delta = 0$, $x_d = 0$, $d_0 = 1$ (§2.4)."""
        A = np.array([[0.0, 1.0], [0.0, 0.0]])
        B = np.array([[0.0], [1.0]])
        C = np.array([[1.0, 0.0]])
        return A, B, C
