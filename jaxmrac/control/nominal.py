r"""The existing linear controller: nominal control law, observer and reference model.

Each piece is a pure `init`/`step` pair with a NamedTuple state, the way diffrax solvers and
optax transformations are shaped; continuous-time pieces are discretised once at the controller
period (`discretise(dt)`) and the loop steps the result:

- `NominalController`, $u_n = -K_x\hat x + K_r r$ (2.11), no state;
- `IntegralController`, (2.11) plus the integral of the tracking error, $\dot x_{int} = r - h$
  (5.8), for the flexible UAV of Chapter 5;
- `Observer`, the Luenberger observer (2.12), optionally with the reference input $B_r r$ of
  (5.15);
- `ReferenceModel`, the nominal closed loop (2.13) that the tracking metrics compare against.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jaxtyping import Array, Float

from .._validate import floating, floating_or_none
from ..ops import matvec

OBSERVER_RULES = ("euler", "zoh")


class NominalState(NamedTuple):
    """The stateless controller (2.11) carries nothing."""


class IntegralState(NamedTuple):
    """The integrator $x_{int}$ of (5.8)."""

    x_int: Array


class NominalController(eqx.Module):
    r"""$u_n = -K_x \hat x + K_r r$ (2.11).

    Arguments:
        Kx: state feedback on the observer's estimate, shape `(m, n_x)`.
        Kr: reference feedforward, shape `(m, n_r)` ($K_r = -(C_rA_m^{-1}B)^{-1}$ gives zero
            steady-state error of the reference model).
    """

    Kx: Float[Array, "m n_x"] = eqx.field(converter=floating)
    Kr: Float[Array, "m n_r"] = eqx.field(converter=floating)

    def init(self, dtype=float) -> NominalState:
        return NominalState()

    def step(self, state: NominalState, xhat, r, y, dt: float):
        r"""`(state, u_n)` at sample k from $\hat x_k$, $r_k$ (and $y_k$, unused here)."""
        # written out (not `@`) so that the products fuse into the step: see `jaxmrac.ops`
        return state, matvec(self.Kr, r) - matvec(self.Kx, xhat)

    def measurement(self, state, y):
        """What the observer measures: the plant's outputs $y$."""
        return y

    def reference_model(self, observer: Observer, Cr) -> ReferenceModel:
        r"""The nominal closed loop on the observer's design model (2.13): $A_m = A - BK_x$,
        $B_m = BK_r + B_r$, $y_m = C_r x_m$."""
        A, B = observer.A, observer.B
        return ReferenceModel(A - B @ self.Kx, _reference_input(B, self.Kr, observer.Br), Cr)


