r"""Differentiable parameter-dependent Riccati equation and $\bar\mu$ in JAX (thesis §2.2).

The parameter-dependent Riccati equation (PDRE) (2.24)–(2.25) of the thesis,

$$0 = A_e^T P + P A_e + Q_0 + \mu N N^T, \qquad N = C_e^T - P B,$$

is, expanded, the algebraic Riccati equation
$F^T P + P F + P(\mu B B^T)P + (Q_0 + \mu C_e^T C_e) = 0$ with $F = A_e - \mu B C_e$, whose
Hamiltonian is (2.30)

$$H = \begin{bmatrix} F & \mu B B^T \\ -(Q_0 + \mu C_e^T C_e) & -F^T \end{bmatrix}.$$

The solution used by the thesis (Lemma 2.2.1, $P = \mathrm{Ric}(H)$) is the stabilising one: the
closed loop $A_c = A_e - \mu B N^T$ is Hurwitz and $P = X_2 X_1^{-1}$ where
$[X_1; X_2]$ spans the stable invariant subspace of $H$ (Potter's method).

This module computes it with JAX only — no `eig`, no Schur form in the solve — so it runs
under `jit`, `vmap`, `grad`, in float32 and float64, on CPU and accelerators:

* **forward** (`solve_pdre_jax`): the matrix sign function of $H$ by the scaled Newton
  iteration $Z \leftarrow \tfrac12(cZ + (cZ)^{-1})$, $c = |\det Z|^{-1/2n}$ (Roberts 1971,
  Byers 1987); the stable subspace is the null space of $\mathrm{sign}(H) + I$, from which
  $P$ follows by a least-squares solve; a Newton (Kleinman) step on (2.24) polishes it (up to
  three more while the residual is above tolerance and falling: a badly conditioned $A_e$).
* **derivative**: implicit differentiation of the residual $\mathcal R(P, \theta)$ of (2.24).
  $d\mathcal R = A_c^T\,dP + dP\,A_c + \partial_\theta \mathcal R\,d\theta = 0$ is a Lyapunov
  equation in $dP$, solved in JAX (Kronecker/LU for $n \le 16$, the sign-function Lyapunov
  iteration above) inside `lax.custom_linear_solve`, so forward mode (`jvp`, `jacfwd`),
  reverse mode (`grad`, `vjp`) and higher orders all work.

$\bar\mu$ (`mu_bar_jax`) — exact characterisation. Multiplying (2.24) by $-1$ shows it is the
Kalman–Yakubovich–Popov Riccati equation of the Popov function
$\Pi_\mu(j\omega) = I/\mu - \Phi(\omega)$ with

$$\Phi(\omega) = \mathcal H(j\omega)^* Q_0\, \mathcal H(j\omega) - G(j\omega) - G(j\omega)^*,
\qquad \mathcal H(s) = (sI - A_e)^{-1} B,\quad G(s) = C_e \mathcal H(s)$$

(the positive-real lemma for $G$ with $D + D^T = I/\mu$, tightened by the $Q_0$-weighted
input-to-state energy). With $A_e$ Hurwitz and $Q_0 \succ 0$:

1. the stabilising solution exists iff $\Pi_\mu(j\omega) \succ 0$ for all $\omega$
   (Willems 1971). $\det(sI - H)$ vanishes on the imaginary axis exactly where
   $\det\Pi_\mu$ does, and without imaginary-axis eigenvalues $X_1$ is invertible because
   $\mu B B^T \succeq 0$ is sign-definite and $(F, B)$ stabilisable (the dom(Ric) conditions
   of the thesis' ref. [16], Doyle–Glover–Khargonekar–Francis 1989). As
   $\Pi_\mu(j\infty) = I/\mu \succ 0$, failure always means an eigenvalue of $\Pi_\mu$
   crossing zero at a finite $\omega$, i.e. a (double) eigenvalue $\pm j\omega^\star$ of $H$;
2. no symmetric solution at all exists once $\Pi_\mu(j\omega)$ is indefinite for some $\omega$
   (every solution gives the spectral factorisation $\Pi_\mu = W^* W / \mu$);
3. every real symmetric solution is positive definite:
   $P = \int_0^\infty e^{A_e^T t}(Q_0 + \mu N N^T)e^{A_e t}\,dt \succ 0$; moreover the
   stabilising one grows with $\mu$, $dP/d\mu = \int_0^\infty e^{A_c^T t} N N^T e^{A_c t}\,dt
   \succeq 0$, so $P(\mu) \succeq P_0$ of (2.26). **P cannot lose definiteness before the
   Hamiltonian fails**; the failure mode at $\bar\mu$ is always the imaginary-axis
   eigenvalue (loss of definiteness only occurs when $A_e$ is not Hurwitz, which is flagged).

Hence, since $\Pi_\mu$ decreases monotonically in $\mu$,

$$\bar\mu = \frac{1}{\sup_\omega \lambda_{\max}\Phi(\omega)} \quad(\bar\mu = \infty \text{ if }
\sup_\omega \lambda_{\max}\Phi \le 0),$$

and a solution exists for every $0 < \mu < \bar\mu$ (the "for all $\mu' < \mu$" of the
definition is automatic). $Q_0$ enters only through the term $\mathcal H^* Q_0 \mathcal H$:
a larger $Q_0$ lowers $\bar\mu$; with $C_e^T = P_0 B$ (Remark 2.2.5, $N_0 = 0$),
$G + G^* = \mathcal H^* Q_0 \mathcal H$, so $\Phi \equiv 0$ and $\bar\mu = \infty$.

The derivative follows from the envelope (Danskin) theorem — equivalently the implicit function
theorem on the boundary conditions $\det \Pi_{\bar\mu}(j\omega^\star) = 0$,
$\partial_\omega \det \Pi_{\bar\mu}(j\omega^\star) = 0$: with $v$ the unit eigenvector of
$\lambda_{\max}\Phi(\omega^\star)$,

$$d\bar\mu = -\bar\mu^2\, v^* \, d\Phi(\omega^\star)\, v,$$

valid when the maximiser $\omega^\star$ is unique and $\lambda_{\max}$ is simple there.

Precision: the library never changes JAX's precision; everything is computed in the dtype the
inputs promote to.
"""

from __future__ import annotations

import functools as ft

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, ArrayLike, Float

from .. import _validate

__all__ = ["solve_pdre_jax", "mu_bar_jax", "observer_gain_kappa_jax", "pdre_residual"]

# Lyapunov equations up to this order are solved by LU of the n^2 x n^2 Kronecker matrix
# (exact, and factored once for all tangent directions); larger ones by the sign iteration.
_KRON_MAX = 16
# Default iteration caps. Scaled Newton sign iterations converge in ~10-30 steps when the
# spectrum is well separated from the imaginary axis; the cap only bounds the work when it is
# not (no solution), where the iteration never settles.
_SIGN_MAX_ITER = 100
_GOLDEN_ITERS = 100
_N_CANDIDATES = 4
# Newton-Kleinman steps beyond the first, taken only while the residual is too large and
# falling (`_polish_and_accept`)
_EXTRA_NEWTON = 3


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------


