"""The parameter-dependent Riccati equation (2.24), mu_bar (Lemma 2.2.1) and M0 (2.29).

Independent references: SciPy's Schur-based CARE solver with the indefinite weight R = -I/mu
(expanding mu N N^T: A^T X + X A - (X B + S) R^{-1} (B^T X + S^T) + Q = 0 with Q = Q0,
S = -Ce^T, R = -I/mu), the KYP frequency-domain characterisation of mu_bar, and scalar closed
forms.
"""

import warnings

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from jaxmrac._errors import NoSolutionError
from jaxmrac.design import _pdre, lyap, mu_bar, optimal_output_map, solve_pdre

SEEDS = [0, 1, 2, 3, 4]


def _random_stable(seed, n=6, m=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A = A - (np.max(np.linalg.eigvals(A).real) + 0.3) * np.eye(n)
    B = rng.standard_normal((n, m))
    Ce = rng.standard_normal((m, n))
    X = rng.standard_normal((n, n))
    Q0 = X @ X.T / n + 0.5 * np.eye(n)
    return A, B, Ce, Q0


def _residual(Ae, B, Ce, Q0, mu, P):
    N = Ce.T - P @ B
    return Ae.T @ P + P @ Ae + Q0 + mu * N @ N.T


def _scipy_pdre(Ae, B, Ce, Q0, mu):
    m = B.shape[1]
    return scipy.linalg.solve_continuous_are(Ae, B, Q0, -np.eye(m) / mu, s=-Ce.T)


def _phi_max(Ae, B, Ce, Q0, w):
    """lambda_max of Phi(w) = G* Q0 G - T - T*, G = (jw - Ae)^-1 B, T = Ce G (KYP)."""
    G = np.linalg.solve(1j * w * np.eye(Ae.shape[0]) - Ae, B)
    T = Ce @ G
    Phi = G.conj().T @ Q0 @ G - T - T.conj().T
    return float(np.linalg.eigvalsh(0.5 * (Phi + Phi.conj().T))[-1])


def _mu_bar_frequency(Ae, B, Ce, Q0):
    """1 / sup_w lambda_max Phi(w): dense grid, then a bounded scalar refinement of the peak."""
    w = np.concatenate([[0.0], np.geomspace(1e-3, 1e3, 3000)])
    vals = np.array([_phi_max(Ae, B, Ce, Q0, wi) for wi in w])
    k = int(np.argmax(vals))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    res = scipy.optimize.minimize_scalar(
        lambda x: -_phi_max(Ae, B, Ce, Q0, x),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-12 * max(hi, 1.0)},
    )
    return 1.0 / max(vals[k], -res.fun)


@pytest.fixture(scope="module")
def systems():
    out = []
    for seed in SEEDS:
        Ae, B, Ce, Q0 = _random_stable(seed)
        out.append((seed, Ae, B, Ce, Q0, mu_bar(Ae, B, Ce, Q0, rtol=1e-9)))
    return out


# --------------------------------------------------------------------------------------------
# solve_pdre
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("frac", [0.05, 0.5, 0.9, 0.999])
def test_solve_pdre_matches_scipy_and_has_small_residual(systems, frac):
    for seed, Ae, B, Ce, Q0, mb in systems:
        mu = frac * mb
        P = solve_pdre(Ae, B, Ce, Q0, mu)
        P_ref = _scipy_pdre(Ae, B, Ce, Q0, mu)
        rel = np.linalg.norm(P - P_ref) / np.linalg.norm(P_ref)
        assert rel < 1e-8, (seed, frac, rel)
        assert np.linalg.norm(_residual(Ae, B, Ce, Q0, mu, P), 2) < 1e-9 * np.linalg.norm(P, 2)
        assert np.array_equal(P, P.T)
        assert np.min(np.linalg.eigvalsh(P)) > 0
        # the stabilising solution: A_e - mu B N^T Hurwitz
        N = Ce.T - P @ B
        assert np.max(np.linalg.eigvals(Ae - mu * B @ N.T).real) < 0


