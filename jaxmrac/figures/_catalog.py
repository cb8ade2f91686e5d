"""What each thesis figure shows and what the docs say of its claims, without running anything.

`CATALOG` maps every thesis figure 6–35 to its caption (the figures carry no title: the caption
goes to `jaxmrac reproduce --list` and to the claims report), the statuses its claims have
(`jaxmrac.figures.STATUSES`; from docs/wing_rock.md, docs/spacecraft.md, docs/flexible_uav.md
and the README's "What reproduces and what does not") and a one-line verdict. The claims
report compares the statuses a run computes with these (``matches_docs``), so the docs and the
numbers cannot drift apart unnoticed.
"""

from __future__ import annotations

import dataclasses

R, S, N, U = "reproduces", "substitute", "does-not-reproduce", "surrogate"


@dataclasses.dataclass(frozen=True)
class FigureInfo:
    """caption: one line, what the figure shows; statuses: those of its thesis claims (not the
    diagnostics, not the design numbers); verdict: one line, why (the substitute setting,
    the reason it does not reproduce)."""

    caption: str
    statuses: tuple[str, ...]
    verdict: str


_WR_SUB = "the delay-line law shown at mu = 85 (< mu_bar = 87.57) instead of the printed mu = 70"
_UAV = "45-state surrogate UAV model (the printed 44-state model is incomplete)"