def _sym(X):
    return 0.5 * (X + X.T)


def _fro(X):
    return jnp.sqrt(jnp.sum(X * X))


def _eps(dtype):
    return float(jnp.finfo(dtype).eps)


def _norm1(X):
    return jnp.max(jnp.sum(jnp.abs(X), axis=0))


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _arrays(**named):
    """Each argument as an array: JAX arrays and tracers as they are, anything else (nested
    lists, NumPy arrays, numbers) through NumPy; a string, a bool or another non-number is a
    `ValueError` naming it."""
    out = []
    for name, x in named.items():
        if not isinstance(x, (jax.Array, jax.core.Tracer)):
            # (complex: refused by name in `_check_inputs`)
            x = _validate.numeric(name, x, "a real number or array of numbers", complex_ok=True)
        out.append(x)
    return out


def _check_inputs(Ae, B, Ce, Q0, mu=None):
    """Shape checks (always, before tracing) and value checks (only for concrete inputs)."""
    arrs = {"Ae": Ae, "B": B, "Ce": Ce, "Q0": Q0}
    shapes = {}
    for name, a in arrs.items():
        if np.ndim(a) != 2:
            raise ValueError(f"{name} must be a 2-D array, got shape {np.shape(a)}")
        if np.iscomplexobj(a):
            dtype = a.dtype if hasattr(a, "dtype") else np.asarray(a).dtype
            raise ValueError(f"{name} must be real, got dtype {dtype}")
        shapes[name] = tuple(np.shape(a))
    n = shapes["Ae"][0]
    if shapes["Ae"] != (n, n):
        raise ValueError(f"Ae must be square, got shape {shapes['Ae']}")
    if shapes["B"][0] != n:
        raise ValueError(f"B must have {n} rows (as Ae), got shape {shapes['B']}")
    m = shapes["B"][1]
    if shapes["Ce"] != (m, n):
        raise ValueError(
            f"Ce must be (m, n) = ({m}, {n}) (one row per input of B), got shape {shapes['Ce']}"
        )
    if shapes["Q0"] != (n, n):
        raise ValueError(f"Q0 must be ({n}, {n}) (as Ae), got shape {shapes['Q0']}")
    if mu is not None and np.iscomplexobj(mu):
        raise ValueError(f"mu must be real, got {mu!r}")
    if mu is not None and np.ndim(mu) != 0:
        raise ValueError(
            f"mu must be a scalar, got shape {np.shape(mu)}; use jax.vmap for a batch of mu"
        )
    # Value checks need numbers; under jit/vmap the inputs are tracers and failures are
    # reported through the `ok` flag instead.
    concrete = {k: v for k, v in arrs.items() if _is_concrete(v)}
    for name, a in concrete.items():
        if not np.all(np.isfinite(np.asarray(a))):
            raise ValueError(f"{name} has NaN or inf entries")
    if "Ae" in concrete:
        ev = np.linalg.eigvals(np.asarray(Ae, dtype=np.float64))
        if np.max(ev.real) >= 0:
            raise ValueError(
                f"Ae must be Hurwitz (the observer error dynamics A - L C), but it has an "
                f"eigenvalue with real part {np.max(ev.real):.3g} >= 0; choose L so that "
                "A - L C is stable"
            )
    if "Q0" in concrete:
        q = np.asarray(Q0, dtype=np.float64)
        if not np.allclose(q, q.T, rtol=1e-6, atol=1e-12 * max(1.0, np.abs(q).max())):
            raise ValueError("Q0 must be symmetric")
        if np.linalg.eigvalsh(0.5 * (q + q.T))[0] <= 0:
            raise ValueError("Q0 must be positive definite")
    if mu is not None and _is_concrete(mu):
        mu_ = np.asarray(mu)
        if not np.isfinite(mu_) or mu_ <= 0:
            raise ValueError(f"mu must be a finite number > 0, got {mu_}")


_EXECUTABLES: dict = {}


def _call_forward(fn_jit, args, static):
    """Run a jitted, non-differentiable forward pass.

    With concrete arguments (eager use, and the primal half of an eager `grad`/`jvp`) the
    ahead-of-time executable for this signature is reused, so every derivative mode shares
    the one compilation of the plain call (calling the jitted function from inside JAX's
    linearisation would compile it again). With tracers (inside a user's `jit`/`vmap`) it is
    an ordinary call and inlines.
    """
    if not all(_is_concrete(a) for a in args):
        return fn_jit(*args, *static)
    key = (fn_jit, static) + tuple((jax.typeof(a), getattr(a, "sharding", None)) for a in args)
    exe = _EXECUTABLES.get(key)
    if exe is None:
        exe = _EXECUTABLES[key] = fn_jit.lower(*args, *static).compile()
    return exe(*args)


def _promote(*xs):
    """Arrays of the common floating dtype (integers promote to JAX's default float)."""
    dtype = jnp.result_type(*xs)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return tuple(jnp.asarray(x, dtype) for x in xs), dtype


# --------------------------------------------------------------------------------------------
# matrix sign function and Lyapunov solvers
# --------------------------------------------------------------------------------------------


def _inv_logabsdet(Z):
    """Inverse and log|det| from one LU factorisation."""
    lu, piv = jax.scipy.linalg.lu_factor(Z)
    Zi = jax.scipy.linalg.lu_solve((lu, piv), jnp.eye(Z.shape[-1], dtype=Z.dtype))
    return Zi, jnp.sum(jnp.log(jnp.abs(jnp.diagonal(lu))))


def _matrix_sign(Z, max_iter: int):
    r"""$\mathrm{sign}(Z)$ by the determinant-scaled Newton iteration.

    Stops at round-off (relative change below $10N\epsilon$), at stagnation (the change is
    small, < 1e-3, but no longer shrinking quadratically: when $\|\mathrm{sign}(Z)\|$ is large
    the attainable relative accuracy is about $\epsilon\|\mathrm{sign}(Z)\|^2$), or after
    `max_iter` steps. An eigenvalue on the imaginary axis makes the iteration wander; the
    result is then judged by the residual of the Riccati solution built from it, not here.
    """
    N = Z.shape[-1]
    tol_stop = 10.0 * N * _eps(Z.dtype)

    def cond(c):
        k, _, rel, prev = c
        stagnant = (rel < 1e-3) & (rel > 0.25 * prev)
        return (k < max_iter) & (rel > tol_stop) & jnp.logical_not(stagnant)

    def body(c):
        k, Z, rel, _ = c
        Zi, logdet = _inv_logabsdet(Z)
        # Scaling speeds up the initial phase; switched off near convergence, where it would
        # only perturb the quadratic convergence.
        g = jnp.where(rel > 1e-2, jnp.exp(-logdet / N), 1.0).astype(Z.dtype)
        Zn = 0.5 * (g * Z + Zi / g)
        reln = _norm1(Zn - Z) / _norm1(Zn)
        # A singular Z ends the loop with a NaN result (judged downstream).
        bad = jnp.logical_not(jnp.isfinite(reln))
        return k + 1, jnp.where(bad, jnp.nan, Zn), jnp.where(bad, 0.0, reln), rel

    one = jnp.asarray(1.0, Z.dtype)
    _, S, _, _ = lax.while_loop(cond, body, (0, Z, one, one))
    return S


