r"""The flexible-UAV altitude-control examples of thesis Ch. 5 (§5.3–5.5, Figs. 26–35).

**Design model** (5.5)–(5.9), state $x^* = [\bar u\ \alpha\ q\ \theta\ h\ x_{int}]$:

$$A^* = \begin{bmatrix} A & 0 & 0\\ C_h & 0 & 0\\ 0 & -1 & 0\end{bmatrix},\quad
  C_h = [0\ {-U_0}\ 0\ U_0],\quad B^* = \begin{bmatrix} B\\ 0\\ 0\end{bmatrix},\quad
  B^*_r = e_6,\quad C^*_s = \begin{bmatrix} C & 0 & 0\\ 0 & 1 & 0\\ 0 & 0 & 1\end{bmatrix},$$

$(A, B, C)$ of (A.1)–(A.3), $\dot x_{int} = h_c - h$ (5.8) (the printed "$-\tilde C_r$" of
(5.9) must be $-C_r$ to agree with (5.8)), $y_s = [\bar u\ q\ h\ x_{int}]$, $U_0 = 58$ ft/s
(inferred, `jaxmrac.plants.flexible_uav`).

**Nominal control** $u_n = -K_{x^*}\hat x^*$, $K_r = 0$: the printed (5.11) "$u_n = K\hat x$"
with the printed $K_{x^*}$ (5.10) is unstable (the printed K is the LQR gain of MATLAB's
convention, $u = -Kx$); with the minus sign of (2.11) it is stable. $K_{x^*}$ is LQR with
$\bar Q = \mathrm{diag}(0, 0, 0, 1, 1, 0.01)$, $R = 10^2\,\mathrm{diag}(1/20, 1/100, 1/20)$
(`gains="lqr"` recomputes it; `"printed"` is (5.10)).

**Weights** are advanced with ``weight_rule="zoh"`` (exact over the sample, as for the
spacecraft): forward Euler of (2.23) is unstable here, $\Delta t\,\gamma|\zeta|^2/(2\mu)$
reaches $0.004\cdot1000\cdot300/70 = 17 > 2$.

**Which second output** (`measurement`): the text says $q$ ((5.4), (A.3)); the printed $L$
(5.14) and $M$ (5.20) are the Kalman gain and the normalised $M_0$ of a design that measures
α (below). The default is α, so that the printed design is used as it was computed (the
4-state models then measure α too; the 9-state model's rows are used as printed); ``"q"``
gives the text's output with $L$ and $M$ recomputed for it. With the printed $L$, $M$ and a
$q$-measuring plant the adaptive loop diverges on the 41-surrogate at $k = 1$, where the
consistent loop is bounded (`docs/flexible_uav.md`).

**Observer** (5.12)–(5.16): $\dot{\hat x}^* = A^*\hat x^* + B^*u_n + B^*_r h_c +
L(y_s - C^*_s\hat x^*)$, the controller's own integrator measured as the fourth output. $L$
is the Kalman gain for process noise $W = B^*B^{*T}$ (the printed "$\Gamma_w = \rho^2(B^* +
B^{*T})$" of (5.13) does not conform) and $R_v = 10^{-3}\,\mathrm{diag}(1, 1, 0.1, 1)$.
The printed $L$ (5.14) is the Kalman gain of this recipe **for a second measurement α, not
q** (its structure $L R_v = P C^{*T}_s$ with $P$ symmetric forces it). `observer_gain=
"printed"` uses (5.14) whatever the measurement; `"kalman"` recomputes it for the chosen one.

**Adaptive element** (§5.4): bias + sigmoids (2.72) of $n_y = 44$ taps of $y_s$ (potential
0.5) and $n_u = 41$ taps of $u$ (potential 2; 43 in §5.5, as printed there), $d = 0.004$ s
$= \Delta t$, so that $4\cdot44 + 3\cdot41 + 1 = 300$ basis functions (306 with 43 taps);
γ = 1000, μ = 35, σ = 2.5·10⁻⁵; $M$ (5.20) $= M_0/\|M_0\|_F$ of (2.29) with $Q_0 = I$
(`M="printed"`, the printed matrix, or ``"M0-normalised"``, computed; ``"M0"`` is $M_0$
itself, not normalised: $\|M_0\|_F = 0.023$, μ̄ = 4390 instead of 601). Ch. 4 (§5.5): $\hat W_2$ on sigmoids of $\hat x^*$ with potential
1/50, no bias, as §5.5 prints it ("activation potential for $\hat x$ is chosen as 1/50"; the
theory's (4.8)–(4.9) write $\zeta(u_x)$), $\gamma_{W_2} =
0$ (Fig. 32) or 10 (Fig. 33), $\sigma_{W_2} = 2.5\cdot10^{-5}$; $K_r = 0$ so the $\hat D$ law
(4.20) is not used. Every unstated choice is listed in `docs/flexible_uav.md`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import _validate, design
from ..control.basis import Activation
from ..control.delay_line import DelayLine
from ..control.error import FilteredError, OutputError
from ..control.laws import WEIGHT_RULES, AdaptiveElement, Channel
from ..control.nominal import IntegralController, Observer
from ..plants.flexible_uav import MEASUREMENTS, MODELS, U0, FlexibleUAV, longitudinal_model
from ..sim.reference import Step
from ..sim.sensors import BandLimitedWhiteNoise
from ..sim.system import ClosedLoop
from ._spacecraft import noise_psd
from ._wing_rock import whole_samples

CHAPTERS = (2, 3, 4)

#: (5.10) as printed (u_n = -K x*)
K_PRINTED = (
    (-32.08, 12.14, -21.29, -57.79, -0.48, 0.03),
    (-53.72, 2.70, -4.79, -5.98, -0.53, 0.01),
    (10.58, -7.51, 9.27, 28.32, 0.32, -0.03),
)
#: (5.14) as printed
L_PRINTED = (
    (0.0131, 0.0019, -0.0440, 0.0008),
    (0.0019, 0.0601, -1.2634, -0.0001),
    (0.0033, 0.0111, 0.1104, 0.0000),
    (0.0024, 0.0226, 0.4786, -0.0005),
    (-0.0044, -0.1263, 14.2060, -0.0996),
    (0.0008, -0.0001, -0.9960, 0.3162),
)
#: (5.20) as printed
M_PRINTED = (
    (0.2472, -0.0181, 0.0190, 0.0016),
    (-0.5874, 0.0014, -0.0053, 0.0001),
    (-0.0289, -0.7682, 0.0347, 0.0003),
)
#: §5.3: LQR weights, Kalman measurement covariance
QBAR = (0.0, 0.0, 0.0, 1.0, 1.0, 0.01)
R_LQR = (100.0 / 20.0, 100.0 / 100.0, 100.0 / 20.0)
RV = (1e-3, 1e-3, 1e-4, 1e-3)
#: §5.4, §5.5
MU_BAR_PRINTED = 98.3
C_PRINTED = 28.3
LAMBDA_FIG32 = (1.5, 0.8, 1.3)
#: §5.4 (Figs. 30–31): PSD on u/U0 and q; §5.5 (Figs. 34–35): on every output
NOISE_PSD_CH3 = (1e-3, 1e-3, 0.0)
NOISE_PSD_CH4 = 1e-7
#: default command: a unit altitude step (ft); the thesis does not print its command
COMMAND = 1.0


def design_model(U0: float = U0, measurement: str = "alpha"):
    r"""$(A^*, B^*, B^*_r, C^*_s)$ of (5.9) (module docstring)."""
    if measurement not in MEASUREMENTS:
        raise ValueError(f"measurement must be one of {MEASUREMENTS}, got {measurement!r}")
    A, B, _ = longitudinal_model(U0)
    As = np.zeros((6, 6))
    As[:5, :5] = A
    As[5, 4] = -1.0  # x_int' = h_c - h (5.8)
    Bs = np.vstack([B, np.zeros((1, 3))])
    Br = np.zeros((6, 1))
    Br[5, 0] = 1.0
    Cs = np.zeros((4, 6))
    Cs[0, 0] = 1.0
    Cs[1, 2 if measurement == "q" else 1] = 1.0
    Cs[2, 4] = 1.0
    Cs[3, 5] = 1.0
    return As, Bs, Br, Cs


def flexible_uav_design(
    U0: float = U0,
    measurement: str = "alpha",
    gains: str = "printed",
    observer_gain: str | None = None,
    M: str | None = None,
    Q0=None,
):
    r"""The nominal and adaptive design numbers of §5.3–5.4.

    Arguments:
        U0: trim speed (ft/s; inferred 58).
        measurement: the second measurement, ``"alpha"`` (default: the one the printed $L$
            and $M$ were computed for) or ``"q"`` (as (5.4) and (A.3) print it).
        gains: ``"printed"`` ($K_{x^*}$ of (5.10)) or ``"lqr"`` (recomputed with $\bar Q$, $R$).
        observer_gain: ``"printed"`` ($L$ of (5.14)) or ``"kalman"`` (recomputed, $W =
            B^*B^{*T}$, $R_v$); default: printed for α, recomputed for $q$ (the printed $L$ is
            not a Kalman gain for the $q$ measurement).
        M: ``"printed"`` ((5.20)), ``"M0"`` ($M_0$ of (2.29) for `Q0`) or ``"M0-normalised"``
            ($M_0/\|M_0\|_F$); default: printed for α, ``"M0-normalised"`` for $q$.
        Q0: $Q_0$ of (2.24) for $M_0$ and μ̄ (default $I_6$).

    Returns:
        dict with `A, B, Br, C` (the design model), `Kx, L, M, Ae, Q0`, `K_lqr`, `L_kalman`,
        `M0`, `mu_bar`.
    """
    alpha = measurement == "alpha"
    observer_gain = ("printed" if alpha else "kalman") if observer_gain is None else observer_gain
    M = ("printed" if alpha else "M0-normalised") if M is None else M
    for name, v, ok in (
        ("gains", gains, ("printed", "lqr")),
        ("observer_gain", observer_gain, ("printed", "kalman")),
        ("M", M, ("printed", "M0", "M0-normalised")),
    ):
        if v not in ok:
            raise ValueError(f"{name} must be one of {ok}, got {v!r}")
    As, Bs, Br, Cs = design_model(U0, measurement)
    K_lqr, _, _ = design.lqr(As, Bs, np.diag(QBAR), np.diag(R_LQR))
    L_kal, _, _ = design.lqe(As, Bs, Cs, np.eye(3), np.diag(RV))
    Kx = np.array(K_PRINTED) if gains == "printed" else K_lqr
    L = np.array(L_PRINTED) if observer_gain == "printed" else L_kal
    Ae = As - L @ Cs
    Q0 = np.eye(6) if Q0 is None else np.asarray(Q0, dtype=float)
    M0 = design.optimal_output_map(Cs, Bs, Ae, Q0)
    Mm = {"printed": np.array(M_PRINTED), "M0": M0, "M0-normalised": M0 / np.linalg.norm(M0)}[M]
    mb = design.mu_bar(Ae, Bs, Mm @ Cs, Q0)
    return dict(
        A=As, B=Bs, Br=Br, C=Cs, Kx=Kx, L=L, M=Mm, Ae=Ae, Q0=Q0, K_lqr=K_lqr, L_kalman=L_kal,
        M0=M0, mu_bar=mb,
    )  # fmt: skip


def flexible_uav(
    model: str = "45-surrogate",
    chapter: int = 2,
    *,
    adaptive: bool = True,
    measurement: str = "alpha",
    gains: str = "printed",
    observer_gain: str | None = None,
    M: str | None = None,
    Q0=None,
    U0: float = U0,
    coupling: float = 1.0,
    mode_gains=None,
    Lambda=None,
    noise=None,
    filtered: bool | None = None,
    tau: float = 0.1,
    filter_order: int = 1,
    gamma: float = 1000.0,
    sigma: float = 2.5e-5,
    mu: float = 35.0,
    mu_divisor: float | None = None,
    gamma_W2: float = 10.0,
    sigma_W2: float = 2.5e-5,
    x_potential: float = 1.0 / 50.0,
    delay: float = 0.004,
    n_y_taps: int = 44,
    n_u_taps: int | None = None,
    y_potential: float = 0.5,
    u_potential: float = 2.0,
    h_c: float = COMMAND,
    dt: float = 0.004,
    weight_rule: str = "zoh",
    observer_rule: str = "euler",
    n_substeps: int = 1,
    integrator="rk4",
    divergence_bound: float = 1e8,
    error_bound: float | None = None,
    allow_mu_above_mu_bar: bool = False,
) -> ClosedLoop:
    r"""The flexible-UAV altitude loop of §5.3–5.5 (Figs. 26–35).

    Arguments:
        model: ``"4-state"`` (Fig. 26), ``"9-state"`` (Fig. 27) or ``"45-surrogate"`` (Figs.
            28–35; **a surrogate** for the incompletely printed 44-state model,
            `jaxmrac.plants.flexible_uav`).
        chapter: 2 (law (2.23), Fig. 29), 3 (sensor noise on $\bar u$ and $q$, PSD $10^{-3}$,
            and the filtered law (3.1)–(3.2) with τ = 0.1, Figs. 30–31) or 4 (input
            uncertainty, laws (4.18)–(4.19) / (4.59)–(4.60), Figs. 32–35).
        adaptive: augment the nominal controller (False: Figs. 26–28).
        measurement, gains, observer_gain, M, Q0, U0: the design readings of
            `flexible_uav_design` (defaults: the printed gains, with the α measurement they
            were designed for).
        coupling, mode_gains: $k$ and $\kappa_j$ of the surrogates (default $k = 1$, above the
            45-surrogate's nominal stability boundary $k = 0.88$, `docs/flexible_uav.md`).
        Lambda: control effectiveness $\mathrm{diag}(\lambda_i)$ (default $I$; Figs. 32–35:
            `LAMBDA_FIG32` = (1.5, 0.8, 1.3), the chapter 4 default).
        noise: sensor noise: None (chapter 3: PSD $10^{-3}$ on $\bar u$, $q$; otherwise off),
            False, True (the chapter's PSD; chapter 4: $10^{-7}$ on every output) or the PSD,
            a scalar or shape `(3,)` for $[\bar u, q, h]$.
        filtered: the filtered error (3.2)/(4.62) (default: on for chapter 3 only).
        tau, filter_order: the filter's time constant (0.1 s, §5.4) and order.
        gamma, sigma, mu: γ, σ, μ of (2.23) ($\gamma_{W_1}$, $\sigma_{W_1}$ in chapter 4).
        mu_divisor: $c_\mu$ of $\zeta\zeta^T/(c_\mu\mu)$; None: as printed ((2.23), (3.1),
            (4.59)–(4.60): 2; (4.18)–(4.19): 1).
        gamma_W2, sigma_W2, x_potential: the $\hat W_2$ block of chapter 4 (10, 2.5e-5, 1/50).
        delay, n_y_taps, n_u_taps, y_potential, u_potential: the delay line (0.004 s, 44 taps
            of $y_s$, 41 taps of $u$ (43 in chapter 4, §5.5), potentials 0.5 and 2).
        h_c: the altitude step command (ft; not printed, default 1; nonzero).
        dt: controller period (0.004 s: $d = \Delta t$, one sample between taps).
        weight_rule, observer_rule, n_substeps, integrator: see `ClosedLoop`, `AdaptiveElement`.
        divergence_bound: state bound (default $10^8$: the 9-state model's modal states are
            about $10^3$ times $h$, App. B's scaling).
        error_bound: flag and freeze a run whose altitude error $|h - h_m|$ exceeds it
            (default $10\,|h_c|$: ten times the command, the loop has lost it).
        allow_mu_above_mu_bar: simulate even if μ ≥ μ̄.

    Returns:
        A `ClosedLoop`.
    """
    if chapter not in CHAPTERS:
        raise ValueError(f"chapter must be one of {CHAPTERS}, got {chapter!r}")
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")
    _validate.number("dt", dt, what="the controller period (s)")
    h_c = _validate.number("h_c", h_c, "real", what="the altitude command (ft)")
    if h_c == 0.0 and error_bound is None:
        raise ValueError("h_c must be nonzero for the default error_bound = 10 |h_c|; pass "
                         "error_bound too")  # fmt: skip
    if weight_rule not in WEIGHT_RULES:
        raise ValueError(f"weight_rule must be one of {WEIGHT_RULES}, got {weight_rule!r}")
    ch4 = chapter == 4
    if Lambda is None:
        Lambda = LAMBDA_FIG32 if ch4 else (1.0, 1.0, 1.0)
    if error_bound is None:
        error_bound = 10.0 * abs(h_c)
    filtered = (chapter == 3) if filtered is None else bool(filtered)
    _validate.number("tau", tau, what="the filter time constant of (3.2)")
    psd = _noise_psd(noise, chapter)
    if not model.endswith("surrogate") and (
        np.any(np.asarray(coupling) != 1.0) or mode_gains is not None
    ):
        raise ValueError(
            f"coupling and mode_gains belong to the surrogates (45-surrogate, 41-surrogate), "
            f"not {model!r}"
        )
    plant = FlexibleUAV.from_model(
        model, U0=U0, measurement=measurement, Lambda=Lambda, coupling=coupling,
        mode_gains=mode_gains,
    )  # fmt: skip
    d = flexible_uav_design(U0, measurement, gains, observer_gain, M, Q0)
    nominal = IntegralController(
        Kx=d["Kx"], Ki=np.zeros((3, 1)), Kr=np.zeros((3, 1)), Ci=[[0.0, 0.0, 1.0]],
        observed=True,
    )  # fmt: skip
    observer = Observer(A=d["A"], B=d["B"], C=d["C"], L=d["L"], Br=d["Br"], rule=observer_rule)
    element = None
    if adaptive:
        element = _adaptive_element(
            d, chapter=chapter, filtered=filtered, tau=tau, filter_order=filter_order,
            gamma=gamma, sigma=sigma, mu=mu, mu_divisor=mu_divisor, gamma_W2=gamma_W2,
            sigma_W2=sigma_W2, x_potential=x_potential, delay=delay, n_y_taps=n_y_taps,
            n_u_taps=n_u_taps, y_potential=y_potential, u_potential=u_potential, dt=dt,
            weight_rule=weight_rule, allow=allow_mu_above_mu_bar,
        )  # fmt: skip
    Cr = np.zeros((1, 6))
    Cr[0, 4] = 1.0
    return ClosedLoop(
        plant=plant,
        nominal=nominal,
        observer=observer,
        reference=Step(jnp.asarray([h_c])),
        Cr=Cr,
        x0=plant.initial_state(),
        xhat0=jnp.zeros(6),
        dt=dt,
        adaptive=element,
        noise=None if psd is None else BandLimitedWhiteNoise(psd),
        n_substeps=n_substeps,
        integrator=integrator,
        divergence_bound=divergence_bound,
        error_bound=error_bound,
    )


def _adaptive_element(
    d, *, chapter, filtered, tau, filter_order, gamma, sigma, mu, mu_divisor, gamma_W2,
    sigma_W2, x_potential, delay, n_y_taps, n_u_taps, y_potential, u_potential, dt,
    weight_rule, allow,
):  # fmt: skip
    ch4 = chapter == 4
    _validate.number("mu", mu, what="0 < mu < mu_bar (Lemma 2.2.1)")
    for name, v in (("gamma", gamma), ("sigma", sigma), ("gamma_W2", gamma_W2),
                    ("sigma_W2", sigma_W2)):  # fmt: skip
        _validate.number(name, v, "nonnegative")
    for name, v in (("y_potential", y_potential), ("u_potential", u_potential),
                    ("x_potential", x_potential)):  # fmt: skip
        _validate.number(name, v, what="an activation potential of (2.72)")
    if n_u_taps is None:
        n_u_taps = 43 if ch4 else 41
    n_y_taps = _validate.integer("n_y_taps", n_y_taps, 0)
    n_u_taps = _validate.integer("n_u_taps", n_u_taps, 0)
    if d["mu_bar"] <= mu and not allow:
        raise ValueError(
            f"mu={mu} must be < mu_bar={d['mu_bar']:.4g} for Theorem 2.3.1 / 4.3.1; lower mu "
            "or pass allow_mu_above_mu_bar=True"
        )
    D = whole_samples("delay", delay, dt)
    dl = DelayLine(n_y=4, n_u=3, n_y_taps=n_y_taps, n_u_taps=n_u_taps, delay_samples=D)
    pots = [y_potential] * 4 + [u_potential] * 3  # one per signal: y_s = [u/U0, q, h, x_int], u
    channels = [dict(basis=Activation(pots), gamma=gamma, sigma=sigma)]
    if ch4:
        xb = Activation([x_potential] * 6, bias=False)
        channels.append(dict(basis=xb, gamma=gamma_W2, sigma=sigma_W2, source="observer_state",
                             name="W2"))  # fmt: skip
    if mu_divisor is None:
        divs = ((2.0, 2.0) if filtered else (1.0, 1.0)) if ch4 else (2.0,)
    else:
        _validate.number("mu_divisor", mu_divisor, what="the c in zeta zeta^T / (c mu)")
        divs = (float(mu_divisor),) * len(channels)
    channels = [Channel(**c, mu_divisor=dv) for c, dv in zip(channels, divs)]
    error = OutputError(d["M"])
    if filtered:
        error = FilteredError(error, tau, _validate.positive_int("filter_order", filter_order))
    return AdaptiveElement(channels, error, mu, weight_rule=weight_rule, delay_line=dl)


def _noise_psd(noise, chapter):
    on = NOISE_PSD_CH4 * np.ones(3) if chapter == 4 else NOISE_PSD_CH3
    return noise_psd(noise, chapter == 3, on, "output [u/U0, q, h]")
