"""The flexible-UAV design (thesis §5.3–5.5) against python-control and the printed numbers,
the PI loop's zero steady-state error, and the adaptive element's sizes."""

import control
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import mu_bar_kyp

import jaxmrac as jm
from jaxmrac.figures import uav_figs as F
from jaxmrac.scenarios import _flexible_uav as S
from jaxmrac.scenarios import flexible_uav, flexible_uav_design


@pytest.mark.parametrize("measurement", ["alpha", "q"])
def test_lqr_and_kalman_gains_against_python_control(measurement):
    d = flexible_uav_design(measurement=measurement)
    K, _, _ = control.lqr(d["A"], d["B"], np.diag(S.QBAR), np.diag(S.R_LQR))
    np.testing.assert_allclose(d["K_lqr"], K, rtol=1e-8, atol=1e-9)
    L, _, _ = control.lqe(d["A"], d["B"], d["C"], np.eye(3), np.diag(S.RV))
    np.testing.assert_allclose(d["L_kalman"], L, rtol=1e-7, atol=1e-9)


def test_gains_against_the_printed_5_10_and_5_14():
    d = flexible_uav_design(measurement="alpha")
    K = np.array(S.K_PRINTED)
    err = np.abs(d["K_lqr"] - K)
    # rows 1 and 3 within 0.34 (3 %); the worst entry, K(2, 1), is B's print rounding
    assert np.delete(err, 1, axis=0).max() < 0.35
    assert err.max() == pytest.approx(err[1, 0]) and 2.5 < err[1, 0] < 2.8
    lo, hi = F.k_rounding_spread((1, 0))
    assert lo <= K[1, 0] <= hi
    # u_n = -K x is stable, the printed (5.11) u_n = +K x is not
    assert np.linalg.eigvals(d["A"] - d["B"] @ K).real.max() < 0
    assert np.linalg.eigvals(d["A"] + d["B"] @ K).real.max() > 0.5
    # L: the Kalman gain of W = B*B*^T for the alpha measurement, not for q
    assert np.abs(d["L_kalman"] - np.array(S.L_PRINTED)).max() < 0.02
    dq = flexible_uav_design(measurement="q")
    assert np.abs(dq["L_kalman"] - np.array(S.L_PRINTED)).max() > 0.1
    # the printed L cannot be a Kalman gain for q: L Rv = P Cs^T needs P symmetric
    L = np.array(S.L_PRINTED)
    assert L[0, 1] == L[1, 0]  # symmetric for alpha (state 2) ...
    assert abs(L[0, 1] - L[2, 0]) > 1e-3  # ... not for q (state 3)


def test_M_is_the_normalised_M0_and_mu_is_below_mu_bar():
    d = flexible_uav_design(measurement="alpha")
    M0n = d["M0"] / np.linalg.norm(d["M0"])
    assert np.abs(M0n - np.array(S.M_PRINTED)).max() < 0.07
    assert np.linalg.norm(np.array(S.M_PRINTED)) == pytest.approx(1.0, abs=1e-3)
    assert 35.0 < d["mu_bar"]
    # mu_bar (601.1 for the printed M, Q0 = I) against the KYP frequency condition
    assert d["mu_bar"] == pytest.approx(mu_bar_kyp(d["Ae"], d["B"], d["M"] @ d["C"], np.eye(6)),
                                        rel=1e-6)  # fmt: skip
    # mu_bar is invariant to scaling Q0 and M together; for the printed M, Q0 = c I gives a
    # larger mu_bar for smaller c: Q0 = I gives ~600, Q0 = I / ||M0|| ~119 (thesis 98.3)
    mb = jm.design.mu_bar(d["Ae"], d["B"], d["M"] @ d["C"], np.eye(6) / np.linalg.norm(d["M0"]))
    assert 100 < mb < 130 < d["mu_bar"]
    Q0 = np.eye(6) / np.linalg.norm(d["M0"])
    assert mb == pytest.approx(mu_bar_kyp(d["Ae"], d["B"], d["M"] @ d["C"], Q0), rel=1e-6)


def test_mu_bar_98_3_needs_an_unprinted_Q0_and_c_of_4_32_fails_for_the_identity():
    """What docs/flexible_uav.md claims of mu_bar and of c of (4.32) (Lambda_bar = 1.5, mu = 35):
    Q0 = I gives a mu_bar far above the printed 98.3 and c < 0 (Theorem 4.3.1's condition
    fails); the q I that reproduces 98.3 is found by bisection and is near 48; c grows with
    Q0 (I, I/||M0||_F, that q I) and none of the three is the printed 28.3."""
    d = flexible_uav_design()
    assert d["mu_bar"] > 5 * 98.3
    q98 = F.q0_for_mu_bar(d)
    assert 40.0 < q98 < 56.0
    assert jm.design.mu_bar(d["Ae"], d["B"], d["M"] @ d["C"], q98 * np.eye(6)) == pytest.approx(
        98.3, abs=0.01
    )  # the thesis' number, at the Q0 found
    q_s = 1.0 / np.linalg.norm(d["M0"])
    c = [F._c_432(d, q * np.eye(6)) for q in (1.0, q_s, q98)]
    assert c[0] < 0 < c[1] < c[2] and 1.0 < q_s < q98
    assert all(abs(ci - 28.3) > 1.0 for ci in c)