def _lyap_sign(A, W0, max_iter: int = _SIGN_MAX_ITER):
    r"""Solve $A^T X + X A = W_0$ for Hurwitz $A$ by the sign function of
    $[[A, 0], [W_0, -A^T]]$ (whose (2,1) block converges to $-2X$). Block-triangular Newton:
    $A \leftarrow \tfrac12(cA + (cA)^{-1})$, $W \leftarrow \tfrac12(cW + A^{-T} W A^{-1}/c)$,
    stopped as in `_matrix_sign`.
    """
    n = A.shape[0]
    tol_stop = 10.0 * n * _eps(A.dtype)

    def cond(c):
        k, _, _, rel, prev = c
        stagnant = (rel < 1e-3) & (rel > 0.25 * prev)
        return (k < max_iter) & (rel > tol_stop) & jnp.logical_not(stagnant)

    def body(c):
        k, Ak, Wk, rel, _ = c
        Ai, logdet = _inv_logabsdet(Ak)
        g = jnp.where(rel > 1e-2, jnp.exp(-logdet / n), 1.0).astype(A.dtype)
        An = 0.5 * (g * Ak + Ai / g)
        Wn = 0.5 * (g * Wk + (Ai.T @ Wk @ Ai) / g)  # W may be a batch (..., n, n)
        reln = _norm1(An - Ak) / _norm1(An)
        bad = jnp.logical_not(jnp.isfinite(reln))
        return k + 1, An, jnp.where(bad, jnp.nan, Wn), jnp.where(bad, 0.0, reln), rel

    one = jnp.asarray(1.0, A.dtype)
    _, _, W, _, _ = lax.while_loop(cond, body, (0, A, W0, one, one))
    return -0.5 * W


def _make_lyap_solver(A):
    r"""A function `solve(b, transpose)` returning $X$ with $A^T X + X A = b$
    (`transpose=False`) or $A X + X A^T = b$ (`transpose=True`); `b` may carry leading batch
    axes (several right-hand sides, one factorisation)."""
    n = A.shape[0]
    if n <= _KRON_MAX:
        eye = jnp.eye(n, dtype=A.dtype)
        # Row-major vec: vec(A^T X) = (A^T kron I) vec X, vec(X A) = (I kron A^T) vec X.
        K = jnp.kron(A.T, eye) + jnp.kron(eye, A.T)
        lu = jax.scipy.linalg.lu_factor(K)

        def solve(b, transpose):
            rhs = b.reshape(-1, n * n).T
            x = jax.scipy.linalg.lu_solve(lu, rhs, trans=1 if transpose else 0)
            return x.T.reshape(b.shape)

    else:

        def solve(b, transpose):
            return _lyap_sign(A.T if transpose else A, b)

    return solve


def _lyap_implicit(Ac, E):
    r"""$X$ with $A_c^T X + X A_c + E = 0$, as a `custom_linear_solve` (so that JAX can
    transpose it for reverse mode and differentiate it again for higher orders)."""
    solver = _make_lyap_solver(lax.stop_gradient(Ac))

    def matvec(X):
        return Ac.T @ X + X @ Ac

    return lax.custom_linear_solve(
        matvec,
        -E,
        solve=lambda _, b: solver(b, False),
        transpose_solve=lambda _, b: solver(b, True),
    )


# --------------------------------------------------------------------------------------------
# the PDRE
# --------------------------------------------------------------------------------------------


def pdre_residual(
    P: Float[ArrayLike, "n n"],
    Ae: Float[ArrayLike, "n n"],
    B: Float[ArrayLike, "n m"],
    Ce: Float[ArrayLike, "m n"],
    Q0: Float[ArrayLike, "n n"],
    mu: Float[ArrayLike, ""],
) -> Float[Array, "n n"]:
    r"""Residual of the parameter-dependent Riccati equation (2.24)–(2.25),

    $$\mathcal R(P) = A_e^T P + P A_e + Q_0 + \mu N N^T, \qquad N = C_e^T - P B.$$

    $Q_0$ enters through its symmetric part.

    Arguments:
        P: candidate solution, (n, n).
        Ae: $A_e = A - L C$, (n, n).
        B: input matrix, (n, m).
        Ce: $C_e = M C$, (m, n).
        Q0: (n, n), symmetric positive definite.
        mu: $\mu$, scalar.

    Returns:
        $\mathcal R(P)$, (n, n).
    """
    N = Ce.T - P @ B
    return Ae.T @ P + P @ Ae + _sym(Q0) + mu * (N @ N.T)


def _closed_loop(P, Ae, B, Ce, mu):
    return Ae - mu * B @ (Ce - B.T @ P)


def _relative_residual(P, Ae, B, Ce, Q0, mu):
    """‖R(P)‖_F over the size of its terms (so that 1 means 'no cancellation at all')."""
    F = Ae - mu * B @ Ce
    scale = (
        _fro(_sym(Q0) + mu * Ce.T @ Ce)
        + 2.0 * _fro(F) * _fro(P)
        + jnp.abs(mu) * _fro(B) ** 2 * _fro(P) ** 2
    )
    return _fro(pdre_residual(P, Ae, B, Ce, Q0, mu)) / scale


def _potter_sign(Ae, B, Ce, Q0, mu, max_iter: int):
    """P from the stable invariant subspace of the Hamiltonian (2.30), via sign(H)."""
    n = Ae.shape[0]
    eye = jnp.eye(n, dtype=Ae.dtype)
    F = Ae - mu * B @ Ce
    H = jnp.block([[F, mu * B @ B.T], [-(_sym(Q0) + mu * Ce.T @ Ce), -F.T]])
    S = _matrix_sign(H, max_iter)
    # (S + I) [I; P] = 0 on the stable subspace: least squares for P (2n x n, full rank).
    M = jnp.concatenate([S[:n, n:], S[n:, n:] + eye], axis=0)
    rhs = -jnp.concatenate([S[:n, :n] + eye, S[n:, :n]], axis=0)
    Qm, Rm = jnp.linalg.qr(M)
    return _sym(jax.scipy.linalg.solve_triangular(Rm, Qm.T @ rhs, lower=False))


