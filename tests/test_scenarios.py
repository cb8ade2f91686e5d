"""The scenarios' designs and arguments (thesis §2.4–2.5, §4.4): the nominal design numbers
against SciPy and the thesis, and every argument's bad input."""

import helpers
import numpy as np
import pytest
import scipy.linalg

import jaxmrac as jm
from jaxmrac.plants.spacecraft import DELTA_CH2, INERTIA, Spacecraft
from jaxmrac.scenarios import spacecraft, spacecraft_design


def test_nominal_design_numbers():
    """Kr = −(C A_m⁻¹ B)⁻¹ gives zero steady-state error; the printed −(C A_m B)⁻¹ does not."""
    for chapter in (2, 4):
        d = spacecraft_design(chapter)
        A, B, C, Kx, Kr, Am = (d[k] for k in ("A", "B", "C", "Kx", "Kr", "Am"))
        np.testing.assert_allclose(Kr, np.sqrt(1000.0) * np.eye(3), atol=1e-9)
        np.testing.assert_allclose(-C @ np.linalg.solve(Am, B) @ Kr, np.eye(3), atol=1e-12)
        dc_printed = -C @ np.linalg.solve(Am, B) @ d["Kr_printed"]
        assert np.all(np.diag(dc_printed) < 0)  # steers the wrong way
        # LQR / Kalman residuals (independent of jaxmrac.design)
        S = scipy.linalg.solve_continuous_are(A, B, np.eye(6), 1e-3 * np.eye(3))
        np.testing.assert_allclose(Kx, 1e3 * B.T @ S, rtol=1e-9, atol=1e-9)
        assert np.all(np.linalg.eigvals(A - d["L"] @ C).real < 0)
    np.testing.assert_allclose(spacecraft_design(2)["Kr_printed"], -2 * np.array(INERTIA))


def test_mu_bar_and_output_map():
    """μ̄(M = I) = 14168 for Ch. 2 (thesis 14160); Ch. 4 M₀ = −I₃, μ̄(M₀) = 5.24 (thesis
    −0.9659 I₃ and 5.42 — documented as not reproducing)."""
    d = spacecraft_design(2)
    mb = jm.design.mu_bar(d["Ae"], d["B"], d["C"], np.eye(6))
    assert abs(mb - 14160) / 14160 < 1e-3
    d = spacecraft_design(4)
    M0 = jm.design.optimal_output_map(d["C"], d["B"], d["Ae"], np.eye(6))
    np.testing.assert_allclose(M0, -np.eye(3), atol=1e-6)
    mb4 = jm.design.mu_bar(d["Ae"], d["B"], M0 @ d["C"], np.eye(6))
    # the per-axis KYP value of tests/test_design_thesis_numbers.py (5.24278; thesis 5.42)
    assert mb4 == pytest.approx(5.2428, abs=5e-4)
    sys4 = helpers.spacecraft(4)
    np.testing.assert_allclose(np.asarray(sys4.parameters()["M"]), M0)


@pytest.mark.parametrize("lam", [(1.0, 0.0, 1.0), (1.2, -0.6, 1.2), (np.nan, 1.0, 1.0)])
def test_lambda_must_be_positive(lam):
    with pytest.raises(ValueError, match="Lambda entries must be a finite number > 0"):
        spacecraft(4, Lambda=lam)
    with pytest.raises(ValueError, match="Lambda entries must be a finite number > 0"):
        Spacecraft(Lambda=lam)


def test_lambda_shape_and_diagonal():
    with pytest.raises(ValueError, match=r"Lambda must have shape \(3,\)"):
        spacecraft(4, Lambda=(1.0, 1.0))
    with pytest.raises(ValueError, match="Lambda must be diagonal"):
        Spacecraft(Lambda=np.ones((3, 3)))
    np.testing.assert_array_equal(
        np.asarray(Spacecraft(Lambda=np.diag([1.2, 0.6, 1.2])).Lambda), [1.2, 0.6, 1.2]
    )


def test_negative_psd():
    with pytest.raises(ValueError, match="noise PSD must be a finite number >= 0"):
        spacecraft(3, noise=-2e-4)
    with pytest.raises(ValueError, match="noise PSD must be a finite number >= 0"):
        spacecraft(4, noise=(2e-4, -1e-4, 2e-4))
    with pytest.raises(ValueError, match="psd must be a finite number >= 0"):
        jm.sim.BandLimitedWhiteNoise(-1.0)


@pytest.mark.parametrize("tau", [0.0, -0.3])
def test_tau_must_be_positive(tau):
    with pytest.raises(ValueError, match="tau must be a finite number > 0"):
        spacecraft(3, tau=tau)


def test_other_bad_input():
    with pytest.raises(ValueError, match="mass matrix"):
        Spacecraft(delta=10 * np.array(DELTA_CH2))
    with pytest.raises(ValueError, match="mu=.* must be < mu_bar"):
        spacecraft(4, mu=6.0)
    with pytest.raises(ValueError, match="gamma_W2 is a gain of the Chapter 4 law"):
        spacecraft(2, gamma_W2=5.0)
    with pytest.raises(ValueError, match="chapter must be one of"):
        spacecraft(5)
    with pytest.raises(ValueError, match="delay=0.012 must be a positive whole number"):
        spacecraft(2, delay=0.012)
    with pytest.raises(ValueError, match="gamma_d must be a finite number >= 0"):
        spacecraft(4, gamma_d=-1.0)
    with pytest.raises(ValueError, match="weight_rule must be one of"):
        spacecraft(2, weight_rule="rk4")


def test_spacecraft_default_error_bound_flags_a_tumble():
    """The nominal controller of Fig. 13 on the nonlinear rigid spacecraft loses the command:
    its state stays bounded (|q| <= 1), so only the scenario's default error bound (0.5 on a
    quaternion component, 60 degrees of rotation) flags it; with inf it runs to the end, and
    the adaptive loop of Fig. 14 stays well inside the bound."""
    T = 150.0
    lost = jm.simulate(spacecraft(2, rigid=True, adaptive=False), T, save=False).metrics
    assert int(lost.status) == jm.sim.Status.error_bound
    assert 60.0 < float(lost.t_diverged) < T
    free = spacecraft(2, rigid=True, adaptive=False, error_bound=np.inf)
    res = jm.simulate(free, T, save=False).metrics
    assert int(res.status) == jm.sim.Status.ok and float(res.max_abs_error) > 1.0
    held = jm.simulate(spacecraft(2, rigid=True), T, save=False).metrics
    assert int(held.status) == jm.sim.Status.ok and float(held.max_abs_error) < 0.1