def test_pi_loop_has_zero_steady_state_error_whatever_lambda():
    """The integrator (5.8) drives h to h_c also with a wrong control effectiveness: the
    closed-loop DC gain from h_c to h is exactly 1, and a simulated step settles on it."""
    for lam in [(1.0, 1.0, 1.0), (1.5, 0.8, 1.3)]:
        for model in ("4-state", "9-state"):
            s = flexible_uav(model, adaptive=False, Lambda=lam)
            M = F.nominal_loop_matrix(s)
            assert np.linalg.eigvals(M).real.max() < 0
            n = s.plant.n_state
            Br = np.zeros(M.shape[0])
            Br[n] = 1.0  # x_int' = h_c - h
            Br[n + 1 :] += np.asarray(s.observer.Br)[:, 0]  # and the observer's B*_r h_c
            Cf = F.plant_matrices(s.plant)[2][2]
            dc = -np.concatenate([Cf, np.zeros(M.shape[0] - n)]) @ np.linalg.solve(M, Br)
            assert dc == pytest.approx(1.0, abs=1e-9)
    res = jm.simulate(flexible_uav("4-state", adaptive=False, Lambda=(1.5, 0.8, 1.3), h_c=2.0),
                      300.0, save_every=100)  # fmt: skip
    assert float(res.y_r[-1, 0]) == pytest.approx(2.0, abs=2e-3)
    assert int(res.metrics.status) == 0


def test_adaptive_element_sizes_and_the_delay_line_of_the_measured_outputs():
    s = flexible_uav()
    a = s.adaptive
    dl = a.delay_line
    assert (dl.n_y, dl.n_u, dl.n_y_taps, dl.n_u_taps, dl.delay_samples) == (4, 3, 44, 41, 1)
    assert a.n_basis(0) == 4 * 44 + 3 * 41 + 1 == 300
    assert sum(int(np.prod(w.shape)) for w in a.init_weights()) == 900
    s4 = flexible_uav(chapter=4)
    assert s4.adaptive.n_basis(0) == 4 * 44 + 3 * 43 + 1 == 306
    assert s4.adaptive.n_basis(1) == 6  # W2: sigmoids of x_hat, no bias (4.9)
    names = set(s4.parameters())
    assert {"gamma_W1", "gamma_W2", "coupling", "mode_gains", "Lambda"} <= names
    # the delay line stores what the observer measures, [u/U0, alpha, h, x_int]: a line of the
    # plant's 3 outputs is refused with the reason
    bad = jm.control.DelayLine(n_y=3, n_u=3, n_y_taps=2, n_u_taps=2, delay_samples=1)
    import equinox as eqx

    with pytest.raises(ValueError, match=r"n_y=4 \(what the observer measures\)"):
        jm.ClosedLoop(
            s.plant, s.nominal, s.observer, s.reference, s.Cr, s.x0, s.xhat0, s.dt,
            adaptive=eqx.tree_at(lambda e: e.delay_line, a, bad),
        )  # fmt: skip


def test_taps_hold_the_measured_outputs_at_whole_delays():
    """ξ_k of (2.9): tap j of y_s is the record of sample k - j (D = 1), u taps one sample
    older, read before the write: against a plain list of records."""
    a = flexible_uav(n_y_taps=3, n_u_taps=2).adaptive
    dl = a.delay_line
    rng = np.random.default_rng(0)
    recs = [rng.normal(size=7) for _ in range(6)]
    st = dl.init(jnp.asarray(recs[0]))
    for k in range(1, 5):
        xi = np.asarray(dl.read(st, jnp.asarray(k), jnp.asarray(recs[k])))
        want = np.concatenate([recs[k][:4], recs[k - 1][:4], recs[k - 2][:4],
                               recs[k][4:], recs[k - 1][4:]])  # fmt: skip
        if k >= 2:
            np.testing.assert_array_equal(xi, want)
        st = dl.write(st, jnp.asarray(k), jnp.asarray(recs[k]))


def test_euler_weights_are_unstable_at_the_thesis_numbers_and_zoh_is_the_default():
    """Forward Euler is unstable once dt gamma |zeta|^2 / (2 mu) > 2 (|zeta|^2 up to 300, the
    bias and 299 sigmoids: up to 17 at the thesis' numbers): on the 4-state model (no
    unmodeled modes) the Euler rule loses the loop within 10 s, the default zoh rule does not."""
    s = flexible_uav("4-state")
    assert s.adaptive.weight_rule == "zoh"
    zoh = jm.simulate(s, 10.0, save=False).metrics
    euler = jm.simulate(flexible_uav("4-state", weight_rule="euler"), 10.0, save=False).metrics
    assert int(zoh.status) == jm.sim.Status.ok
    assert int(euler.status) != jm.sim.Status.ok and float(euler.t_diverged) < 10.0


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="chapter must be one of"):
        flexible_uav(chapter=5)
    with pytest.raises(ValueError, match="model must be one of"):
        flexible_uav("44-state")
    with pytest.raises(ValueError, match="coupling and mode_gains belong to the surrogates"):
        flexible_uav("9-state", coupling=2.0)
    with pytest.raises(ValueError, match="delay=0.005 must be a positive whole number"):
        flexible_uav(delay=0.005)
    with pytest.raises(ValueError, match=r"mu=700.0 must be < mu_bar=601"):
        flexible_uav(mu=700.0)
    with pytest.raises(ValueError, match="observer_gain must be one of"):
        flexible_uav_design(observer_gain="lqe")
    with pytest.raises(ValueError, match="noise must be a bool or the PSD"):
        flexible_uav(noise=np.ones(4))
    with pytest.raises(ValueError, match="dt"):
        flexible_uav(dt=0.0)
    with pytest.raises(ValueError, match="h_c must be nonzero"):
        flexible_uav(h_c=0.0)
    with pytest.raises(ValueError, match="x_potential"):
        flexible_uav(chapter=4, x_potential=0.0)
    with pytest.raises(ValueError, match="coupling and mode_gains belong"):
        flexible_uav("4-state", coupling=np.array([1.0, 2.0]))