class IntegralController(eqx.Module):
    r"""(2.11) with integral action on the tracking error (5.8):

    $$u_n = -K_x\hat x - K_i x_{int} + K_r r,\qquad \dot x_{int} = r - C_i y,$$

    discretised by forward Euler at the controller period,
    $x_{int,k+1} = x_{int,k} + \Delta t\,(r_k - C_i y_k)$ ($y_k$ the measured output). The
    integrator drives the steady-state error of the integrated output $C_i y$ to zero for
    constant commands and constant disturbances, whatever the model error, as long as the loop
    is stable. (The reference model is discretised exactly, the integrator by Euler, so even
    for a perfect model $y_r - y_m$ is $O(\Delta t)$ during transients.)

    Arguments:
        Kx: state feedback, shape `(m, n_x)`.
        Ki: integrator feedback, shape `(m, n_r)`.
        Kr: reference feedforward, shape `(m, n_r)` (the thesis' Ch. 5 design has $K_r = 0$).
        Ci: the map from the measured outputs to the integrated ones, shape `(n_r, n_y)` (e.g.
            the row that picks the altitude $h$ out of $y$).
        observed: also give the observer the integrator as a measurement, $y_s = [y;
            x_{int}]$, as in (5.12)–(5.15) where the observer's design model contains the
            integrator and $C^*_s$ measures it: $K_x$ then acts on the estimate
            $\hat x_{int}$, and $K_i$ (on the controller's own $x_{int}$) is usually 0. The
            reference model is then the closed loop of the design model alone, which already
            holds the integrator ($K_i$ does not enter it).
    """

    Kx: Float[Array, "m n_x"] = eqx.field(converter=floating)
    Ki: Float[Array, "m n_r"] = eqx.field(converter=floating)
    Kr: Float[Array, "m n_r"] = eqx.field(converter=floating)
    Ci: Float[Array, "n_r n_y"] = eqx.field(converter=floating)
    observed: bool = eqx.field(static=True, default=False)

    def init(self, dtype=float) -> IntegralState:
        return IntegralState(jnp.zeros((self.Ci.shape[0],), dtype))

    def step(self, state: IntegralState, xhat, r, y, dt: float):
        u_n = matvec(self.Kr, r) - matvec(self.Kx, xhat) - matvec(self.Ki, state.x_int)
        return IntegralState(state.x_int + dt * (r - matvec(self.Ci, y))), u_n

    def measurement(self, state: IntegralState, y):
        """What the observer measures: $y$, or $[y; x_{int}]$ if `observed`."""
        return jnp.concatenate([y, state.x_int]) if self.observed else y

    def reference_model(self, observer: Observer, Cr) -> ReferenceModel:
        r"""The nominal closed loop with the integrator appended to the state,
        $[x_m; x_{int,m}]$: $A_m = [[A - BK_x, -BK_i], [-C_iC, 0]]$, $B_m = [BK_r + B_r; I]$,
        $y_m = [C_r\ 0]\,[x_m; x_{int,m}]$ ($C$: the observer's rows of the plant's outputs).
        With `observed`, the closed loop of the design model alone (it holds the integrator)."""
        A, B = observer.A, observer.B
        top = _reference_input(B, self.Kr, observer.Br)
        if self.observed:
            return ReferenceModel(A - B @ self.Kx, top, Cr)
        q, n_y = self.Ci.shape
        C = observer.C[:n_y]
        z = jnp.zeros((q, q), top.dtype)
        Am = jnp.block([[A - B @ self.Kx, -B @ self.Ki], [-self.Ci @ C, z]])
        Bm = jnp.concatenate([top, jnp.eye(q, dtype=top.dtype)])
        Cm = jnp.concatenate([Cr, jnp.zeros((Cr.shape[0], q), Cr.dtype)], axis=1)
        return ReferenceModel(Am, Bm, Cm)


def _reference_input(B, Kr, Br):
    """$B K_r + B_r$ of the reference model ($B_r$ of (5.15) if the observer has one)."""
    Bm = B @ Kr
    return Bm if Br is None else Bm + Br


class ObserverState(NamedTuple):
    r"""The estimate $\hat x$."""

    xhat: Array


class DiscreteObserver(NamedTuple):
    r"""$\hat x_{k+1} = \Phi\hat x_k + \Gamma_u u_{n,k} + \Gamma_y y_k + \Gamma_r r_k$."""

    Phi: Array
    Gamma_u: Array
    Gamma_y: Array
    Gamma_r: Array | None


