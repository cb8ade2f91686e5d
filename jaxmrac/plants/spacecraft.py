r"""Flexible spacecraft attitude dynamics (thesis §2.5, (2.74)–(2.86); §4.4, (4.50)–(4.56)).

The plant is simulated in its own coordinates, the flat state

$$s = (q_0,\ q_1, q_2, q_3,\ \omega_1, \omega_2, \omega_3,\ \eta_1 \dots \eta_N,\
      \dot\eta_1 \dots \dot\eta_N) \in \mathbb R^{7 + 2N},$$

with the unit quaternion $(q_0, q)$, body rate $\omega$ and modal coordinates $\eta$:

$$\dot q_0 = -\tfrac12 q^T\omega,\qquad \dot q = \tfrac12(q\times\omega + q_0\,\omega)
  \quad (2.74),$$

$$J\dot\omega + \omega\times(J\omega + \delta^T\dot\eta) + \delta^T\ddot\eta = \tau \quad (2.75),
  \qquad \ddot\eta + C\dot\eta + K\eta + \delta\dot\omega = 0 \quad (2.76),$$

$K = \mathrm{diag}(\Lambda_i^2)$, $C = \mathrm{diag}(2\zeta_i\Lambda_i)$. The thesis prints
$\omega\times(J\omega + \delta\dot\eta)$; with $\delta\in\mathbb R^{N\times3}$ only
$\delta^T\dot\eta$ conforms for general $N$ (it is the appendages' angular momentum, as in the
thesis' source, Xiao, Hu & Zhang 2011 [80]), so $\delta^T$ is used.

**Solving the coupled equations.** (2.75)–(2.76) have the mass matrix
$\begin{bmatrix} J & \delta^T \\ \delta & I_N\end{bmatrix}$. Eliminating $\ddot\eta$ with
(2.76) gives, with the main-body inertia $J_{mb} = J - \delta^T\delta$ (positive definite, checked),

$$\dot\omega = J_{mb}^{-1}\big[\tau - \omega\times(J\omega + \delta^T\dot\eta)
              + \delta^T(C\dot\eta + K\eta)\big],\qquad
  \ddot\eta = -C\dot\eta - K\eta - \delta\dot\omega.$$

(The thesis' (2.81)–(2.82), "$\dot\eta_1 = \eta_2$, $\dot\eta_2 = \eta_1 + \delta\omega$", are
garbled; with $\eta_1 = \eta$, $\eta_2 = \dot\eta + \delta\omega$ the correct forms are
$\dot\eta_1 = \eta_2 - \delta\omega$, $\dot\eta_2 = -K\eta_1 - C\eta_2 + C\delta\omega$. They are
not needed here: the simulation uses $(\eta, \dot\eta)$ directly.)

**Modeled state** (2.79)–(2.80): $z_1 = q$, $z_2 = 2\dot q = q\times\omega + q_0\omega =
\bar Q\,\omega$ with $\bar Q = q_0 I_3 + [q]_\times$ (2.83), so that $\dot z_1 = \tfrac12 z_2$ and
$\dot z_2 = \bar Q J^{-1}\tau + g_0$. `modeled_state` returns $[z_1; z_2]$.

**Control input** (static `control`):
  - ``"torque"`` (Chapter 2): the input is the torque, $\tau = \Lambda u$;
  - ``"pseudo"`` (Chapter 4, (4.50)–(4.51)): the input is the pseudo-control $u_1$ and the
    torque is obtained by model inversion, $\tau = J\bar Q^{-1}\Lambda u_1$, so that for the
    rigid body $\dot z_2 = \Lambda u_1 + g_0$ — the form $B\Lambda[u + g]$ of (4.1). $\bar Q$ is
    computed from the plant's own (noise-free) quaternion; the thesis does not say which
    quaternion its inversion uses. $\det\bar Q = q_0$, so the inversion is singular at
    $q_0 = 0$ (a 180° rotation). With ``inversion="linearised"`` the inversion uses the
    equilibrium value $\bar Q_e = I_3$ instead, $\tau = J\Lambda u_1$: a diagnostic variant (see
    `docs/spacecraft.md`; it is the reading under which the nominal loop of Fig. 20 diverges).

$\Lambda = \mathrm{diag}(\lambda_1, \lambda_2, \lambda_3)$ (4.55) is the input-uncertainty
leaf (all ones in Chapter 2).

**Linearised variant** (static `linear=True`): the linearisation of (2.74)–(2.76) at
$q_0 = 1$, $q = 0$, $\omega = 0$: $\dot q_0 = 0$, $\dot q = \tfrac12\omega$, no gyroscopic
term, $\bar Q = I_3$ (used for Fig. 19, "without nonlinearities"). Its modeled state is
$[q; \omega]$. With the rigid body ($\delta = 0$) it is exactly the design model
$\dot x = Ax + B\Lambda u$ of (2.84)–(2.85) / (4.52)–(4.53) (see `nominal_model`).

The quaternion norm is not renormalised: RK4 keeps $q_0^2 + |q|^2 = 1$ to round-off-level
drift at $\Delta t = 0.005$ (measured in `tests/test_plants_spacecraft.py`).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _validate
from .._params import Parameter
from ._base import AbstractPlant, input_uncertainty

#: (2.77), kg m²
INERTIA = ((350.0, 3.0, 4.0), (3.0, 270.0, 10.0), (4.0, 10.0, 190.0))
#: (2.78): rigid–flexible coupling of Chapter 2 (N × 3)
DELTA_CH2 = ((6.46, 1.28, 2.16), (-1.25, 0.91, -1.67), (1.11, 2.48, -0.83))
#: (4.56): rigid–flexible coupling of Chapter 4 (N × 3)
DELTA_CH4 = (
    (14.2040, 2.8119, 4.7438),
    (-2.7680, 2.0186, -3.6798),
    (2.4571, 5.4758, -1.8408),
)
#: §2.5: natural frequencies Λ_i (rad/s) and damping ratios ζ_i of the N = 3 modes
MODE_FREQUENCIES = (0.768, 1.104, 1.873)
MODE_DAMPING = (0.0056, 0.0086, 0.013)

CONTROLS = ("torque", "pseudo")
INVERSIONS = ("exact", "linearised")


class Spacecraft(AbstractPlant):
    r"""Nonlinear flexible-spacecraft attitude dynamics (2.74)–(2.76); see the module docstring.

    Arguments:
        J: total moment of inertia (2.77), shape `(3, 3)`, symmetric positive definite.
        delta: rigid–flexible coupling $\delta$, shape `(N, 3)` ((2.78) or (4.56));
            zeros for the rigid spacecraft.
        mode_frequencies: $\Lambda_i$ (rad/s), shape `(N,)`, positive.
        mode_damping: $\zeta_i$, shape `(N,)`, non-negative.
        Lambda: input uncertainty $\lambda_i$ of (4.55), shape `(3,)` (or a diagonal
            `(3, 3)` matrix), positive.
        control: ``"torque"`` (Chapter 2) or ``"pseudo"`` (Chapter 4 model inversion).
        linear: simulate the linearisation at $q_0 = 1$ instead of the nonlinear model.
        inversion: ``"exact"`` ($\tau = J\bar Q^{-1}\Lambda u_1$) or ``"linearised"``
            ($\tau = J\Lambda u_1$); only for ``control="pseudo"``.
    """

    J: Float[Array, "3 3"]
    delta: Float[Array, "N 3"]
    mode_frequencies: Float[Array, " N"]
    mode_damping: Float[Array, " N"]
    Lambda: Float[Array, " 3"]
    control: str = eqx.field(static=True)
    linear: bool = eqx.field(static=True)
    inversion: str = eqx.field(static=True)
    n_modes: int = eqx.field(static=True)
    n_state: int = eqx.field(static=True)
    n_x: int = eqx.field(static=True)
    n_y: int = eqx.field(static=True)
    n_u: int = eqx.field(static=True)
    batch_trailing: ClassVar[bool] = True
    #: units (`AbstractPlant`): the command, measurement and y_r are the quaternion's vector
    #: part q (a pure number)
    command_unit: ClassVar[str] = "–"
    output_unit: ClassVar[str] = "–"

    def __init__(
        self,
        J=INERTIA,
        delta=DELTA_CH2,
        mode_frequencies=MODE_FREQUENCIES,
        mode_damping=MODE_DAMPING,
        Lambda=(1.0, 1.0, 1.0),
        *,
        control: str = "torque",
        linear: bool = False,
        inversion: str = "exact",
    ):
        if control not in CONTROLS:
            raise ValueError(f"control must be one of {CONTROLS}, got {control!r}")
        if inversion not in INVERSIONS:
            raise ValueError(f"inversion must be one of {INVERSIONS}, got {inversion!r}")
        self.J = _validate.float_array(J)
        if self.J.shape != (3, 3):
            raise ValueError(f"J must have shape (3, 3), got {self.J.shape}")
        self.delta = _validate.float_array(delta)
        if self.delta.ndim != 2 or self.delta.shape[1] != 3:
            raise ValueError(
                f"delta must have shape (N, 3) (one row per flexible mode), got {self.delta.shape}"
            )
        n = self.delta.shape[0]
        self.mode_frequencies = _validate.float_array(mode_frequencies, 1)
        self.mode_damping = _validate.float_array(mode_damping, 1)
        for name in ("mode_frequencies", "mode_damping"):
            got = getattr(self, name).shape
            if got != (n,):
                raise ValueError(f"{name} must have shape ({n},) (N = rows of delta), got {got}")
        self.Lambda = input_uncertainty(Lambda)
        self.control = control
        self.linear = bool(linear)
        self.inversion = inversion
        self.n_modes = n
        self.n_state = 7 + 2 * n
        self.n_x = 6
        self.n_y = 3
        self.n_u = 3
        self.check_values()

    def check_values(self):
        try:
            J = np.asarray(self.J)
            delta = np.asarray(self.delta)
            freqs = np.asarray(self.mode_frequencies)
            damp = np.asarray(self.mode_damping)
        except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            return  # built under a transform: values are checked where they are concrete
        if not np.allclose(J, J.T, rtol=1e-12, atol=1e-12) or np.any(np.linalg.eigvalsh(J) <= 0):
            raise ValueError(f"J must be symmetric positive definite, got {J.tolist()}")
        Jmb = J - delta.T @ delta
        if np.any(np.linalg.eigvalsh(0.5 * (Jmb + Jmb.T)) <= 0):
            raise ValueError(
                "the mass matrix [[J, delta^T], [delta, I]] of (2.75)-(2.76) must be positive "
                "definite, i.e. J - delta^T delta > 0; got eigenvalues "
                f"{np.linalg.eigvalsh(0.5 * (Jmb + Jmb.T)).round(4).tolist()} (delta too large)"
            )
        _validate.check("mode_frequencies", freqs, what="rad/s")
        _validate.check("mode_damping", damp, "nonnegative")

    @property
    def input_unit(self) -> str:
        r"""The torque τ (N m, Chapter 2), or the pseudo control $u_1 = \bar Q J^{-1}\tau$ of
        Chapter 4 (1/s²)."""
        return "N m" if self.control == "torque" else "1/s²"

    def parameters(self) -> dict[str, Parameter]:
        """``J``, ``delta``, ``mode_frequencies``, ``mode_damping``, ``Lambda``."""
        return {
            "J": Parameter(lambda p: p.J, "real", "moment of inertia (2.77)", unit="kg m²"),
            # (δᵀδ has the unit of J by (2.75)–(2.76); the thesis prints none)
            "delta": Parameter(
                lambda p: p.delta, "real", "rigid-flexible coupling (2.78)/(4.56)", unit="kg^½ m"
            ),  # fmt: skip
            "mode_frequencies": Parameter(
                lambda p: p.mode_frequencies, "positive", "modal frequencies", unit="rad/s"
            ),
            "mode_damping": Parameter(
                lambda p: p.mode_damping, "nonnegative", "modal damping", unit="–"
            ),  # fmt: skip
            "Lambda": Parameter(
                lambda p: p.Lambda, "positive", "input uncertainty (4.55)", unit="–"
            ),  # fmt: skip
        }

    # ----------------------------------------------------------------------------------------
    # state layout
    # ----------------------------------------------------------------------------------------

    def split(self, state):
        """`(q0, q, omega, eta, eta_dot)` of a flat state."""
        n = self.n_modes
        return state[0], state[1:4], state[4:7], state[7 : 7 + n], state[7 + n : 7 + 2 * n]

    def initial_state(self, attitude=(1.0, 0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0), eta=None):
        r"""A flat state from an attitude, a body rate and modal coordinates (η̇ = 0).

        Arguments:
            attitude: the unit quaternion $(q_0, q_1, q_2, q_3)$, shape `(4,)`, or its vector
                part $q$, shape `(3,)` with $|q| \le 1$ ($q_0 = \sqrt{1 - |q|^2} \ge 0$).
            omega: body rate, shape `(3,)`.
            eta: modal coordinates, shape `(N,)` (default zeros).
        """
        quat = attitude_quaternion(attitude)
        omega = _validate.float_array(omega)
        if omega.shape != (3,):
            raise ValueError(f"omega must have shape (3,), got {omega.shape}")
        eta = jnp.zeros(self.n_modes) if eta is None else _validate.float_array(eta)
        if eta.shape != (self.n_modes,):
            raise ValueError(f"eta must have shape ({self.n_modes},), got {eta.shape}")
        return jnp.concatenate([quat, omega, eta, jnp.zeros(self.n_modes)])

    # ----------------------------------------------------------------------------------------
    # dynamics
    # ----------------------------------------------------------------------------------------

    def torque(self, state, u):
        r"""The body torque $\tau$ produced by the input `u` (see the module docstring)."""
        lu = self.Lambda * u
        if self.control == "torque":
            return lu
        if self.linear or self.inversion == "linearised":
            return _matvec(self.J, lu)
        q0, q, _, _, _ = self.split(state)
        return _matvec(self.J, _qbar_inv_apply(q0, q, lu))

    def vector_field(self, t, state, u):
        r"""$\dot s$ of (2.74)–(2.76) (or their linearisation), input held."""
        self._check_call_shapes(state, u)
        q0, q, w, eta, deta = self.split(state)
        tau = self.torque(state, u)
        Cd = 2.0 * self.mode_damping * self.mode_frequencies
        Kd = self.mode_frequencies**2
        modal = Cd * deta + Kd * eta  # Cη̇ + Kη
        rhs = tau + _rmatvec(self.delta, modal)  # τ + δᵀ(Cη̇ + Kη)
        if self.linear:
            dq0 = jnp.zeros_like(q0)
            dq = 0.5 * w
        else:
            h = _matvec(self.J, w) + _rmatvec(self.delta, deta)  # Jω + δᵀη̇
            rhs = rhs - _cross(w, h)
            dq0 = -0.5 * jnp.sum(q * w, axis=0)
            dq = 0.5 * (_cross(q, w) + q0 * w)
        Jmb = self.J - _gram(self.delta)
        dw = _matvec(_inv3(Jmb), rhs)
        ddeta = -modal - _matvec(self.delta, dw)
        return jnp.concatenate([dq0[None], dq, dw, deta, ddeta])

    def _check_call_shapes(self, state, u):
        # only the leading (event) axis: trailing axes are a batch (`jaxmrac.ops`)
        if jnp.shape(u)[:1] != (3,) or jnp.ndim(u) != jnp.ndim(state):
            raise ValueError(
                f"the spacecraft input (torque, or pseudo-control u1 = Qbar J^-1 u) must have "
                f"shape (3,), got {jnp.shape(u)}"
            )
        if jnp.shape(state)[:1] != (self.n_state,):
            raise ValueError(
                f"state must have shape ({self.n_state},) = (q0, q[3], omega[3], eta[N], "
                f"eta_dot[N]), got {jnp.shape(state)}"
            )

    def output(self, state):
        """Measured output $y = q$ (the quaternion vector part), (2.86)."""
        return state[1:4]

    def regulated_output(self, state):
        """Regulated output $y_r = q$, (2.86)."""
        return state[1:4]

    def modeled_state(self, state):
        r"""$x = [z_1; z_2] = [q;\ \bar Q\omega]$ (2.79)–(2.80); $[q; \omega]$ if linear."""
        q0, q, w, _, _ = self.split(state)
        z2 = w if self.linear else _cross(q, w) + q0 * w
        return jnp.concatenate([q, z2])

    def quaternion_norm_error(self, state):
        """$q_0^2 + |q|^2 - 1$ (zero for the exact solution)."""
        return state[0] ** 2 + jnp.sum(state[1:4] ** 2, axis=0) - 1.0

    def nominal_model(self):
        r"""$(A, B, C)$ of the linear design model at $q_0 = 1$ (the thesis omits (2.84)–(2.85),
        (4.52)–(4.53)); derived from (2.79)–(2.80), (4.50)–(4.51) with $\bar Q_e = I_3$,
        $g_0 = 0$, $\Lambda = I$:

        $$A = \begin{bmatrix} 0 & \tfrac12 I_3 \\ 0 & 0\end{bmatrix},\quad
          B = \begin{bmatrix} 0 \\ J^{-1}\end{bmatrix} \text{(torque)}\ \text{or}\
          \begin{bmatrix} 0 \\ I_3\end{bmatrix} \text{(pseudo)},\quad
          C = C_r = [I_3\ \ 0].$$
        """
        return spacecraft_nominal_model(np.asarray(self.J), self.control)


def spacecraft_nominal_model(J=INERTIA, control: str = "torque"):
    """$(A, B, C)$ of `Spacecraft.nominal_model` as NumPy arrays."""
    if control not in CONTROLS:
        raise ValueError(f"control must be one of {CONTROLS}, got {control!r}")
    J = np.asarray(J, dtype=float)
    A = np.zeros((6, 6))
    A[:3, 3:] = 0.5 * np.eye(3)
    B = np.zeros((6, 3))
    B[3:] = np.linalg.inv(J) if control == "torque" else np.eye(3)
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    return A, B, C


def attitude_quaternion(attitude) -> Array:
    """A unit quaternion `(4,)` from a quaternion `(4,)` or a vector part `(3,)`; see
    `Spacecraft.initial_state`."""
    a = _validate.float_array(attitude)
    if a.shape == (4,):
        nrm = float(jnp.linalg.norm(a))
        if abs(nrm - 1.0) > 1e-9:
            raise ValueError(
                f"attitude quaternion (q0, q1, q2, q3) must have unit norm, got norm {nrm:.12g}"
            )
        return a
    if a.shape == (3,):
        s = float(jnp.sum(a**2))
        if s > 1.0:
            raise ValueError(
                f"attitude vector part q must have |q| <= 1 (q0 = sqrt(1 - |q|^2)), got "
                f"|q| = {s**0.5:.6g}"
            )
        return jnp.concatenate([jnp.sqrt(1.0 - s)[None], a])
    raise ValueError(
        f"attitude must be a unit quaternion of shape (4,) or its vector part of shape (3,), "
        f"got shape {a.shape}"
    )


# --------------------------------------------------------------------------------------------
# small fixed-size linear algebra, written out: a dot or LAPACK call per step would block the
# single-kernel while loop on XLA:CPU (`jaxmrac.ops`). All of it indexes and reduces the leading
# axes only, so it also runs on batch-trailing arrays (`jaxmrac.ops`).
# --------------------------------------------------------------------------------------------


def _matvec(M, v):
    return jnp.sum(M * v[None, :], axis=1)


def _rmatvec(M, v):
    """$M^T v$."""
    return jnp.sum(M * v[:, None], axis=0)


def _gram(M):
    """$M^T M$."""
    return jnp.sum(M[:, :, None] * M[:, None, :], axis=0)


def _cross(a, b):
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _inv3(M):
    """Inverse of a 3 × 3 matrix by its adjugate."""
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 0], M[1, 1], M[1, 2]
    g, h, i = M[2, 0], M[2, 1], M[2, 2]
    A_, B_, C_ = e * i - f * h, -(d * i - f * g), d * h - e * g
    det = a * A_ + b * B_ + c * C_
    adj = jnp.stack(
        [
            jnp.stack([A_, -(b * i - c * h), b * f - c * e]),
            jnp.stack([B_, a * i - c * g, -(a * f - c * d)]),
            jnp.stack([C_, -(a * h - b * g), a * e - b * d]),
        ]
    )
    return adj / det


def _qbar_inv_apply(q0, q, v):
    r"""$\bar Q^{-1} v$ with $\bar Q = q_0 I + [q]_\times$ (2.83):
    $\bar Q^{-1} = (q_0^2 I - q_0[q]_\times + q q^T) / (q_0 (q_0^2 + |q|^2))$."""
    num = q0**2 * v - q0 * _cross(q, v) + q * jnp.sum(q * v, axis=0)
    den = q0 * (q0**2 + jnp.sum(q**2, axis=0))
    # Q̄ is singular at q0 = 0 (a 180° rotation): keep the inversion finite there, so that a run
    # reaching it is flagged and frozen rather than turning the batch's gradient into NaN.
    tiny = jnp.finfo(den.dtype).eps ** 0.5
    return num / jnp.where(jnp.abs(den) > tiny, den, jnp.where(den < 0, -tiny, tiny))