def _pdre_forward(Ae, B, Ce, Q0, mu, max_iter: int):
    """Potter/Roberts forward solve. Returns (P, ok); P is NaN where not ok."""
    P = _potter_sign(Ae, B, Ce, Q0, mu, max_iter)
    P, ok = _polish_and_accept(P, Ae, B, Ce, Q0, mu)
    return jnp.where(ok, P, jnp.nan), ok


def _is_pd(X):
    return jnp.all(jnp.isfinite(jnp.linalg.cholesky(X)))


def _polish_and_accept(P, Ae, B, Ce, Q0, mu):
    r"""Newton–Kleinman steps on (2.24), $A_c^T\,\Delta + \Delta A_c + \mathcal R(P) = 0$
    (each kept if it lowers the residual), and the acceptance test of P as *the* solution of
    Lemma 2.2.1: relative residual at most $10^3\epsilon$, $P \succ 0$, and $A_c$ Hurwitz
    (Lyapunov's test: $A_c^T X + X A_c + I = 0$ has a solution $X \succ 0$; solved with the
    same operator as the first Newton step).

    One step is the rule; up to `_EXTRA_NEWTON` more run only while the residual is above the
    tolerance and still falling: close to $\bar\mu$ of a badly conditioned $A_e$ (cond
    $10^7$) the sign function leaves a residual of $10^{-7}$, which one quadratic step brings
    to $4\cdot 10^{-10}$ and the next to round-off. The Lyapunov test is made at the $A_c$
    of the P the last kept step started from (the final P differs from it by that step, of
    the order of the residual before it).

    The tolerance is tight on purpose. A genuine solution reaches a relative residual of
    about $\epsilon$ after the Newton steps (measured: $\le 10^{-16}$ in float64 up to
    $(1 - 10^{-6})\bar\mu$, $\le 5\cdot 10^{-8}$ in float32), whereas beyond $\bar\mu$ a
    narrow violation of $\Pi_\mu \succ 0$ (a weakly coupled, lightly damped mode) can leave
    near-solutions with residuals of $10^{-12}$–$10^{-10}$ that Newton cannot improve.
    """
    eye = jnp.eye(Ae.shape[0], dtype=Ae.dtype)
    tol = 1e3 * _eps(Ae.dtype)

    def newton(P):
        """(P + Δ, its residual, A_c of P, and X of the Lyapunov test at that A_c)."""
        Ac = _closed_loop(P, Ae, B, Ce, mu)
        R = pdre_residual(P, Ae, B, Ce, Q0, mu)
        D, X = _make_lyap_solver(Ac)(jnp.stack([-R, -eye]), False)
        P1 = _sym(P + D)
        return P1, _relative_residual(P1, Ae, B, Ce, Q0, mu), Ac, X

    finite = jnp.all(jnp.isfinite(P))
    P = jnp.where(finite, P, eye)
    P1, r1, Ac, X = newton(P)
    r0 = _relative_residual(P, Ae, B, Ce, Q0, mu)
    better = jnp.isfinite(r1) & (r1 < r0)
    P, res = jnp.where(better, P1, P), jnp.where(better, r1, r0)

    def more(c):
        k, _, res, falling, _, _ = c
        return (k < _EXTRA_NEWTON) & (res > tol) & falling

    def step(c):
        k, P, res, _, Ac, X = c
        P1, r1, Ac1, X1 = newton(P)
        better = jnp.isfinite(r1) & (r1 < res)
        pick = lambda new, old: jnp.where(better, new, old)  # noqa: E731
        return k + 1, pick(P1, P), pick(r1, res), better, pick(Ac1, Ac), pick(X1, X)

    _, P, res, _, Ac, X = lax.while_loop(more, step, (0, P, res, better, Ac, X))

    X_ok = jnp.all(jnp.isfinite(X))
    X = _sym(jnp.where(X_ok, X, -eye))
    lyap_res = _fro(Ac.T @ X + X @ Ac + eye) / (1.0 + 2.0 * _fro(Ac) * _fro(X))
    hurwitz = X_ok & _is_pd(X) & (lyap_res <= tol)
    ok = finite & jnp.isfinite(res) & (res <= tol) & _is_pd(P) & hurwitz
    return P, ok


# The non-differentiable forward passes are jitted on their own: eager calls then compile once
# per shape/dtype (and are reused by every derivative mode, whose tangent parts are small),
# while inside a user's jit everything inlines.
_pdre_forward_jit = jax.jit(_pdre_forward, static_argnums=(5,))


@ft.partial(jax.custom_jvp, nondiff_argnums=(5,))
def _pdre(Ae, B, Ce, Q0, mu, max_iter):
    return _call_forward(_pdre_forward_jit, (Ae, B, Ce, Q0, mu), (max_iter,))


@_pdre.defjvp
def _pdre_jvp(max_iter, primals, tangents):
    # Calling the custom_jvp function itself (not _pdre_forward) keeps higher orders right.
    P, ok = _pdre(*primals, max_iter)
    dP = _pdre_tangent(P, ok, primals, tangents)
    return (P, ok), (dP, np.zeros(jnp.shape(ok), dtype=jax.dtypes.float0))


@jax.jit
def _pdre_tangent(P, ok, primals, tangents):
    r"""$dP$ from $A_c^T dP + dP A_c + \partial_\theta \mathcal R\, d\theta = 0$ (jitted so that
    an eager derivative compiles one small program instead of dispatching op by op)."""
    Ae, B, Ce, Q0, mu = primals
    n = Ae.shape[0]
    # Failed solves get zero tangents computed from finite stand-ins, so that a masked loss
    # (jnp.where(ok, ...)) has a finite gradient in both modes.
    P_safe = jnp.where(ok, P, jnp.zeros_like(P))
    Ac = jnp.where(ok, _closed_loop(P_safe, Ae, B, Ce, mu), -jnp.eye(n, dtype=P.dtype))
    # (the primals too: the linear map's coefficients, e.g. mu = inf, must be finite, or
    # reverse mode's zero cotangent times them is NaN)
    safe = [jnp.where(ok, x, jnp.zeros_like(x)) for x in primals]
    _, E = jax.jvp(lambda *th: pdre_residual(P_safe, *th), tuple(safe), tangents)
    dP = _sym(_lyap_implicit(Ac, E))
    return jnp.where(ok, dP, jnp.zeros_like(dP))