def test_solve_pdre_scalar_closed_form():
    # -2 a p + q0 + mu (ce - b p)^2 = 0; stabilising root p = (a + mu b ce - sqrt(D)) / (mu b^2)
    a, b, ce, q0, mu = 1.0, 1.0, 0.2, 1.0, 1.2
    D = (a + mu * b * ce) ** 2 - mu * b**2 * (q0 + mu * ce**2)
    p_ref = (a + mu * b * ce - np.sqrt(D)) / (mu * b**2)
    P = solve_pdre(-a, b, ce, q0, mu)
    assert P.shape == (1, 1)
    assert P[0, 0] == pytest.approx(p_ref, rel=1e-12)


def test_solve_pdre_tends_to_lyapunov_as_mu_to_zero():
    Ae, B, Ce, Q0 = _random_stable(0)
    P0 = lyap(Ae.T, Q0)
    P = solve_pdre(Ae, B, Ce, Q0, 1e-9)
    assert np.linalg.norm(P - P0) / np.linalg.norm(P0) < 1e-6


def test_solve_pdre_fails_just_above_mu_bar(systems):
    for _, Ae, B, Ce, Q0, mb in systems:
        solve_pdre(Ae, B, Ce, Q0, mb * (1 - 1e-6))
        with pytest.raises(NoSolutionError, match=r"imaginary axis \(min \|Re λ\| = "):
            solve_pdre(Ae, B, Ce, Q0, mb * (1 + 1e-4))
        with pytest.raises(NoSolutionError, match=r"imaginary axis"):
            solve_pdre(Ae, B, Ce, Q0, 10 * mb)


def test_no_solution_error_is_value_error():
    assert issubclass(NoSolutionError, ValueError)


def test_x1_singular_message(monkeypatch):
    # In exact arithmetic X1 is invertible whenever the Hamiltonian has a dichotomy and Ae is
    # Hurwitz (Willems), so force a singular X1 through the Schur factorisation.
    Ae, B, Ce, Q0 = _random_stable(1)
    real_schur = scipy.linalg.schur

    def bad_schur(H, **kw):
        T, U, sdim = real_schur(H, **kw)
        U = U.copy()
        U[: Ae.shape[0], 0] = 0.0
        return T, U, sdim

    monkeypatch.setattr(_pdre.scipy.linalg, "schur", bad_schur)
    with pytest.raises(NoSolutionError, match=r"X1 is singular \(cond = "):
        solve_pdre(Ae, B, Ce, Q0, 1e-3)


def test_not_pd_and_residual_messages(monkeypatch):
    # Any symmetric solution of (2.24) with Ae Hurwitz and Q0 > 0 is PD (Lyapunov), so the PD
    # guard is a numerical safety net: exercise it by flipping the basis sign of X2 (P -> -P).
    Ae, B, Ce, Q0 = _random_stable(2)
    real_schur = scipy.linalg.schur
    n = Ae.shape[0]

    def flipped(H, **kw):
        T, U, sdim = real_schur(H, **kw)
        U = U.copy()
        U[n:, :] *= -1.0
        return T, U, sdim

    monkeypatch.setattr(_pdre.scipy.linalg, "schur", flipped)
    # -P has a large residual; Newton refinement from -P may converge to the true P (then the
    # solve succeeds and must be right) or stay off (then a residual/PD error must be raised)
    mu = 1e-3
    try:
        P = solve_pdre(Ae, B, Ce, Q0, mu)
    except NoSolutionError as err:
        assert "residual" in str(err) or "not positive definite" in str(err)
    else:
        assert np.linalg.norm(P - _scipy_pdre(Ae, B, Ce, Q0, mu)) < 1e-8 * np.linalg.norm(P)
    monkeypatch.setattr(_pdre, "_newton_step", lambda Ae, B, Ce, Q0, mu, P: P)
    monkeypatch.setattr(
        _pdre, "_residual", lambda Ae, B, Ce, Q0, mu, P: (np.zeros_like(P), Ce.T - P @ B)
    )
    with pytest.raises(NoSolutionError, match=r"P is not positive definite \(min eigenvalue = "):
        solve_pdre(Ae, B, Ce, Q0, mu)


