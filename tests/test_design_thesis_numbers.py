"""The thesis' printed design numbers (§2.4, §2.5, §4.4), computed with the public functions.

Reproduced (asserted against the printed value, μ̄ within 0.5 %):
  wing rock §2.4: K_x, K_r, ω_n, ζ, L(κ = 8), L(κ = 10), μ̄(κ = 8) = 87.59;
  spacecraft §2.5: μ̄ = 14160 for M = I_3.
Not reproduced (asserted against an independent closed-form / per-axis computation; the thesis'
number and the discrepancy are recorded next to each test):
  §2.4 prints L = [20.9762, 200] under κ = 8 — that is the κ = 10 gain;
  §4.4 M_0 = -0.9659 I_3, μ̄ = 5.42, c = 0.6991.
"""

import numpy as np
import pytest
import scipy.linalg
from helpers import mu_bar_kyp

from jaxmrac.design import (
    lqe,
    lqr,
    lyap,
    mu_bar,
    observer_gain_kappa,
    optimal_output_map,
    solve_pdre,
    theorem_431_c,
)

# ---- wing rock §2.4: x = (phi, phi_dot), x1' = x2, x2' = u, y = phi ------------------------
A_WR = np.array([[0.0, 1.0], [0.0, 0.0]])
B_WR = np.array([[0.0], [1.0]])
C_WR = np.array([[1.0, 0.0]])

# ---- spacecraft §2.5 / §4.4: z1 = q, z2 = 2 q_dot, linearised at q0 = 1 ---------------------
J = np.array([[350.0, 3.0, 4.0], [3.0, 270.0, 10.0], [4.0, 10.0, 190.0]])
Z3, I3 = np.zeros((3, 3)), np.eye(3)
A_SC = np.block([[Z3, 0.5 * I3], [Z3, Z3]])  # z1' = z2 / 2 (2.79)
B_SC25 = np.vstack([Z3, np.linalg.inv(J)])  # z2' = J^-1 u (2.80) at Q_bar = I
B_SC44 = np.vstack([Z3, I3])  # z2' = u1 after model inversion (4.51)
C_SC = np.hstack([I3, Z3])  # (2.86), (4.54)
GAMMA = np.vstack([Z3, I3])  # process noise enters z2' (2.87)


def _rel(a, b):
    return abs(a - b) / abs(b)


# =============================================================================================
# wing rock §2.4
# =============================================================================================


@pytest.fixture(scope="module")
def wing_rock():
    Kx, _, _ = lqr(A_WR, B_WR, np.diag([20.0, 2.0]), 5.0)
    Am = A_WR - B_WR @ Kx
    return Kx, Am


def test_wing_rock_kx(wing_rock):
    Kx, _ = wing_rock
    np.testing.assert_allclose(Kx, [[2.0000, 2.0976]], atol=5e-5)  # thesis: [2.0000, 2.0976]


def test_wing_rock_kr(wing_rock):
    Kx, Am = wing_rock
    Kr = -np.linalg.inv(C_WR @ np.linalg.solve(Am, B_WR))  # zero steady-state error
    assert Kr[0, 0] == pytest.approx(2.0, rel=1e-9)  # thesis: K_r = 2


def test_wing_rock_reference_model(wing_rock):
    _, Am = wing_rock
    lam = np.linalg.eigvals(Am)[0]
    wn, zeta = abs(lam), -lam.real / abs(lam)
    assert wn == pytest.approx(1.41, abs=5e-3)  # thesis: 1.41 rad/s
    assert zeta == pytest.approx(0.74, abs=5e-3)  # thesis: 0.74


def test_wing_rock_observer_gains(wing_rock):
    Kx, _ = wing_rock
    L8 = observer_gain_kappa(A_WR, B_WR, C_WR, Kx, 8.0)
    L10 = observer_gain_kappa(A_WR, B_WR, C_WR, Kx, 10.0)
    np.testing.assert_allclose(L8.ravel(), [16.78, 128.0], atol=5e-3)
    np.testing.assert_allclose(L10.ravel(), [20.9762, 200.0], atol=5e-5)
    # The thesis prints L = [20.9762, 200.0000] under "κ = 8": that is the κ = 10 gain. Its
    # μ̄ = 87.59 belongs to κ = 8 (next test); with the printed gain μ̄ would be 136.95.
    Ae_printed = A_WR - np.array([[20.9762], [200.0]]) @ C_WR
    mb_printed = mu_bar(Ae_printed, B_WR, C_WR, np.eye(2))
    assert mb_printed == pytest.approx(136.95, rel=1e-3)
    assert _rel(mb_printed, mu_bar_kyp(Ae_printed, B_WR, C_WR, np.eye(2))) < 1e-6