class Observer(eqx.Module):
    r"""Luenberger observer (2.12) $\dot{\hat x} = A\hat x + B u_n + L(y - C\hat x)$, with the
    optional reference input $B_r r$ of (5.15).

    It is driven by the nominal control $u_n$, not by $u = u_n - u_{ad}$: the observer then
    plays the role of the reference model, and $\tilde y = M(y - C\hat x)$ measures how far
    the plant is from the nominal closed loop.

    Discrete rule (the controller runs at the sample period $\Delta t$):
      - ``"euler"`` (default): forward Euler of (2.12), $\hat x_{k+1} = \hat x_k + \Delta t\,
        \dot{\hat x}_k$, as a discrete implementation of the thesis' ODE;
      - ``"zoh"``: the exact discretisation of (2.12) with $u_n$, $r$ and the innovation
        $\nu_k = y_k - C\hat x_k$ held over the sample (the correction is computed from the
        sample and held, as a sampled-data observer does):
        $\hat x_{k+1} = e^{A\Delta t}\hat x_k + \Gamma_B u_{n,k} + \Gamma_L \nu_k + \Gamma_r
        r_k$. With $u_{ad} = 0$, $g = 0$ and $\hat x_k = x_k$ it reproduces the plant's sample
        exactly.

    Arguments:
        A, B, C, L: the design model and the observer gain, shapes `(n_x, n_x)`, `(n_x, m)`,
            `(p, n_x)`, `(n_x, p)`.
        Br: reference input matrix $B_r$ of (5.15), shape `(n_x, n_r)`, or None.
        rule: ``"euler"`` or ``"zoh"``.
    """

    A: Float[Array, "n_x n_x"] = eqx.field(converter=floating)
    B: Float[Array, "n_x m"] = eqx.field(converter=floating)
    C: Float[Array, "p n_x"] = eqx.field(converter=floating)
    L: Float[Array, "n_x p"] = eqx.field(converter=floating)
    Br: Float[Array, "n_x n_r"] | None = eqx.field(default=None, converter=floating_or_none)
    rule: str = eqx.field(static=True, default="euler")

    def __check_init__(self):
        if self.rule not in OBSERVER_RULES:
            raise ValueError(f"rule must be one of {OBSERVER_RULES}, got {self.rule!r}")

    def init(self, xhat0) -> ObserverState:
        return ObserverState(xhat0)

    def discretise(self, dt: float) -> DiscreteObserver:
        """The matrices of the chosen rule (`DiscreteObserver`)."""
        n, m = self.B.shape
        if self.rule == "euler":
            F = self.A - self.L @ self.C
            Gr = None if self.Br is None else dt * self.Br
            return DiscreteObserver(
                jnp.eye(n, dtype=F.dtype) + dt * F, dt * self.B, dt * self.L, Gr
            )
        parts = [self.B, self.L] + ([] if self.Br is None else [self.Br])
        E = _zoh(self.A, jnp.concatenate(parts, axis=1), dt)
        p = self.L.shape[1]
        Phi, Gb, Gl = E[:, :n], E[:, n : n + m], E[:, n + m : n + m + p]
        Gr = None if self.Br is None else E[:, n + m + p :]
        return DiscreteObserver(Phi - Gl @ self.C, Gb, Gl, Gr)

    def step(self, d: DiscreteObserver, state: ObserverState, u_n, y, r) -> ObserverState:
        """$\\hat x_{k+1}$ from $\\hat x_k$, $u_{n,k}$, the measurement $y_k$ and $r_k$."""
        xhat = matvec(d.Phi, state.xhat) + matvec(d.Gamma_u, u_n) + matvec(d.Gamma_y, y)
        if d.Gamma_r is not None:
            xhat = xhat + matvec(d.Gamma_r, r)
        return ObserverState(xhat)

    def output(self, state: ObserverState):
        """$\\hat y = C\\hat x$."""
        return matvec(self.C, state.xhat)


def _zoh(F, G, dt):
    r"""$[e^{F\Delta t},\ \int_0^{\Delta t} e^{Fs}ds\,G]$ side by side, shape `(n, n + q)`."""
    n, q = G.shape
    M = jnp.zeros((n + q, n + q), F.dtype).at[:n, :n].set(F).at[:n, n:].set(G)
    return jsl.expm(M * dt)[:n]


class ReferenceModelState(NamedTuple):
    """The reference model's state $x_m$."""

    x_m: Array


class DiscreteReferenceModel(NamedTuple):
    r"""$x_{m,k+1} = \Phi_m x_{m,k} + \Gamma_m r_k$, $y_{m,k} = C_m x_{m,k}$."""

    Phi: Array
    Gamma: Array
    C: Array


class ReferenceModel(eqx.Module):
    r"""The reference model (2.13), $\dot x_m = A_m x_m + B_m r$, $y_m = C_m x_m$: the nominal
    closed loop on the design model ($A_m = A - BK_x$, $B_m = BK_r + B_r$ for (2.11)). It runs
    beside the plant so that the tracking error $y_r - y_m$ can be measured, and it is the
    $x_m$ of the classical state-error law.

    Discretised exactly with $r$ held over each sample. Built by the nominal controller,
    `controller.reference_model(observer, Cr)`, which knows its own closed loop."""

    Am: Float[Array, "n n"]
    Bm: Float[Array, "n n_r"]
    Cm: Float[Array, "n_r n"]

    def init(self, dtype=float) -> ReferenceModelState:
        return ReferenceModelState(jnp.zeros((self.Am.shape[0],), dtype))

    def discretise(self, dt: float) -> DiscreteReferenceModel:
        n = self.Am.shape[0]
        E = _zoh(self.Am, self.Bm, dt)
        return DiscreteReferenceModel(E[:, :n], E[:, n:], self.Cm)

    @staticmethod
    def step(d: DiscreteReferenceModel, state: ReferenceModelState, r):
        """`(state, y_m)`: $y_{m,k} = C_m x_{m,k}$ and $x_{m,k+1}$."""
        y_m = matvec(d.C, state.x_m)
        return ReferenceModelState(matvec(d.Phi, state.x_m) + matvec(d.Gamma, r)), y_m
