"""Ultimate bounds (2.40)–(2.51) and the Theorem 4.3.1 quantity c (4.32), against hand values."""

import math

import numpy as np
import pytest

from jaxmrac.design import theorem_431_c, ultimate_bounds

# A scalar case worked by hand:
#   P = 2, B = 1, Q0 = 0.5, sigma = 0.1, gamma_w = 10, mu = 4, s = 2, zeta_bar = 1, W_bar = 3,
#   eps_bar = 0.2, c1 = 1, c2 = 2, c3 = 0.5, c4 = 1, b_d = 0.3
#   c = 0.5, d1 = 0.2 * 2 = 0.4, d2 = 2^2 * 1 * 3 / 4 = 3, d3 = 0.3
#   e^2 = 0.1 * 9 + 0.16 / 0.5 + 9 / 0.4 + 0.09 / 0.5 = 0.9 + 0.32 + 22.5 + 0.18 = 23.9
#   vartheta = min(2, 1/10, 1) = 0.1
KW = dict(
    sigma=0.1,
    gamma_w=10.0,
    mu=4.0,
    s=2,
    zeta_bar=1.0,
    W_bar=3.0,
    eps_bar=0.2,
    c1=1.0,
    c2=2.0,
    c3=0.5,
    c4=1.0,
    b_d=0.3,
)


def test_ultimate_bounds_scalar_hand_computation():
    ub = ultimate_bounds([[2.0]], [[1.0]], [[0.5]], **KW)
    e = math.sqrt(23.9)
    assert ub.c == pytest.approx(0.5, rel=1e-14)
    assert ub.d1 == pytest.approx(0.4, rel=1e-14)
    assert ub.d2 == pytest.approx(3.0, rel=1e-14)
    assert ub.d3 == pytest.approx(0.3, rel=1e-14)
    assert ub.e == pytest.approx(e, rel=1e-14)
    psi1 = 0.8 + e / math.sqrt(0.5)
    psi2 = 15.0 + e / math.sqrt(0.1)
    psi3 = 0.6 + e / math.sqrt(0.5)
    assert (ub.Psi1, ub.Psi2, ub.Psi3) == pytest.approx((psi1, psi2, psi3), rel=1e-14)
    num = 2.0 * psi1**2 + psi2**2 / 10.0 + 2.0 * psi3**2
    assert ub.vartheta == pytest.approx(0.1, rel=1e-14)
    assert ub.r_eta == pytest.approx(math.sqrt(num / 0.1), rel=1e-14)
    assert ub.r == pytest.approx(math.sqrt(num / 2.0), rel=1e-14)


def test_ultimate_bounds_make_vdot_bound_vanish_on_boundary():
    # (2.45): each completed square equals e^2 exactly at its Psi when the others vanish
    ub = ultimate_bounds([[2.0]], [[1.0]], [[0.5]], **KW)
    assert ub.c * (ub.Psi1 - ub.d1 / ub.c) ** 2 == pytest.approx(ub.e**2, rel=1e-12)
    assert KW["sigma"] * (ub.Psi2 - ub.d2 / (2 * KW["sigma"])) ** 2 == pytest.approx(
        ub.e**2, rel=1e-12
    )
    assert KW["c3"] * (ub.Psi3 - ub.d3 / KW["c3"]) ** 2 == pytest.approx(ub.e**2, rel=1e-12)


def test_ultimate_bounds_matrix_norms():
    # d1 uses the spectral norm of P B; c the smallest eigenvalue of Q0; r uses lambda_min(P)
    P = np.diag([4.0, 1.0])
    B = np.array([[1.0], [1.0]])
    Q0 = np.diag([3.0, 0.25])
    ub = ultimate_bounds(P, B, Q0, **KW)
    assert ub.c == pytest.approx(0.25)
    assert ub.d1 == pytest.approx(0.2 * math.sqrt(16.0 + 1.0))
    num = 4.0 * ub.Psi1**2 + ub.Psi2**2 / 10.0 + 2.0 * ub.Psi3**2
    assert ub.r == pytest.approx(math.sqrt(num / 1.0))
    assert ub.vartheta == pytest.approx(0.1)


def test_ultimate_bounds_grow_as_mu_shrinks():
    # d2 ~ 1/mu (2.42): a smaller mu gives a larger weight bound Psi2
    big = ultimate_bounds([[2.0]], [[1.0]], [[0.5]], **{**KW, "mu": 1.0})
    small = ultimate_bounds([[2.0]], [[1.0]], [[0.5]], **KW)
    assert big.d2 == pytest.approx(4 * small.d2)
    assert big.Psi2 > small.Psi2


@pytest.mark.parametrize(
    "override, match",
    [
        ({"sigma": 0.0}, r"sigma must be a finite number > 0"),
        ({"gamma_w": -1.0}, r"gamma_w must be a finite number > 0"),
        ({"mu": np.nan}, r"mu must be a finite number > 0"),
        ({"W_bar": -1.0}, r"W_bar must be a finite number >= 0"),
        ({"c3": 0.0}, r"c3 must be a finite number > 0"),
        ({"b_d": np.inf}, r"b_d must be a finite number >= 0"),
        ({"s": 2.5}, r"s must be a positive int"),
        ({"W_bar": 1e200}, r"the bounds overflow float64"),  # (an OverflowError before)
    ],
)
def test_ultimate_bounds_bad_scalars(override, match):
    with pytest.raises(ValueError, match=match):
        ultimate_bounds([[2.0]], [[1.0]], [[0.5]], **{**KW, **override})