def solve_pdre_jax(
    Ae: Float[ArrayLike, "n n"],
    B: Float[ArrayLike, "n m"],
    Ce: Float[ArrayLike, "m n"],
    Q0: Float[ArrayLike, "n n"],
    mu: Float[ArrayLike, ""],
    *,
    return_info: bool = False,
    max_iter: int = _SIGN_MAX_ITER,
):
    r"""Stabilising solution of the parameter-dependent Riccati equation (2.24)–(2.25), in JAX.

    $$0 = A_e^T P + P A_e + Q_0 + \mu N N^T, \qquad N = C_e^T - P B,$$

    the $P = \mathrm{Ric}(H)$ of Lemma 2.2.1 with $H$ the Hamiltonian (2.30):
    $A_c = A_e - \mu B N^T$ is Hurwitz and $P \succ 0$.

    Forward: sign function of $H$ by scaled Newton iteration (Potter's stable subspace without
    an eigen-decomposition), $P$ from $(\mathrm{sign} H + I)[I; P] = 0$ by least squares, a
    Newton–Kleinman polishing step (up to three more while the residual is above the
    tolerance and still falling). Derivative: implicit differentiation of (2.24),
    $A_c^T\,dP + dP\,A_c + \partial_\theta\mathcal R\,d\theta = 0$ (a Lyapunov solve), so
    `jax.jvp`/`jacfwd`/`grad`/`vjp` give $dP/d\mu$, $dP/dA_e$, … (hence $dP/dL$ through
    $A_e = A - L C$). Works under `jit` and `vmap` (batch by `vmap`, not by extra axes).

    Success means: after the Newton steps the relative residual of (2.24) (its norm over a
    bound on its terms' sizes, `_relative_residual`) is at most $10^3\epsilon$, $P \succ 0$
    and $A_c$ is Hurwitz (a Lyapunov test). No symmetric solution exists beyond $\bar\mu$
    (see the module docstring), so there the residual cannot be small.
    Inside `jit` nothing can be raised before running, so:

    * `return_info=False`: a failure raises at run time through `equinox.error_if` (under
      `vmap`, if any element fails);
    * `return_info=True`: returns `(P, ok)`; where `ok` is False, `P` is all-NaN (never a
      plausible-looking wrong matrix) and its tangent is zero, so
      `jnp.where(ok, f(jnp.where(ok, P, P_fallback)), 0.0)` is NaN-free in value and gradient.

    Shapes are checked before tracing; with concrete (non-traced) inputs the values are too
    ($A_e$ Hurwitz, $Q_0$ symmetric PD, $\mu > 0$, all finite), raising `ValueError`.

    Arguments:
        Ae: $A_e = A - L C$, (n, n), Hurwitz.
        B: input matrix, (n, m).
        Ce: $C_e = M C$, (m, n).
        Q0: (n, n), symmetric positive definite (its symmetric part is used).
        mu: $\mu > 0$, scalar.
        return_info: also return the success flag (see above).
        max_iter: cap on the sign-function iterations (static).

    Returns:
        P: (n, n) symmetric positive definite, in the dtype the inputs promote to; with
        `return_info=True`, `(P, ok)` with `ok` a boolean scalar.

    Limitations: first and higher derivatives are exact for the computed solution; the
    tangent Lyapunov solve uses an $n^2 \times n^2$ LU for $n \le 16$ (O(n^6) once per
    linearisation point) and the sign iteration above that (O(n^3) per step, accurate to
    roughly $\kappa(A_c)\epsilon$). Accuracy degrades as $\mu \to \bar\mu$, where the
    Hamiltonian's eigenvalues approach the imaginary axis.
    """
    Ae, B, Ce, Q0, mu = _arrays(Ae=Ae, B=B, Ce=Ce, Q0=Q0, mu=mu)
    _check_inputs(Ae, B, Ce, Q0, mu)
    return_info = _validate.flag("return_info", return_info)
    max_iter = _validate.positive_int("max_iter", max_iter)
    (Ae, B, Ce, Q0, mu), _ = _promote(Ae, B, Ce, Q0, mu)
    P, ok = _pdre(Ae, B, Ce, Q0, mu, max_iter)
    valid = jnp.isfinite(mu) & (mu > 0)  # (a traced mu: not checked above)
    P, ok = jnp.where(valid, P, jnp.nan), ok & valid
    if return_info:
        return P, ok
    return eqx.error_if(
        P,
        jnp.logical_not(ok),
        "solve_pdre_jax: no positive-definite stabilising solution of (2.24) (mu >= mu_bar, "
        "Ae not Hurwitz, or too ill-conditioned near mu_bar); use return_info=True to "
        "get a flag instead",
    )


# --------------------------------------------------------------------------------------------
# mu_bar
# --------------------------------------------------------------------------------------------


def _phi_blocks(omega, Ae, B, Ce, Q0s):
    r"""Real and imaginary parts $X + jY$ of $\Phi(\omega)$, computed in real arithmetic, and
    the size of its terms (its scale before cancellation)."""
    n = Ae.shape[0]
    eye = jnp.eye(n, dtype=Ae.dtype)
    # (j w I - Ae)(Hr + j Hi) = B  <=>  [[-Ae, -w I], [w I, -Ae]] [Hr; Hi] = [B; 0]
    M = jnp.block([[-Ae, -omega * eye], [omega * eye, -Ae]])
    sol = jnp.linalg.solve(M, jnp.concatenate([B, jnp.zeros_like(B)], axis=0))
    Hr, Hi = sol[:n], sol[n:]
    Gr, Gi = Ce @ Hr, Ce @ Hi
    HQH_r = Hr.T @ Q0s @ Hr + Hi.T @ Q0s @ Hi
    HQH_i = Hr.T @ Q0s @ Hi - Hi.T @ Q0s @ Hr
    X = HQH_r - Gr - Gr.T
    Y = HQH_i - Gi + Gi.T
    size = _fro(HQH_r) + _fro(HQH_i) + 2.0 * (_fro(Gr) + _fro(Gi))
    return X, Y, size


def _phi_embed(omega, Ae, B, Ce, Q0s):
    """Real symmetric embedding [[X, -Y], [Y, X]] of the Hermitian Phi (eigenvalues doubled)."""
    X, Y, _ = _phi_blocks(omega, Ae, B, Ce, Q0s)
    if X.shape[0] == 1:
        return X
    return jnp.block([[X, -Y], [Y, X]])


def _lam_max(omega, Ae, B, Ce, Q0s):
    E = _phi_embed(omega, Ae, B, Ce, Q0s)
    if E.shape[0] == 1:
        return E[0, 0]
    return jnp.linalg.eigvalsh(E)[-1]


def _top_eig_and_slope(omega, Ae, B, Ce, Q0s):
    """lambda_max of (the embedding of) Phi(omega), a unit eigenvector v, and the slope
    d lambda_max / d omega = v^T (d Phi / d omega) v (Hellmann-Feynman, simple eigenvalue)."""
    E, dE = jax.jvp(lambda w: _phi_embed(w, Ae, B, Ce, Q0s), (omega,), (jnp.ones_like(omega),))
    if E.shape[0] == 1:
        return E[0, 0], jnp.ones((1,), E.dtype), dE[0, 0]
    lam, V = jnp.linalg.eigh(E)
    v = V[:, -1]
    return lam[-1], v, v @ dE @ v


