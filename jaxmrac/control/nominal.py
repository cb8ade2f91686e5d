r"""The existing linear controller: nominal control law (2.11) and observer (2.12)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jaxtyping import Array, Float

from .._ops import matvec

OBSERVER_RULES = ("euler", "zoh")


class NominalController(eqx.Module):
    r"""$u_n = -K_x \hat x + K_r r$ (2.11)."""

    Kx: Float[Array, "m n_x"]
    Kr: Float[Array, "m m"]

    def __call__(self, xhat, r):
        # written out (not `@`) so that the products fuse into the step: see `jaxmrac._ops`
        return matvec(self.Kr, r) - matvec(self.Kx, xhat)


class Observer(eqx.Module):
    r"""Luenberger observer (2.12) $\dot{\hat x} = A\hat x + B u_n + L(y - C\hat x)$.

    It is driven by the nominal control $u_n$, not by $u = u_n - u_{ad}$: the observer then
    plays the role of the reference model, and $\tilde y = M(y - C\hat x)$ measures how far
    the plant is from the nominal closed loop.

    Discrete rule (the controller runs at the sample period $\Delta t$):
      - ``"euler"`` (default): forward Euler of (2.12), $\hat x_{k+1} = \hat x_k + \Delta t\,
        \dot{\hat x}_k$, as a discrete implementation of the thesis' ODE;
      - ``"zoh"``: the exact discretisation of (2.12) with $u_n$ and the innovation
        $\nu_k = y_k - C\hat x_k$ held over the sample (the correction is computed from the
        sample and held, as a sampled-data observer does):
        $\hat x_{k+1} = e^{A\Delta t}\hat x_k + \Gamma_B u_{n,k} + \Gamma_L \nu_k$. With
        $u_{ad} = 0$, $g = 0$ and $\hat x_k = x_k$ it reproduces the plant's sample exactly.
    """

    A: Float[Array, "n_x n_x"]
    B: Float[Array, "n_x m"]
    C: Float[Array, "p n_x"]
    L: Float[Array, "n_x p"]
    rule: str = eqx.field(static=True, default="euler")

    def __check_init__(self):
        if self.rule not in OBSERVER_RULES:
            raise ValueError(f"rule must be one of {OBSERVER_RULES}, got {self.rule!r}")

    def derivative(self, xhat, u_n, y):
        return self.A @ xhat + self.B @ u_n + self.L @ (y - self.C @ xhat)

    def discretise(self, dt):
        """Matrices $(\\Phi, \\Gamma_u, \\Gamma_y)$ with $\\hat x_{k+1} = \\Phi\\hat x_k +
        \\Gamma_u u_{n,k} + \\Gamma_y y_k$ for the chosen rule."""
        n, m = self.B.shape
        if self.rule == "euler":
            F = self.A - self.L @ self.C
            return jnp.eye(n, dtype=F.dtype) + dt * F, dt * self.B, dt * self.L
        G = jnp.concatenate([self.B, self.L], axis=1)
        Phi, Gb, Gl = _zoh(self.A, G, dt, m)
        return Phi - Gl @ self.C, Gb, Gl


def _zoh(F, G, dt, m):
    n, q = G.shape
    M = jnp.zeros((n + q, n + q), F.dtype).at[:n, :n].set(F).at[:n, n:].set(G)
    E = jsl.expm(M * dt)
    return E[:n, :n], E[:n, n : n + m], E[:n, n + m :]


def reference_model_discrete(A, B, Kx, Kr, dt):
    r"""Exact discretisation of the reference model (2.13), $A_m = A - BK_x$, $B_m = BK_r$,
    with $r$ held over each sample: $x_{m,k+1} = \Phi_m x_{m,k} + \Gamma_m r_k$."""
    Am = A - B @ Kx
    Bm = B @ Kr
    Phi, Gam, _ = _zoh(
        Am, jnp.concatenate([Bm, jnp.zeros((Am.shape[0], 0), Am.dtype)], 1), dt, Bm.shape[1]
    )
    return Phi, Gam
