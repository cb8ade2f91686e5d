"""jaxmrac.design linear tools against python-control, SciPy and closed forms (thesis §2.4–2.5)."""

import control
import numpy as np
import pytest

from jaxmrac.design import (
    lqe,
    lqr,
    lyap,
    observer_gain,
    observer_gain_kappa,
    place,
    theorem_431_c,
)

SEEDS = [0, 1, 2, 3]


def _rel(a, b):
    return np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b))


def _random_system(seed, n=5, m=2, p=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    X = rng.standard_normal((n, n))
    Q = X @ X.T / n + 0.1 * np.eye(n)
    Y = rng.standard_normal((m, m))
    R = Y @ Y.T + np.eye(m)
    return A, B, C, Q, R


def _sorted(e):
    e = np.asarray(e)
    return e[np.lexsort((np.round(e.imag, 8), np.round(e.real, 8)))]


# --------------------------------------------------------------------------------------------
# lqr
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_lqr_matches_python_control(seed):
    A, B, _, Q, R = _random_system(seed)
    K, S, E = lqr(A, B, Q, R)
    Kc, Sc, Ec = control.lqr(A, B, Q, R)
    assert K.shape == (2, 5) and S.shape == (5, 5) and E.shape == (5,)
    assert _rel(K, Kc) < 1e-8
    assert _rel(S, Sc) < 1e-8
    np.testing.assert_allclose(_sorted(E), _sorted(Ec), rtol=1e-8, atol=1e-10)
    assert np.all(E.real < 0)


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_lqr_cross_term_matches_python_control(seed):
    A, B, _, Q, R = _random_system(seed)
    N = 0.1 * np.random.default_rng(seed + 100).standard_normal(B.shape)
    K, S, _ = lqr(A, B, Q, R, N)
    Kc, Sc, _ = control.lqr(A, B, Q, R, N)
    assert _rel(K, Kc) < 1e-8 and _rel(S, Sc) < 1e-8


def test_lqr_scalar_closed_form():
    # x' = a x + b u: S = r (a + sqrt(a^2 + b^2 q / r)) / b^2, K = b S / r
    a, b, q, r = 0.7, 2.0, 3.0, 0.5
    K, S, E = lqr(a, b, q, r)
    S_ref = r * (a + np.sqrt(a**2 + b**2 * q / r)) / b**2
    assert S[0, 0] == pytest.approx(S_ref, rel=1e-12)
    assert K[0, 0] == pytest.approx(b * S_ref / r, rel=1e-12)
    assert E[0] == pytest.approx(-np.sqrt(a**2 + b**2 * q / r), rel=1e-12)


def test_lqr_wing_rock_closed_form():
    # Double integrator, Q = diag(q1, q2), R = r: K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))]
    K, _, _ = lqr([[0, 1], [0, 0]], [[0], [1]], np.diag([20.0, 2.0]), 5.0)
    k1 = np.sqrt(20.0 / 5.0)
    np.testing.assert_allclose(K, [[k1, np.sqrt(2.0 / 5.0 + 2 * k1)]], rtol=1e-12)


# --------------------------------------------------------------------------------------------
# lqe
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_lqe_matches_python_control(seed):
    A, _, C, _, _ = _random_system(seed)
    # small-integer G and QN keep G QN Gᵀ symmetric to the last bit (python-control checks
    # symmetry to eps)
    G = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, 0.0], [2.0, 1.0]])
    QN = np.diag([3.0, 1.0])
    RN = np.diag([0.5, 2.0])
    L, P, E = lqe(A, G, C, QN, RN)
    Lc, Pc, Ec = control.lqe(A, G, C, QN, RN)
    assert L.shape == (5, 2)
    assert _rel(L, Lc) < 1e-8
    assert _rel(P, Pc) < 1e-8
    np.testing.assert_allclose(_sorted(E), _sorted(Ec), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(_sorted(E), _sorted(np.linalg.eigvals(A - L @ C)), rtol=1e-10)


def test_lqe_cross_covariance_riccati_residual():
    # python-control does not implement NN; check the defining equation directly
    A, G, C, _, _ = _random_system(7)
    QN, RN = np.eye(2), np.eye(2)
    NN = 0.2 * np.ones((2, 2))
    L, P, E = lqe(A, G, C, QN, RN, NN)
    K = P @ C.T + G @ NN
    res = A @ P + P @ A.T - K @ np.linalg.solve(RN, K.T) + G @ QN @ G.T
    assert np.linalg.norm(res) < 1e-9 * np.linalg.norm(P)
    np.testing.assert_allclose(L, K @ np.linalg.inv(RN), rtol=1e-12)
    assert np.all(E.real < 0)


def test_lqe_per_axis_closed_form():
    # z1' = z2 / 2, z2' = w, y = z1 + v (spacecraft §4.4 per axis): L = [sqrt(sqrt(q/r)), sqrt(q/r)]
    q, r = 1.0, 1e-3
    L, _, _ = lqe([[0, 0.5], [0, 0]], [[0], [1]], [[1, 0]], q, r)
    np.testing.assert_allclose(L.ravel(), [(q / r) ** 0.25, np.sqrt(q / r)], rtol=1e-10)


# --------------------------------------------------------------------------------------------
# place / observer gains
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_place_multi_input_eigenvalues(seed):
    A, B, _, _, _ = _random_system(seed)
    poles = np.array([-1.0, -2.0, -3.0 + 1.0j, -3.0 - 1.0j, -5.0])
    K = place(A, B, poles)
    assert K.shape == (2, 5)
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(A - B @ K)), _sorted(poles), atol=1e-8)
    # the multi-input gain is not unique; python-control uses the same Tits–Yang method
    assert _rel(K, control.place(A, B, poles)) < 1e-8