def _lam_max_and_size(omega, Ae, B, Ce, Q0s):
    X, Y, size = _phi_blocks(omega, Ae, B, Ce, Q0s)
    if X.shape[0] == 1:
        return X[0, 0], size
    return jnp.linalg.eigvalsh(jnp.block([[X, -Y], [Y, X]]))[-1], size


def _golden_max(f, a, b, iters: int):
    """Golden-section search for a maximum of f on [a, b]; returns (x, f(x))."""
    r = (5.0**0.5 - 1.0) / 2.0
    c = b - r * (b - a)
    d = a + r * (b - a)
    fc, fd = jax.vmap(f)(jnp.stack([c, d]))  # one traced copy of f for both points

    def body(_, s):
        a, b, c, d, fc, fd = s
        left = fc > fd  # maximum in [a, d]
        a2 = jnp.where(left, a, c)
        b2 = jnp.where(left, d, b)
        x = jnp.where(left, b2 - r * (b2 - a2), a2 + r * (b2 - a2))
        fx = f(x)
        c2 = jnp.where(left, x, d)
        d2 = jnp.where(left, c, x)
        fc2 = jnp.where(left, fx, fd)
        fd2 = jnp.where(left, fc, fx)
        return a2, b2, c2, d2, fc2, fd2

    a, b, c, d, fc, fd = lax.fori_loop(0, iters, body, (a, b, c, d, fc, fd))
    return jnp.where(fc > fd, c, d), jnp.maximum(fc, fd)


def _mu_bar_forward(Ae, B, Ce, Q0, n_grid: int, pole_seeds: bool, max_iter: int):
    """Returns (mu_bar, ok, omega_star, v) (v: top eigenvector of the embedded Phi)."""
    dtype = Ae.dtype
    eps = _eps(dtype)
    Q0s = _sym(Q0)
    lam = ft.partial(_lam_max, Ae=Ae, B=B, Ce=Ce, Q0s=Q0s)

    # Frequency range from eigenvalue-magnitude bounds that need no eig:
    # 1/||Ae^-1||_F <= min |lambda| and max |lambda| <= ||Ae||_F.
    w_lo = 1e-3 / _fro(jnp.linalg.inv(Ae))
    w_hi = 1e3 * _fro(Ae)
    grid = w_lo * (w_hi / w_lo) ** jnp.linspace(0.0, 1.0, n_grid, dtype=dtype)
    pts = [jnp.zeros((1,), dtype), grid]
    if pole_seeds:
        # Lightly damped modes make Phi peak in a band of relative width ~ the damping ratio,
        # which a log grid can step over; seeding the grid with the modal frequencies
        # resolves them. (eigvals runs on CPU and GPU, not TPU: pole_seeds=False there.)
        ev = jnp.linalg.eigvals(Ae)
        pts += [jnp.abs(ev.imag).astype(dtype), jnp.abs(ev).astype(dtype)]
    w = jnp.sort(jnp.concatenate(pts))
    f, sizes = jax.vmap(ft.partial(_lam_max_and_size, Ae=Ae, B=B, Ce=Ce, Q0s=Q0s))(w)
    f = jnp.where(jnp.isfinite(f), f, -jnp.inf)

    # Refine the best few local maxima of the sampled curve by golden section on the bracket
    # formed by their neighbours, and keep the best.
    K = min(_N_CANDIDATES, w.shape[0])
    fl = jnp.concatenate([jnp.full((1,), -jnp.inf, dtype), f[:-1]])
    fr = jnp.concatenate([f[1:], jnp.full((1,), -jnp.inf, dtype)])
    is_max = (f >= fl) & (f >= fr)
    top_f, top_i = lax.top_k(jnp.where(is_max, f, -jnp.inf), K)
    a = w[jnp.clip(top_i - 1, 0, w.shape[0] - 1)]
    b = w[jnp.clip(top_i + 1, 0, w.shape[0] - 1)]
    wx, fx = jax.vmap(lambda a, b: _golden_max(lam, a, b, _GOLDEN_ITERS))(a, b)
    better = fx > top_f
    wx = jnp.where(better, wx, w[top_i])
    fx = jnp.where(better, fx, top_f)
    fx = jnp.where(jnp.isfinite(top_f), fx, -jnp.inf)
    j = jnp.argmax(fx)
    w_star, phi_star = wx[j], fx[j]

    # Golden section locates the maximiser only to ~sqrt(eps) (f is flat there), which would
    # limit d mu_bar to ~1e-8. One secant step on the stationarity condition
    # d lambda_max / d omega = v^T (dPhi/d omega) v = 0 (Hellmann-Feynman), through two points
    # straddling the golden-section estimate, recovers full precision; it is kept only if it
    # stays within that interval and does not lower lambda_max.
    top = jax.vmap(ft.partial(_top_eig_and_slope, Ae=Ae, B=B, Ce=Ce, Q0s=Q0s))
    delta = eps ** (1.0 / 3.0) * jnp.maximum(jnp.abs(w_star), w_lo)
    lam3, v3, g3 = top(jnp.stack([w_star - delta, w_star + delta, w_star]))
    (wl, wr), (gl, gr) = (w_star - delta, w_star + delta), (g3[0], g3[1])
    w_sec = wl - gl * (wr - wl) / (gr - gl)
    lam_sec, v_sec, _ = top(w_sec[None])
    lam_sec, v_sec = lam_sec[0], v_sec[0]
    take = (
        (jnp.abs(w_sec - w_star) <= delta)
        & jnp.isfinite(lam_sec)
        & (lam_sec >= phi_star - 1e3 * eps * jnp.abs(phi_star))
    )
    w_star = jnp.where(take, jnp.abs(w_sec), w_star)
    phi_star = jnp.where(take, jnp.maximum(lam_sec, phi_star), phi_star)
    v = jnp.where(take, v_sec, v3[2])

    # Phi carries a rounding error of order eps times the size of its terms; a peak below
    # 100 eps times that size is indistinguishable from sup Phi <= 0, i.e. mu_bar = inf.
    scale = jnp.max(jnp.where(jnp.isfinite(sizes), sizes, 0.0))
    finite_peak = phi_star > 100.0 * eps * scale
    mubar = jnp.where(finite_peak, 1.0 / jnp.where(finite_peak, phi_star, 1.0), jnp.inf)

    # Certificate: the sampled peak can only under-estimate sup Phi, so 1/phi_star is an upper
    # bound on the true mu_bar; a PDRE solve at (1 - c) of it proves mu_bar >= (1 - c) mu_bar.
    # For mu_bar = inf the check is at 1/(sqrt(eps) * scale); where Phi is zero at every
    # frequency (B = 0: mu does not enter (2.24)), at mu = 1, which proves Ae Hurwitz.
    c = 100.0 * eps**0.5
    phi_c = jnp.maximum(phi_star, eps**0.5 * scale)
    mu_c = jnp.where(phi_c > 0, (1.0 - c) / jnp.where(phi_c > 0, phi_c, 1.0), 1.0)
    _, ok_c = _pdre_forward(Ae, B, Ce, Q0, mu_c, max_iter)
    ok = ok_c & jnp.isfinite(phi_star) & jnp.all(jnp.isfinite(Ae))
    mubar = jnp.where(ok, mubar, jnp.nan)
    return mubar, ok, w_star, v


