r"""Ultimate bounds of Theorem 2.3.1 / Corollary 2.3.1 and the condition of Theorem 4.3.1.

These are closed-form expressions in constants the user supplies (most of them — $\bar W$,
$\bar\epsilon$, $c_1 \dots c_4$, $b_d$ — are properties of the unknown uncertainty that the thesis
does not compute); they are useful to see how the bounds scale with $\mu$, $\sigma$, $\gamma_w$
and $Q_0$.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .. import _validate
from ._linear import _as_matrix, _check_psd, _system

__all__ = ["UltimateBounds", "ultimate_bounds", "theorem_431_c"]


class UltimateBounds(NamedTuple):
    r"""Constants and bounds of (2.40)–(2.51).

    Attributes:
        c: $\lambda_{\min}(Q_0)$ (2.40).
        d1: $\bar\epsilon \|P B\|$ (2.41).
        d2: $s^2 \bar\zeta^2 \bar W / \mu$ (2.42).
        d3: $c_4 b_d$ (2.43).
        e: $\sqrt{\sigma \bar W^2 + d_1^2/c + d_2^2/(4\sigma) + d_3^2/c_3}$ (2.44).
        Psi1: bound on $|\tilde x|$ outside which $\dot V < 0$ (2.47).
        Psi2: bound on $\|\tilde W\|$ (2.48).
        Psi3: bound on $|x_d|$ (2.49).
        vartheta: $\min(\lambda_{\min}(P), 1/\gamma_w, c_1)$ (below (2.50)).
        r_eta: ultimate bound on $\eta = [\tilde x; \tilde W; x_d]$ (2.50).
        r: ultimate bound on $\tilde x$ (2.51).
    """

    c: float
    d1: float
    d2: float
    d3: float
    e: float
    Psi1: float
    Psi2: float
    Psi3: float
    vartheta: float
    r_eta: float
    r: float


def ultimate_bounds(
    P,
    B,
    Q0,
    *,
    sigma,
    gamma_w,
    mu,
    s,
    zeta_bar,
    W_bar,
    eps_bar,
    c1,
    c2,
    c3,
    c4,
    b_d,
) -> UltimateBounds:
    r"""Ultimate bounds $\Psi_1, \Psi_2, \Psi_3, r_\eta, r$ of Theorem 2.3.1 and Corollary 2.3.1.

    $$c = \lambda_{\min}(Q_0) \tag{2.40}$$
    $$d_1 = \bar\epsilon \|P B\|_2 \tag{2.41}$$
    $$d_2 = \frac{1}{\mu} s^2 \bar\zeta^2 \bar W \tag{2.42}$$
    $$d_3 = c_4 b_d \tag{2.43}$$
    $$e^2 = \sigma \bar W^2 + \frac{d_1^2}{c} + \frac{d_2^2}{4\sigma} + \frac{d_3^2}{c_3} \tag{2.44}$$
    $$\Psi_1 = \frac{d_1}{c} + \frac{e}{\sqrt c},\quad
      \Psi_2 = \frac{d_2}{2\sigma} + \frac{e}{\sqrt\sigma},\quad
      \Psi_3 = \frac{d_3}{c_3} + \frac{e}{\sqrt{c_3}} \tag{2.47–2.49}$$
    $$r_\eta = \sqrt{\frac{\lambda_{\max}(P)\Psi_1^2 + \Psi_2^2/\gamma_w + c_2\Psi_3^2}{\vartheta}},
      \quad \vartheta = \min(\lambda_{\min}(P), 1/\gamma_w, c_1) \tag{2.50}$$
    $$r = \sqrt{\frac{\lambda_{\max}(P)\Psi_1^2 + \Psi_2^2/\gamma_w + c_2\Psi_3^2}
      {\lambda_{\min}(P)}} \tag{2.51}$$

    Outside $|\tilde x| \le \Psi_1$, $\|\tilde W\| \le \Psi_2$, $|x_d| \le \Psi_3$ the bound
    (2.45) on $\dot V$ is negative. Norms are spectral norms.

    The $x_d$ terms are as printed, $d_3^2/c_3$ in (2.44) and $d_3/c_3$ in (2.49), although
    completing the square of $-c_3|x_d|^2 + d_3|x_d|$ in (2.38) gives $d_3^2/(4c_3)$ and
    $d_3/(2c_3)$ (as the thesis does for $d_2$: $d_2^2/(4\sigma)$, $d_2/(2\sigma)$). The
    printed terms are larger, so the bounds stay valid, only conservative where $d_3$
    dominates (by up to 2× in $\Psi_3$'s first term).

    Arguments:
        P: PDRE solution of (2.24) at this `mu` (e.g. `solve_pdre(...)`), (n, n), SPD.
        B: input matrix, (n, m).
        Q0: the $Q_0$ used for P, (n, n), SPD.
        sigma: σ-modification gain of (2.23), > 0.
        gamma_w: adaptation gain $\gamma_w$ of (2.23), > 0.
        mu: the μ of (2.23)/(2.24), > 0.
        s: number of basis functions (length of ζ), a positive int.
        zeta_bar: bound $\bar\zeta$ on $|\zeta_i|$ (Assumption 2.4), ≥ 0.
        W_bar: bound $\bar W$ on $\|W\|$ (Assumption 2.4), ≥ 0.
        eps_bar: bound $\bar\epsilon$ on the residual $|\epsilon|$ (Assumption 2.4), ≥ 0.
        c1, c2, c3, c4: constants of the unmodeled-dynamics Lyapunov function (2.4)–(2.6),
            > 0 (c4 ≥ 0).
        b_d: bound of Assumption 2.3 on $\|f_d(x, x_d) - f_d(0, x_d)\|$, ≥ 0.

    Returns:
        `UltimateBounds` (a NamedTuple of floats).
    """
    n, P, B = _system("P", P, rows=[("B", B)])
    P = _check_psd(P, "P", strict=True)
    Q0 = _as_matrix(Q0, "Q0")
    if Q0.shape != (n, n):
        raise ValueError(f"Q0 must have shape {(n, n)} (as P), got {Q0.shape}")
    Q0 = _check_psd(Q0, "Q0", strict=True)
    sigma = _validate.number("sigma", sigma)
    gamma_w = _validate.number("gamma_w", gamma_w)
    mu = _validate.number("mu", mu)
    s = _validate.positive_int("s", s)  # (a number of functions: 7, or np.int64(7))
    zeta_bar = _validate.number("zeta_bar", zeta_bar, "nonnegative")
    W_bar = _validate.number("W_bar", W_bar, "nonnegative")
    eps_bar = _validate.number("eps_bar", eps_bar, "nonnegative")
    c1 = _validate.number("c1", c1)
    c2 = _validate.number("c2", c2)
    c3 = _validate.number("c3", c3)
    c4 = _validate.number("c4", c4, "nonnegative")
    b_d = _validate.number("b_d", b_d, "nonnegative")

    try:  # (float64 arithmetic: a bound of 1e200 squared overflows)
        lam_P = np.linalg.eigvalsh(P)
        c = float(np.min(np.linalg.eigvalsh(Q0)))  # (2.40)
        d1 = eps_bar * float(np.linalg.norm(P @ B, 2))  # (2.41)
        d2 = s**2 * zeta_bar**2 * W_bar / mu  # (2.42)
        d3 = c4 * b_d  # (2.43)
        e = math.sqrt(sigma * W_bar**2 + d1**2 / c + d2**2 / (4.0 * sigma) + d3**2 / c3)  # (2.44)
        Psi1 = d1 / c + e / math.sqrt(c)  # (2.47)
        Psi2 = d2 / (2.0 * sigma) + e / math.sqrt(sigma)  # (2.48)
        Psi3 = d3 / c3 + e / math.sqrt(c3)  # (2.49)
        num = float(lam_P[-1]) * Psi1**2 + Psi2**2 / gamma_w + c2 * Psi3**2
        vartheta = min(float(lam_P[0]), 1.0 / gamma_w, c1)
        r_eta = math.sqrt(num / vartheta)  # (2.50)
        r = math.sqrt(num / float(lam_P[0]))  # (2.51)
    except OverflowError:
        raise ValueError(
            "ultimate_bounds: the bounds overflow float64 (W_bar, zeta_bar, eps_bar, s or the "
            "constants are too large): rescale the problem"
        ) from None
    out = UltimateBounds(c, d1, d2, d3, e, Psi1, Psi2, Psi3, vartheta, r_eta, r)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"ultimate_bounds: a bound is not finite ({out}): rescale the problem")
    return out


def theorem_431_c(Q0, N, Lambda, mu, *, tight=False) -> float:
    r"""The quantity $c$ of (4.32) whose positivity Theorem 4.3.1 requires.

    **As printed**, (4.32) reads $c = \lambda_{\min}(Q_0) + \mu \|N (I - \Lambda) N^T\| > 0$,
    which can never be below $\lambda_{\min}(Q_0)$ (so never "required"), while the theorem
    itself states the condition $\lambda_{\min}(Q_0) > \mu \|N (I - \Lambda) N^T\|$ and §4.4
    reports $c = 0.6991 < 1 = \lambda_{\min}(I_6)$. Tracing the proof: (4.26) has
    $-\tilde x^T (Q_0 + \mu N N^T) \tilde x$ and the two Young inequalities (4.27)–(4.28) add
    $+\mu \tilde x^T N \Lambda N^T \tilde x$, so the quadratic term of (4.31) is
    $-\tilde x^T (Q_0 + \mu N (I - \Lambda) N^T) \tilde x$. The consistent reading, and what
    this function returns by default, is the theorem's condition

    $$c = \lambda_{\min}(Q_0) - \mu\,\|N (I - \Lambda) N^T\|_2,$$

    a lower bound of the exact coefficient $\lambda_{\min}(Q_0 + \mu N (I - \Lambda) N^T)$,
    returned with `tight=True`. Both reduce to (2.40) for $\Lambda = I$ (Remark 4.3.2) and
    coincide when $Q_0 = q I$ and $\Lambda \succeq I$. Since $Q_0 + \mu N (I - \Lambda) N^T$
    decreases (Loewner order) in every $\lambda_i$, the worst case over
    $\underline\lambda < \lambda_i < \bar\lambda$ is $\Lambda = \bar\lambda I$: pass the scalar
    $\bar\lambda$ as `Lambda` for the §4.4 usage ("$\mu = 3$, $\bar\lambda = 1.5$").

    Arguments:
        Q0: (n, n), symmetric positive definite.
        N: $N = C_e^T - P B$ of (4.22) at this μ, (n, m).
        Lambda: input-effectiveness matrix: an (m, m) diagonal matrix, its (m,) diagonal, or a
            scalar $\bar\lambda$ meaning $\bar\lambda I_m$; entries > 0.
        mu: μ > 0.
        tight: return $\lambda_{\min}(Q_0 + \mu N (I - \Lambda) N^T)$ instead.

    Returns:
        c as a float; Theorem 4.3.1 needs c > 0.
    """
    n, Q0, N = _system("Q0", Q0, rows=[("N", N)])
    Q0 = _check_psd(Q0, "Q0", strict=True)
    m = N.shape[1]
    what = "a real number, its diagonal or a diagonal matrix"
    lam = _validate.numeric("Lambda", Lambda, what).astype(np.float64)
    if not np.all(np.isfinite(lam)):
        raise ValueError(f"Lambda must be finite, got {lam.tolist()}")
    if lam.ndim == 0:
        lam = np.full(m, float(lam))
    elif lam.ndim == 2:
        if lam.shape != (m, m):
            raise ValueError(f"Lambda must have shape {(m, m)}, got {lam.shape}")
        if np.any(lam - np.diag(np.diag(lam))):
            raise ValueError("Lambda must be diagonal (thesis (4.1)–(4.55))")
        lam = np.diag(lam).copy()
    elif lam.shape != (m,):
        raise ValueError(f"Lambda must be a scalar, shape ({m},) or {(m, m)}, got {lam.shape}")
    _validate.check("Lambda entries", lam, what="4.1: 0 < lambda_min < lambda_i")
    mu = _validate.number("mu", mu)
    with np.errstate(all="ignore"):  # (an overflow is the error below)
        S = N @ np.diag(1.0 - lam) @ N.T
        S = 0.5 * (S + S.T)
        if tight:
            Qc = Q0 + mu * S
            c = float(np.min(np.linalg.eigvalsh(Qc))) if np.all(np.isfinite(Qc)) else np.nan
        else:
            c = float(np.min(np.linalg.eigvalsh(Q0)) - mu * np.linalg.norm(S, 2))
    if not np.isfinite(c):
        raise ValueError(
            "theorem_431_c: c is not finite (mu N (I - Lambda) N^T overflows float64): rescale "
            "N or mu"
        )
    return c