def test_residual_message(monkeypatch):
    Ae, B, Ce, Q0 = _random_stable(3)
    monkeypatch.setattr(_pdre, "_newton_step", lambda Ae, B, Ce, Q0, mu, P: P + 1.0)
    with pytest.raises(NoSolutionError, match=r"residual .* after Newton refinement"):
        solve_pdre(Ae, B, Ce, Q0, 1e-3, rtol=1e-30)


# --------------------------------------------------------------------------------------------
# mu_bar
# --------------------------------------------------------------------------------------------


def test_mu_bar_matches_frequency_domain_characterisation(systems):
    for seed, Ae, B, Ce, Q0, mb in systems:
        ref = _mu_bar_frequency(Ae, B, Ce, Q0)
        assert mb == pytest.approx(ref, rel=1e-6), seed


def test_mu_bar_scalar_closed_form():
    # discriminant of the scalar PDRE vanishes at mu_bar = a^2 / (b^2 q0 - 2 a b ce)
    a, b, ce, q0 = 1.0, 1.0, 0.2, 1.0
    mb = mu_bar(-a, b, ce, q0, rtol=1e-10)
    assert mb == pytest.approx(a**2 / (b**2 * q0 - 2 * a * b * ce), rel=1e-9)
    assert mb <= a**2 / (b**2 * q0 - 2 * a * b * ce)  # returns the feasible end


@pytest.mark.parametrize("rtol", [1e-3, 1e-6])
def test_mu_bar_bracket_width(rtol):
    Ae, B, Ce, Q0 = _random_stable(4)
    exact = mu_bar(Ae, B, Ce, Q0, rtol=1e-12)
    mb = mu_bar(Ae, B, Ce, Q0, rtol=rtol)
    assert mb <= exact * (1 + 1e-12)
    assert mb >= exact / (1 + rtol) * (1 - 1e-12)


def test_feasible_set_is_an_interval(systems):
    # every mu in (0, mu_bar) solves; a scan above mu_bar never does (KYP monotonicity)
    for _, Ae, B, Ce, Q0, mb in systems[:3]:
        for f in np.geomspace(1e-4, 0.9999, 12):
            solve_pdre(Ae, B, Ce, Q0, f * mb)
        for f in [1.001, 1.5, 3.0, 10.0, 1e3, 1e6]:
            with pytest.raises(NoSolutionError):
                solve_pdre(Ae, B, Ce, Q0, f * mb)


def test_mu_bar_infinite_for_spr_error_system():
    # Ae = -1, B = 1, Q0 = 2, Ce = 2: Phi = (2 - 4) / (1 + w^2) < 0 for all w: SPR, mu_bar = inf
    with pytest.warns(RuntimeWarning, match="returning inf"):
        assert mu_bar(-1.0, 1.0, 2.0, 2.0) == float("inf")
    # and the solver indeed succeeds for huge mu
    P = solve_pdre(-1.0, 1.0, 2.0, 2.0, 1e6)
    assert np.abs(_residual(-np.eye(1), np.eye(1), 2 * np.eye(1), 2 * np.eye(1), 1e6, P)) < 1e-6