@pytest.mark.parametrize("seed", SEEDS)
def test_place_single_input_unique_gain_matches_acker(seed):
    A, B, _, _, _ = _random_system(seed)
    b = B[:, :1]
    poles = [-1.0, -2.0, -3.0, -4.0, -5.0]
    assert _rel(place(A, b, poles), control.acker(A, b, poles)) < 1e-8


def test_place_repeated_poles_single_input():
    # Ackermann route: SciPy's place_poles rejects repeated poles for rank(B) = 1
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    K = place(A, B, [-3.0, -3.0])
    np.testing.assert_allclose(K, [[9.0, 6.0]], rtol=1e-12)  # s^2 + 6 s + 9


@pytest.mark.parametrize("kappa", [1.0, 5.0, 20.0])
def test_small_single_input_placement_is_exact_and_needs_no_scipy_signal(kappa):
    # Ackermann's formula up to 4 states: the wing rock's observer gain is its closed form
    # L = kappa [a1, kappa a2] with s^2 + a1 s + a2 the polynomial of A - B Kx (place_poles was
    # 7e-8 off it), in a process that never imports scipy.signal (0.6 s of start-up)
    import subprocess
    import sys

    code = (
        "import sys, numpy as np, jaxmrac as jm\n"
        "from jaxmrac.scenarios._wing_rock import wing_rock_design\n"
        f"d = wing_rock_design(kappa={kappa})\n"
        "a = np.poly(np.asarray(d['A']) - np.asarray(d['B']) @ np.asarray(d['Kx']))\n"
        f"want = np.array([{kappa} * a[1], {kappa}**2 * a[2]])\n"
        "print(float(np.max(np.abs(np.ravel(d['L']) - want) / np.abs(want))), "
        "'scipy.signal' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    err, imported = out.stdout.split()
    assert float(err) < 1e-14 and imported == "False"


def test_small_single_input_placement_falls_back_to_scipy():
    # where Ackermann's formula refuses (an ill-conditioned controllability matrix), SciPy's
    # place_poles is still tried: a badly scaled chain, and an uncontrollable mode that is
    # itself one of the requested poles
    A0, b = np.array([[0, 1, 0], [0, 0, 1], [-1, -2, -3.0]]), np.array([[0], [0], [1.0]])
    T = np.diag([1.0, 1e8, 1e-8])
    A, B = T @ A0 @ np.linalg.inv(T), T @ b
    K = place(A, B, [-1.0, -2.0, -3.0])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A - B @ K).real), [-3, -2, -1], rtol=1e-6)
    K = place(np.diag([-1.0, -2.0]), [[1.0], [0.0]], [-3.0, -2.0])
    np.testing.assert_allclose(K, [[2.0, 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match=r"\(A, B\) is not controllable"):
        place(np.diag([-1.0, -2.0]), [[1.0], [0.0]], [-3.0, -4.0])


@pytest.mark.parametrize("n", [8, 12])
def test_place_never_returns_a_gain_that_misses_its_poles(n):
    # a single-output observer 100 times faster than an n-state chain: SciPy's place_poles
    # returned a gain placing a pole at +27.7 (n = 8) or refused (n = 12); the unique gain by
    # Ackermann's formula (python-control's acker) places them
    A, B, C = np.diag(np.ones(n - 1), 1), np.eye(n)[:, [-1]], np.eye(n)[[0]]
    Kx = place(A, B, -np.arange(1.0, n + 1))
    L = observer_gain_kappa(A, B, C, Kx, 100.0)
    want = -100.0 * np.arange(1.0, n + 1)
    got = np.sort(np.linalg.eigvals(A - L @ C).real)
    np.testing.assert_allclose(got, np.sort(want), rtol=1e-6)
    assert _rel(L, np.reshape(control.acker(A.T, C.T, want), (n, 1))) < 1e-6


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_observer_gain_duality(seed):
    A, _, C, _, _ = _random_system(seed)
    poles = [-2.0, -3.0, -4.0, -5.0 + 2j, -5.0 - 2j]
    L = observer_gain(A, C, poles)
    assert L.shape == (5, 2)
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(A - L @ C)), _sorted(poles), atol=1e-8)
    assert _rel(L, control.place(A.T, C.T, poles).T) < 1e-8


