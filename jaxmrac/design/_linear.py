"""Linear design tools: LQR, Kalman filter, pole placement, Lyapunov equation (thesis §2.4–2.5).

All functions take array-likes, validate them before computing (raising `ValueError` that names
the offending argument), and return float64 NumPy arrays following python-control's conventions,
so that results can be compared with `control.lqr`, `control.lqe`, `control.place` and
`control.lyap` directly.

The private `_check_*` helpers are shared with `_pdre.py` and `_bounds.py`.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .. import _validate

__all__ = ["lqr", "lqe", "place", "observer_gain", "observer_gain_kappa", "lyap"]

# Relative tolerance of the symmetry and definiteness checks. Matrices built by hand or from
# products such as `G @ QN @ G.T` are symmetric to a few ulps; anything beyond this is a user
# error (e.g. a transposed block), not round-off.
_SYM_RTOL = 1e-10


# --------------------------------------------------------------------------------------------
# validation helpers (shared with _pdre.py and _bounds.py)
# --------------------------------------------------------------------------------------------


def _as_matrix(x, name: str) -> np.ndarray:
    """`x` as a finite float64 2-D array; a scalar becomes a 1 x 1 matrix."""
    a = _validate.numeric(name, x, "a 2-D array of numbers", complex_ok=True)
    if np.iscomplexobj(a):
        raise ValueError(f"{name} must be real, got dtype {a.dtype}")
    try:
        a = a.astype(np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a 2-D array of numbers: {err}") from None
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has NaN or inf entries")
    return a


def _check_square(a: np.ndarray, name: str) -> int:
    if a.shape[0] != a.shape[1]:
        raise ValueError(f"{name} must be square, got shape {a.shape}")
    return a.shape[0]


def _system(name: str, A, *, rows=(), cols=()):
    """The prologue of every design function: `A` as a finite square float64 matrix and the
    matrices that must have as many rows (`rows`, e.g. B, G) or columns (`cols`, e.g. C) as it.

    Arguments:
        name: `A`'s name in the caller ("A", "Ae", "P", ...), for the messages.
        A: the square matrix.
        rows, cols: `(name, matrix)` pairs.

    Returns:
        `(n, A, *rows, *cols)` as float64 arrays, in the order given.
    """
    A = _as_matrix(A, name)
    n = _check_square(A, name)
    out = [A]
    for other, x in rows:
        a = _as_matrix(x, other)
        if a.shape[0] != n:
            raise ValueError(f"{other} must have {n} rows (as {name}), got shape {a.shape}")
        out.append(a)
    for other, x in cols:
        a = _as_matrix(x, other)
        if a.ndim != 2 or a.shape[1] != n:
            raise ValueError(f"{other} must have {n} columns (as {name}), got shape {a.shape}")
        out.append(a)
    return (n, *out)


def _check_shape(a: np.ndarray, shape: tuple[int, int], name: str, hint: str = "") -> None:
    if a.shape != shape:
        extra = f" ({hint})" if hint else ""
        raise ValueError(f"{name} must have shape {shape}{extra}, got {a.shape}")


def _check_symmetric(a: np.ndarray, name: str) -> np.ndarray:
    # (relative to the matrix's own size: a weight of order 1e-12 is checked as one of order 1)
    scale = float(np.max(np.abs(a)))
    asym = float(np.max(np.abs(a - a.T)))
    if asym > _SYM_RTOL * scale:
        raise ValueError(f"{name} must be symmetric, got max |{name} - {name}ᵀ| = {asym:.3g}")
    return 0.5 * (a + a.T)


def _check_psd(a: np.ndarray, name: str, *, strict: bool) -> np.ndarray:
    """Symmetric and positive (semi)definite; returns the symmetrised matrix."""
    a = _check_symmetric(a, name)
    lam = float(np.min(np.linalg.eigvalsh(a)))
    scale = float(np.max(np.abs(a)))
    if strict and lam <= 0.0:
        raise ValueError(
            f"{name} must be symmetric positive definite, got min eigenvalue {lam:.3g}"
        )
    if not strict and lam < -_SYM_RTOL * scale:
        raise ValueError(
            f"{name} must be symmetric positive semidefinite, got min eigenvalue {lam:.3g}"
        )
    return a


def _check_hurwitz(a: np.ndarray, name: str, what: str = "") -> None:
    re = float(np.max(np.linalg.eigvals(a).real))
    if not re < 0.0:
        what = f" ({what})" if what else ""
        raise ValueError(
            f"{name}{what} must be Hurwitz (all eigenvalues in the open left half-plane), "
            f"got max real eigenvalue {re:.6g}"
        )


def _check_stabilising(E: np.ndarray, fn: str, loop: str, hint: str) -> None:
    """Raise if the closed-loop eigenvalues `E` of a Riccati design are not strictly stable.

    `solve_continuous_are` returns a solution also where no stabilising one exists (a mode on
    the imaginary axis that Q, or the process noise, does not see): its eigenvalues then sit on
    the axis. Strictly stable means max Re(E) < -1e-9 max(1, |E|), so that a rounding of an
    axis eigenvalue to a tiny negative real part is not taken for stability.
    """
    re = float(np.max(E.real))
    if not re < -1e-9 * max(1.0, float(np.max(np.abs(E)))):
        raise ValueError(
            f"{fn}: the gain does not stabilise {loop} (max real eigenvalue {re:.3g}); {hint}"
        )


def _as_poles(poles, n: int, name: str = "poles") -> np.ndarray:
    p = _validate.numeric(name, poles, "a 1-D array of numbers", complex_ok=True)
    p = np.atleast_1d(p).astype(complex)
    if p.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {p.shape}")
    if p.size != n:
        raise ValueError(f"{name} must have {n} entries (the state dimension), got {p.size}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} has NaN or inf entries")
    # complex poles must come in conjugate pairs for a real gain to exist
    tol = 1e-10 * max(1.0, float(np.max(np.abs(p))))
    cplx = p[np.abs(p.imag) > tol]
    if cplx.size:
        rest = list(np.conj(cplx))
        for z in cplx:
            k = int(np.argmin(np.abs(np.asarray(rest) - z)))
            if abs(rest[k] - z) > 1e3 * tol:
                raise ValueError(
                    f"{name} must be closed under complex conjugation, {z} has no conjugate"
                )
            rest.pop(k)
    return p


# --------------------------------------------------------------------------------------------
# LQR / LQE
# --------------------------------------------------------------------------------------------


def lqr(A, B, Q, R, N=None):
    r"""Continuous-time linear quadratic regulator (python-control conventions).

    Minimises $\int_0^\infty x^T Q x + u^T R u + 2 x^T N u \, dt$ for $\dot x = A x + B u$ with
    $u = -K x$. $S$ solves the continuous algebraic Riccati equation

    $$A^T S + S A - (S B + N) R^{-1} (B^T S + N^T) + Q = 0,\qquad K = R^{-1}(B^T S + N^T).$$

    Used for the nominal controller $u_n = -K_x \hat x + K_r r$ (2.11): wing rock §2.4
    ($\bar Q = \mathrm{diag}(20, 2)$, $R = 5$ gives $K_x = [2, 2.0976]$) and spacecraft §2.5/§4.4.

    Arguments:
        A: state matrix, (n, n).
        B: input matrix, (n, m).
        Q: state weight, (n, n), symmetric positive semidefinite.
        R: input weight, (m, m), symmetric positive definite (a scalar is accepted for m = 1).
        N: cross weight, (n, m); zero if omitted.

    Returns:
        `(K, S, E)`: gain (m, n), Riccati solution (n, n), closed-loop eigenvalues of
        $A - B K$ (n,), as returned by `control.lqr`.

    Raises:
        ValueError: bad shapes, NaN/inf entries, Q not symmetric PSD, R not symmetric PD, or no
            stabilising solution ((A, B) not stabilisable / (Q, A) has unobservable modes on the
            imaginary axis: checked on the eigenvalues of $A - B K$).
    """
    n, A, B = _system("A", A, rows=[("B", B)])
    m = B.shape[1]
    Q = _as_matrix(Q, "Q")
    _check_shape(Q, (n, n), "Q", "as A")
    Q = _check_psd(Q, "Q", strict=False)
    R = _as_matrix(R, "R")
    _check_shape(R, (m, m), "R", "m x m, m = number of columns of B")
    R = _check_psd(R, "R", strict=True)
    if N is None:
        N = np.zeros((n, m))
    else:
        N = _as_matrix(N, "N")
        _check_shape(N, (n, m), "N", "as B")
    try:
        S = scipy.linalg.solve_continuous_are(A, B, Q, R, s=N)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ValueError(
            f"lqr: no stabilising Riccati solution for (A, B, Q, R, N): {err}. "
            "Check that (A, B) is stabilisable."
        ) from None
    S = 0.5 * (S + S.T)
    K = np.linalg.solve(R, B.T @ S + N.T)
    E = np.linalg.eigvals(A - B @ K)
    _check_stabilising(
        E, "lqr", "A - B K",
        "every mode on the imaginary axis must be seen by Q ((Q, A) detectable), e.g. Q > 0",
    )  # fmt: skip
    return K, S, E


def lqe(A, G, C, QN, RN, NN=None):
    r"""Continuous-time Kalman filter (linear quadratic estimator), python-control conventions.

    For $\dot x = A x + B u + G w$, $y = C x + v$ with $E[w w^T] = Q_N$, $E[v v^T] = R_N$,
    $E[w v^T] = N_N$, the steady-state error covariance $P$ solves

    $$A P + P A^T - (P C^T + G N_N) R_N^{-1} (C P + N_N^T G^T) + G Q_N G^T = 0,$$

    and the observer gain is $L = (P C^T + G N_N) R_N^{-1}$, so that $A - L C$ is Hurwitz. Used
    for the spacecraft observer of §2.5 ($\Gamma = [0_3; I_3]$, $Q_w = I_3$, $R_v = 10^{-3} I_3$).
    (python-control's `lqe` does not implement $N_N$; without it the two agree.)

    Arguments:
        A: state matrix, (n, n).
        G: process-noise input matrix, (n, k).
        C: output matrix, (p, n).
        QN: process-noise covariance, (k, k), symmetric positive semidefinite.
        RN: measurement-noise covariance, (p, p), symmetric positive definite.
        NN: cross covariance, (k, p); zero if omitted.

    Returns:
        `(L, P, E)`: observer gain (n, p), error covariance (n, n), eigenvalues of $A - L C$.

    Raises:
        ValueError: bad shapes or entries, or no stabilising solution ((C, A) not detectable,
            or a mode on the imaginary axis that the process noise $G Q_N G^T$ does not drive:
            checked on the eigenvalues of $A - L C$).
    """
    n, A, G, C = _system("A", A, rows=[("G", G)], cols=[("C", C)])
    k, p = G.shape[1], C.shape[0]
    QN = _as_matrix(QN, "QN")
    _check_shape(QN, (k, k), "QN", "k x k, k = number of columns of G")
    QN = _check_psd(QN, "QN", strict=False)
    RN = _as_matrix(RN, "RN")
    _check_shape(RN, (p, p), "RN", "p x p, p = number of rows of C")
    RN = _check_psd(RN, "RN", strict=True)
    if NN is None:
        NN = np.zeros((k, p))
    else:
        NN = _as_matrix(NN, "NN")
        _check_shape(NN, (k, p), "NN", "k x p")
    try:
        P = scipy.linalg.solve_continuous_are(A.T, C.T, G @ QN @ G.T, RN, s=G @ NN)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ValueError(
            f"lqe: no stabilising Riccati solution: {err}. Check that (C, A) is detectable."
        ) from None
    P = 0.5 * (P + P.T)
    L = np.linalg.solve(RN, C @ P + NN.T @ G.T).T
    E = np.linalg.eigvals(A - L @ C)
    _check_stabilising(
        E, "lqe", "A - L C",
        "every mode on the imaginary axis must be driven by the process noise "
        "((A, G QN^1/2) stabilisable), e.g. QN > 0",
    )  # fmt: skip
    return L, P, E


# --------------------------------------------------------------------------------------------
# pole placement
# --------------------------------------------------------------------------------------------


def _acker(A: np.ndarray, b: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Ackermann's formula $K = e_n^T \\mathcal{C}^{-1} \\phi(A)$ for a single input."""
    n = A.shape[0]
    ctrb = np.empty((n, n))
    col = b[:, 0]
    for i in range(n):
        ctrb[:, i] = col
        col = A @ col
    coeffs = np.real(np.poly(poles))  # monic characteristic polynomial, highest power first
    phi = np.zeros((n, n))
    for c in coeffs:  # Horner: phi = (...((A + c1 I) A + c2 I) ...)
        phi = phi @ A + c * np.eye(n)
    cond = np.linalg.cond(ctrb)
    if not np.isfinite(cond) or cond > 1e14:
        raise ValueError(
            f"(A, B) is not controllable (controllability matrix condition number {cond:.3g}); "
            "the poles cannot be placed"
        )
    en = np.zeros(n)
    en[-1] = 1.0
    return np.linalg.solve(ctrb.T, en)[None, :] @ phi


def place(A, B, poles):
    r"""State-feedback gain $K$ with $\mathrm{eig}(A - B K) = $ `poles` (python-control `place`).

    Multi-input systems use SciPy's `place_poles` (Tits–Yang method, which also maximises the
    robustness of the closed-loop eigenvectors; a pole may be repeated at most rank(B) times).
    Single-input systems have a unique gain: up to `ACKERMANN_MAX_N` = 4 states, and for
    repeated poles (which `place_poles` rejects for rank(B) = 1), it is computed by
    Ackermann's formula $K = e_n^T \mathcal C^{-1} \phi(A)$; larger ones use `place_poles`.
    Ackermann's formula goes through the controllability matrix and loses accuracy for large n
    or poorly controllable pairs; an ill-conditioned controllability matrix raises.

    **The gain is checked**: the characteristic polynomial of $A - BK$ must be that of
    `poles` (coefficients scaled to poles of modulus at most 1, to 10⁻⁶). `place_poles` can
    fail quietly on a badly scaled problem (a single-output observer 100 times faster than
    its plant, an 8-state chain); a single-input system then falls back to Ackermann's
    formula, and a gain that still misses raises.

    Arguments:
        A: state matrix, (n, n).
        B: input matrix, (n, m).
        poles: desired closed-loop eigenvalues, (n,), closed under complex conjugation.

    Returns:
        K: gain, (m, n).

    Raises:
        ValueError: bad shapes or entries, poles not closed under conjugation, (A, B) not
            controllable, or a pole repeated more than rank(B) times.
    """
    n, A, B = _system("A", A, rows=[("B", B)])
    p = _as_poles(poles, n)
    p = np.where(np.abs(p.imag) <= 1e-10 * max(1.0, float(np.max(np.abs(p)))), p.real, p)
    repeated = len(np.unique(np.round(p, 10))) < n
    single = B.shape[1] == 1
    found, errors = [], []  # (miss, K) of each gain computed; Ackermann's errors, then SciPy's

    def ackermann():
        try:  # (raises if the controllability matrix is ill-conditioned)
            K = _acker(A, B, p)
        except ValueError as err:
            errors.insert(0, err)  # (it says why: "(A, B) is not controllable")
            return
        found.append((_placement_error(A, B, K, p), K))

    if single and (repeated or n <= ACKERMANN_MAX_N):
        ackermann()
        if repeated:  # (place_poles refuses repeated poles for rank(B) = 1)
            if not found:
                raise errors[0]
            return found[0][1]
        if found and found[0][0] <= PLACE_RTOL:
            return found[0][1]
    import scipy.signal  # (lazily: 0.6 s of import time for this one function)

    try:
        K = np.asarray(scipy.signal.place_poles(A, B, p, method="YT").gain_matrix, np.float64)
        found.append((_placement_error(A, B, K, p), K))
    except ValueError as err:
        if not single:
            raise ValueError(f"place: cannot place poles {p}: {err}") from None
        errors.append(ValueError(f"place: cannot place poles {p}: {err}"))
    if single and n > ACKERMANN_MAX_N and min([m for m, _ in found], default=np.inf) > PLACE_RTOL:
        ackermann()  # (place_poles missed: the unique gain, directly)
    if not found:
        raise errors[0]
    miss, K = min(found, key=lambda f: f[0])
    if miss > PLACE_RTOL:
        got = np.sort_complex(np.linalg.eigvals(A - B @ K))
        raise ValueError(
            f"place: the poles {p} could not be placed accurately (the gain found places "
            f"{np.round(got, 4)}; scaled characteristic polynomial off by {miss:.2g}): the "
            "problem is too badly conditioned, e.g. poles far faster than the plant's (a "
            "smaller kappa) or a barely controllable pair"
        )
    return K


#: single-input systems of at most this many states are placed by Ackermann's formula first:
#: their gain is unique, the formula is exact to round-off there (SciPy's `place_poles` put
#: the wing rock's observer gain 7e-8 off its closed form [2.0976 κ, 2 κ²]), and it spares
#: importing `scipy.signal` (0.6 s of a figure's start-up)
ACKERMANN_MAX_N = 4

#: how far the characteristic polynomial of A - BK may be from that of the requested poles,
#: its coefficients scaled to poles of modulus at most 1 (`_placement_error`)
PLACE_RTOL = 1e-6


def _placement_error(A, B, K, poles) -> float:
    """The largest difference between the coefficients of the characteristic polynomials of
    $A - BK$ and of `poles`, with $s$ scaled by the largest pole's modulus and relative to the
    largest scaled coefficient (which grows like a binomial coefficient with n); well posed
    also for repeated poles, whose eigenvalues a rounding error moves by its square root."""
    R = max(1.0, float(np.max(np.abs(poles))))
    k = np.arange(len(poles) + 1)
    want = np.real(np.poly(poles)) / R**k
    with np.errstate(all="ignore"):
        got = np.real(np.poly(A - B @ K)) / R**k
    err = np.max(np.abs(got - want)) / max(1.0, float(np.max(np.abs(want))))
    return float(err) if np.isfinite(err) else float("inf")


def observer_gain(A, C, poles):
    r"""Observer gain $L$ with $\mathrm{eig}(A - L C) = $ `poles`.

    By duality, $L = $ `place(A.T, C.T, poles).T`.
    Observer (2.12): $\dot{\hat x} = A \hat x + B u_n + L (y - C \hat x)$.

    Arguments:
        A: state matrix, (n, n).
        C: output matrix, (p, n).
        poles: desired observer eigenvalues, (n,).

    Returns:
        L: observer gain, (n, p).
    """
    _, A, C = _system("A", A, cols=[("C", C)])
    try:
        return place(A.T, C.T, poles).T
    except ValueError as err:
        msg = str(err).replace("(A, B) is not controllable", "(C, A) is not observable")
        raise ValueError(msg) from None


def observer_gain_kappa(A, B, C, Kx, kappa):
    r"""Observer gain with poles $\kappa$ times the poles of $A_m = A - B K_x$ (thesis §2.4).

    §2.4: "the poles of the observer are κ times faster than the closed loop model". For the
    wing rock ($A = [[0, 1], [0, 0]]$, $B = [0; 1]$, $C = [1, 0]$, $K_x = [2, 2.0976]$) the
    closed-loop polynomial is $s^2 + 2.0976 s + 2$, so $\kappa$ gives
    $L = [2.0976\,\kappa, 2\kappa^2]$: $\kappa = 8 \to [16.78, 128]$, $\kappa = 10 \to
    [20.976, 200]$ (the thesis prints the latter under κ = 8).

    Arguments:
        A: state matrix, (n, n).
        B: input matrix, (n, m).
        C: output matrix, (p, n).
        Kx: state-feedback gain, (m, n), with $A - B K_x$ Hurwitz.
        kappa: speed-up factor, > 0.

    Returns:
        L: observer gain, (n, p), with $\mathrm{eig}(A - L C) = \kappa\,\mathrm{eig}(A - B K_x)$.
    """
    n, A, B = _system("A", A, rows=[("B", B)])
    Kx = _as_matrix(Kx, "Kx")
    _check_shape(Kx, (B.shape[1], n), "Kx", "m x n")
    kappa = _validate.number("kappa", kappa)
    Am = A - B @ Kx
    _check_hurwitz(Am, "A - B Kx", "the reference model A_m")
    return observer_gain(A, C, kappa * np.linalg.eigvals(Am))


# --------------------------------------------------------------------------------------------
# Lyapunov
# --------------------------------------------------------------------------------------------


def lyap(A, Q):
    r"""Solve the continuous Lyapunov equation $A X + X A^T + Q = 0$ (python-control's `lyap`).

    Sign and transpose convention as `control.lyap(A, Q)`: the transpose is on the *right*.
    The thesis writes its Lyapunov equations as $A^T P + P A + Q_0 = 0$ (e.g. (2.29),
    $A_e^T P_0 + P_0 A_e + Q_0 = 0$); that is `lyap(A.T, Q0)`.

    Arguments:
        A: (n, n); no eigenvalue pair may satisfy $\lambda_i + \lambda_j = 0$ (e.g. A Hurwitz).
        Q: (n, n), symmetric.

    Returns:
        X: (n, n) symmetric solution.

    Raises:
        ValueError: bad shapes or entries, Q not symmetric, or the equation singular.
    """
    n, A = _system("A", A)
    Q = _as_matrix(Q, "Q")
    _check_shape(Q, (n, n), "Q", "as A")
    Q = _check_symmetric(Q, "Q")
    lam = np.linalg.eigvals(A)
    gap = float(np.min(np.abs(lam[:, None] + lam[None, :])))
    if gap <= 1e-12 * max(1.0, float(np.max(np.abs(lam)))):
        raise ValueError(
            "lyap: A has eigenvalues with λi + λj = 0 (min |λi + λj| = "
            f"{gap:.3g}), so A X + X Aᵀ + Q = 0 has no unique solution"
        )
    X = scipy.linalg.solve_continuous_lyapunov(A, -Q)
    return 0.5 * (X + X.T)
