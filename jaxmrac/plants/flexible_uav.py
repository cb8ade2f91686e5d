r"""Flexible-UAV longitudinal altitude dynamics (thesis Ch. 5, App. A): the printed 4- and
9-state models and a **45-state surrogate** with matched unmodeled modes.

All of them are linear, with the control effectiveness $\Lambda$ of (4.1) and the matched
unmodeled dynamics of (2.1):

$$\dot x = A x + B\Lambda\,[u + g],\qquad g = k\,C_d x_d,\qquad \dot x_d = A_d x_d + B_d u,
  \qquad y = C x,$$

state $s = (x, x_d)$, input $u = [\delta_e\ \delta_T\ \delta_f]$ (elevator, throttle, flaps),
measured output $y = [\bar u\ q\ h]$ ((5.4) with the altitude $h$ of (5.6)), regulated
output $h$.

**Models** (`MODELS`):

- ``"4-state"``: the longitudinal model (A.1)–(A.3), $x = [\bar u\ \alpha\ q\ \theta]$, plus
  the altitude of (5.5)–(5.7), $\dot h = U_0(\theta - \alpha)$: 5 states. Eigenvalues: Table 1
  and 0 (the altitude).
- ``"9-state"``: the "eight state model augmented with the altitude state" (A.4)–(A.16), in the
  modal (real Jordan) coordinates in which it is printed; its altitude row is (A.9)–(A.10).
  The meaning of its output rows 1–2 (A.14)–(A.15) is not stated: they are fed to the
  controller as $[\bar u, q]$, as (5.4) names the outputs (`docs/flexible_uav.md`).
  Eigenvalues: Table 2, with the short-period imaginary part 0.704 of (A.8): Table 2's 0.740
  is the typo (its own frequency 2.850 is $|-2.76 \pm 0.704i| = 2.848$; 0.740 gives 2.857).
- ``"45-surrogate"``: **a surrogate, not the thesis' model.** App. A.3 prints the 44-state
  model incompletely (C₁–C₇, part of A and B and the altitude row are missing; the notes in
  `docs/flexible_uav.md`), so it cannot be rebuilt. The surrogate is the printed 9-state model
  plus the 36 remaining eigenvalues of Table 3 (22 real "aero-lag", 7 lightly to well damped
  complex pairs, "flexible") as **matched** unmodeled modes $x_d$ in real Jordan form. Each
  mode is a unit-DC-gain filter on one input channel (mode $j$ on channel $j \bmod 3$ in
  Table 3 order):

  $$\text{real } \lambda = -a:\ \dot x_j = -a x_j + a u_c,\qquad
    \text{pair } \sigma \pm i\omega:\ \begin{bmatrix}\dot x_{j1}\\ \dot x_{j2}\end{bmatrix} =
    \begin{bmatrix}\sigma & \omega\\ -\omega & \sigma\end{bmatrix}
    \begin{bmatrix}x_{j1}\\ x_{j2}\end{bmatrix} +
    \begin{bmatrix}0\\ (\sigma^2 + \omega^2)/\omega\end{bmatrix} u_c,$$

  each contributing $\kappa_j x_{j1}$ to $g_c$ (`mode_gains` $\kappa_j$, default 1), times the
  overall coupling gain $k$ (`coupling`): each mode is a path of DC gain $k\kappa_j$ beside the
  rigid one (with $n_c \approx 10$ modes per channel, $g = 10 k\,u$ at DC). The gains are invented
  (the thesis' are not printed): report results against $k$, never at one chosen $k$.

**Units** (not stated in the thesis, inferred in `docs/flexible_uav.md`): $U_0 = 58$ ft/s
(three independent routes: the LQR fit of (5.10), the Kalman fit of (5.14), and
$A_{14} = -g/U_0 = -0.5529$ with $g = 32.174$ ft/s²), so $h$ is in feet; angles in rad.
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
from ..ops import matvec
from ._base import AbstractPlant, input_uncertainty

MODELS = ("4-state", "9-state", "45-surrogate", "41-surrogate")
MEASUREMENTS = ("q", "alpha")

#: inferred trim speed (ft/s); see the module docstring
U0 = 58.0
#: g in ft/s², for the U0 check A(1, 4) = -g/U0
G_FT = 32.174

# ---------------------------------------------------------------------------------------------
# App. A.1, (A.1)–(A.3): x = [u/U0, alpha, q, theta], u = [de, dT, df], y = [u/U0, q]
# ---------------------------------------------------------------------------------------------
A4 = (
    (-0.0059, 0.5280, 0.1389, -0.5529),
    (-0.9219, -2.9445, -0.0990, -0.0091),
    (0.0668, -1.2083, -2.7510, 0.0),
    (0.0, 0.0, 1.0, 0.0),
)
B4 = (
    (-0.0001, -0.0005, -0.0001),
    (-0.0011, 0.0, -0.0229),
    (-0.0190, -0.0001, -0.0049),
    (0.0, 0.0, 0.0),
)
C4 = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))

# ---------------------------------------------------------------------------------------------
# App. A.2, (A.4)–(A.16): the 8-state model in real modal form + altitude (row 9)
# ---------------------------------------------------------------------------------------------
A9_1 = (
    (-1.21e-01, 5.87e-02, 0.0, 0.0),
    (-5.87e-02, -1.21e-01, 0.0, 0.0),
    (0.0, 0.0, -5.76e-02, 2.98e-01),
    (0.0, 0.0, -2.98e-01, -5.76e-02),
)
A9_2 = (
    (-1.15e00, 0.0, 0.0, 0.0),
    (0.0, -2.76e00, 7.04e-01, 0.0),
    (0.0, -7.04e-01, -2.76e00, 0.0),
    (0.0, 0.0, 0.0, -9.64e00),
)
A9_31 = (9.54e-07, -1.08e-06, -4.16e-04, -5.62e-04)
A9_32 = (-1.19e-06, -4.39e-05, -1.08e-03, -1.56e-06)
B9_1 = (
    (-7.24e-02, 2.14e-03, 4.96e-03),
    (-1.11e-02, -4.90e-04, 9.63e-03),
    (1.56e02, -4.04e00, 1.06e01),
    (1.61e02, 7.58e00, -9.48e01),
)
B9_2 = (
    (-1.70e-03, 1.05e-03, -1.37e-02),
    (-2.79e03, -7.73e01, -5.24e02),
    (2.70e02, 3.11e01, -3.40e03),
    (-1.60e-01, -2.17e-03, 1.19e-01),
)
C9_1 = (
    (-1.88e-07, -8.17e-07, -5.08e-05, -3.46e-05),
    (1.32e-11, -2.90e-10, -1.54e-07, -7.44e-08),
    (0.0, 0.0, 0.0, 0.0),
)
C9_2 = (
    (8.99e-09, 7.69e-07, 1.33e-06, 2.27e-09),
    (-2.21e-10, 1.18e-07, 3.02e-08, 1.51e-10),
    (0.0, 0.0, 0.0, 0.0),
)

# ---------------------------------------------------------------------------------------------
# Tables 1–3 (eigenvalues as printed, with the conjugate-sign typos corrected: one entry per
# real eigenvalue and per complex pair, the pair as sigma + i omega with omega > 0)
# ---------------------------------------------------------------------------------------------
TABLE1 = (complex(-2.81, 0.142), complex(-0.0455, 0.300))
#: Table 2 as printed (0.740 in the short period; A.8 has 0.704)
TABLE2 = (
    complex(-0.121, 0.059),
    complex(-0.0576, 0.298),
    -1.15,
    complex(-2.76, 0.740),
    -9.64,
)
#: Table 3 in its printed order (44 eigenvalues: 24 real, 10 complex pairs)
TABLE3 = (
    complex(-0.115, 0.0767), complex(-0.0617, 0.291), -1.30, complex(-1.94, 1.69),
    complex(-2.52, 0.557), -3.34, -3.99, -4.52, -5.19, -5.56, -5.89, -6.37, -6.53,
    complex(-4.59, 4.72), -6.88, -7.46, -7.87, -8.15, complex(-0.797, 8.61), -8.72,
    complex(-6.33, 6.06), complex(-7.20, 5.50), -9.06, -9.41, -9.90, -10.1, -10.4, -10.5,
    -10.8, complex(-0.334, 10.9), -11.1, -11.2, -11.4, complex(-3.99, 10.8),
)  # fmt: skip
#: the rigid-body modes of Table 3 named in the text (L1317): Dutch roll, phugoid, spiral,
#: short period, roll; the other 36 eigenvalues are the "aero lag and flexible modes"
TABLE3_RIGID = (complex(-0.115, 0.0767), complex(-0.0617, 0.291), -1.30,
                complex(-2.52, 0.557), -9.41)  # fmt: skip
#: the surrogate's unmodeled modes: Table 3 without its rigid-body modes, in printed order
SURROGATE_MODES = tuple(e for e in TABLE3 if e not in TABLE3_RIGID)


def expand_eigenvalues(table) -> np.ndarray:
    """A table of one entry per real eigenvalue / complex pair as all its eigenvalues."""
    out = []
    for e in table:
        e = complex(e)
        out += [e, e.conjugate()] if e.imag != 0 else [e]
    return np.array(out)


def longitudinal_model(U0: float = U0, measurement: str = "q"):
    r"""$(A, B, C)$ of the 4-state model (A.1)–(A.3) with the altitude (5.5)–(5.7):
    $x = [\bar u\ \alpha\ q\ \theta\ h]$, $\dot h = U_0(\theta - \alpha)$,
    $y = [\bar u\ q\ h]$ ((5.4), (A.3)), or $[\bar u\ \alpha\ h]$ with
    ``measurement="alpha"`` (the reading the printed $L$ (5.14) and $M$ (5.20) imply)."""
    _validate.number("U0", U0, what="the trim speed (ft/s)")
    if measurement not in MEASUREMENTS:
        raise ValueError(f"measurement must be one of {MEASUREMENTS}, got {measurement!r}")
    A = np.zeros((5, 5))
    A[:4, :4] = A4
    A[4, 1], A[4, 3] = -U0, U0  # C_h = [0 -U0 0 U0] (5.7)
    B = np.zeros((5, 3))
    B[:4] = B4
    C = np.zeros((3, 5))
    C[:2, :4] = C4
    if measurement == "alpha":
        C[1] = 0.0
        C[1, 1] = 1.0
    C[2, 4] = 1.0
    return A, B, C


def modal_model():
    r"""$(A, B, C)$ of the 9-state model (A.4)–(A.16), as printed (state 9 is $h$)."""
    A = np.zeros((9, 9))
    A[:4, :4] = A9_1
    A[4:8, 4:8] = A9_2
    A[8, :4], A[8, 4:8] = A9_31, A9_32
    B = np.vstack([B9_1, B9_2, np.zeros((1, 3))])
    C = np.hstack([C9_1, C9_2, [[0.0], [0.0], [1.0]]])
    return A, B, C


def surrogate_modes(modes=SURROGATE_MODES):
    r"""The unmodeled modes of the surrogate in real Jordan form.

    Returns:
        `(Ad, Bd, Cd, mode_of_state, channel_of_mode)`: $A_d$ `(n_d, n_d)`, $B_d$ `(n_d, 3)`
        (unit DC gain per mode on its channel), $C_d$ `(3, n_d)` with unit entries at each
        mode's output state (before the per-mode gains), and the mode index of each state and
        the input channel of each mode.
    """
    blocks, bcols, ccols, mode_of_state, channel = [], [], [], [], []
    for j, e in enumerate(modes):
        e = complex(e)
        c = j % 3
        channel.append(c)
        if e.imag == 0:
            a = -e.real
            if not a > 0:
                raise ValueError(f"unmodeled mode {e} must be stable (Re < 0)")
            blocks.append(np.array([[-a]]))
            bcols.append(np.array([[a]]))
            ccols.append(np.array([[1.0]]))
            mode_of_state.append(j)
        else:
            s, w = e.real, abs(e.imag)
            if not s < 0:
                raise ValueError(f"unmodeled mode {e} must be stable (Re < 0)")
            blocks.append(np.array([[s, w], [-w, s]]))
            bcols.append(np.array([[0.0], [(s * s + w * w) / w]]))
            ccols.append(np.array([[1.0, 0.0]]))
            mode_of_state += [j, j]
    n = sum(b.shape[0] for b in blocks)
    Ad, Bd, Cd = np.zeros((n, n)), np.zeros((n, 3)), np.zeros((3, n))
    i = 0
    for blk, b, cc, c in zip(blocks, bcols, ccols, channel):
        m = blk.shape[0]
        Ad[i : i + m, i : i + m] = blk
        Bd[i : i + m, c] = b[:, 0]
        Cd[c, i : i + m] = cc[0]
        i += m
    return Ad, Bd, Cd, np.array(mode_of_state), np.array(channel)


def default_mode_gains(modes=SURROGATE_MODES) -> np.ndarray:
    r"""$\kappa_j = 1$: every mode a unit-DC-gain path, scaled by the one coupling gain $k$."""
    return np.ones(len(modes))


class FlexibleUAV(AbstractPlant):
    r"""A linear flexible-UAV model, $\dot x = Ax + B\Lambda[u + g]$ (module docstring).

    Build it with `FlexibleUAV.from_model(model)`; the constructor takes the matrices.

    Arguments:
        A, B, C: the rigid model (shapes `(n, n)`, `(n, 3)`, `(3, n)`; $C$ gives
            $[\bar u, q, h]$); $A$ Hurwitz apart from the altitude integrator.
        Lambda: control effectiveness $\mathrm{diag}(\lambda_i)$ (4.1), shape `(3,)`, > 0.
        mode_A, mode_B, mode_C: the matched unmodeled modes $A_d$, $B_d$, $C_d$
            (`surrogate_modes`), or empty (shape `(0, 0)`, …) for the printed models.
        mode_of_state: the mode index of each unmodeled state (static).
        coupling: $k \ge 0$, the unmodeled path's overall gain.
        mode_gains: $\kappa_j \ge 0$, one per mode.
        model: the model's name (static, for messages and figures).
    """

    A: Float[Array, "n n"]
    B: Float[Array, "n 3"]
    C: Float[Array, "3 n"]
    Lambda: Float[Array, " 3"]
    mode_A: Float[Array, "nd nd"]
    mode_B: Float[Array, "nd 3"]
    mode_C: Float[Array, "3 nd"]
    coupling: Float[Array, ""]
    mode_gains: Float[Array, " n_modes"]
    mode_of_state: tuple = eqx.field(static=True)
    mode_partner: tuple = eqx.field(static=True)
    model: str = eqx.field(static=True)
    n_state: int = eqx.field(static=True)
    n_x: int = eqx.field(static=True)
    n_y: ClassVar[int] = 3
    n_u: ClassVar[int] = 3
    batch_trailing: ClassVar[bool] = True
    #: units (`AbstractPlant`): the altitude command and h in ft (inferred, module docstring);
    #: the inputs (δe, δT, δf) and the measurement [ū, q, h] mix units
    command_unit: ClassVar[str] = "ft"

    def __init__(
        self,
        A,
        B,
        C,
        Lambda=(1.0, 1.0, 1.0),
        *,
        mode_A=None,
        mode_B=None,
        mode_C=None,
        mode_of_state=(),
        coupling=0.0,
        mode_gains=(),
        model: str = "custom",
    ):
        self.A = _validate.float_array(A)
        n = self.A.shape[0] if self.A.ndim == 2 else -1
        if self.A.shape != (n, n) or n < 1:
            raise ValueError(f"A must be a square matrix, got shape {self.A.shape}")
        self.B = _validate.float_array(B)
        self.C = _validate.float_array(C)
        for name, arr, shape in (("B", self.B, (n, 3)), ("C", self.C, (3, n))):
            if arr.shape != shape:
                raise ValueError(
                    f"{name} must have shape {shape} (inputs [de, dT, df], outputs "
                    f"[u/U0, q, h]), got {arr.shape}"
                )
        self.Lambda = input_uncertainty(Lambda)
        nd = len(mode_of_state)
        self.mode_of_state = tuple(int(i) for i in mode_of_state)
        n_modes = (max(self.mode_of_state) + 1) if nd else 0
        if nd and (min(self.mode_of_state) < 0 or set(self.mode_of_state) != set(range(n_modes))):
            raise ValueError(
                "mode_of_state must give each unmodeled state its mode 0, 1, ..., n_modes - 1 "
                f"(every mode used), got {self.mode_of_state}"
            )
        self.mode_A = jnp.zeros((0, 0)) if mode_A is None else _validate.float_array(mode_A)
        self.mode_B = jnp.zeros((0, 3)) if mode_B is None else _validate.float_array(mode_B)
        self.mode_C = jnp.zeros((3, 0)) if mode_C is None else _validate.float_array(mode_C)
        for name, arr, shape in (
            ("mode_A", self.mode_A, (nd, nd)),
            ("mode_B", self.mode_B, (nd, 3)),
            ("mode_C", self.mode_C, (3, nd)),
        ):
            if arr.shape != shape:
                raise ValueError(
                    f"{name} must have shape {shape} ({nd} unmodeled states, the length of "
                    f"mode_of_state), got {arr.shape}"
                )
        self.mode_partner = _partners(self.mode_A, self.mode_of_state)
        self.coupling = _validate.float_array(coupling)
        if self.coupling.shape != ():
            raise ValueError(f"coupling must be a scalar, got shape {self.coupling.shape}")
        self.mode_gains = _validate.float_array(mode_gains, 1)
        if self.mode_gains.shape != (n_modes,):
            raise ValueError(
                f"mode_gains must have shape ({n_modes},) (one per unmodeled mode), got "
                f"{self.mode_gains.shape}"
            )
        self.model = model
        self.n_x = n
        self.n_state = n + nd
        self.check_values()

    @classmethod
    def from_model(
        cls, model: str = "4-state", *, U0: float = U0, measurement: str = "q",
        Lambda=(1.0, 1.0, 1.0), coupling=1.0, mode_gains=None,
    ) -> FlexibleUAV:  # fmt: skip
        r"""One of `MODELS` built from the printed matrices.

        Arguments:
            model: ``"4-state"``, ``"9-state"``, ``"45-surrogate"`` or ``"41-surrogate"``
                (module docstring).
            U0: trim speed of the 4-state model's altitude row (ft/s; inferred 58).
            measurement: the 4-state model's second output, ``"q"`` or ``"alpha"``
                (`longitudinal_model`; the 9-state model's rows are used as printed).
            Lambda: control effectiveness (4.1).
            coupling, mode_gains: $k$ and $\kappa_j$ of the surrogate (ignored otherwise;
                default $k = 1$, $\kappa_j = 1$).
        """
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        if model == "4-state":
            return cls(*longitudinal_model(U0, measurement), Lambda, model=model)
        if model == "9-state":
            return cls(*modal_model(), Lambda, model=model)
        if model == "45-surrogate":
            A, B, C = modal_model()
        else:
            A, B, C = longitudinal_model(U0, measurement)
        Ad, Bd, Cd, mos, _ = surrogate_modes()
        gains = default_mode_gains() if mode_gains is None else mode_gains
        return cls(
            A, B, C, Lambda, mode_A=Ad, mode_B=Bd, mode_C=Cd, mode_of_state=mos,
            coupling=coupling, mode_gains=gains, model=model,
        )  # fmt: skip

    def check_values(self):
        try:
            A = np.asarray(self.A)
            k = np.asarray(self.coupling)
            kj = np.asarray(self.mode_gains)
            Ad = np.asarray(self.mode_A)
        except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            return  # built under a transform: values are checked where they are concrete
        for name in ("A", "B", "C", "mode_A", "mode_B", "mode_C"):
            if not np.all(np.isfinite(np.asarray(getattr(self, name)))):
                raise ValueError(f"{name} has NaN or inf entries")
        ev = np.linalg.eigvals(A)
        if np.any(ev.real > 1e-9):
            raise ValueError(
                f"A ({self.model}) must have no unstable eigenvalues (the open-loop aircraft is "
                f"stable; only the altitude integrator sits at 0), got max Re = "
                f"{ev.real.max():.4g}"
            )
        if Ad.size and np.any(np.linalg.eigvals(Ad).real >= 0):
            raise ValueError("mode_A must be Hurwitz (stable unmodeled modes)")
        _validate.check("coupling", k, "nonnegative", what="the unmodeled path's gain k")
        _validate.check("mode_gains", kj, "nonnegative", what="the per-mode gains kappa_j")

    def parameters(self) -> dict[str, Parameter]:
        """``Lambda``, ``coupling``, ``mode_gains`` (and the matrices ``A``, ``B``)."""
        return {
            "Lambda": Parameter(
                lambda p: p.Lambda, "positive", "control effectiveness (4.1)", unit="–"
            ),  # fmt: skip
            "coupling": Parameter(
                lambda p: p.coupling,
                "nonnegative",
                "unmodeled-mode coupling gain k (surrogate)",
                unit="–",
            ),
            "mode_gains": Parameter(
                lambda p: p.mode_gains,
                "nonnegative",
                "per-mode gains kappa_j (surrogate)",
                unit="–",
            ),  # fmt: skip
            "A": Parameter(lambda p: p.A, "real", "rigid model A (App. A)"),
            "B": Parameter(lambda p: p.B, "real", "rigid model B (App. A)"),
        }

    @property
    def n_modes(self) -> int:
        return self.mode_gains.shape[0]

    def initial_state(self, x=None):
        """A flat state: the rigid state `x` (default 0) and the unmodeled modes at rest."""
        x = jnp.zeros(self.n_x) if x is None else _validate.float_array(x)
        if x.shape != (self.n_x,):
            raise ValueError(f"x must have shape ({self.n_x},), got {x.shape}")
        return jnp.concatenate([x, jnp.zeros(self.n_state - self.n_x)])

    def unmodeled_input(self, state):
        r"""$g = k\,C_d\,\mathrm{diag}(\kappa)\,x_d$ (zero for the printed models)."""
        xd = state[self.n_x :]
        if xd.shape[0] == 0:
            return jnp.zeros((3,) + state.shape[1:], state.dtype)
        idx = np.asarray(self.mode_of_state)
        kappa = self.mode_gains[idx]  # (nd, *B)
        return self.coupling * matvec(self.mode_C, kappa * xd)

    def vector_field(self, t, state, u):
        r"""$[\dot x;\ \dot x_d]$ with the input held."""
        if jnp.shape(u)[:1] != (3,) or jnp.ndim(u) != jnp.ndim(state):
            raise ValueError(
                f"the flexible-UAV input [de, dT, df] must have shape (3,), got {jnp.shape(u)}"
            )
        if jnp.shape(state)[:1] != (self.n_state,):
            raise ValueError(
                f"state must have shape ({self.n_state},) ({self.n_x} rigid + "
                f"{self.n_state - self.n_x} unmodeled), got {jnp.shape(state)}"
            )
        x = state[: self.n_x]
        v = self.Lambda * (u + self.unmodeled_input(state))
        dx = matvec(self.A, x) + matvec(self.B, v)
        if self.n_state == self.n_x:
            return dx
        xd = state[self.n_x :]
        dxd = _block_jordan(self.mode_A, xd, self.mode_partner) + matvec(self.mode_B, u)
        return jnp.concatenate([dx, dxd])

    def output(self, state):
        r"""$y = [\bar u\ q\ h] = Cx$ (5.4), (5.6)."""
        return matvec(self.C, state[: self.n_x])

    def regulated_output(self, state):
        """The altitude $h$ (last row of $C$)."""
        return self.output(state)[2:3]

    def modeled_state(self, state):
        """The rigid state $x$."""
        return state[: self.n_x]


def _block_jordan(Ad, xd, partner):
    r"""$A_d x_d$ for a real Jordan form (1 × 1 and 2 × 2 blocks on the diagonal), as a diagonal
    and a partner term (`partner[i]`: the other state of state i's pair, or i): $2 n_d$
    multiplications instead of $n_d^2$."""
    n = Ad.shape[0]
    diag = jnp.stack([Ad[i, i] for i in range(n)])
    off = jnp.stack([Ad[i, j] if j != i else 0.0 * Ad[i, i] for i, j in enumerate(partner)])
    return diag * xd + off * xd[np.asarray(partner)]


def jordan_partners(Ad) -> tuple[int, ...]:
    """For each state of a real Jordan form, its pair's other state (itself if real); a clear
    error if `Ad` has couplings outside 2 × 2 diagonal blocks."""
    Ad = np.asarray(Ad)
    n = Ad.shape[0]
    partner = list(range(n))
    i = 0
    while i < n:
        if i + 1 < n and (Ad[i, i + 1] != 0 or Ad[i + 1, i] != 0):
            partner[i], partner[i + 1] = i + 1, i
            i += 2
        else:
            i += 1
    mask = np.eye(n, dtype=bool)
    mask[np.arange(n), partner] = True
    if np.any(Ad[~mask] != 0):
        raise ValueError(
            "mode_A must be in real Jordan form (1 x 1 and 2 x 2 blocks on the diagonal)"
        )
    return tuple(partner)


def _partners(Ad, mode_of_state) -> tuple[int, ...]:
    """`jordan_partners` of a concrete `Ad`; under a transform (a traced `Ad`), the pairs that
    `mode_of_state` gives (two consecutive states of one mode)."""
    if not mode_of_state:
        return ()
    try:
        return jordan_partners(np.asarray(Ad))
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        m = mode_of_state
        return tuple(
            i + 1 if i + 1 < len(m) and m[i + 1] == m[i] else i - 1 if i and m[i - 1] == m[i] else i
            for i in range(len(m))
        )