_mu_bar_forward_jit = jax.jit(_mu_bar_forward, static_argnums=(4, 5, 6))


@ft.partial(jax.custom_jvp, nondiff_argnums=(4, 5, 6))
def _mu_bar(Ae, B, Ce, Q0, n_grid, pole_seeds, max_iter):
    mubar, ok, *_ = _call_forward(
        _mu_bar_forward_jit, (Ae, B, Ce, Q0), (n_grid, pole_seeds, max_iter)
    )
    return mubar, ok


@_mu_bar.defjvp
def _mu_bar_jvp(n_grid, pole_seeds, max_iter, primals, tangents):
    mubar, ok, w_star, v = _call_forward(
        _mu_bar_forward_jit, primals, (n_grid, pole_seeds, max_iter)
    )

    dmu = _mu_bar_tangent(mubar, ok, w_star, v, primals, tangents)
    return (mubar, ok), (dmu, np.zeros(jnp.shape(ok), dtype=jax.dtypes.float0))


@jax.jit
def _mu_bar_tangent(mubar, ok, w_star, v, primals, tangents):
    r"""$d\bar\mu = -\bar\mu^2\, v^T d\Phi(\omega^\star) v$ (envelope theorem)."""

    def quad(Ae, B, Ce, Q0):
        # v^T Phi(w*) v with w*, v frozen: by the envelope theorem its first derivative is
        # that of sup_w lambda_max Phi(w).
        return v @ _phi_embed(w_star, Ae, B, Ce, _sym(Q0)) @ v

    _, dphi = jax.jvp(quad, primals, tangents)
    live = ok & jnp.isfinite(mubar)
    mb = jnp.where(live, mubar, 0.0)
    return jnp.where(live, -(mb**2) * dphi, 0.0)


def mu_bar_jax(
    Ae: Float[ArrayLike, "n n"],
    B: Float[ArrayLike, "n m"],
    Ce: Float[ArrayLike, "m n"],
    Q0: Float[ArrayLike, "n n"],
    *,
    return_info: bool = False,
    n_grid: int = 256,
    pole_seeds: bool | None = None,
    max_iter: int = _SIGN_MAX_ITER,
):
    r"""$\bar\mu$ of Lemma 2.2.1 / Fig. 6 — the supremum of $\mu$ for which (2.24) has a
    positive-definite (stabilising) solution — differentiable, in JAX.

    Computed from its exact frequency-domain characterisation (see the module docstring):

    $$\bar\mu = 1 \Big/ \sup_{\omega \ge 0} \lambda_{\max}\Phi(\omega),\qquad
    \Phi = \mathcal H^* Q_0 \mathcal H - G - G^*,\ \mathcal H = (j\omega I - A_e)^{-1}B,\
    G = C_e\mathcal H,$$

    ($\bar\mu = \infty$ when the supremum is $\le 0$, e.g. $N_0 = 0$ in Remark 2.2.5).
    Forward: $\lambda_{\max}\Phi$ on a log grid of `n_grid` frequencies spanning the spectrum
    of $A_e$ (bounded by $1/\|A_e^{-1}\|_F$ and $\|A_e\|_F$, three decades of margin) plus
    $\omega = 0$ and, with `pole_seeds`, the modal frequencies $|\mathrm{Im}\,\lambda_i|$,
    $|\lambda_i|$ of $A_e$; the four best local maxima are refined by golden section, and the
    winner by one secant step on $d\lambda_{\max}/d\omega = 0$ (so that $\omega^\star$, and
    with it $d\bar\mu$, is accurate to round-off rather than $\sqrt\epsilon$). The
    result is then *certified* by a PDRE solve at $(1 - c)\bar\mu$, $c = 100\sqrt\epsilon$: the
    sampled peak can only under-estimate the supremum, so the true value lies in
    $[(1 - c)\bar\mu, \bar\mu]$ when `ok`. (With $s$ the size of $\Phi$'s terms, a peak below
    $100\epsilon s$ is indistinguishable from 0 and gives $\bar\mu = \infty$; beyond
    $1/(\sqrt\epsilon s)$ the PDRE is too ill-conditioned to solve, and the certificate is
    made at $\mu = 1/(\sqrt\epsilon s)$ instead.) Derivative (custom JVP, forward and
    reverse mode): $d\bar\mu = -\bar\mu^2 v^*\,d\Phi(\omega^\star)\,v$ (envelope theorem),
    so $d\bar\mu/d\kappa$ works through $A_e = A - L(\kappa) C$ (see
    `observer_gain_kappa_jax`).

    Failure (`ok` False: the certificate failed — a peak the search missed, $A_e$ not Hurwitz,
    non-finite input): `return_info=True` gives `(nan, False)` with zero tangent;
    `return_info=False` raises at run time via `equinox.error_if`. That is for traced inputs
    (under `jit`, `grad`, `vmap`): shapes are checked before tracing, and with concrete inputs
    the values are too ($A_e$ Hurwitz, $Q_0$ symmetric PD, all finite), raising `ValueError`.

    Arguments:
        Ae: $A_e = A - L C$, (n, n), Hurwitz.
        B: input matrix, (n, m).
        Ce: $C_e = M C$, (m, n).
        Q0: (n, n), symmetric positive definite (its symmetric part is used).
        return_info: also return the success flag.
        n_grid: number of log-spaced frequencies (static).
        pole_seeds: add $A_e$'s modal frequencies to the grid (uses `jnp.linalg.eigvals`, no
            gradient needed; not available on TPU). Default: True except on TPU.
        max_iter: cap on sign-function iterations of the certificate solve (static).

    Returns:
        mu_bar: scalar ($\infty$ if unbounded); with `return_info=True`, `(mu_bar, ok)`.

    Limitations: the derivative assumes a unique maximising frequency with a simple
    $\lambda_{\max}$ (where two peaks tie, $\bar\mu$ has a kink and the derivative of the
    one found is returned); where $\bar\mu = \infty$ it is 0. Second derivatives come from
    differentiating the refinement step: right for single-input systems (m = 1; checked
    against finite differences), NaN for m > 1 (the real embedding doubles every eigenvalue).
    The certificate cannot see a missed peak whose violation of $\Pi_\mu \succ 0$ is too
    narrow to move the PDRE residual above $10^3\epsilon$ (a very weakly coupled, very
    lightly damped mode): keep `pole_seeds` on where `eigvals` is available. Under `vmap`
    every element runs the whole search (and the certificate's sign iteration runs until
    the slowest element converges).
    """
    Ae, B, Ce, Q0 = _arrays(Ae=Ae, B=B, Ce=Ce, Q0=Q0)
    _check_inputs(Ae, B, Ce, Q0)
    return_info = _validate.flag("return_info", return_info)
    n_grid = _validate.integer("n_grid", n_grid, 2)
    max_iter = _validate.positive_int("max_iter", max_iter)
    (Ae, B, Ce, Q0), _ = _promote(Ae, B, Ce, Q0)
    if pole_seeds is None:
        pole_seeds = jax.default_backend() != "tpu"
    pole_seeds = _validate.flag("pole_seeds", pole_seeds)
    mubar, ok = _mu_bar(Ae, B, Ce, Q0, n_grid, pole_seeds, max_iter)
    if return_info:
        return mubar, ok
    return eqx.error_if(
        mubar,
        jnp.logical_not(ok),
        "mu_bar_jax: the frequency search for mu_bar could not be certified (Ae not Hurwitz, "
        "non-finite input, or a peak of Phi was missed: use pole_seeds=True or raise n_grid); "
        "use return_info=True to get a flag instead",
    )


