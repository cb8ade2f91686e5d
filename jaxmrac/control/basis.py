r"""Basis functions $\zeta(\xi)$ of the adaptive element (thesis (1.6)–(1.8), (2.72), (2.73)).

A basis maps a regressor vector $\xi$ to $\zeta = [1, \phi(a_1 \bar\xi_1), \dots]$ where
$\bar\xi_i = \xi_i / s_i$ is the normalised input (e.g. $\phi_n = \phi / (\pi/2)$ in §2.4) and
$a_i$ the per-input activation potential. Scales, potentials and RBF centres/widths are array
leaves; the activation kind and whether a bias is present are static.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import _validate

ACTIVATIONS = ("sigmoid", "tanh", "rbf", "linear")


def bipolar_sigmoid(z):
    r"""Bipolar sigmoid (1.6), (2.72): $\sigma(z) = (1 - e^{-z}) / (1 + e^{-z})$.

    Evaluated as $\tanh(z/2)$, which is the same function and cannot overflow (the literal form
    overflows for large negative $z$).
    """
    return jnp.tanh(0.5 * z)


class Activation(eqx.Module):
    r"""Elementwise activation with bias: $\zeta = [1, \phi(a \odot \xi / s)]$.

    Arguments:
        potentials: activation potentials $a_i$, shape `(n,)` (2.72).
        scale: input normalisation $s_i$, shape `(n,)`; the activation sees $\xi_i / s_i$.
        kind: ``"sigmoid"`` (bipolar sigmoid (1.6)/(2.72)), ``"tanh"`` (1.7), ``"rbf"``
            ($\exp(-(a_i\bar\xi_i - c_i)^2 / w_i)$, (1.8) with the sign of the exponent corrected:
            the thesis prints $e^{|z-c|^2/\mu}$, which is unbounded), or ``"linear"``
            ($\zeta_i = a_i \bar\xi_i$, e.g. the $\hat D^T u_r$ term of (4.10)).
        bias: whether $\zeta_1 = 1$ is prepended.
        centres, widths: RBF centres $c_i$ and widths $w_i > 0$ (only for ``kind="rbf"``).
    """

    potentials: Float[Array, " n"]
    scale: Float[Array, " n"]
    centres: Float[Array, " n"]
    widths: Float[Array, " n"]
    kind: str = eqx.field(static=True)
    bias: bool = eqx.field(static=True)

    def __init__(
        self, potentials, scale=1.0, *, kind="sigmoid", bias=True, centres=0.0, widths=1.0
    ):
        if kind not in ACTIVATIONS:
            raise ValueError(f"kind must be one of {ACTIVATIONS}, got {kind!r}")
        self.potentials = _validate.float_array(potentials, 1)
        n = self.potentials.shape[0]
        if self.potentials.ndim != 1:
            raise ValueError(f"potentials must be 1-D, got shape {self.potentials.shape}")
        self.scale = _broadcast("scale", scale, n)
        self.centres = _broadcast("centres", centres, n)
        self.widths = _broadcast("widths", widths, n)
        self.kind = kind
        self.bias = bias

    @property
    def n_inputs(self) -> int:
        return self.potentials.shape[0]

    @property
    def n_basis(self) -> int:
        return self.n_inputs + int(self.bias)

    def __call__(self, xi: Float[Array, " n"]) -> Float[Array, " s"]:
        r"""$\zeta = [1, \phi(a \odot \xi / s)]$ (also for batch-trailing arrays,
        `jaxmrac.ops`: ξ `(n, *B)`, leaves `(n, 1)`)."""
        return self.with_bias(self.activate(xi))

    def activate(self, xi: Float[Array, " n"]) -> Float[Array, " n"]:
        r"""$\phi(a \odot \xi / s)$, without the bias."""
        return self._activation(self.potentials * (xi / self.scale), slice(None))

    def with_bias(self, phi: Float[Array, " n"]) -> Float[Array, " s"]:
        r"""`phi` with the bias $\zeta_1 = 1$ prepended (if this basis has one)."""
        if not self.bias:
            return phi
        return jnp.concatenate([jnp.ones((1,) + phi.shape[1:], phi.dtype), phi])

    def _activation(self, z, i):
        """The activation of `z`, the inputs `i` of this basis (an index or a slice)."""
        if self.kind == "sigmoid":
            return bipolar_sigmoid(z)
        if self.kind == "tanh":
            return jnp.tanh(z)
        if self.kind == "rbf":
            return jnp.exp(-((z - self.centres[i]) ** 2) / self.widths[i])
        return z


def _broadcast(name, value, n):
    arr = _validate.float_array(value)
    if arr.ndim == 0:
        return jnp.full((n,), arr)
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    return arr