def test_wing_rock_mu_bar_kappa_8(wing_rock):
    Kx, _ = wing_rock
    Ae = A_WR - observer_gain_kappa(A_WR, B_WR, C_WR, Kx, 8.0) @ C_WR
    mb = mu_bar(Ae, B_WR, C_WR, np.eye(2))  # M = 1, Q0 = I2
    assert _rel(mb, 87.59) < 5e-3  # thesis: 87.59 (we get 87.568, -0.03 %)
    assert _rel(mb, mu_bar_kyp(Ae, B_WR, C_WR, np.eye(2))) < 1e-6
    solve_pdre(Ae, B_WR, C_WR, np.eye(2), 70.0)  # the thesis' μ = 70 < μ̄ is admissible


# =============================================================================================
# spacecraft §2.5 (B = [0; J^-1], M = I3)
# =============================================================================================


def _spacecraft(B):
    Kx, _, _ = lqr(A_SC, B, np.eye(6), 1e-3 * I3)
    L, _, _ = lqe(A_SC, GAMMA, C_SC, I3, 1e-3 * I3)
    return Kx, A_SC - L @ C_SC


def test_spacecraft_25_mu_bar():
    _, Ae = _spacecraft(B_SC25)
    mb = mu_bar(Ae, B_SC25, C_SC, np.eye(6))
    assert _rel(mb, 14160.0) < 5e-3  # thesis: 14160 (we get 14168, +0.06 %)
    assert _rel(mb, mu_bar_kyp(Ae, B_SC25, C_SC, np.eye(6))) < 1e-6


def test_spacecraft_kalman_gain_closed_form():
    # the Kalman filter is the same in §2.5 and §4.4 and decouples per axis into
    # z1' = z2/2, z2' = w, y = z1 + v with q = 1, r = 1e-3: L = [(q/r)^(1/4), (q/r)^(1/2)]
    L, _, _ = lqe(A_SC, GAMMA, C_SC, I3, 1e-3 * I3)
    np.testing.assert_allclose(L[:3], 1e3**0.25 * I3, atol=1e-9)
    np.testing.assert_allclose(L[3:], 1e3**0.5 * I3, atol=1e-9)


# =============================================================================================
# spacecraft §4.4 (B = [0; I3]): M0, μ̄, c — do NOT reproduce as printed
# =============================================================================================
#
# §4.4 decouples into three identical 2-state problems (A = [[0, 1/2], [0, 0]], B = [0; 1],
# C = [1, 0], same Kalman gain per axis). Per axis, with Ae = [[-l1, 1/2], [-l2, 0]] and
# P0 = [[p, q], [q, r]], the (2, 2) entry of Ae^T P0 + P0 Ae + I = 0 reads q + 1 = 0, so
# M0 = C P0 B = q = -1 *whatever the observer gain*: M0 = -I3 exactly (the thesis prints
# -0.9659 I3, which no choice of L, Kalman weights or the "Q_w = I6" reading can produce with
# Q0 = I6; any M0 = -β/(2α) Q0[2,2] for z1' = α z2, z2' = β u1 — α, β or Q0 would have to change).
# With M0 = -I3: μ̄ = 5.2428 (thesis 5.42, -3.3 %); with the printed M = -0.9659 I3 it is
# 5.3026 (still -2.2 %). The thesis' c = 0.6991 (μ = 3, λ̄ = 1.5) is not reproduced either:
# we get c = 1 - μ(λ̄ - 1)‖N‖² = 0.5842. (Observation only: with the printed M = -0.9659 and
# D = I - Λ⁻¹ of (4.4) in place of I - Λ, 1 - μ(1 - 1/λ̄)‖N‖² = 0.7002, 0.16 % from 0.6991 —
# a plausible but unverifiable explanation; we implement (4.32) as Theorem 4.3.1 states it.)

A_AX = np.array([[0.0, 0.5], [0.0, 0.0]])
B_AX = np.array([[0.0], [1.0]])
C_AX = np.array([[1.0, 0.0]])
L_AX = np.array([[1e3**0.25], [1e3**0.5]])  # closed-form Kalman gain per axis (test above)
AE_AX = A_AX - L_AX @ C_AX


@pytest.fixture(scope="module")
def spacecraft_44():
    _, Ae = _spacecraft(B_SC44)
    M0 = optimal_output_map(C_SC, B_SC44, Ae, np.eye(6))
    return Ae, M0