def test_mu_bar_finite_below_ceiling_warns_not():
    Ae, B, Ce, Q0 = _random_stable(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isfinite(mu_bar(Ae, B, Ce, Q0))


def test_mu_bar_respects_small_ceiling():
    Ae, B, Ce, Q0 = _random_stable(0)
    mb = mu_bar(Ae, B, Ce, Q0)
    with pytest.warns(RuntimeWarning, match=r"mu_max=.*, so mu_bar >= mu_max"):
        assert mu_bar(Ae, B, Ce, Q0, mu_max=0.5 * mb) == float("inf")


# --------------------------------------------------------------------------------------------
# optimal_output_map
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS[:3])
def test_optimal_output_map_minimises_frobenius_norm(seed):
    rng = np.random.default_rng(seed)
    Ae, B, _, Q0 = _random_stable(seed)
    C = rng.standard_normal((3, 6))  # p = 3 outputs, m = 2 inputs
    M0 = optimal_output_map(C, B, Ae, Q0)
    assert M0.shape == (2, 3)
    P0 = scipy.linalg.solve_continuous_lyapunov(Ae.T, -Q0)

    def n0(M):
        return np.linalg.norm((M @ C).T - P0 @ B, "fro")

    # least squares: C^T M^T ≈ P0 B
    Mt_ref = np.linalg.lstsq(C.T, P0 @ B, rcond=None)[0]
    np.testing.assert_allclose(M0, Mt_ref.T, rtol=1e-9)
    for _ in range(5):
        assert n0(M0) < n0(M0 + 1e-3 * rng.standard_normal(M0.shape))


def test_optimal_output_map_pseudo_inverse_for_rank_deficient_c():
    # Remark 2.2.6: a repeated sensor row makes C C^T singular
    Ae, B, _, Q0 = _random_stable(1)
    c = np.random.default_rng(9).standard_normal((1, 6))
    C = np.vstack([c, c])
    M0 = optimal_output_map(C, B, Ae, Q0)
    P0 = lyap(Ae.T, Q0)
    np.testing.assert_allclose(M0, (np.linalg.pinv(C @ C.T) @ C @ P0 @ B).T, rtol=1e-12)
    # the minimum-norm solution splits the weight equally between the identical sensors
    np.testing.assert_allclose(M0[:, 0], M0[:, 1], rtol=1e-12)
    assert np.all(np.isfinite(M0))


def test_optimal_output_map_gives_zero_n0_when_possible():
    # if P0 B lies in range(C^T), M0 makes N0 = 0 (Remark 2.2.5: then mu_bar = inf)
    Ae, B, _, Q0 = _random_stable(2)
    P0 = lyap(Ae.T, Q0)
    C = (P0 @ B).T  # p = m
    M0 = optimal_output_map(C, B, Ae, Q0)
    np.testing.assert_allclose((M0 @ C).T, P0 @ B, rtol=1e-9, atol=1e-12)


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------

