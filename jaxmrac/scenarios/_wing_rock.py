r"""The wing-rock example of thesis §2.4 with the thesis' numbers as defaults.

Nominal design (all on the linear model $\Delta = 0$, $x_d = 0$, $d_0 = 1$):
$K_x$ = LQR with $\bar Q = \mathrm{diag}(20, 2)$, $R = 5$ ($[2.0000, 2.0976]$);
$K_r = -(C_r A_m^{-1} B)^{-1} = 2$ (zero steady-state error);
observer poles κ times those of $A_m = A - BK_x$ (κ = 8 gives $L = [16.78, 128]$; the thesis
prints $[20.9762, 200]$, which is κ = 10 — see `docs/wing_rock.md`).

Adaptive element (2.23) with the delay-line basis (2.72): bias + 6 bipolar sigmoids of
$\xi = [\phi_n(t), \phi_n(t-d), \phi_n(t-2d), \phi_n(t-3d), u(t-dt), u(t-d-dt)]$,
$\phi_n = \phi/(\pi/2)$, $d = 0.15$ s, $dt = 0.005$ s. The thesis lists 5 potentials for 6
sigmoids (`a = [0.82 0.82 0.82 0.82 5]`); we read it as 0.82 for the four roll taps and 5 for
both input taps. γ = 1000, σ = 0.05/γ, μ = 70 (< μ̄ = 87.59 at κ = 8), M = 1.

The Kim–Yucelen–Calise baseline ("Ref [?]", (2.73)): bias + 2 sigmoids of the normalised
observer states, a = 0.82, σ = 0.005 as printed for Fig. 11.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .. import _validate, design
from ..control.basis import Activation
from ..control.delay_line import DelayLine
from ..control.error import OutputError, StateError
from ..control.laws import AdaptiveElement, Channel
from ..control.nominal import NominalController, Observer
from ..plants.wing_rock import B_COEFFS, F_MATRIX, G_MATRIX, WingRock
from ..sim.reference import Step
from ..sim.sensors import BandLimitedWhiteNoise
from ..sim.system import ClosedLoop

BASES = ("delay-line", "observer-states", "state-mrac")


def whole_samples(name: str, value: float, dt: float) -> int:
    """`value / dt` as an int, or a ValueError if it is not a whole number of samples."""
    dt = _validate.number("dt", dt, what="the controller period (s)")
    value = _validate.number(name, value, what="a time (s)")
    n = round(value / dt)
    if n < 1 or abs(n * dt - value) > 1e-9 * max(1.0, abs(value)):
        raise ValueError(
            f"{name}={value} must be a positive whole number of samples dt={dt} "
            f"(e.g. {max(n, 1) * dt:g})"
        )
    return n


def _sigma(gamma: float) -> float:
    """The default σ = 0.05/γ of §2.4 (0 for γ = 0, a block that does not adapt)."""
    return 0.05 / gamma if gamma > 0 else 0.0


def wing_rock_design(kappa: float = 8.0, Qbar=(20.0, 2.0), R: float = 5.0):
    """Nominal design of §2.4: returns dict with A, B, C, Kx, Kr, L, Am."""
    A, B, C = WingRock.nominal_model()
    Kx, _, _ = design.lqr(A, B, np.diag(Qbar), np.array([[R]]))
    Am = A - B @ Kx
    Kr = -np.linalg.inv(C @ np.linalg.solve(Am, B))
    L = design.observer_gain_kappa(A, B, C, Kx, kappa)
    return dict(A=A, B=B, C=C, Kx=Kx, Kr=Kr, L=L, Am=Am)


class _ObserverGain:
    """κ -> {"L": L(κ)} of the wing rock's nominal design (`observer_gain_kappa_jax`)."""

    def __init__(self, A, B, C, Kx):
        self.A, self.B, self.C, self.Kx = (jnp.asarray(m) for m in (A, B, C, Kx))

    def __call__(self, kappa):
        return {"L": design.observer_gain_kappa_jax(self.A, self.B, self.C, self.Kx, kappa)}


def wing_rock_observer_speed(kappa: float = 8.0):
    r"""The observer speed-up κ of §2.4 as a tunable `jaxmrac.tuning.Design`: it sets the
    observer gain $L(\kappa)$ whose poles are κ times those of $A_m = A - BK_x$ (Ackermann,
    differentiable: $L = [2.0976\kappa, 2\kappa^2]^T$), so that
    ``jm.tuning.tune(jm.scenarios.wing_rock(kappa=8.0, mu=85.0),
    (jm.scenarios.wing_rock_observer_speed(8.0), "mu"), ...)`` tunes κ with μ kept below
    μ̄(L(κ)) of (2.24). `kappa` must be the value the system was built with."""
    from ..tuning import Design  # (tuning builds on the simulation, not the other way)

    _validate.number("kappa", kappa, what="the observer speed-up")
    d = wing_rock_design(kappa)
    return Design("kappa", float(kappa), _ObserverGain(d["A"], d["B"], d["C"], d["Kx"]))