CATALOG: dict[int, FigureInfo] = {
    6: FigureInfo(
        "Limit μ̄ of Lemma 2.2.1 against the observer speed-up κ (poles of A − LC at κ times those "
        "of A_m), wing rock §2.4, Q₀ = I₂, M = 1",
        (R,),
        "mu_bar = 87.57 at kappa = 8 (thesis 87.59); the observer gain printed for kappa = 8 is "
        "the kappa = 10 gain (a design number that does not reproduce)",
    ),
    7: FigureInfo(
        "Wing rock, nominal control, no uncertainty and no unmodeled dynamics: bank angle φ "
        "tracking the 60° command",
        (R,),
        "phi(30 s) = 60.00 deg, tracks the reference model",
    ),
    8: FigureInfo(
        "Wing rock, nominal control, no uncertainty and no unmodeled dynamics: aileron input u",
        (R,),
        "the input of the tracking loop of Fig. 7",
    ),
    9: FigureInfo(
        "Wing rock with uncertainty Δ and unmodeled dynamics x_d: bank angle φ under nominal "
        "and delay-line adaptive control (κ = 8; printed μ = 70, and μ = 85)",
        (R, N, S),
        "nominal diverges (reproduces); the printed mu = 70 adaptive loop diverges at 14.6 s "
        f"(does not reproduce); it is bounded only with {_WR_SUB}",
    ),
    10: FigureInfo(
        "Wing rock with uncertainty Δ and unmodeled dynamics x_d: aileron inputs of Fig. 9",
        (R, N, S),
        f"as Fig. 9: bounded only with {_WR_SUB}",
    ),
    11: FigureInfo(
        "Wing rock with Δ and x_d: bank angle φ with the Kim et al. [41] observer-state basis "
        "against the tapped delay line",
        (R, S, N),
        "the baseline diverges with its printed sigma = 0.005 (reproduces); the delay line is "
        f"bounded only with {_WR_SUB}; that the basis makes the difference does not reproduce "
        "(with equal sigma both behave alike)",
    ),
    12: FigureInfo(
        "Wing rock with Δ and x_d: aileron inputs of Fig. 11",
        (R, S, N),
        f"as Fig. 11: the delay line is bounded only with {_WR_SUB}",
    ),
    13: FigureInfo(
        "Rigid spacecraft, nonlinear model: attitude q and torque u under nominal control",
        (R,),
        "loses the command and tumbles from t = 63 s; the linearised model tracks",
    ),
    14: FigureInfo(
        "Rigid spacecraft: attitude q and torque u under delay-line adaptive control (2.23)",
        (R,),
        "tracks the reference model",
    ),
    15: FigureInfo(
        "Flexible spacecraft: attitude q and torque u under the Kim et al. [41] observer-state "
        "adaptive control",
        (R,),
        "loses the command from t = 122 s, the flexible modes grow",
    ),
    16: FigureInfo(
        "Flexible spacecraft: attitude q and torque u under delay-line adaptive control (2.23)",
        (R,),
        "tracks without destabilising the modes",
    ),
    17: FigureInfo(
        "Flexible spacecraft with attitude sensor noise: q, u, u_ad and Ŵ under the weight "
        "update (2.23)",
        (R,),
        "u_ad and the weights are extremely noisy",
    ),
    18: FigureInfo(
        "Flexible spacecraft with attitude sensor noise: q, u, u_ad and Ŵ under the filtered "
        "update (3.1), τ = 0.5 s",
        (R,),
        "the filter cuts the high-pass RMS of u_ad to 0.19x and of W to 0.13x",
    ),
    19: FigureInfo(
        "Spacecraft, Ch. 4: attitude q and pseudo-control u₁ under nominal control on the "
        "linear rigid model (the reference response q₁₉)",
        (R,),
        "tracks; the Ch. 4 design numbers M0, mu_bar and c do not reproduce (design numbers)",
    ),
    20: FigureInfo(
        "Spacecraft, Ch. 4: nominal control on the nonlinear flexible model",
        (N,),
        "with the exact model inversion (4.50)-(4.51) the nominal loop tracks instead of going "
        "unstable",
    ),
    21: FigureInfo(
        "Spacecraft, Ch. 4: adaptive control with γ_d = γ_W2 = 0, Λ = I",
        (R,),
        "tracks, but only trivially: the nominal loop alone already does (max |u_ad| = 0.04)",
    ),
    22: FigureInfo(
        "Spacecraft, Ch. 4: adaptive control with γ_d = γ_W2 = 0, Λ = diag(1.2, 0.6, 1.2)",
        (N,),
        "not visibly hurt by Lambda: the nominal loop's implicit integrator absorbs it",
    ),
    23: FigureInfo(
        "Spacecraft, Ch. 4: adaptive control with γ_d = 10, γ_W2 = 5, Λ = diag(1.2, 0.6, 1.2)",
        (N,),
        "does not bring the response closer to Fig. 19 than Fig. 22's law",
    ),
    24: FigureInfo(
        "Spacecraft, Ch. 4 with sensor noise: q, u, u_ad and Ŵ under the laws (4.18)-(4.20), "
        "Λ = diag(1.2, 0.6, 1.2)",
        (R,),
        "tracks with noisy u_ad and weights",
    ),
    25: FigureInfo(
        "Spacecraft, Ch. 4 with sensor noise: q, u, u_ad and Ŵ under the filtered laws "
        "(4.59)-(4.62), τ = 0.3 s",
        (R, N),
        "the filter cuts the noise in u_ad and W (reproduces) but not in the control u, whose "
        "noise comes through the nominal loop (does not reproduce)",
    ),
    26: FigureInfo(
        "Flexible UAV: altitude h and inputs under nominal PI/LQR + Kalman control, 4-state "
        "model (A.1)-(A.3), unit step",
        (R,),
        "zero steady-state error (U0 = 58 ft/s inferred; u_n = -K x_hat as (2.11), the printed "
        "+K of (5.11) is unstable)",
    ),
    27: FigureInfo(
        "Flexible UAV: altitude h and inputs under nominal PI/LQR + Kalman control, 9-state "
        "model (A.4)-(A.16), unit step",
        (R,),
        "adequate tracking, zero steady-state error",
    ),
    28: FigureInfo(
        "Flexible UAV on the 45-state surrogate (coupling k = 1): altitude h and inputs under "
        "nominal control",
        (U,),
        f"{_UAV}: the nominal loop goes unstable for k > 0.878 only (holds there)",
    ),
    29: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 1): altitude h, u_ad and Ŵ under adaptive "
        "control (2.23)",
        (U,),
        f"{_UAV}: does not hold at any k of the sweep (the adaptive loops tolerate less coupling "
        "than the nominal one)",
    ),
    30: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 0.01), sensor noise on ū and the second "
        "output: the law (2.23)",
        (U,),
        f"{_UAV}, at k = 0.01 (the adaptive loops diverge at k = 1): u_ad extremely noisy, holds",
    ),
    31: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 0.01), sensor noise: the filtered law "
        "(3.1), τ = 0.1 s",
        (U,),
        f"{_UAV}, at k = 0.01: the filter cuts the noise (holds), tracking is not 'essentially "
        "the same' (does not hold)",
    ),
    32: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 0.01): Λ = diag(1.5, 0.8, 1.3), laws "
        "(4.18)-(4.19) with γ_W2 = 0",
        (U,),
        f"{_UAV}, at k = 0.01: not destabilised by Lambda (does not hold)",
    ),
    33: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 0.01): Λ = diag(1.5, 0.8, 1.3), laws "
        "(4.18)-(4.19) with γ_W2 = 10",
        (U,),
        f"{_UAV}, at k = 0.01: adequate performance (holds)",
    ),
    34: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 0.01), output noise PSD 10⁻⁷: laws "
        "(4.18)-(4.19)",
        (U,),
        f"{_UAV}, at k = 0.01: u_ad extremely noisy (holds)",
    ),
    35: FigureInfo(
        "Flexible UAV on the 45-state surrogate (k = 0.01), output noise PSD 10⁻⁷: filtered "
        "laws (4.59)-(4.60), τ = 0.1 s",
        (U,),
        f"{_UAV}, at k = 0.01: the noise is cut (holds), the response is not similar (does not "
        "hold: the printed 2 mu halves the mu-term)",
    ),
}

#: captions of the reproductions that are not thesis figures (`jaxmrac.figures.EXTRAS`)
EXTRA_CAPTIONS: dict[str, str] = {
    "wing-rock-stability-map": "Wing rock, delay-line law: divergence time over a (κ, μ) grid, "
    "120 s runs (white: bounded), with μ̄(κ) of Fig. 6",
    "montecarlo-maps": "Monte Carlo robustness maps: wing rock over μ × Δ scale and Δ × x_d "
    "scale (ISE), Ch. 4 spacecraft over λ₁ × λ₂ (max |q − q_m|), nominal against adaptive",
}