AE = np.array([[-1.0, 1.0], [0.0, -2.0]])
BB = np.array([[0.0], [1.0]])
CE = np.array([[1.0, 0.0]])
I2 = np.eye(2)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: solve_pdre(np.ones((2, 3)), BB, CE, I2, 1.0), r"Ae must be square"),
        (lambda: solve_pdre(AE, np.ones((3, 1)), CE, I2, 1.0), r"B must have 2 rows"),
        (lambda: solve_pdre(AE, BB, np.ones((1, 3)), I2, 1.0), r"Ce must have shape \(1, 2\)"),
        (lambda: solve_pdre(AE, BB, np.ones((2, 2)), I2, 1.0), r"Ce must have shape \(1, 2\)"),
        (lambda: solve_pdre(AE, BB, CE, np.eye(3), 1.0), r"Q0 must have shape \(2, 2\)"),
        (lambda: solve_pdre(-AE, BB, CE, I2, 1.0), r"Ae .* must be Hurwitz.*max real eigen"),
        (lambda: solve_pdre([[0, 1], [0, 0]], BB, CE, I2, 1.0), r"Ae .* must be Hurwitz"),
        (lambda: solve_pdre(AE, BB, CE, [[1, 0.5], [0, 1]], 1.0), r"Q0 must be symmetric"),
        (lambda: solve_pdre(AE, BB, CE, [[1, 0], [0, 0]], 1.0), r"Q0 must be symmetric positive"),
        (lambda: solve_pdre(AE, BB, CE, -I2, 1.0), r"Q0 must be symmetric positive definite"),
        (lambda: solve_pdre(AE, BB, CE, I2, 0.0), r"mu must be a finite number > 0, got 0"),
        (lambda: solve_pdre(AE, BB, CE, I2, -1.0), r"mu must be a finite number > 0"),
        (lambda: solve_pdre(AE, BB, CE, I2, np.inf), r"mu must be a finite number > 0"),
        (lambda: solve_pdre(AE, BB, CE, I2, np.nan), r"mu must be a finite number > 0"),
        (lambda: solve_pdre(AE, BB, CE, I2, "a"), r"mu must be a real number"),
        (lambda: solve_pdre([[np.nan, 0], [0, -1]], BB, CE, I2, 1.0), r"Ae has NaN or inf"),
        (lambda: solve_pdre(AE, [[0.0], [np.nan]], CE, I2, 1.0), r"B has NaN or inf"),
        (lambda: solve_pdre(AE, BB, [[np.inf, 0.0]], I2, 1.0), r"Ce has NaN or inf"),
        (lambda: solve_pdre(AE, BB, CE, [[1, 0], [0, np.nan]], 1.0), r"Q0 has NaN or inf"),
        (lambda: solve_pdre(AE, BB, CE, I2, 1.0, rtol=0.0), r"rtol must be a finite number > 0"),
        (lambda: mu_bar(-AE, BB, CE, I2), r"Ae .* must be Hurwitz"),
        (lambda: mu_bar(AE, BB, CE, -I2), r"Q0 must be symmetric positive definite"),
        (lambda: mu_bar(AE, BB, np.ones((1, 3)), I2), r"Ce must have shape"),
        (lambda: mu_bar(AE, BB, CE, I2, rtol=-1.0), r"rtol must be a finite number > 0"),
        (lambda: mu_bar(AE, BB, CE, I2, rtol=5.0), r"rtol must be below 1"),
        (lambda: mu_bar(AE, BB, CE, I2, mu_max=np.inf), r"mu_max must be a finite number > 0"),
        (lambda: optimal_output_map(np.ones((1, 3)), BB, AE, I2), r"C must have 2 columns"),
        (lambda: optimal_output_map(CE, np.ones((3, 1)), AE, I2), r"B must have 2 rows"),
        (lambda: optimal_output_map(CE, BB, -AE, I2), r"Ae .* must be Hurwitz"),
        (lambda: optimal_output_map(CE, BB, AE, [[1, 2], [0, 1]]), r"Q0 must be symmetric"),
    ],
)
def test_bad_input_messages(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_validation_happens_before_computation(monkeypatch):
    calls = []
    monkeypatch.setattr(_pdre, "_hamiltonian", lambda *a: calls.append(a))
    with pytest.raises(ValueError):
        solve_pdre(AE, BB, CE, I2, -1.0)
    with pytest.raises(ValueError):
        mu_bar(-AE, BB, CE, I2)
    assert calls == []


def test_mu_bar_is_inf_when_n0_vanishes():
    # Remark 2.2.5: with Ce = Bᵀ P0 (so N0 = 0) the PDRE has a solution for every μ, and μ̄ = ∞;
    # the Hamiltonian test alone misjudges this for large μ (review finding B2).
    Ae = np.array([[-1.0, 0.5], [-0.5, -2.0]])
    B = np.array([[1.0], [0.3]])
    P0 = scipy.linalg.solve_continuous_lyapunov(Ae.T, -np.eye(2))
    with pytest.warns(RuntimeWarning, match="returning inf"):
        assert mu_bar(Ae, B, B.T @ P0, np.eye(2)) == float("inf")
