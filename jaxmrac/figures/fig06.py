r"""Figure 6 of the thesis: the limit $\bar\mu$ versus the observer speed-up $\kappa$ (wing rock, §2.4).

The nominal design of §2.4: the wing-rock model (2.67) linearised with $\Delta = 0$, $x_d = 0$
($A = [[0, 1], [0, 0]]$, $B = [0; 1]$, $C = [1, 0]$), $K_x$ from LQR with
$\bar Q = \mathrm{diag}(20, 2)$, $R = 5$, the observer $L$ placing the poles of
$A_e = A - L C$ at $\kappa$ times those of $A_m = A - B K_x$, output map $M = 1$ ($C_e = C$),
and $\bar\mu$ from Lemma 2.2.1 for $Q_0 = I_2$.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..design import lqr, mu_bar, observer_gain_kappa
from ._plot import figure, save
from ._report import Claim, FigureReport

__all__ = ["WING_ROCK_A", "WING_ROCK_B", "WING_ROCK_C", "mu_bar_vs_kappa", "reproduce"]

WING_ROCK_A = np.array([[0.0, 1.0], [0.0, 0.0]])
WING_ROCK_B = np.array([[0.0], [1.0]])
WING_ROCK_C = np.array([[1.0, 0.0]])

THESIS_KAPPA = 8.0
THESIS_MU_BAR = 87.59
THESIS_L = (20.9762, 200.0)


def _wing_rock_kx() -> np.ndarray:
    Kx, _, _ = lqr(WING_ROCK_A, WING_ROCK_B, np.diag([20.0, 2.0]), 5.0)
    return Kx


def mu_bar_vs_kappa(kappas, Q0=None, *, rtol=1e-6) -> np.ndarray:
    r"""$\bar\mu(\kappa)$ for the §2.4 wing-rock design (the curve of Figure 6).

    For each κ: $L$ = `observer_gain_kappa(A, B, C, K_x, κ)`, $A_e = A - L C$, $C_e = C$
    ($M = 1$) and $\bar\mu$ = `mu_bar(A_e, B, C_e, Q_0)` (Lemma 2.2.1, (2.24)–(2.30)).

    Arguments:
        kappas: observer speed-up factors, each > 0, shape (k,).
        Q0: (2, 2) symmetric positive definite weight of (2.24); $I_2$ (the figure's) if None.
        rtol: relative tolerance of each μ̄.

    Returns:
        μ̄ for each κ, float64 array of shape (k,) (`inf` where no bound is found).
    """
    Q0 = np.eye(2) if Q0 is None else Q0
    kappas = np.atleast_1d(np.asarray(kappas, dtype=np.float64))
    if kappas.ndim != 1:
        raise ValueError(f"kappas must be a 1-D array, got shape {kappas.shape}")
    Kx = _wing_rock_kx()
    out = np.empty(kappas.shape)
    for i, k in enumerate(kappas):
        L = observer_gain_kappa(WING_ROCK_A, WING_ROCK_B, WING_ROCK_C, Kx, k)
        Ae = WING_ROCK_A - L @ WING_ROCK_C
        out[i] = mu_bar(Ae, WING_ROCK_B, WING_ROCK_C, Q0, rtol=rtol)
    return out


def reproduce(out_dir) -> FigureReport:
    """Write `fig06_mu_bar_vs_kappa` (PNG, or the format of `save_options`) into `out_dir` and
    check the thesis' §2.4 numbers.

    Arguments:
        out_dir: directory to write into (created if missing).

    Returns:
        `FigureReport` with the saved path and the claims: μ̄ at κ = 8 against 87.59, and the
        printed observer gain [20.9762, 200] against the gains for κ = 8 and κ = 10.
    """
    out_dir = Path(out_dir)

    kappas = np.linspace(1.0, 20.0, 77)  # includes κ = 8 and κ = 10 exactly
    mubars = mu_bar_vs_kappa(kappas)
    mb8 = float(mu_bar_vs_kappa([THESIS_KAPPA])[0])
    Kx = _wing_rock_kx()
    L8 = observer_gain_kappa(WING_ROCK_A, WING_ROCK_B, WING_ROCK_C, Kx, 8.0).ravel()
    L10 = observer_gain_kappa(WING_ROCK_A, WING_ROCK_B, WING_ROCK_C, Kx, 10.0).ravel()

    fig, ax = figure(figsize=(6.4, 4.4))
    ax.semilogy(kappas, mubars, "-", color="C0", lw=2, label=r"$\bar\mu(\kappa)$, jaxmrac")
    ax.fill_between(kappas, 1e-3, mubars, color="C0", alpha=0.12, label=r"$\mu<\bar\mu$: PD $P$")
    ax.plot(
        [THESIS_KAPPA],
        [THESIS_MU_BAR],
        "o",
        ms=9,
        mfc="none",
        mec="C3",
        mew=2,
        label=r"thesis: $\kappa=8$, $\bar\mu=87.59$",
    )
    ax.annotate(
        rf"$\kappa=8$: $\bar\mu={mb8:.2f}$ (thesis 87.59)",
        xy=(THESIS_KAPPA, THESIS_MU_BAR),
        xytext=(9.5, 25.0),
        arrowprops=dict(arrowstyle="->", color="C3"),
        color="C3",
    )
    ax.set_xlabel(r"observer speed-up $\kappa$ (–)")
    ax.set_ylabel(r"limit $\bar\mu$ on $\mu$ of (2.23)–(2.24) (–)")
    ax.set_xlim(kappas[0], kappas[-1])
    ax.set_ylim(0.5 * float(mubars.min()), 2.0 * float(mubars.max()))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="lower right")
    path = save(fig, out_dir, "fig06_mu_bar_vs_kappa")

    claims = [
        Claim(
            name="mu_bar at kappa = 8 (Q0 = I2, M = 1)",
            value=mb8,
            thesis=THESIS_MU_BAR,
            reproduces=abs(mb8 - THESIS_MU_BAR) / THESIS_MU_BAR < 5e-3,
            note=f"relative difference {(mb8 - THESIS_MU_BAR) / THESIS_MU_BAR:+.2%} "
            "(Hamiltonian bisection, tolerance 1e-6)",
        ),
        Claim(
            name="observer gain printed for kappa = 8",
            value=f"kappa=8: [{L8[0]:.4f}, {L8[1]:.4f}]; kappa=10: [{L10[0]:.4f}, {L10[1]:.4f}]",
            thesis="L = [20.9762, 200.0000] for kappa = 8",
            reproduces=False,
            reason="the printed gain is the kappa = 10 gain (a typo); mu_bar = 87.59 belongs to "
            f"kappa = 8 (the printed gain would give mu_bar = "
            f"{float(mu_bar_vs_kappa([10.0])[0]):.2f})",
            design=True,
        ),
        Claim(
            name="mu_bar increases monotonically with kappa on [1, 20]",
            value=bool(np.all(np.diff(mubars) > 0)),
            thesis=None,
            reproduces=bool(np.all(np.diff(mubars) > 0)),
            note=f"mu_bar from {mubars[0]:.3g} (kappa = 1) to {mubars[-1]:.4g} (kappa = 20); "
            "the thesis text only says kappa 'influences' mu_bar",
        ),
    ]
    return FigureReport(figure="6", paths=[path], claims=claims)