@pytest.mark.parametrize("kappa", [2.0, 8.0, 10.0])
def test_observer_gain_kappa_wing_rock_closed_form(kappa):
    # A - L C = [[-l1, 1], [-l2, 0]] has polynomial s^2 + l1 s + l2; A_m has s^2 + k2 s + k1, so
    # poles scaled by kappa give l1 = kappa k2, l2 = kappa^2 k1.
    A, B, C = np.array([[0, 1.0], [0, 0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0]])
    Kx = np.array([[2.0, 2.0976]])
    L = observer_gain_kappa(A, B, C, Kx, kappa)
    np.testing.assert_allclose(L.ravel(), [2.0976 * kappa, 2.0 * kappa**2], rtol=1e-10)


def test_observer_gain_kappa_mimo_eigenvalues():
    A, B, C, Q, R = _random_system(3)
    Kx, _, E = lqr(A, B, Q, R)
    L = observer_gain_kappa(A, B, C, Kx, 4.0)
    np.testing.assert_allclose(
        _sorted(np.linalg.eigvals(A - L @ C)), _sorted(4.0 * E), rtol=1e-7, atol=1e-8
    )


# --------------------------------------------------------------------------------------------
# lyap
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_lyap_matches_python_control(seed):
    A, _, _, Q, _ = _random_system(seed)
    A = A - (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(5)
    X = lyap(A, Q)
    assert _rel(X, control.lyap(A, Q)) < 1e-8
    assert np.linalg.norm(A @ X + X @ A.T + Q) < 1e-10 * np.linalg.norm(X)
    # the thesis' form A^T P + P A + Q = 0 is lyap(A.T, Q)
    P = lyap(A.T, Q)
    assert np.linalg.norm(A.T @ P + P @ A + Q) < 1e-10 * np.linalg.norm(P)


def test_lyap_scalar_closed_form():
    assert lyap(-2.0, 3.0)[0, 0] == pytest.approx(0.75, rel=1e-14)  # -4 x + 3 = 0


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------

A2 = np.array([[0.0, 1.0], [0.0, 0.0]])
B2 = np.array([[0.0], [1.0]])
C2 = np.array([[1.0, 0.0]])


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: lqr(np.ones((2, 3)), B2, np.eye(2), 1.0), r"A must be square, got shape \(2, 3\)"),
        (lambda: lqr(A2, np.ones((3, 1)), np.eye(2), 1.0), r"B must have 2 rows"),
        (lambda: lqr(A2, B2, np.eye(3), 1.0), r"Q must have shape \(2, 2\)"),
        (lambda: lqr(A2, B2, np.eye(2), np.eye(2)), r"R must have shape \(1, 1\)"),
        (lambda: lqr(A2, B2, [[1.0, 1.0], [0.0, 1.0]], 1.0), r"Q must be symmetric"),
        (lambda: lqr(A2, B2, -np.eye(2), 1.0), r"Q must be symmetric positive semidefinite"),
        (lambda: lqr(A2, B2, np.eye(2), 0.0), r"R must be symmetric positive definite"),
        (lambda: lqr(A2, B2, np.eye(2), -1.0), r"R must be symmetric positive definite"),
        (lambda: lqr([[np.nan, 1], [0, 0]], B2, np.eye(2), 1.0), r"A has NaN or inf"),
        (lambda: lqr(A2, [[0.0], [np.inf]], np.eye(2), 1.0), r"B has NaN or inf"),
        (lambda: lqr(A2, B2, np.eye(2), 1.0, N=np.ones((2, 2))), r"N must have shape \(2, 1\)"),
        (lambda: lqr(A2, [0.0, 1.0], np.eye(2), 1.0), r"B must be a 2-D array"),
        (lambda: lqr(A2 + 0j, B2, np.eye(2), 1.0), r"A must be real"),
        (lambda: lqr("1", "1", "1", "1"), r"A must be a 2-D array of numbers, got '1'"),
        # (the checks are relative to the matrix: a tiny weight is not silently symmetrised)
        (lambda: lqr(A2, B2, 1e-12 * np.array([[1, 0.9], [0, 1]]), 1.0), r"Q must be symmetric"),
        (lambda: lqr(A2, B2, -1e-11 * np.eye(2), 1.0), r"Q must be symmetric positive semi"),
        (lambda: lqr([[True]], [[1.0]], 1.0, 1.0), r"A must be a 2-D array of numbers"),
        (lambda: place(A2, B2, ["-1", "-2"]), r"poles must be a 1-D array of numbers"),
        (lambda: place(A2, B2, "ab"), r"poles must be a 1-D array of numbers"),
        (lambda: theorem_431_c(np.eye(2), np.eye(2), "1.5", 3.0), r"Lambda must be a real"),
        (lambda: theorem_431_c(np.eye(2), np.eye(2), None, 3.0), r"Lambda must be a real"),
        (
            lambda: theorem_431_c(np.eye(2), np.eye(2), np.diag([1.0, np.nan]), 3.0),
            r"Lambda must be finite",
        ),  # fmt: skip
        (lambda: lqr(A2, np.zeros((2, 1)), np.eye(2), 1.0), r"lqr: no stabilising"),
        (lambda: lqe(A2, B2, np.ones((1, 3)), 1.0, 1.0), r"C must have 2 columns"),
        (lambda: lqe(A2, B2, C2, np.eye(2), 1.0), r"QN must have shape \(1, 1\)"),
        (lambda: lqe(A2, B2, C2, 1.0, 0.0), r"RN must be symmetric positive definite"),
        (lambda: lqe(A2, B2, C2, -1.0, 1.0), r"QN must be symmetric positive semidefinite"),
        (lambda: lqe(A2, B2, C2, 1.0, 1.0, NN=np.ones((2, 2))), r"NN must have shape \(1, 1\)"),
        (lambda: lqe(A2, B2, [[0.0, 0.0]], 1.0, 1.0), r"lqe: no stabilising"),
        (lambda: place(A2, B2, [-1.0]), r"poles must have 2 entries"),
        (lambda: place(A2, B2, [-1.0 + 1j, -2.0]), r"closed under complex conjugation"),
        (lambda: place(A2, B2, [np.nan, -1.0]), r"poles has NaN or inf"),
        (lambda: place(A2, [[1.0], [0.0]], [-1.0, -1.0]), r"not controllable"),
        (lambda: observer_gain(A2, [[0.0, 1.0]], [-1.0, -1.0]), r"\(C, A\) is not observable"),
        (lambda: observer_gain(A2, np.ones((1, 3)), [-1.0, -2.0]), r"C must have 2 columns"),
        (
            lambda: observer_gain_kappa(A2, B2, C2, [[2.0, 2.0]], 0.0),
            r"kappa must be a finite number > 0",
        ),
        (
            lambda: observer_gain_kappa(A2, B2, C2, [[2.0, 2.0]], np.nan),
            r"kappa must be a finite number > 0",
        ),
        (lambda: observer_gain_kappa(A2, B2, C2, [[2.0, 2.0, 1.0]], 2.0), r"Kx must have shape"),
        (lambda: observer_gain_kappa(A2, B2, C2, [[-2.0, 2.0]], 2.0), r"A - B Kx .* Hurwitz"),
        (lambda: lyap(A2, np.eye(3)), r"Q must have shape \(2, 2\)"),
        (lambda: lyap(-np.eye(2), [[1.0, 2.0], [0.0, 1.0]]), r"Q must be symmetric"),
        (lambda: lyap(A2, np.eye(2)), r"λi \+ λj = 0"),
    ],
)
def test_bad_input_messages(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_lqr_and_lqe_refuse_gains_that_do_not_stabilise():
    """Where no stabilising solution exists, SciPy still returns one: Q = 0 on the undamped
    oscillator gives K = 0 (eigenvalues ±j), QN = 0 on the double integrator L = 0. The
    closed-loop eigenvalues are checked, as the docstrings say; a weight that sees the modes
    gives a stable loop again (python-control agrees)."""
    osc = np.array([[0.0, 1.0], [-1.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(ValueError, match=r"lqr: the gain does not stabilise A - B K"):
        lqr(osc, b, np.zeros((2, 2)), [[1.0]])
    K, _, E = lqr(osc, b, np.diag([1.0, 0.0]), [[1.0]])  # (Q, A) detectable through x1
    assert np.max(E.real) < 0
    np.testing.assert_allclose(K, control.lqr(osc, b, np.diag([1.0, 0.0]), [[1.0]])[0])
    dbl = np.array([[0.0, 1.0], [0.0, 0.0]])
    c = np.array([[1.0, 0.0]])
    with pytest.raises(ValueError, match=r"lqe: the gain does not stabilise A - L C"):
        lqe(dbl, np.eye(2), c, np.zeros((2, 2)), [[1.0]])
    L, _, E = lqe(dbl, np.eye(2), c, np.eye(2), [[1.0]])
    assert np.max(E.real) < 0
