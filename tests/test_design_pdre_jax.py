"""Tests of the differentiable PDRE (2.24)-(2.25) and mu_bar in JAX (`jaxmrac.design._pdre_jax`).

References are independent of the module: SciPy's ordered real Schur form of the Hamiltonian
(2.30) (Potter's method) for P, and a bisection on "the Hamiltonian has no eigenvalue on the
imaginary axis" (`numpy.linalg.eigvals`) for mu_bar. Derivatives are checked against central
finite differences of the forward solve and against each other (forward vs reverse mode).
All random systems come from `numpy.random.default_rng(seed)` with the seed in the test id.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from jaxmrac.design._pdre_jax import (
    mu_bar_jax,
    observer_gain_kappa_jax,
    pdre_residual,
    solve_pdre_jax,
)

# --------------------------------------------------------------------------------------------
# references and fixtures
# --------------------------------------------------------------------------------------------

A_WR = np.array([[0.0, 1.0], [0.0, 0.0]])
B_WR = np.array([[0.0], [1.0]])
C_WR = np.array([[1.0, 0.0]])
KX_WR = np.array([[2.0, 2.0976]])


def wing_rock_Ae(kappa, dtype=jnp.float64):
    """A_e = A - L(kappa) C of §2.4 (M = 1, so C_e = C), built in JAX from kappa."""
    A, B, C, Kx = (jnp.asarray(x, dtype) for x in (A_WR, B_WR, C_WR, KX_WR))
    return A - observer_gain_kappa_jax(A, B, C, Kx, jnp.asarray(kappa, dtype)) @ C


def hamiltonian(Ae, B, Ce, Q0, mu):
    F = Ae - mu * B @ Ce
    return np.block([[F, mu * B @ B.T], [-(Q0 + mu * Ce.T @ Ce), -F.T]])


def potter_scipy(Ae, B, Ce, Q0, mu):
    """Stabilising solution by the ordered real Schur form (stable eigenvalues first)."""
    n = Ae.shape[0]
    _, U, sdim = scipy.linalg.schur(hamiltonian(Ae, B, Ce, Q0, mu), sort="lhp")
    assert sdim == n
    P = np.linalg.solve(U[:n, :n].T, U[n:, :n].T).T
    return 0.5 * (P + P.T)


def mu_bar_bisection(Ae, B, Ce, Q0, iters=64):
    """Lemma 2.2.1 literally: the largest mu whose Hamiltonian has no imaginary eigenvalue."""

    def feasible(mu):
        ev = np.linalg.eigvals(hamiltonian(Ae, B, Ce, Q0, mu))
        return np.min(np.abs(ev.real)) > 1e-8 * np.max(np.abs(ev))

    hi = 1.0
    while feasible(hi):
        hi *= 2.0
    lo = 0.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


def random_system(seed, n, m):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)
    B = rng.standard_normal((n, m))
    Ce = rng.standard_normal((m, n))
    G = rng.standard_normal((n, n))
    Q0 = G @ G.T / n + 0.5 * np.eye(n)
    return A, B, Ce, Q0


# Two shapes only, since each new shape or dtype costs a compilation: single-input (2, 1)
# systems (the wing rock's shape) and multi-input (5, 2) systems, three seeds each.
SYSTEMS = [(0, 2, 1), (1, 5, 2), (2, 2, 1), (3, 5, 2), (4, 2, 1), (5, 5, 2)]


# Compiled once and shared by the transform tests and the failure-path tests.
BATCHED_SOLVE = jax.jit(
    jax.vmap(
        lambda Ae, mu: solve_pdre_jax(Ae, B_WR, C_WR, jnp.eye(2), mu, return_info=True),
        in_axes=(None, 0),
    )
)
BATCHED_MU_BAR = jax.jit(
    jax.vmap(lambda Ae: mu_bar_jax(Ae, B_WR, C_WR, jnp.eye(2), return_info=True))
)


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b)))


# --------------------------------------------------------------------------------------------
# forward pass
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed,n,m", SYSTEMS)
@pytest.mark.parametrize("frac", [0.3, 0.99])
def test_solve_matches_scipy_potter(seed, n, m, frac):
    Ae, B, Ce, Q0 = random_system(seed, n, m)
    mu = frac * mu_bar_bisection(Ae, B, Ce, Q0)
    P, ok = solve_pdre_jax(Ae, B, Ce, Q0, mu, return_info=True)
    assert bool(ok) and P.shape == (n, n) and P.dtype == jnp.float64
    assert rel(P, potter_scipy(Ae, B, Ce, Q0, mu)) < 1e-8
    P = np.asarray(P)
    assert np.linalg.norm(pdre_residual(P, Ae, B, Ce, Q0, mu)) < 1e-9 * np.linalg.norm(P)
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P)[0] > 0
    Ac = Ae - mu * B @ (Ce - B.T @ P)
    assert np.max(np.linalg.eigvals(Ac).real) < 0


def test_P_grows_with_mu_and_never_loses_definiteness():
    # Module docstring, point 3: dP/dmu >= 0, so P(mu) >= P0 > 0 all the way up to mu_bar.
    Ae, B, Q0 = wing_rock_Ae(8.0), jnp.asarray(B_WR), jnp.eye(2)
    mb = float(mu_bar_jax(Ae, B, C_WR, Q0))
    P0 = scipy.linalg.solve_continuous_lyapunov(np.asarray(Ae).T, -np.eye(2))
    mus = mb * jnp.array([0.1, 0.5, 0.9, 0.99, 0.999, 1.0 - 1e-6])
    P, ok = BATCHED_SOLVE(Ae, mus)
    assert bool(jnp.all(ok))
    for i in range(len(mus)):
        assert np.linalg.eigvalsh(np.asarray(P[i]) - P0)[0] > -1e-9
        if i:
            assert np.linalg.eigvalsh(np.asarray(P[i] - P[i - 1]))[0] > -1e-9
    _, dP = jax.jvp(lambda mu: solve_pdre_jax(Ae, B, C_WR, Q0, mu), (0.9 * mb,), (1.0,))
    assert np.linalg.eigvalsh(np.asarray(dP))[0] >= 0


def test_solve_large_n_uses_sign_lyapunov():
    # n = 20 > 16: the polishing, Hurwitz-test and tangent Lyapunov solves take the
    # sign-iteration path instead of the Kronecker LU.
    Ae, B, Ce, Q0 = random_system(11, 20, 2)
    mu = 0.5 * mu_bar_bisection(Ae, B, Ce, Q0, iters=30)
    P = solve_pdre_jax(Ae, B, Ce, Q0, mu)
    assert rel(P, potter_scipy(Ae, B, Ce, Q0, mu)) < 1e-8
    res = np.linalg.norm(pdre_residual(np.asarray(P), Ae, B, Ce, Q0, mu))
    assert res < 1e-9 * np.linalg.norm(P)
    W = np.random.default_rng(12).standard_normal((20, 20))
    f = lambda mu: jnp.sum(W * solve_pdre_jax(Ae, B, Ce, Q0, mu))
    h = 1e-5 * mu
    g = jax.grad(f)(mu)  # reverse mode: the transposed sign-iteration Lyapunov solve
    assert float(g) == pytest.approx(float((f(mu + h) - f(mu - h)) / (2 * h)), rel=1e-6)


@pytest.mark.parametrize("seed,n,m", SYSTEMS)
def test_mu_bar_matches_hamiltonian_bisection(seed, n, m):
    Ae, B, Ce, Q0 = random_system(seed, n, m)
    mb, ok = mu_bar_jax(Ae, B, Ce, Q0, return_info=True)
    assert bool(ok) and mb.shape == () and mb.dtype == jnp.float64
    assert float(mb) == pytest.approx(mu_bar_bisection(Ae, B, Ce, Q0), rel=1e-8)


def test_mu_bar_lightly_damped_modes():
    # Two modes with damping ratio 1e-3 (Phi peaks in bands 0.1 % wide) and a real pole.
    blocks = [np.array([[0.0, 1.0], [-(w**2), -2e-3 * w]]) for w in (0.7, 11.0)]
    Ae = scipy.linalg.block_diag(*blocks, [[-3.0]])
    rng = np.random.default_rng(21)
    B, Ce = rng.standard_normal((5, 2)), rng.standard_normal((2, 5))
    mb, ok = mu_bar_jax(Ae, B, Ce, np.eye(5), return_info=True)
    assert bool(ok)
    assert float(mb) == pytest.approx(mu_bar_bisection(Ae, B, Ce, np.eye(5)), rel=1e-6)


# An observer error matrix with poles -1, ..., -5 but entries of 1e3-1e4 (cond 1e7): random A,
# C (default_rng(3)) and the L that places those poles. mu_bar = 6.9e-6 (the peak at w = 0).
AE_ILL = np.array([
    [3149.8485398918506, -534.26405034708, 3854.6159550867483, 6822.703727080502, 1243.7315903899212],
    [2280.0994813106163, -386.51236424035994, 2792.190005447915, 4940.04279978067, 901.4548031022083],
    [3153.703615784402, -534.2907160802259, 3859.141216222379, 6829.026232084804, 1246.774887926242],
    [-2309.7318224196906, 391.9904038778037, -2826.5482697753596, -5001.27475948235, -912.9104895288909],
    [-4143.016051832489, 701.0294863838615, -5068.349829306958, -8972.952925481844, -1636.2026323913065],
])  # fmt: skip
B_ILL = np.array([[0.7532546907537343], [1.2089702496885697], [0.7144889121895972],
                  [0.02846183335685169], [0.8365259894445134]])  # fmt: skip
C_ILL = np.array([[0.5936032404079788, -0.10057526654145102, 0.726072718540168,
                   1.285697394529069, 0.2345713239341999]])  # fmt: skip


def test_mu_bar_certified_for_a_badly_conditioned_observer():
    # The sign function leaves a residual of 1e-7 at (1 - 1.5e-6) mu_bar here, one Newton
    # step 4e-10 (above the 2.2e-13 tolerance): the certificate used to fail (nan, False)
    # where the NumPy mu_bar works. A second step reaches round-off. P is checked in NumPy:
    # its residual, P > 0 and A_c Hurwitz (Lemma 2.2.1's solution); against SciPy's Schur
    # form only to 1e-4, since P is this ill-conditioned (cond 2e7: SciPy's own residual is
    # 2.5e-11, and the two differ by 1e-5 at 0.9999 mu_bar)
    Q0 = np.eye(5)
    mb, ok = mu_bar_jax(AE_ILL, B_ILL, C_ILL, Q0, return_info=True)
    assert bool(ok)
    assert float(mb) == pytest.approx(mu_bar_bisection(AE_ILL, B_ILL, C_ILL, Q0), rel=1e-6)
    for frac in (0.9999, 1 - 1.5e-6):
        mu = frac * float(mb)
        P, ok = solve_pdre_jax(AE_ILL, B_ILL, C_ILL, Q0, mu, return_info=True)
        assert bool(ok)
        P = np.asarray(P)
        N = C_ILL.T - P @ B_ILL
        R = AE_ILL.T @ P + P @ AE_ILL + Q0 + mu * N @ N.T
        # over the bound on its terms' sizes that the solver's tolerance uses, and over the
        # terms' actual sizes (they cancel to 1e-4 of that bound here)
        F, fro = AE_ILL - mu * B_ILL @ C_ILL, np.linalg.norm
        bound = (
            fro(Q0 + mu * C_ILL.T @ C_ILL)
            + 2 * fro(F) * fro(P)
            + mu * fro(B_ILL) ** 2 * fro(P) ** 2
        )
        assert fro(R) / bound < 1e-12
        terms = [AE_ILL.T @ P, P @ AE_ILL, Q0, mu * N @ N.T]
        assert fro(R) / sum(fro(t) for t in terms) < 1e-8
        assert np.linalg.eigvalsh(P).min() > 0
        Ac = AE_ILL - mu * B_ILL @ N.T
        assert np.linalg.eigvals(Ac).real.max() < 0
    P9, _ = solve_pdre_jax(AE_ILL, B_ILL, C_ILL, Q0, 0.9999 * float(mb), return_info=True)
    assert rel(P9, potter_scipy(AE_ILL, B_ILL, C_ILL, Q0, 0.9999 * float(mb))) < 1e-4


def test_mu_bar_certificate_catches_a_missed_peak():
    # A weakly coupled mode (zeta = 1e-4 at 3 rad/s) added to the wing rock: its peak of Phi
    # is the highest but only ~1e-3 rad/s wide, so a plain log grid steps over it. The PDRE
    # certificate then fails (flag, NaN); seeding the grid with the modal frequencies finds it.
    e, w0 = 4e-4, 3.0
    Ae = scipy.linalg.block_diag(
        np.asarray(wing_rock_Ae(8.0)), [[0.0, 1.0], [-(w0**2), -2e-4 * w0]], [[-3.0]]
    )
    B, Ce = np.zeros((5, 2)), np.zeros((2, 5))
    B[1, 0], B[3, 1], B[4, 1] = 1.0, e, 1.0
    Ce[0, 0], Ce[1, 2], Ce[1, 4] = 1.0, e, 0.1
    mb, ok = mu_bar_jax(Ae, B, Ce, np.eye(5), return_info=True, pole_seeds=False)
    assert not bool(ok) and np.isnan(float(mb))
    with pytest.raises(Exception, match="could not be certified"):
        mu_bar_jax(Ae, B, Ce, np.eye(5), pole_seeds=False)
    mb, ok = mu_bar_jax(Ae, B, Ce, np.eye(5), return_info=True)
    assert bool(ok)
    assert float(mb) == pytest.approx(mu_bar_bisection(Ae, B, Ce, np.eye(5)), rel=1e-6)
    assert float(mb) < 0.1 * 87.5  # the mode, not the wing rock, sets mu_bar


def test_wing_rock_mu_bar_thesis_numbers():
    # §2.4 / Fig. 6: mu_bar = 87.59 for kappa = 8 (M = 1, Q0 = I2).
    Q0 = jnp.eye(2)
    mb8 = float(mu_bar_jax(wing_rock_Ae(8.0), B_WR, C_WR, Q0))
    mb10 = float(mu_bar_jax(wing_rock_Ae(10.0), B_WR, C_WR, Q0))
    assert mb8 == pytest.approx(87.59, rel=5e-3)
    assert mb8 == pytest.approx(
        mu_bar_bisection(np.asarray(wing_rock_Ae(8.0)), B_WR, C_WR, np.eye(2)), rel=1e-9
    )
    assert mb10 == pytest.approx(
        mu_bar_bisection(np.asarray(wing_rock_Ae(10.0)), B_WR, C_WR, np.eye(2)), rel=1e-9
    )
    assert mb8 == pytest.approx(87.5679, rel=1e-5) and mb10 == pytest.approx(136.9538, rel=1e-5)


def test_mu_bar_infinite_when_N0_vanishes():
    # Remark 2.2.5: C_e^T = P0 B makes N = 0 for every mu, so mu_bar = inf (and d mu_bar = 0).
    Ae, B, _, Q0 = random_system(7, 5, 2)
    P0 = scipy.linalg.solve_continuous_lyapunov(Ae.T, -Q0)
    Ce = (P0 @ B).T
    mb, ok = mu_bar_jax(Ae, B, Ce, Q0, return_info=True)
    assert bool(ok) and float(mb) == np.inf
    _, d = jax.jvp(lambda a: mu_bar_jax(a, B, Ce, Q0), (jnp.asarray(Ae),), (jnp.ones((5, 5)),))
    assert float(d) == 0.0
    P = solve_pdre_jax(Ae, B, Ce, Q0, 1e3)
    assert rel(P, P0) < 1e-9


def test_observer_gain_kappa_jax():
    for kappa in (8.0, 10.0):
        L = observer_gain_kappa_jax(A_WR, B_WR, C_WR, KX_WR, kappa)
        assert L.shape == (2, 1)
        np.testing.assert_allclose(L[:, 0], [2.0976 * kappa, 2.0 * kappa**2], rtol=1e-13)
    # a 3-state system: eig(A - L C) = kappa eig(A - B Kx)
    rng = np.random.default_rng(5)
    A, B, C = rng.standard_normal((3, 3)), rng.standard_normal((3, 1)), rng.standard_normal((1, 3))
    Kx = scipy.signal.place_poles(A, B, [-1.0, -2.0, -3.0]).gain_matrix
    L = np.asarray(observer_gain_kappa_jax(A, B, C, Kx, 4.0))
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(A - L @ C).real), [-12.0, -8.0, -4.0], rtol=1e-9
    )
    with pytest.raises(ValueError, match="single-output"):
        observer_gain_kappa_jax(A, B, np.eye(3)[:2], Kx, 4.0)
    with pytest.raises(ValueError, match="kappa must be a finite number > 0"):
        observer_gain_kappa_jax(A, B, C, Kx, -1.0)


# --------------------------------------------------------------------------------------------
# transforms
# --------------------------------------------------------------------------------------------


def test_jit_vmap_over_mu_equals_eager_loop():
    Ae, B, Q0 = wing_rock_Ae(8.0), jnp.asarray(B_WR), jnp.eye(2)
    mus = jnp.array([1.0, 20.0, 50.0, 70.0, 85.0, 90.0])  # the last one is beyond mu_bar
    P_v, ok_v = BATCHED_SOLVE(Ae, mus)
    assert P_v.shape == (6, 2, 2) and ok_v.shape == (6,)
    for i, mu in enumerate(mus):
        P, ok = solve_pdre_jax(Ae, B, C_WR, Q0, mu, return_info=True)
        assert bool(ok_v[i]) == bool(ok)
        np.testing.assert_allclose(P_v[i], P, rtol=1e-12, atol=0)
    assert np.array_equal(np.asarray(ok_v), [True] * 5 + [False])


def test_jit_vmap_mu_bar_over_kappa_equals_eager_loop():
    kappas = [2.0, 5.0, 8.0, 12.0]
    Aes = jnp.stack([wing_rock_Ae(k) for k in kappas])
    batched, ok = BATCHED_MU_BAR(Aes)
    assert batched.shape == (4,) and bool(jnp.all(ok))
    loop = [float(mu_bar_jax(Ae, B_WR, C_WR, jnp.eye(2))) for Ae in Aes]
    np.testing.assert_allclose(batched, loop, rtol=1e-12)
    assert np.all(np.diff(np.asarray(batched)) > 0)  # Fig. 6: mu_bar grows with kappa


# --------------------------------------------------------------------------------------------
# derivatives (central differences of the forward solve; step and tolerance stated per test)
# --------------------------------------------------------------------------------------------


def test_dP_dmu_matches_central_differences():
    Ae, B, Q0, mu = wing_rock_Ae(8.0), jnp.asarray(B_WR), jnp.eye(2), 70.0
    f = lambda mu: solve_pdre_jax(Ae, B, C_WR, Q0, mu)
    # h = 1e-5 mu: truncation ~4e-10, round-off ~eps |P| / h ~ 1e-12 (measured 3e-10)
    h = 1e-5 * mu
    fd = (f(mu + h) - f(mu - h)) / (2 * h)
    np.testing.assert_allclose(jax.jacfwd(f)(mu), fd, rtol=1e-8, atol=1e-13)


@pytest.mark.parametrize("seed,n,m", [SYSTEMS[1]])
def test_dP_dL_matches_central_differences(seed, n, m):
    # P as a function of the observer gain through A_e = A - L C (C: n_y x n, here n_y = m).
    Ae, B, Ce, Q0 = random_system(seed, n, m)
    rng = np.random.default_rng(100 + seed)
    C = rng.standard_normal((m, n))
    L0 = 0.1 * rng.standard_normal((n, m))
    A = Ae + L0 @ C
    mu = 0.5 * mu_bar_bisection(Ae, B, Ce, Q0)
    f = lambda L: solve_pdre_jax(A - L @ C, B, Ce, Q0, mu)
    J = jax.jacfwd(f)(jnp.asarray(L0))  # (n, n, n, m)
    h = 1e-6  # entries of L are O(0.1): measured agreement 3e-10 of max |dP/dL_ij|
    for i in range(n):
        for j in range(m):
            E = np.zeros((n, m))
            E[i, j] = h
            fd = (f(L0 + E) - f(L0 - E)) / (2 * h)
            np.testing.assert_allclose(J[:, :, i, j], fd, rtol=1e-7, atol=1e-8 * np.abs(fd).max())


@pytest.mark.parametrize("seed,n,m", [SYSTEMS[1], SYSTEMS[3]])
def test_reverse_mode_matches_forward_mode_all_inputs(seed, n, m):
    # <grad s, d> (reverse) == jvp(s)(d) (forward) == central difference, for
    # s = sum(W * P) and random directions d in (Ae, B, Ce, Q0 (symmetric), mu).
    Ae, B, Ce, Q0 = random_system(seed, n, m)
    mu = 0.5 * mu_bar_bisection(Ae, B, Ce, Q0)
    rng = np.random.default_rng(200 + seed)
    W = rng.standard_normal((n, n))
    x = tuple(jnp.asarray(v) for v in (Ae, B, Ce, Q0, mu))
    d = [rng.standard_normal(np.shape(v)) for v in x]
    d[3] = d[3] + d[3].T
    d = tuple(jnp.asarray(v) for v in d)
    s = lambda *x: jnp.sum(W * solve_pdre_jax(*x))
    grads = jax.grad(s, argnums=(0, 1, 2, 3, 4))(*x)
    rev = sum(float(jnp.sum(g * t)) for g, t in zip(grads, d))
    _, fwd = jax.jvp(s, x, d)
    # h = 1e-6 along d: the FD error falls as h^2 (5e-8 at 1e-5, 5e-10 at 1e-6 measured)
    h = 1e-6
    fd = (s(*(a + h * t for a, t in zip(x, d))) - s(*(a - h * t for a, t in zip(x, d)))) / (2 * h)
    assert float(fwd) == pytest.approx(rev, rel=1e-10)
    assert float(fwd) == pytest.approx(float(fd), rel=1e-8)


def test_second_derivative_in_mu():
    Ae, B, Q0 = wing_rock_Ae(8.0), jnp.asarray(B_WR), jnp.eye(2)
    f = lambda mu: jnp.trace(solve_pdre_jax(Ae, B, C_WR, Q0, mu))
    h = 1e-3 * 70.0
    fd = (f(70.0 + h) - 2 * f(70.0) + f(70.0 - h)) / h**2
    assert float(jax.hessian(f)(70.0)) == pytest.approx(float(fd), rel=1e-4)


def test_dmubar_dkappa_matches_central_differences():
    f = lambda k: mu_bar_jax(wing_rock_Ae(k), B_WR, C_WR, jnp.eye(2))
    g_rev = float(jax.grad(f)(8.0))  # reverse mode (forward mode: the test below)
    # h = 1e-4 kappa: mu_bar is accurate to ~1e-15 relative, so round-off in the quotient is
    # ~1e-11 and truncation ~1e-10 (measured agreement 8e-11)
    h = 1e-4 * 8.0
    fd = float((f(8.0 + h) - f(8.0 - h)) / (2 * h))
    assert g_rev == pytest.approx(fd, rel=1e-9)
    assert g_rev == pytest.approx(21.949249, rel=1e-7)
    # independent route: central differences of the SciPy bisection (h = 1e-2, as its
    # resolution is ~1e-13 relative; measured agreement 7e-11)
    ref = lambda k: mu_bar_bisection(np.asarray(wing_rock_Ae(k)), B_WR, C_WR, np.eye(2))
    h = 1e-2
    assert g_rev == pytest.approx((ref(8.0 + h) - ref(8.0 - h)) / (2 * h), rel=1e-8)


@pytest.mark.parametrize("seed,n,m", [SYSTEMS[1], SYSTEMS[3]])
def test_dmubar_all_inputs_matches_central_differences(seed, n, m):
    # Several inputs: the envelope derivative uses the eigenvector of lambda_max Phi(w*).
    Ae, B, Ce, Q0 = random_system(seed, n, m)
    rng = np.random.default_rng(300 + seed)
    x = tuple(jnp.asarray(v) for v in (Ae, B, Ce, Q0))
    d = [rng.standard_normal(np.shape(v)) for v in x]
    d[3] = d[3] + d[3].T
    d = tuple(jnp.asarray(v) for v in d)
    f = lambda *x: mu_bar_jax(*x)
    mb, fwd = jax.jvp(f, x, d)
    grads = jax.grad(f, argnums=(0, 1, 2, 3))(*x)
    rev = sum(float(jnp.sum(g * t)) for g, t in zip(grads, d))
    # h = 1e-6 along d: FD error ~h^2 (1e-9 at 1e-5, 5e-11 at 1e-6 measured)
    h = 1e-6
    fd = (f(*(a + h * t for a, t in zip(x, d))) - f(*(a - h * t for a, t in zip(x, d)))) / (2 * h)
    assert float(fwd) == pytest.approx(rev, rel=1e-10)
    assert float(fwd) == pytest.approx(float(fd), rel=1e-8)


# --------------------------------------------------------------------------------------------
# float32
# --------------------------------------------------------------------------------------------


def test_float32_agrees_with_float64():
    # Stated tolerances (wing rock, kappa = 8): P at mu = 70 (80 % of mu_bar) within 1e-4
    # relative, mu_bar within 1e-5, dP/dmu within 1e-3 (measured: 5e-8, 4e-7, 2e-6).
    Ae64 = wing_rock_Ae(8.0)
    Ae32, B32, C32, Q32 = (
        jnp.asarray(np.asarray(x), jnp.float32) for x in (Ae64, B_WR, C_WR, np.eye(2))
    )
    P32, ok = solve_pdre_jax(Ae32, B32, C32, Q32, jnp.float32(70.0), return_info=True)
    P64 = solve_pdre_jax(Ae64, B_WR, C_WR, np.eye(2), 70.0)
    assert bool(ok) and P32.dtype == jnp.float32
    assert rel(P32, P64) < 1e-4
    mb32 = mu_bar_jax(Ae32, B32, C32, Q32)
    assert mb32.dtype == jnp.float32
    assert float(mb32) == pytest.approx(float(mu_bar_jax(Ae64, B_WR, C_WR, np.eye(2))), rel=1e-5)
    f32 = lambda mu: solve_pdre_jax(Ae32, B32, C32, Q32, mu)
    f64 = lambda mu: solve_pdre_jax(Ae64, B_WR, C_WR, np.eye(2), mu)
    _, d32 = jax.jvp(f32, (jnp.float32(70.0),), (jnp.float32(1.0),))
    _, d64 = jax.jvp(f64, (70.0,), (1.0,))
    assert d32.dtype == jnp.float32 and rel(d32, d64) < 1e-3


# --------------------------------------------------------------------------------------------
# failure paths
# --------------------------------------------------------------------------------------------


def test_failure_flag_beyond_mu_bar():
    Ae, B, Q0 = wing_rock_Ae(8.0), jnp.asarray(B_WR), jnp.eye(2)
    mb = float(mu_bar_jax(Ae, B, C_WR, Q0))
    mus = jnp.array([0.999 * mb, 1.001 * mb, 2.0 * mb, 1e3 * mb, 1.0, 1.0])
    P, ok = BATCHED_SOLVE(Ae, mus)  # under jit and vmap
    assert np.array_equal(np.asarray(ok), [True, False, False, False, True, True])
    assert np.all(np.isnan(np.asarray(P[1:4]))) and np.all(np.isfinite(np.asarray(P[0])))
    for mu in mus[1:4]:
        P, ok = solve_pdre_jax(Ae, B, C_WR, Q0, mu, return_info=True)
        assert not bool(ok) and np.all(np.isnan(np.asarray(P)))
    msg = "no positive-definite stabilising solution"
    with pytest.raises(Exception, match=msg):
        solve_pdre_jax(Ae, B, C_WR, Q0, 1.01 * mb)
    with pytest.raises(Exception, match=msg):  # inside jit, one failing element of a batch
        jax.jit(jax.vmap(lambda mu: solve_pdre_jax(Ae, B, C_WR, Q0, mu)))(jnp.array([10.0, 1e3]))


def test_failed_elements_do_not_poison_a_masked_gradient():
    # The documented pattern: mask P before using it, then mask the loss. The failing
    # element contributes zero, in value and in gradient (reverse and forward mode).
    Ae, B, Q0 = wing_rock_Ae(8.0), jnp.asarray(B_WR), jnp.eye(2)

    def loss(mus):
        total = 0.0
        for i in range(2):
            P, ok = solve_pdre_jax(Ae, B, C_WR, Q0, mus[i], return_info=True)
            P = jnp.where(ok, P, 0.0)
            total = total + jnp.where(ok, jnp.trace(P @ P), 0.0)
        return total

    mus = jnp.array([50.0, 100.0])  # 100 > mu_bar = 87.57
    for g in (jax.grad(loss)(mus), jax.jacfwd(loss)(mus)):
        assert np.all(np.isfinite(np.asarray(g))) and float(g[1]) == 0.0 and float(g[0]) > 0

    # and in the other inputs where the failing element's mu is inf, -1 or 0 (traced, so
    # flagged, not refused): reverse mode's zero cotangent met mu = inf as NaN
    def loss_ce(Ce, mu):
        P, ok = solve_pdre_jax(Ae, B, Ce, Q0, mu, return_info=True)
        return jnp.where(ok, jnp.trace(jnp.where(ok, P, 0.0)), 0.0)

    grad = jax.jit(jax.grad(loss_ce, argnums=(0, 1)))
    for mu in (jnp.inf, -1.0, 0.0):
        g_ce, g_mu = grad(jnp.asarray(C_WR), mu)
        assert np.all(np.asarray(g_ce) == 0.0) and float(g_mu) == 0.0, mu
    assert np.all(np.asarray(grad(jnp.asarray(C_WR), 30.0)[0]) != 0.0)


def test_non_hurwitz_Ae_is_flagged_under_jit_and_rejected_eagerly():
    bad = jnp.array([[0.5, 1.0], [0.0, -1.0]])
    P, ok = BATCHED_SOLVE(bad, jnp.ones(6))
    assert not bool(jnp.any(ok)) and np.all(np.isnan(np.asarray(P)))
    Aes = jnp.stack([wing_rock_Ae(8.0), bad, wing_rock_Ae(8.0), bad])
    mb, ok = BATCHED_MU_BAR(Aes)
    assert np.array_equal(np.asarray(ok), [True, False, True, False])
    assert np.isnan(float(mb[1])) and float(mb[0]) == pytest.approx(87.5679, rel=1e-5)
    with pytest.raises(ValueError, match="Ae must be Hurwitz"):
        solve_pdre_jax(bad, B_WR, C_WR, np.eye(2), 1.0)
    with pytest.raises(ValueError, match="Ae must be Hurwitz"):
        mu_bar_jax(bad, B_WR, C_WR, np.eye(2))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"Ae": np.ones((2, 3))}, "Ae must be square"),
        ({"B": np.ones((3, 1))}, "B must have 2 rows"),
        ({"Ce": np.ones((1, 3))}, r"Ce must be \(m, n\) = \(1, 2\)"),
        ({"Q0": np.eye(3)}, r"Q0 must be \(2, 2\)"),
        ({"Q0": np.array([[1.0, 0.5], [0.0, 1.0]])}, "Q0 must be symmetric"),
        ({"Q0": -np.eye(2)}, "Q0 must be positive definite"),
        ({"Ae": np.array([[np.nan, 1.0], [-1.0, -1.0]])}, "Ae has NaN or inf"),
        ({"mu": 0.0}, "mu must be a finite number > 0"),
        ({"mu": np.ones(2)}, "mu must be a scalar"),
        ({"B": [0.0, 1.0]}, "B must be a 2-D array"),
        ({"mu": "5"}, "mu must be a real number or array of numbers, got '5'"),
        ({"mu": True}, "mu must be a real number or array of numbers, got True"),
        ({"mu": 1 + 2j}, "mu must be real"),
        ({"return_info": "no"}, "return_info must be True or False"),
        ({"max_iter": 0}, "max_iter must be a positive int"),
    ],
)
def test_bad_input_raises_before_computing(kwargs, match):
    args = {"Ae": np.asarray(wing_rock_Ae(8.0)), "B": B_WR, "Ce": C_WR, "Q0": np.eye(2), "mu": 1.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        solve_pdre_jax(**args)


def test_plain_lists_and_traced_out_of_range_values():
    # nested lists are arrays (they failed in JAX's dtype inference); a mu <= 0 that is only
    # known inside jit is flagged, not solved (P was returned with ok=True for mu = -1)
    Ae = np.asarray(wing_rock_Ae(8.0))
    lists = [x.tolist() for x in (Ae, B_WR, C_WR, np.eye(2))]
    P = solve_pdre_jax(*lists, 30.0)
    np.testing.assert_allclose(P, solve_pdre_jax(Ae, B_WR, C_WR, np.eye(2), 30.0), rtol=1e-12)
    assert float(mu_bar_jax(*lists)) == pytest.approx(87.5679, rel=1e-5)
    solve = jax.jit(lambda mu: solve_pdre_jax(Ae, B_WR, C_WR, np.eye(2), mu, return_info=True))
    for mu in (-1.0, 0.0, np.nan):
        P, ok = solve(mu)
        assert not bool(ok) and np.all(np.isnan(np.asarray(P))), mu
    with pytest.raises(ValueError, match="n_grid must be an int >= 2"):
        mu_bar_jax(Ae, B_WR, C_WR, np.eye(2), n_grid=0)
    with pytest.raises(ValueError, match="pole_seeds must be True or False"):
        mu_bar_jax(Ae, B_WR, C_WR, np.eye(2), pole_seeds="no")
    A, Kx = [[0.0, 1.0], [0.0, 0.0]], [[2.0, 2.0976]]
    L = observer_gain_kappa_jax(A, B_WR.tolist(), C_WR.tolist(), Kx, 8.0)
    np.testing.assert_allclose(np.ravel(L), [2.0976 * 8, 2 * 64], rtol=1e-12)  # (§2.4)
    with pytest.raises(ValueError, match="A - B Kx .* must be Hurwitz"):
        observer_gain_kappa_jax(A, B_WR, C_WR, [[-2.0, -2.0]], 8.0)
    with pytest.raises(ValueError, match="A has NaN or inf entries"):
        observer_gain_kappa_jax([[np.nan, 1.0], [0.0, 0.0]], B_WR, C_WR, Kx, 8.0)


def test_mu_bar_infinite_without_input():
    # B = 0: mu does not enter (2.24), Phi = 0 at every frequency; NumPy's mu_bar says inf,
    # and so must the JAX one (it flagged NaN: its certificate was made at mu = 1/0)
    from jaxmrac.design import mu_bar

    Ae, B, Ce, Q0 = random_system(3, 4, 1)
    B = np.zeros_like(B)
    mb, ok = mu_bar_jax(Ae, B, Ce, Q0, return_info=True)
    with pytest.warns(RuntimeWarning, match="returning inf"):
        assert bool(ok) and float(mb) == np.inf == mu_bar(Ae, B, Ce, Q0)
    assert float(jax.grad(lambda a: mu_bar_jax(a, B, Ce, Q0))(jnp.asarray(Ae)).sum()) == 0.0