def wing_rock(
    *,
    uncertainty: bool = True,
    unmodeled: bool = True,
    adaptive: bool = True,
    basis: str = "delay-line",
    r0_deg: float = 60.0,
    dt: float = 0.005,
    delay: float = 0.15,
    kappa: float = 8.0,
    gamma: float = 1000.0,
    sigma: float | None = None,
    mu: float = 70.0,
    M: float = 1.0,
    Q0=None,
    potentials=None,
    normalisation: float = math.pi / 2,
    n_y_taps: int = 4,
    n_u_taps: int = 2,
    b=B_COEFFS,
    F=F_MATRIX,
    G=G_MATRIX,
    observer_rule: str = "euler",
    n_substeps: int = 1,
    integrator="rk4",
    noise_psd: float | None = None,
    divergence_bound: float = 1e4,
    error_bound: float = math.pi / 3,
    allow_mu_above_mu_bar: bool = False,
) -> ClosedLoop:
    r"""The wing-rock closed loop of §2.4 (Figs. 7–12).

    Arguments:
        uncertainty: include $\Delta(x)$ (2.68) (False: the linear nominal model, Fig. 7).
        unmodeled: couple the unmodeled dynamics (2.69)–(2.70).
        adaptive: augment the nominal controller with the adaptive element.
        basis: ``"delay-line"`` (the thesis' method), ``"observer-states"`` (the Kim et al.
            baseline of Fig. 11) or ``"state-mrac"`` (classical state-feedback σ-modification
            MRAC with the true state and the reference model, for comparison).
        r0_deg: step command in degrees.
        dt, delay: controller period and tap delay $d$ (a whole number of samples).
        kappa: observer poles κ times faster than $A_m$.
        gamma, sigma, mu, M: adaptation gain, σ-modification (default 0.05/γ for the delay line,
            0.005 for the observer-state baseline as printed; γ = 0 switches the adaptation
            off, and the delay line's default σ is then 0), μ, output map.
        Q0: $Q_0$ of (2.24) used for the μ̄ check (default $I_2$).
        potentials: activation potentials of the delay line, one per regressor (default: 0.82
            on every φ tap and 5 on every u tap, given per signal, `AdaptiveElement.cached_channel`).
        divergence_bound: flag and freeze a run once a state leaves $|s| < 10^4$ (see
            `ClosedLoop`): a wing rock that diverges reaches it within a few seconds.
        error_bound: flag and freeze a run once $|\phi - y_m|$ exceeds it (`Status.error_bound`,
            see `ClosedLoop`). Default $\pi/3$: a roll angle 60° off the reference model (as
            far off as the whole 60° command) has lost the command; the bounded runs of
            Figs. 9–12 stay within 42°. ``inf`` switches the check off.
        noise_psd: PSD of band-limited white noise on the roll measurement (None: no noise).
        allow_mu_above_mu_bar: by default μ ≥ μ̄(κ, M, Q0) is an error (Theorem 2.3.1 needs
            μ < μ̄); set True to simulate anyway.
    """
    _validate.number("dt", dt, what="the controller period (s)")
    if basis not in BASES:
        raise ValueError(f"basis must be one of {BASES}, got {basis!r}")
    _validate.number("mu", mu, what="0 < mu < mu_bar (Lemma 2.2.1)")
    gamma = _validate.number("gamma", gamma, "nonnegative", what="the adaptation gain (0: off)")
    _validate.number("kappa", kappa, what="the observer speed-up")
    d = wing_rock_design(kappa)
    A, B, C = d["A"], d["B"], d["C"]
    plant = WingRock(
        b=b, F=F, G=G, delta_gain=1.0 if uncertainty else 0.0, xd_gain=1.0 if unmodeled else 0.0
    )
    nominal = NominalController(Kx=d["Kx"], Kr=d["Kr"])
    observer = Observer(
        A=A,
        B=B,
        C=C,
        L=d["L"],
        rule=observer_rule,
    )
    Q0 = np.eye(2) if Q0 is None else np.asarray(Q0, dtype=float)
    Mm = np.atleast_2d(np.asarray(M, dtype=float))
    _validate.check("M", Mm, "real", what="the output map of (2.17)")

    element = None
    if adaptive:
        if basis != "state-mrac":
            mb = design.mu_bar(A - d["L"] @ C, B, Mm @ C, Q0)
            if mu >= mb and not allow_mu_above_mu_bar:
                raise ValueError(
                    f"mu={mu} must be < mu_bar={mb:.4g} (kappa={kappa}, M={M}) for Theorem "
                    f"2.3.1; lower mu or pass allow_mu_above_mu_bar=True"
                )
        if basis == "delay-line":
            D = whole_samples("delay", delay, dt)
            dl = DelayLine(n_y=1, n_u=1, n_y_taps=n_y_taps, n_u_taps=n_u_taps, delay_samples=D)
            if potentials is None:  # one per signal (φ, u): the delay line stores activations
                a, scale = [0.82, 5.0], [normalisation, 1.0]
            else:  # one per regressor
                a, scale = potentials, [normalisation] * n_y_taps + [1.0] * n_u_taps
            ch = Channel(Activation(a, scale), gamma, _sigma(gamma) if sigma is None else sigma)
            element = AdaptiveElement([ch], OutputError(Mm), mu, delay_line=dl)
        elif basis == "observer-states":
            a = [0.82, 0.82] if potentials is None else potentials
            ch = Channel(
                Activation(a, normalisation),
                gamma,
                0.005 if sigma is None else sigma,
                source="observer_state",
            )
            element = AdaptiveElement([ch], OutputError(Mm), mu)
        else:
            Am = d["Am"]
            Pm = design.lyap(Am.T, np.eye(2))
            a = [0.82, 0.82] if potentials is None else potentials
            ch = Channel(
                Activation(a, normalisation),
                gamma,
                _sigma(gamma) if sigma is None else sigma,
                source="state",
            )
            element = AdaptiveElement([ch], StateError(B.T @ Pm), jnp.inf)
    return ClosedLoop(
        plant=plant,
        nominal=nominal,
        observer=observer,
        reference=Step([math.radians(r0_deg)]),
        Cr=C,
        x0=np.zeros(4),
        xhat0=np.zeros(2),
        dt=dt,
        adaptive=element,
        noise=None if noise_psd is None else BandLimitedWhiteNoise(jnp.array([noise_psd])),
        n_substeps=n_substeps,
        integrator=integrator,
        divergence_bound=divergence_bound,
        error_bound=error_bound,
    )
