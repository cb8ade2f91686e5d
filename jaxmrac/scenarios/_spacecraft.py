r"""The flexible-spacecraft examples of thesis §2.5, §3.5, §4.4 and §4.6 (Figs. 13–25).

**Design model** (derived; the thesis omits (2.84)–(2.85) and (4.52)–(4.53)). With
$z_1 = q$, $z_2 = 2\dot q$ and the linearisation at $q_0 = 1$ ($\bar Q_e = I_3$):

$$A = \begin{bmatrix} 0_3 & \tfrac12 I_3 \\ 0_3 & 0_3\end{bmatrix},\qquad
  B = \begin{bmatrix} 0_3 \\ J^{-1}\end{bmatrix}\ \text{(Ch. 2, torque input, (2.79)–(2.80))},
  \qquad B = \begin{bmatrix} 0_3 \\ I_3\end{bmatrix}\ \text{(Ch. 4, pseudo-control
  } u_1 = \bar QJ^{-1}u\text{, (4.50)–(4.51))},$$

$C = C_r = [I_3\ 0_3]$ (2.86), (4.54).

**Nominal design**: $K_x$ by LQR with $Q = I_6$, $R = 10^{-3}I_3$; the observer is the Kalman
filter (2.87)–(2.88) for $\Gamma = [0_3; I_3]$, process noise $Q_w = I_3$ (the thesis writes
$I_6$, which does not conform with a 6 × 3 $\Gamma$) and $R_v = 10^{-3}I_3$.
$K_r = -(C_r A_m^{-1} B)^{-1}$: this is the gain that gives zero steady-state error of the
reference model (2.13) ($y_m(\infty) = -C_rA_m^{-1}BK_r r = r$). The thesis prints
$-(C_rA_mB)^{-1}$, which here equals $-2J$ (Ch. 2) or $-2I_3$ (Ch. 4) — a negative gain that
would steer to $y_m(\infty) = -0.063\,r$ (Ch. 4); we read it as a typo for $A_m^{-1}$. Both
chapters give $K_r = 31.62\,I_3$.

**Adaptive elements** (thesis numbers as defaults):
  - Ch. 2 / 3 — (2.23), (3.1): bias + sigmoids of 11 taps of $y$ (potential 3) and 3 taps of
    $u$ (potential 0.2), $d = 0.015$ s, γ = 1000, μ = 2000, σ = 0.0005, $M = I_3$
    (μ̄ = 14168; thesis 14160). The Kim–Yucelen–Calise baseline ([41], Fig. 15) uses the same
    γ, μ, σ with bias + sigmoids of the 6 observer states; the thesis gives no potentials for
    it, we use 3 (the $y$ potential).
  - Ch. 4 — (4.10), (4.18)–(4.20), (4.59)–(4.62): three channels, $\hat W_1$ on the delay
    line ($n_y = 11$, $n_u = 5$, potentials 3 / 0.2, bias, $d = 0.005$ s, $\gamma_{W_1} = 10$,
    $\sigma_{W_1} = 0.005$), $\hat W_2$ on sigmoids of $\bar u_x = u_x/150$ with potential 25
    (no bias, (4.9)), $\hat D$ diagonal on $u_r = K_r r$; $\sigma_{W_2} = \sigma_d = 0.005$,
    μ = 3.2, $M = M_0$ of (2.29) (computed $-1.000\,I_3$, μ̄ = 5.24; thesis $-0.9659\,I_3$,
    5.42). $\gamma_{W_2} = 5$, $\gamma_d = 10$ by default (the full law of Fig. 23); set both
    to 0 for Figs. 21–22.

**μ-term divisor.** (2.23), (3.1), (4.59)–(4.60) divide $\zeta\zeta^T$ by $2\mu$; (4.18)–(4.20)
and (4.61) by $\mu$. `mu_divisor=None` uses the printed divisor of each channel's law (Ch. 2/3:
2; Ch. 4 unfiltered: 1, 1, 1; Ch. 4 filtered: 2, 2, 1); a number applies to all channels.
`docs/spacecraft.md` reports which choice reproduces the figures.

**Weight discretisation** (`weight_rule`, see `jaxmrac.control.laws`). For
the $\hat d_i$ law (4.20) with the thesis' numbers, $\Delta t\,\gamma_d u_{r_i}^2/\mu =
0.005 \cdot 10 \cdot 25.3^2/3.2 = 10 > 2$: forward Euler at the thesis' $\Delta t = 0.005$ is
numerically unstable (the continuous law has a 0.5 ms time constant). The default
``"zoh"`` advances each law exactly over the sample with $\zeta$ and $\tilde y$ held, which
for $\dot{\hat W} = \gamma[\zeta e^T - \sigma\hat W - \zeta\zeta^T\hat W/(c_\mu\mu)]$ is, with
$a = \gamma\sigma$, $b = \gamma/(c_\mu\mu)$, $s = |\zeta|^2$, $\varphi(z) = (1 - e^{-z})/z$:

$$\hat W_{k+1} = e^{-a\Delta t}\big[\hat W_k - b\Delta t\,\varphi(bs\Delta t)\,
  \zeta\zeta^T\hat W_k\big] + \gamma\Delta t\,\varphi((a + bs)\Delta t)\,\zeta e^T,$$

and, for a diagonal channel, the scalar version per $\hat d_i$. It equals forward Euler to
first order in $\Delta t$; ``"euler"`` is forward Euler (the wing rock's default).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import _validate, design
from ..control.basis import Activation
from ..control.delay_line import DelayLine
from ..control.error import FilteredError, OutputError
from ..control.laws import WEIGHT_RULES, AdaptiveElement, Channel
from ..control.nominal import NominalController, Observer
from ..plants.spacecraft import (
    DELTA_CH2,
    DELTA_CH4,
    INERTIA,
    MODE_DAMPING,
    MODE_FREQUENCIES,
    Spacecraft,
    attitude_quaternion,
    input_uncertainty,
    spacecraft_nominal_model,
)
from ..sim.reference import Step
from ..sim.sensors import BandLimitedWhiteNoise
from ..sim.system import ClosedLoop
from ._wing_rock import whole_samples

CHAPTERS = (2, 3, 4)
BASES = ("delay-line", "observer-states")
#: §2.5, §4.4: the attitude command (quaternion vector part)
COMMAND = (-0.5, -0.2, 0.8)
#: §3.5, §4.6: PSD of the attitude sensor noise
NOISE_PSD = 2e-4
#: §4.4: the input uncertainty of Figs. 22–25
LAMBDA_FIG22 = (1.2, 0.6, 1.2)


def spacecraft_design(chapter: int = 2, J=INERTIA, Q=None, R: float = 1e-3, Qw=None, Rv=1e-3):
    r"""Nominal design of §2.5 (chapters 2, 3) or §4.4 (chapter 4).

    Arguments:
        chapter: 2 or 3 (torque input, $B = [0; J^{-1}]$) or 4 (pseudo-control, $B = [0; I]$).
        J: inertia used in $B$ (Ch. 2/3).
        Q, R: LQR weights (default $I_6$, $10^{-3}I_3$).
        Qw, Rv: Kalman process / measurement noise covariances (default $I_3$, $10^{-3}I_3$)
            for $\Gamma = [0_3; I_3]$.

    Returns:
        dict with `A, B, C, Kx, Kr, L, Am, Ae, Gamma` and `Kr_printed`
        ($-(C_rA_mB)^{-1}$ as the thesis prints it, for the record).
    """
    _check_chapter(chapter)
    control = "pseudo" if chapter == 4 else "torque"
    A, B, C = spacecraft_nominal_model(J, control)
    Q = np.eye(6) if Q is None else np.asarray(Q, dtype=float)
    Qw = np.eye(3) if Qw is None else np.asarray(Qw, dtype=float)
    Kx, _, _ = design.lqr(A, B, Q, R * np.eye(3))
    G = np.vstack([np.zeros((3, 3)), np.eye(3)])
    L, _, _ = design.lqe(A, G, C, Qw, Rv * np.eye(3))
    Am = A - B @ Kx
    Kr = -np.linalg.inv(C @ np.linalg.solve(Am, B))
    Kr_printed = -np.linalg.inv(C @ Am @ B)
    return dict(
        A=A, B=B, C=C, Kx=Kx, Kr=Kr, L=L, Am=Am, Ae=A - L @ C, Gamma=G, Kr_printed=Kr_printed
    )


def spacecraft(
    chapter: int = 2,
    *,
    rigid: bool = False,
    linear: bool = False,
    inversion: str = "exact",
    adaptive: bool = True,
    basis: str = "delay-line",
    noise=None,
    filtered: bool | None = None,
    tau: float | None = None,
    filter_order: int = 1,
    Lambda=(1.0, 1.0, 1.0),
    gamma: float | None = None,
    sigma: float | None = None,
    mu: float | None = None,
    mu_divisor: float | None = None,
    M=None,
    Q0=None,
    gamma_W2: float | None = None,
    sigma_W2: float = 0.005,
    gamma_d: float | None = None,
    sigma_d: float = 0.005,
    ux_scale: float = 150.0,
    ux_potential: float = 25.0,
    delay: float | None = None,
    n_y_taps: int = 11,
    n_u_taps: int | None = None,
    y_potential: float = 3.0,
    u_potential: float = 0.2,
    observer_potential: float = 3.0,
    r=COMMAND,
    attitude0=(1.0, 0.0, 0.0, 0.0),
    dt: float = 0.005,
    J=INERTIA,
    delta=None,
    mode_frequencies=MODE_FREQUENCIES,
    mode_damping=MODE_DAMPING,
    weight_rule: str = "zoh",
    observer_rule: str = "euler",
    n_substeps: int = 1,
    integrator="rk4",
    divergence_bound: float = 1e4,
    error_bound: float = 0.5,
    allow_mu_above_mu_bar: bool = False,
) -> ClosedLoop:
    r"""The flexible-spacecraft closed loop of §2.5 / §3.5 / §4.4 / §4.6 (Figs. 13–25).

    Arguments:
        chapter: 2 (delay-line law (2.23), Figs. 13–16), 3 (the same with sensor noise and the
            filtered law (3.1)–(3.2), Figs. 17–18) or 4 (model inversion, input uncertainty,
            laws (4.18)–(4.20) / (4.59)–(4.62), Figs. 19–25).
        rigid: drop the flexible coupling ($\delta = 0$; Figs. 13, 14, 19).
        linear: simulate the linearised plant at $q_0 = 1$ (Fig. 19, "without
            nonlinearities").
        inversion: Ch. 4 model inversion, ``"exact"`` ($\tau = J\bar Q^{-1}\Lambda u_1$) or
            ``"linearised"`` ($\bar Q_e = I_3$; a diagnostic for Fig. 20).
        adaptive: augment the nominal controller (False: nominal only; Figs. 13, 19, 20).
        basis: ``"delay-line"`` (the thesis' method) or ``"observer-states"`` (the Kim et al.
            [41] baseline of Fig. 15; replaces the delay-line block $\hat W_1$).
        noise: sensor noise on the attitude: None (on for chapter 3 only), False, True (PSD
            $2\cdot10^{-4}$ on each axis, §3.5, §4.6) or the PSD, a scalar or shape `(3,)`.
        filtered: use the filtered error (3.2)/(4.62) (default: on for chapter 3 only).
        tau: filter time constant (default 0.5 s for chapters 2–3, 0.3 s for chapter 4).
        filter_order: number of cascaded first-order filters (higher-order filtering, §3.3).
        Lambda: input uncertainty $\mathrm{diag}(\lambda_i)$ (4.55), shape `(3,)`, entries > 0
            (Figs. 22–25: `LAMBDA_FIG22` = (1.2, 0.6, 1.2)).
        gamma, sigma: γ, σ of (2.23) (Ch. 2/3: 1000, 0.0005) or $\gamma_{W_1}$,
            $\sigma_{W_1}$ of (4.18) (Ch. 4: 10, 0.005).
        mu: μ (Ch. 2/3: 2000; Ch. 4: 3.2); must be < μ̄ of Lemma 2.2.1.
        mu_divisor: $c_\mu$ of $\zeta\zeta^T/(c_\mu\mu)$ for all channels; None: as printed
            (module docstring).
        M: output map of (2.17) (Ch. 2/3: $I_3$; Ch. 4: $M_0$ of (2.29)).
        Q0: $Q_0$ of (2.24) for μ̄ and $M_0$ (default $I_6$).
        gamma_W2, sigma_W2, gamma_d, sigma_d: gains of (4.19)–(4.20) (Ch. 4 only; defaults
            5, 0.005, 10, 0.005).
        ux_scale, ux_potential: $\bar u_x = u_x/150$ and its potential 25 (Ch. 4).
        delay: tap delay $d$ (Ch. 2/3: 0.015 s; Ch. 4: 0.005 s), a whole number of samples.
        n_y_taps, n_u_taps: taps of $y$ (11) and $u$ (Ch. 2/3: 3; Ch. 4: 5).
        y_potential, u_potential: activation potentials of the $y$ and $u$ taps (3, 0.2).
        observer_potential: potential of the observer-state baseline (3).
        r: attitude command, the quaternion vector part, shape `(3,)`, $|r| < 1$.
        attitude0: initial attitude, unit quaternion `(4,)` or vector part `(3,)`.
        dt: controller period (0.005 s).
        J, delta, mode_frequencies, mode_damping: plant data ((2.77), (2.78)/(4.56), §2.5).
        weight_rule: ``"zoh"`` (default, exact over the sample) or ``"euler"`` (the core's).
        observer_rule, n_substeps, integrator, divergence_bound: see `ClosedLoop`.
        error_bound: flag and freeze a run once a component of the attitude error
            $q_v - y_m$ exceeds it (`Status.error_bound`, see `ClosedLoop`). Default 0.5: a
            quaternion component 0.5 off is 60° of rotation ($2\arcsin 0.5$) off the reference
            model about that axis; a run that tumbles or drifts away (the nominal controller of
            Fig. 13 on the nonlinear plant, the Kim et al. baseline of Fig. 15) is flagged, the
            bounded runs of Figs. 14–25 stay below 0.39 (with noise) and 0.08 (without). The state
            bound cannot catch a tumble, since $|q| \le 1$. ``inf`` switches the check off.
        allow_mu_above_mu_bar: simulate even if μ ≥ μ̄.

    Returns:
        A `ClosedLoop`; simulate it with `jaxmrac.simulate(system, t_final, key=...)` (a key is
        required when noise is on).
    """
    _check_chapter(chapter)
    _validate.number("dt", dt, what="the controller period (s)")
    if basis not in BASES:
        raise ValueError(f"basis must be one of {BASES}, got {basis!r}")
    if weight_rule not in WEIGHT_RULES:
        raise ValueError(f"weight_rule must be one of {WEIGHT_RULES}, got {weight_rule!r}")
    ch4 = chapter == 4
    if not ch4:
        for name, v in (("gamma_W2", gamma_W2), ("gamma_d", gamma_d)):
            if v is not None:
                raise ValueError(
                    f"{name} is a gain of the Chapter 4 law (4.19)-(4.20); pass chapter=4"
                )
    lam = input_uncertainty(Lambda)
    r_arr = _command(r)
    quat0 = attitude_quaternion(attitude0)
    psd = _noise_psd(noise, chapter)
    filtered = (chapter == 3) if filtered is None else bool(filtered)
    if tau is None:
        tau = 0.3 if ch4 else 0.5
    _validate.number("tau", tau, what="the filter time constant of (3.2)/(4.62)")
    filter_order = _validate.positive_int("filter_order", filter_order)

    d = spacecraft_design(chapter, J=J)
    A, B, C = d["A"], d["B"], d["C"]
    if delta is None:
        delta = DELTA_CH4 if ch4 else DELTA_CH2
    delta = np.asarray(delta, dtype=float)
    if rigid:
        delta = np.zeros_like(delta)
    plant = Spacecraft(
        J=J,
        delta=delta,
        mode_frequencies=mode_frequencies,
        mode_damping=mode_damping,
        Lambda=lam,
        control="pseudo" if ch4 else "torque",
        linear=linear,
        inversion=inversion,
    )
    nominal = NominalController(Kx=jnp.asarray(d["Kx"]), Kr=jnp.asarray(d["Kr"]))
    observer = Observer(
        A=jnp.asarray(A), B=jnp.asarray(B), C=jnp.asarray(C), L=jnp.asarray(d["L"]),
        rule=observer_rule,
    )  # fmt: skip

    element = None
    if adaptive:
        element = _adaptive_element(
            chapter=chapter,
            d=d,
            basis=basis,
            filtered=filtered,
            tau=tau,
            filter_order=filter_order,
            gamma=gamma,
            sigma=sigma,
            mu=mu,
            mu_divisor=mu_divisor,
            M=M,
            Q0=Q0,
            gamma_W2=gamma_W2,
            sigma_W2=sigma_W2,
            gamma_d=gamma_d,
            sigma_d=sigma_d,
            ux_scale=ux_scale,
            ux_potential=ux_potential,
            delay=delay,
            n_y_taps=n_y_taps,
            n_u_taps=n_u_taps,
            y_potential=y_potential,
            u_potential=u_potential,
            observer_potential=observer_potential,
            dt=dt,
            weight_rule=weight_rule,
            allow_mu_above_mu_bar=allow_mu_above_mu_bar,
        )
    return ClosedLoop(
        plant=plant,
        nominal=nominal,
        observer=observer,
        reference=Step(r_arr),
        Cr=jnp.asarray(C),
        x0=plant.initial_state(quat0),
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
    *,
    chapter,
    d,
    basis,
    filtered,
    tau,
    filter_order,
    gamma,
    sigma,
    mu,
    mu_divisor,
    M,
    Q0,
    gamma_W2,
    sigma_W2,
    gamma_d,
    sigma_d,
    ux_scale,
    ux_potential,
    delay,
    n_y_taps,
    n_u_taps,
    y_potential,
    u_potential,
    observer_potential,
    dt,
    weight_rule,
    allow_mu_above_mu_bar,
):
    ch4 = chapter == 4
    A, B, C, L = d["A"], d["B"], d["C"], d["L"]
    Ae = A - L @ C
    Q0 = np.eye(6) if Q0 is None else np.asarray(Q0, dtype=float)
    gamma = (10.0 if ch4 else 1000.0) if gamma is None else gamma
    sigma = (0.005 if ch4 else 0.0005) if sigma is None else sigma
    mu = (3.2 if ch4 else 2000.0) if mu is None else mu
    gamma_W2 = 5.0 if gamma_W2 is None else gamma_W2
    gamma_d = 10.0 if gamma_d is None else gamma_d
    delay = (0.005 if ch4 else 0.015) if delay is None else delay
    n_u_taps = (5 if ch4 else 3) if n_u_taps is None else n_u_taps
    _validate.number("mu", mu, what="0 < mu < mu_bar (Lemma 2.2.1)")
    for name, v in (
        ("gamma", gamma),
        ("sigma", sigma),
        ("gamma_W2", gamma_W2),
        ("sigma_W2", sigma_W2),
        ("gamma_d", gamma_d),
        ("sigma_d", sigma_d),
    ):
        _validate.number(name, v, "nonnegative")
    n_y_taps = _validate.integer("n_y_taps", n_y_taps, 0)
    n_u_taps = _validate.integer("n_u_taps", n_u_taps, 0)
    if M is None:
        Mm = design.optimal_output_map(C, B, Ae, Q0) if ch4 else np.eye(3)
    else:
        Mm = np.asarray(M, dtype=float)
        Mm = Mm * np.eye(3) if Mm.ndim == 0 else Mm
        if Mm.shape != (3, 3):
            raise ValueError(f"M must be a scalar or have shape (3, 3), got {Mm.shape}")
    mb = design.mu_bar(Ae, B, Mm @ C, Q0)
    if mu >= mb and not allow_mu_above_mu_bar:
        raise ValueError(
            f"mu={mu} must be < mu_bar={mb:.4g} (chapter {chapter}) for Theorem 2.3.1 / 4.3.1; "
            "lower mu or pass allow_mu_above_mu_bar=True"
        )

    channels = []
    dl = None
    if basis == "delay-line":
        D = whole_samples("delay", delay, dt)
        dl = DelayLine(n_y=3, n_u=3, n_y_taps=n_y_taps, n_u_taps=n_u_taps, delay_samples=D)
        # one potential per signal: the delay line stores the activations (`cached_channel`)
        pots = [y_potential] * 3 + [u_potential] * 3
        channels.append(dict(basis=Activation(pots), gamma=gamma, sigma=sigma))
    else:
        obs = Activation([observer_potential] * 6)
        channels.append(dict(basis=obs, gamma=gamma, sigma=sigma, source="observer_state"))
    if ch4:
        ux = Activation([ux_potential] * 3, ux_scale, bias=False)
        ur = Activation([1.0] * 3, kind="linear", bias=False)
        channels.append(dict(basis=ux, gamma=gamma_W2, sigma=sigma_W2, source="u_x"))
        channels.append(
            dict(basis=ur, gamma=gamma_d, sigma=sigma_d, source="u_r", diagonal=True, name="D")
        )
    if mu_divisor is None:
        if ch4:
            divs = (2.0, 2.0, 1.0) if filtered else (1.0, 1.0, 1.0)  # (4.59)-(4.61) / (4.18)-(4.20)
        else:
            divs = (2.0,)  # (2.23), (3.1)
    else:
        _validate.number("mu_divisor", mu_divisor, what="the c in zeta zeta^T / (c mu)")
        divs = (float(mu_divisor),) * len(channels)
    channels = [Channel(**c, mu_divisor=dv) for c, dv in zip(channels, divs)]
    error = OutputError(Mm)
    if filtered:
        error = FilteredError(error, tau, filter_order)
    return AdaptiveElement(channels, error, mu, weight_rule=weight_rule, delay_line=dl)


def _check_chapter(chapter):
    if chapter not in CHAPTERS:
        raise ValueError(f"chapter must be one of {CHAPTERS}, got {chapter!r}")


def _command(r):
    arr = jnp.asarray(r, dtype=float)
    if arr.shape != (3,):
        raise ValueError(
            f"r must be the commanded quaternion vector part, shape (3,), got shape {arr.shape}"
        )
    nrm = float(jnp.linalg.norm(arr))
    if not nrm < 1.0:
        raise ValueError(f"r must have |r| < 1 (a quaternion vector part), got |r| = {nrm:.6g}")
    return arr


def _noise_psd(noise, chapter):
    return noise_psd(noise, chapter == 3, np.full(3, NOISE_PSD), "attitude axis")


def noise_psd(noise, default_on: bool, psd_on, outputs: str):
    r"""The sensor-noise PSD a scenario's `noise` argument asks for: None (on if `default_on`),
    False (off: None), True (`psd_on`) or the PSD itself, a scalar or one per output (shape of
    `psd_on`), nonnegative; `outputs` names the outputs for the message."""
    if noise is None:
        noise = default_on
    if noise is False:
        return None
    psd_on = np.asarray(psd_on, dtype=float)
    if noise is True:
        return psd_on
    psd = np.asarray(noise, dtype=float)
    if psd.ndim == 0:
        psd = np.full(psd_on.shape, float(psd))
    if psd.shape != psd_on.shape:
        raise ValueError(
            f"noise must be a bool or the PSD per {outputs}, a scalar or shape {psd_on.shape}, "
            f"got shape {psd.shape}"
        )
    _validate.check("noise PSD", psd, "nonnegative", what="band-limited white noise")
    return psd