def test_spacecraft_44_m0(spacecraft_44):
    _, M0 = spacecraft_44
    np.testing.assert_allclose(M0, -I3, atol=1e-9)  # closed form above; thesis: -0.9659 I3
    # per-axis Lyapunov solve, independent of optimal_output_map
    P0 = scipy.linalg.solve_continuous_lyapunov(AE_AX.T, -np.eye(2))
    assert P0[0, 1] == pytest.approx(-1.0, abs=1e-12)


def test_spacecraft_44_mu_bar(spacecraft_44):
    Ae, M0 = spacecraft_44
    mb = mu_bar(Ae, B_SC44, M0 @ C_SC, np.eye(6))
    # the 6-state μ̄ equals the per-axis 2-state μ̄ (block-diagonal problem), computed
    # independently from the KYP frequency condition
    ref = mu_bar_kyp(AE_AX, B_AX, -C_AX, np.eye(2))
    assert _rel(mb, ref) < 1e-6
    assert mb == pytest.approx(5.2428, abs=5e-4)  # thesis prints 5.42 (-3.3 %, see above)
    mb_printed_m = mu_bar(Ae, B_SC44, -0.9659 * C_SC, np.eye(6))
    assert mb_printed_m == pytest.approx(5.3026, abs=5e-4)  # M = -0.9659 I3: still not 5.42
    assert _rel(mb_printed_m, mu_bar_kyp(AE_AX, B_AX, -0.9659 * C_AX, np.eye(2))) < 1e-6


def test_spacecraft_44_c(spacecraft_44):
    Ae, M0 = spacecraft_44
    mu, lam_bar = 3.0, 1.5
    Ce = M0 @ C_SC
    P = solve_pdre(Ae, B_SC44, Ce, np.eye(6), mu)
    N = Ce.T - P @ B_SC44
    c = theorem_431_c(np.eye(6), N, lam_bar, mu)
    # independent: per-axis 2-state PDRE via SciPy's CARE with R = -1/μ; Q0 = I so
    # c = 1 - μ (λ̄ - 1) ‖N_axis‖²
    P_ax = scipy.linalg.solve_continuous_are(AE_AX, B_AX, np.eye(2), -np.eye(1) / mu, s=C_AX.T)
    N_ax = -C_AX.T - P_ax @ B_AX
    c_ref = 1.0 - mu * (lam_bar - 1.0) * (N_ax.T @ N_ax).item()
    assert c == pytest.approx(c_ref, rel=1e-9)
    assert c == pytest.approx(0.5842, abs=5e-4)  # thesis prints 0.6991 (see above)
    assert c > 0  # Theorem 4.3.1's condition holds, as the thesis concludes
    assert theorem_431_c(np.eye(6), N, lam_bar, mu, tight=True) == pytest.approx(c, rel=1e-12)


def test_spacecraft_44_lyapunov_m0_structure_is_independent_of_observer():
    # the closed-form claim behind M0 = -I3: any Hurwitz per-axis observer gives q = -1
    for l1, l2 in [(1.0, 1.0), (5.0, 31.6), (20.0, 3.0)]:
        Ae = A_AX - np.array([[l1], [l2]]) @ C_AX
        assert lyap(Ae.T, np.eye(2))[0, 1] == pytest.approx(-1.0, abs=1e-12)


# =============================================================================================
# Figure 6
# =============================================================================================


def test_fig06_curve_matches_direct_computation(wing_rock):
    from jaxmrac.figures.fig06 import mu_bar_vs_kappa

    Kx, _ = wing_rock
    kappas = np.array([2.0, 8.0, 10.0])
    curve = mu_bar_vs_kappa(kappas)
    assert curve.shape == (3,) and curve.dtype == np.float64
    for k, mb in zip(kappas, curve):
        Ae = A_WR - observer_gain_kappa(A_WR, B_WR, C_WR, Kx, k) @ C_WR
        assert _rel(mb, mu_bar_kyp(Ae, B_WR, C_WR, np.eye(2))) < 1e-6
    assert _rel(curve[1], 87.59) < 5e-3
    # a heavier Q0 shrinks the admissible mu (Phi grows with Q0)
    assert mu_bar_vs_kappa([8.0], Q0=2 * np.eye(2))[0] < curve[1]


def test_fig06_reproduce_writes_png_and_claims(tmp_path):
    from jaxmrac.figures.fig06 import reproduce

    report = reproduce(tmp_path / "figs")
    (path,) = report.paths
    assert path.name == "fig06_mu_bar_vs_kappa.png"
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    claims = {c.name: c for c in report.claims}
    mb = claims["mu_bar at kappa = 8 (Q0 = I2, M = 1)"]
    assert mb.reproduces and _rel(mb.value, 87.59) < 5e-3
    assert not claims["observer gain printed for kappa = 8"].reproduces
    assert report.figure == "6" and len(report.lines()) == 1 + len(report.claims)