# --------------------------------------------------------------------------------------------
# observer gain for the kappa-scaled poles (thesis §2.4), differentiable in kappa
# --------------------------------------------------------------------------------------------


def _charpoly(A):
    r"""Coefficients $[1, c_1, \dots, c_n]$ of $\det(sI - A)$ by Faddeev–LeVerrier."""
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    coeffs = [jnp.ones((), A.dtype)]
    Mk = eye
    for k in range(1, n + 1):
        AM = A @ Mk
        ck = -jnp.trace(AM) / k
        coeffs.append(ck)
        Mk = AM + ck * eye
    return jnp.stack(coeffs)


def observer_gain_kappa_jax(
    A: Float[ArrayLike, "n n"],
    B: Float[ArrayLike, "n m"],
    C: Float[ArrayLike, "1 n"],
    Kx: Float[ArrayLike, "m n"],
    kappa: Float[ArrayLike, ""],
) -> Float[Array, "n 1"]:
    r"""Single-output observer gain with poles $\kappa$ times those of $A_m = A - B K_x$
    (thesis §2.4), by Ackermann's formula — differentiable in every argument.

    If $\det(sI - A_m) = s^n + a_1 s^{n-1} + \dots + a_n$, the observer polynomial is
    $p(s) = s^n + \kappa a_1 s^{n-1} + \dots + \kappa^n a_n$ (roots $\kappa\lambda_i(A_m)$), and

    $$L = p(A)\,\mathcal O^{-1} e_n, \qquad \mathcal O = [C; CA; \dots; CA^{n-1}].$$

    Wing rock: $L = [2.0976\kappa, 2\kappa^2]^T$.

    Arguments:
        A: (n, n).
        B: (n, m).
        C: (1, n) — single output only.
        Kx: (m, n).
        kappa: scalar > 0.

    Returns:
        L: (n, 1), with $\mathrm{eig}(A - L C) = \kappa\,\mathrm{eig}(A - B K_x)$.

    Limitations: Ackermann's formula and Faddeev–LeVerrier are numerically fragile beyond
    n ≈ 10 (use the NumPy `observer_gain_kappa` there); $(C, A)$ must be observable
    (otherwise $\mathcal O$ is singular and L is not finite).
    """
    A, B, C, Kx, kappa = _arrays(A=A, B=B, C=C, Kx=Kx, kappa=kappa)
    for name, x in {"A": A, "B": B, "C": C, "Kx": Kx}.items():
        if np.ndim(x) != 2:
            raise ValueError(f"{name} must be a 2-D array, got shape {np.shape(x)}")
    n = np.shape(A)[0]
    if np.shape(A) != (n, n):
        raise ValueError(f"A must be square, got shape {np.shape(A)}")
    if np.shape(C)[0] != 1:
        raise ValueError(
            f"observer_gain_kappa_jax is single-output only: C must be (1, n), got shape "
            f"{np.shape(C)}; use jaxmrac.design.observer_gain_kappa for several outputs"
        )
    if np.shape(C) != (1, n):
        raise ValueError(f"C must be (1, {n}), got shape {np.shape(C)}")
    if np.shape(B)[0] != n or np.shape(Kx) != (np.shape(B)[1], n):
        raise ValueError(
            f"B must be (n, m) and Kx (m, n) with n = {n}, got {np.shape(B)} and {np.shape(Kx)}"
        )
    if np.ndim(kappa) != 0:
        raise ValueError(f"kappa must be a scalar, got shape {np.shape(kappa)}; use jax.vmap")
    if _is_concrete(kappa) and not (np.isfinite(np.asarray(kappa)) and np.asarray(kappa) > 0):
        raise ValueError(f"kappa must be a finite number > 0, got {np.asarray(kappa)}")
    named = {"A": A, "B": B, "C": C, "Kx": Kx}
    for name, x in named.items():
        if _is_concrete(x) and not np.all(np.isfinite(np.asarray(x))):
            raise ValueError(f"{name} has NaN or inf entries")
    if all(_is_concrete(x) for x in named.values()):  # (as the NumPy observer_gain_kappa)
        Am = np.asarray(A, np.float64) - np.asarray(B, np.float64) @ np.asarray(Kx, np.float64)
        worst = float(np.max(np.linalg.eigvals(Am).real))
        if worst >= 0:
            raise ValueError(
                f"A - B Kx (the reference model A_m) must be Hurwitz, but it has an eigenvalue "
                f"with real part {worst:.3g} >= 0: kappa times its poles would not be stable"
            )
    (A, B, C, Kx, kappa), _ = _promote(A, B, C, Kx, kappa)
    return _ackermann_kappa(A, B, C, Kx, kappa)


@jax.jit
def _ackermann_kappa(A, B, C, Kx, kappa):
    n = A.shape[0]
    a = _charpoly(A - B @ Kx)
    alpha = a * kappa ** jnp.arange(n + 1, dtype=A.dtype)
    pA = jnp.zeros_like(A)
    for coef in alpha:  # Horner: p(A) = (((A + a1 I) A + a2 I) A ...)
        pA = pA @ A + coef * jnp.eye(n, dtype=A.dtype)
    rows = [C[0]]
    for _ in range(n - 1):
        rows.append(rows[-1] @ A)
    O = jnp.stack(rows)
    en = jnp.zeros((n,), A.dtype).at[-1].set(1.0)
    return (pA @ jnp.linalg.solve(O, en))[:, None]
