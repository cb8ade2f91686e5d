r"""The parameter-dependent Riccati equation (2.24)–(2.25), its bound $\bar\mu$, and $M_0$ (2.29).

For the output-error system $\dot{\tilde x} = A_e \tilde x + B \tilde g$, $\tilde y = C_e \tilde x$
(2.21), (2.17), with $A_e = A - L C$ Hurwitz and $C_e = M C$ ($m \times n$), the stability proof of
Theorem 2.3.1 needs $P \succ 0$ solving

$$0 = A_e^T P + P A_e + Q_0 + \mu N N^T, \qquad N = C_e^T - P B. \tag{2.24–2.25}$$

Expanding $N N^T$ gives a Riccati equation with an *indefinite-sign* quadratic term,

$$0 = F^T P + P F + (Q_0 + \mu C_e^T C_e) + \mu P B B^T P, \qquad F = A_e - \mu B C_e,$$

whose Hamiltonian is (2.30),
$H = \begin{bmatrix} F & \mu B B^T \\ -(Q_0 + \mu C_e^T C_e) & -F^T \end{bmatrix}$ (the thesis
writes $C_e C_e^T$ for the $n \times n$ block $C_e^T C_e$).

**Existence, and why $\{\mu : \text{solution exists}\}$ is an interval.** Writing the equation as a
Schur complement, a solution exists iff the Kalman–Yakubovich–Popov inequality
$\begin{bmatrix} A_e^T P + P A_e + Q_0 & P B - C_e^T \\ B^T P - C_e & -I/\mu \end{bmatrix}
\preceq 0$ is solvable, which (KYP lemma, $A_e$ Hurwitz) is the frequency-domain condition

$$\frac{1}{\mu} > \sup_\omega \lambda_{\max}\,\Phi(\omega),\qquad
\Phi(\omega) = G^*(j\omega) Q_0 G(j\omega) - T(j\omega) - T^*(j\omega),$$

with $G = (sI - A_e)^{-1} B$ and $T = C_e G$. Willems' theorem makes the strict inequality
equivalent to $H$ having no eigenvalue on the imaginary axis, and then the stabilising solution
$P = X_2 X_1^{-1}$ exists; it is automatically $\succ 0$, because
$A_e^T P + P A_e = -(Q_0 + \mu N N^T) \prec 0$ with $A_e$ Hurwitz. The left side, $1/\mu$, decreases
in $\mu$, so the feasible set is exactly $(0, \bar\mu)$ with
$\bar\mu = 1 / \sup_\omega \lambda_{\max}\Phi(\omega)$ ($\bar\mu = \infty$ if the supremum is
$\le 0$, e.g. the SPR case $N_0 = 0$ of Remark 2.2.5). This is what justifies a bisection on
$\mu$ in `mu_bar`, and gives the tests an independent frequency-domain reference.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.linalg

from .. import _validate
from .._errors import NoSolutionError
from ._linear import (
    _as_matrix,
    _check_hurwitz,
    _check_psd,
    _check_shape,
    _system,
    lyap,
)

__all__ = ["solve_pdre", "mu_bar", "optimal_output_map"]

# |Re λ| below this fraction of ‖H‖ counts as "on the imaginary axis". Eigenvalues of a real
# Hamiltonian that are truly imaginary are computed with real parts ~ eps‖H‖; near μ̄ the real
# parts of the colliding pair shrink like sqrt(μ̄ - μ), so a misclassification can only move
# the boundary by a relative ~(1e-9)² — far below any tolerance used here.
_IMAG_AXIS_RTOL = 1e-9
# cond(X1) above this means the stable subspace is not a graph over the first block.
_X1_COND_MAX = 1e12


def _check_inputs(Ae, B, Ce, Q0):
    n, Ae, B = _system("Ae", Ae, rows=[("B", B)])
    m = B.shape[1]
    Ce = _as_matrix(Ce, "Ce")
    _check_shape(Ce, (m, n), "Ce", "m x n with Ce = M C, m = number of columns of B")
    Q0 = _as_matrix(Q0, "Q0")
    _check_shape(Q0, (n, n), "Q0", "as Ae")
    Q0 = _check_psd(Q0, "Q0", strict=True)
    _check_hurwitz(Ae, "Ae", "the observer error matrix A - L C")
    return Ae, B, Ce, Q0


def _hamiltonian(Ae, B, Ce, Q0, mu):
    """Hamiltonian (2.30) of the parameter-dependent Riccati equation."""
    F = Ae - mu * (B @ Ce)
    return np.block([[F, mu * (B @ B.T)], [-(Q0 + mu * (Ce.T @ Ce)), -F.T]])


def _residual(Ae, B, Ce, Q0, mu, P):
    """Left side of (2.24) at P."""
    N = Ce.T - P @ B
    R = Ae.T @ P + P @ Ae + Q0 + mu * (N @ N.T)
    return 0.5 * (R + R.T), N


def _newton_step(Ae, B, Ce, Q0, mu, P):
    """One Newton step on (2.24): (Ae - μ B Nᵀ)ᵀ ΔP + ΔP (Ae - μ B Nᵀ) = -Res(P)."""
    R, N = _residual(Ae, B, Ce, Q0, mu, P)
    Acl = Ae - mu * (B @ N.T)
    dP = scipy.linalg.solve_continuous_lyapunov(Acl.T, -R)
    P = P + 0.5 * (dP + dP.T)
    return P


def _quasi_triangular_real_parts(T):
    """Real parts of the eigenvalues of a real quasi-triangular (Schur) matrix."""
    d = np.diag(T).copy()
    sub = np.abs(np.diag(T, -1)) > 0.0
    # a 2 x 2 block [[a, b], [c, d]] with c != 0 has eigenvalues with real part (a + d) / 2
    for i in np.flatnonzero(sub):
        d[i] = d[i + 1] = 0.5 * (T[i, i] + T[i + 1, i + 1])
    return d


def _has_dichotomy(Ae, B, Ce, Q0, mu) -> bool:
    """Whether H(μ) has no eigenvalue on the imaginary axis (|Re λ| > rtol·‖H‖₁)."""
    H = _hamiltonian(Ae, B, Ce, Q0, mu)
    hnorm = max(1.0, float(np.linalg.norm(H, 1)))
    lam = scipy.linalg.eigvals(H, overwrite_a=True, check_finite=False)
    return bool(np.min(np.abs(lam.real)) > _IMAG_AXIS_RTOL * hnorm)


def _solve(Ae, B, Ce, Q0, mu, rtol):
    n = Ae.shape[0]
    H = _hamiltonian(Ae, B, Ce, Q0, mu)
    hnorm = max(1.0, float(np.linalg.norm(H, 1)))
    try:
        T, U, sdim = scipy.linalg.schur(H, output="real", sort="lhp")
    except np.linalg.LinAlgError:
        # LAPACK could not reorder: eigenvalues too close to the imaginary axis to separate
        lam = scipy.linalg.eigvals(H)
        raise NoSolutionError(
            f"no solution of (2.24) for mu={mu:.6g}: the Hamiltonian (2.30) has eigenvalues on "
            f"the imaginary axis (min |Re λ| = {float(np.min(np.abs(lam.real))):.3g}; the "
            "stable subspace cannot be separated); mu is at or above mu_bar"
        ) from None
    gap = float(np.min(np.abs(_quasi_triangular_real_parts(T))))
    if sdim != n or gap <= _IMAG_AXIS_RTOL * hnorm:
        raise NoSolutionError(
            f"no solution of (2.24) for mu={mu:.6g}: the Hamiltonian (2.30) has eigenvalues on "
            f"the imaginary axis (min |Re λ| = {gap:.3g}, {sdim} of {2 * n} in the open left "
            "half-plane); mu is at or above mu_bar"
        )
    X1, X2 = U[:n, :n], U[n:, :n]
    cond = float(np.linalg.cond(X1))
    if not np.isfinite(cond) or cond > _X1_COND_MAX:
        raise NoSolutionError(
            f"no solution of (2.24) for mu={mu:.6g}: X1 is singular (cond = {cond:.3g}); the "
            "stable invariant subspace of the Hamiltonian (2.30) is not a graph"
        )
    P = np.linalg.solve(X1.T, X2.T).T  # X2 X1⁻¹
    P = 0.5 * (P + P.T)
    R, _ = _residual(Ae, B, Ce, Q0, mu, P)
    pnorm = float(np.linalg.norm(P, 2))
    res = float(np.linalg.norm(R, 2))
    for _ in range(3):  # Newton refinement when Potter's solution is marginal
        if res <= rtol * pnorm:
            break
        P = _newton_step(Ae, B, Ce, Q0, mu, P)
        R, _ = _residual(Ae, B, Ce, Q0, mu, P)
        pnorm = float(np.linalg.norm(P, 2))
        res = float(np.linalg.norm(R, 2))
    if not res <= rtol * pnorm:
        raise NoSolutionError(
            f"no accurate solution of (2.24) for mu={mu:.6g}: residual {res:.3g} > "
            f"rtol*||P|| = {rtol * pnorm:.3g} after Newton refinement"
        )
    lmin = float(np.min(np.linalg.eigvalsh(P)))
    if not lmin > 0.0:
        raise NoSolutionError(
            f"no solution of (2.24) for mu={mu:.6g}: P is not positive definite "
            f"(min eigenvalue = {lmin:.3g})"
        )
    return P


def solve_pdre(Ae, B, Ce, Q0, mu, *, rtol=1e-9):
    r"""Positive-definite solution of the parameter-dependent Riccati equation (2.24)–(2.25).

    $$0 = A_e^T P + P A_e + Q_0 + \mu N N^T,\qquad N = C_e^T - P B,$$

    by Potter's method on the Hamiltonian (2.30) (Lemma 2.2.1): the ordered real Schur form
    of $H$ gives an orthonormal basis $[X_1; X_2]$ of its stable invariant subspace and
    $P = X_2 X_1^{-1}$, symmetrised. The result is refined by up to three Newton steps if its
    residual exceeds `rtol`·‖P‖, and accepted only if the residual of (2.24) is at most
    `rtol`·‖P‖₂ and $P \succ 0$.

    Arguments:
        Ae: observer error matrix $A_e = A - L C$, (n, n), Hurwitz.
        B: input matrix, (n, m).
        Ce: output-error map $C_e = M C$, (m, n).
        Q0: (n, n), symmetric positive definite.
        mu: $\mu > 0$ (the weight-law parameter of (2.23)).
        rtol: accepted relative residual.

    Returns:
        P: (n, n) symmetric positive definite solution (the stabilising one:
        $A_e - \mu B N^T$ is Hurwitz).

    Raises:
        ValueError: bad shapes or entries, `Ae` not Hurwitz, `Q0` not symmetric positive
            definite, `mu` not positive and finite (checked before computing).
        NoSolutionError: no positive-definite solution for this μ (μ ≥ μ̄): the Hamiltonian
            has eigenvalues on the imaginary axis, $X_1$ is singular, the residual is too
            large, or $P$ is not positive definite; the message says which.
    """
    Ae, B, Ce, Q0 = _check_inputs(Ae, B, Ce, Q0)
    mu = _validate.number("mu", mu)
    rtol = _validate.number("rtol", rtol)
    return _solve(Ae, B, Ce, Q0, mu, rtol)


def _peak_frequency_bound(Ae, B, Ce, Q0) -> float:
    r"""$\max_\omega \lambda_{\max}\Phi(\omega)$ over a frequency grid (a lower bound of the sup).

    The grid is log-spaced over the span of $|\lambda(A_e)|$ (two decades either side) plus
    $\omega = 0$ and the imaginary parts of the eigenvalues of $A_e$, where lightly damped
    modes peak.
    """
    n = Ae.shape[0]
    lam = np.linalg.eigvals(Ae)
    mag = np.abs(lam)
    lo, hi = max(float(mag.min()), 1e-12) / 100.0, float(mag.max()) * 100.0
    w = np.concatenate([[0.0], np.geomspace(lo, hi, 120), np.abs(lam.imag)])
    w = np.unique(w)
    eye = np.eye(n)
    Gs = np.linalg.solve(1j * w[:, None, None] * eye - Ae, np.broadcast_to(B, (w.size, *B.shape)))
    T = Ce @ Gs
    Phi = np.conj(np.swapaxes(Gs, 1, 2)) @ Q0 @ Gs - T - np.conj(np.swapaxes(T, 1, 2))
    Phi = 0.5 * (Phi + np.conj(np.swapaxes(Phi, 1, 2)))
    return float(np.max(np.linalg.eigvalsh(Phi)[:, -1]))


def _frequency_scale(Ae, B, Ce, Q0) -> float:
    """The size of the terms of Φ at ω = 0, to judge whether a peak of Φ is round-off."""
    G0 = np.linalg.solve(-Ae, B)
    return float(np.linalg.norm(G0.T @ Q0 @ G0, 2) + 2.0 * np.linalg.norm(Ce @ G0, 2))


def _bisect(feasible, lo, hi, rtol, max_iter=200):
    """Geometric bisection of [lo, hi] (lo feasible, hi not) until hi/lo ≤ 1 + rtol."""
    for _ in range(max_iter):
        if hi <= lo * (1.0 + rtol):
            break
        mid = math.sqrt(lo * hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def mu_bar(Ae, B, Ce, Q0, *, rtol=1e-6, mu_max=1e12):
    r"""$\bar\mu$: the supremum of $\mu$ such that (2.24) has a PD solution for all $0<\mu<\bar\mu$.

    Lemma 2.2.1's remark: "$\bar\mu$ can be determined by searching for the boundary values
    that result in a failure of the algorithm". The feasible set is the interval
    $(0, \bar\mu)$ (see the module docstring: the KYP frequency condition
    $1/\mu > \sup_\omega \lambda_{\max}\Phi(\omega)$ is monotone in $\mu$), so a bracket and
    a bisection find its end:

    0. *Positive real.* $\gamma_g = \max_\omega \lambda_{\max}\Phi$ over a frequency grid
       (`_peak_frequency_bound`) at most $10^{-10}$ of the system's scale: the frequency
       condition holds for every μ *on the grid*; warn and return `inf` (Remark 2.2.5: the
       Hamiltonian test cannot show this for large μ, its tolerance grows with ‖H‖ ∝ μ). A
       positive peak of Φ between the grid's points would be missed here: a grid inference,
       not a certificate.
    1. *Ceiling.* If $\mu$ = `mu_max` is feasible, every smaller $\mu$ is: warn and return
       `inf` ("no failure found up to mu_max").
    2. *Bracket.* $\gamma_g > 0$ is a lower bound of the supremum, so $1/\gamma_g \ge
       \bar\mu$ is an upper end (grown by ×2 until infeasible, to absorb round-off). The lower
       end is the upper end halved until feasible.
    3. *Bisect* geometrically until $\mu_{hi}/\mu_{lo} \le 1 +$ `rtol`.

    The feasibility test inside the search is the cheap one: the Hamiltonian (2.30) has no
    eigenvalue on the imaginary axis (one `eigvals` of a 2n x 2n matrix). The returned lower
    end is then certified by the full `solve_pdre` (Potter + residual + PD checks); should
    that fail there, the search continues below it with `solve_pdre` itself as the test.

    Arguments:
        Ae: observer error matrix $A_e = A - L C$, (n, n), Hurwitz.
        B: input matrix, (n, m).
        Ce: output-error map $C_e = M C$, (m, n).
        Q0: (n, n), symmetric positive definite.
        rtol: relative width of the final bracket.
        mu_max: ceiling of the search.

    Returns:
        The largest $\mu$ found feasible, $\mu_{lo} \le \bar\mu \le \mu_{lo}(1 + $ `rtol`$)$,
        as a float; `float('inf')` (with a `RuntimeWarning`) if `mu_max` is feasible.
    """
    Ae, B, Ce, Q0 = _check_inputs(Ae, B, Ce, Q0)
    rtol = _validate.number("rtol", rtol)
    if rtol >= 1:
        raise ValueError(f"rtol must be below 1 (the bracket's relative width), got {rtol!r}")
    mu_max = _validate.number("mu_max", mu_max)

    def feasible(mu):
        return _has_dichotomy(Ae, B, Ce, Q0, mu)

    gamma = _peak_frequency_bound(Ae, B, Ce, Q0)
    # sup Φ ≤ 0 (up to round-off) means the PR condition holds for every μ: μ̄ = ∞. The
    # Hamiltonian test below cannot show it for large μ, since ‖H‖ grows like μ and its
    # imaginary-axis tolerance with it (Remark 2.2.5: N0 = 0 gives exactly this case).
    if gamma <= 1e-10 * _frequency_scale(Ae, B, Ce, Q0):
        warnings.warn(
            f"mu_bar: sup_w lambda_max Phi(w) = {gamma:.3g} <= 0 on the frequency grid, so "
            "(2.24) has a solution for every mu at the grid's frequencies; returning inf (the "
            "output-error system is positive real there, Remark 2.2.5)",
            RuntimeWarning,
            stacklevel=2,
        )
        return float("inf")
    if feasible(mu_max):
        warnings.warn(
            f"mu_bar: (2.24) has a solution at mu_max={mu_max:.3g}, so mu_bar >= mu_max; "
            "returning inf (give a larger mu_max to find it; at the default 1e12 the "
            "output-error system may be strictly positive real, Remark 2.2.5)",
            RuntimeWarning,
            stacklevel=2,
        )
        return float("inf")

    hi = min(1.0 / gamma, mu_max)  # (gamma > 0 here: step 0 returned otherwise)
    while feasible(hi):
        hi = min(hi * 2.0, mu_max)
    lo = hi / 2.0
    while not feasible(lo):
        hi = lo
        lo = lo / 2.0
        if lo < 1e-300:
            raise NoSolutionError("mu_bar: no feasible mu found (the problem is degenerate)")
    lo, hi = _bisect(feasible, lo, hi, rtol)

    def solvable(mu):
        try:
            _solve(Ae, B, Ce, Q0, mu, 1e-9)
        except NoSolutionError:
            return False
        return True

    if not solvable(lo):  # certify with the full solver; rare fallback near the boundary
        hi = lo
        lo = lo / 2.0
        while not solvable(lo):
            hi, lo = lo, lo / 2.0
            if lo < 1e-300:
                raise NoSolutionError("mu_bar: solve_pdre fails for every mu tried")
        lo, hi = _bisect(solvable, lo, hi, rtol)
    return float(lo)


def optimal_output_map(C, B, Ae, Q0):
    r"""$M_0$ of (2.28)–(2.29): the output map minimising $\|N_0\|_F$, $N_0 = (M C)^T - P_0 B$.

    $$M_0^T = (C C^T)^{+} C P_0 B,\qquad A_e^T P_0 + P_0 A_e + Q_0 = 0,$$

    with the Moore–Penrose pseudo-inverse (Remark 2.2.6), so rank-deficient $C C^T$ is allowed.
    $P_0$ is `lyap(Ae.T, Q0)` (note the transpose: `lyap` solves $A X + X A^T + Q = 0$).

    Arguments:
        C: measured-output matrix, (p, n).
        B: input matrix, (n, m).
        Ae: observer error matrix, (n, n), Hurwitz.
        Q0: (n, n), symmetric positive definite.

    Returns:
        M0: (m, p); use $C_e = M_0 C$.
    """
    n, Ae, B, C = _system("Ae", Ae, rows=[("B", B)], cols=[("C", C)])
    Q0 = _as_matrix(Q0, "Q0")
    _check_shape(Q0, (n, n), "Q0", "as Ae")
    Q0 = _check_psd(Q0, "Q0", strict=True)
    _check_hurwitz(Ae, "Ae", "the observer error matrix A - L C")
    P0 = lyap(Ae.T, Q0)
    return (np.linalg.pinv(C @ C.T) @ C @ P0 @ B).T