def test_ultimate_bounds_bad_matrices():
    with pytest.raises(ValueError, match=r"P must be symmetric positive definite"):
        ultimate_bounds([[-2.0]], [[1.0]], [[0.5]], **KW)
    with pytest.raises(ValueError, match=r"B must have 1 rows"):
        ultimate_bounds([[2.0]], [[1.0], [1.0]], [[0.5]], **KW)
    with pytest.raises(ValueError, match=r"Q0 must have shape \(1, 1\)"):
        ultimate_bounds([[2.0]], [[1.0]], np.eye(2), **KW)


# --------------------------------------------------------------------------------------------
# theorem_431_c
# --------------------------------------------------------------------------------------------


def test_c_closed_form_q0_identity():
    # Q0 = I, N = [a; b], Lambda = lambda_bar I: c = 1 - mu (lambda_bar - 1) (a^2 + b^2)
    N = np.array([[0.3], [0.4]])
    c = theorem_431_c(np.eye(2), N, 1.5, 3.0)
    assert c == pytest.approx(1.0 - 3.0 * 0.5 * 0.25, rel=1e-14)
    assert theorem_431_c(np.eye(2), N, 1.5, 3.0, tight=True) == pytest.approx(c, rel=1e-14)


def test_c_reduces_to_lambda_min_q0_for_unit_lambda():
    # Remark 4.3.2: Lambda = I gives (2.40)
    Q0 = np.diag([2.0, 0.7, 5.0])
    N = np.random.default_rng(0).standard_normal((3, 2))
    assert theorem_431_c(Q0, N, np.eye(2), 10.0) == pytest.approx(0.7, rel=1e-14)
    assert theorem_431_c(Q0, N, 1.0, 10.0, tight=True) == pytest.approx(0.7, rel=1e-12)


def test_c_theorem_form_versus_tight_form():
    # Q0 = diag(1, 3), N = e2: N (I - Lambda) N^T = diag(0, 1 - lambda)
    Q0 = np.diag([1.0, 3.0])
    N = np.array([[0.0], [1.0]])
    # lambda = 2: theorem c = 1 - |1 - 2| = 0; exact coefficient lambda_min(diag(1, 2)) = 1
    assert theorem_431_c(Q0, N, 2.0, 1.0) == pytest.approx(0.0, abs=1e-15)
    assert theorem_431_c(Q0, N, 2.0, 1.0, tight=True) == pytest.approx(1.0, rel=1e-14)
    # lambda = 0.5 < 1 helps the exact coefficient but the theorem's norm bound penalises it
    assert theorem_431_c(Q0, N, 0.5, 1.0) == pytest.approx(0.5, rel=1e-14)
    assert theorem_431_c(Q0, N, 0.5, 1.0, tight=True) == pytest.approx(1.0, rel=1e-14)


def test_c_lambda_forms_agree_and_worst_case_is_upper_bound():
    rng = np.random.default_rng(1)
    N = rng.standard_normal((4, 3))
    Q0 = np.eye(4)
    lam = np.array([1.2, 0.6, 1.2])
    c_vec = theorem_431_c(Q0, N, lam, 0.2)
    assert theorem_431_c(Q0, N, np.diag(lam), 0.2) == c_vec
    # Loewner monotonicity: the exact coefficient is smallest at Lambda = lambda_bar I
    worst = theorem_431_c(Q0, N, 1.2, 0.2, tight=True)
    for _ in range(5):
        sample = rng.uniform(0.6, 1.2, size=3)
        assert theorem_431_c(Q0, N, sample, 0.2, tight=True) >= worst - 1e-14


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.eye(2), np.ones((3, 1)), 1.5, 1.0), r"N must have 2 rows"),
        ((np.eye(2), np.ones((2, 2)), [[1.0, 0.1], [0.0, 1.0]], 1.0), r"Lambda must be diagonal"),
        ((np.eye(2), np.ones((2, 2)), [1.0, 1.0, 1.0], 1.0), r"Lambda must be a scalar"),
        ((np.eye(2), np.ones((2, 2)), np.eye(3), 1.0), r"Lambda must have shape \(2, 2\)"),
        ((np.eye(2), np.ones((2, 1)), -1.0, 1.0), r"Lambda entries must be a finite number > 0"),
        ((np.eye(2), np.ones((2, 1)), 1.5, 0.0), r"mu must be a finite number > 0"),
        ((-np.eye(2), np.ones((2, 1)), 1.5, 1.0), r"Q0 must be symmetric positive definite"),
        ((np.eye(2), 1e200 * np.eye(2), 1.5, 3.0), r"c is not finite"),  # (NaN before)
    ],
)
def test_c_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        theorem_431_c(*args)
    if "finite" in match:
        with pytest.raises(ValueError, match=match):
            theorem_431_c(*args, tight=True)
