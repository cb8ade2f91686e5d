"""Flexible spacecraft (thesis §2.5, §3.5, §4.4, §4.6): plant, design, laws, noise, transforms.

Fast tests (short horizons; one compiled closed loop per static structure, reused). The
figure reproductions are in `test_spacecraft_figures.py` (slow).
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxmrac as jm
from jaxmrac.control.laws import AdaptiveElement
from jaxmrac.plants.spacecraft import (
    DELTA_CH2,
    DELTA_CH4,
    INERTIA,
    MODE_DAMPING,
    MODE_FREQUENCIES,
    Spacecraft,
)
from jaxmrac.scenarios.spacecraft import (
    LAMBDA_FIG22,
    spacecraft,
    spacecraft_design,
)
from jaxmrac.sim.integrators import rk4_step

DT = 0.005
T_SHORT = 2.0  # every closed-loop test uses this horizon: one compile per structure


@functools.cache
def _system(**kw):
    return spacecraft(**kw)


def system(**kw):
    return _system(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()})


def _sim(sys, key=None, **kw):
    return jm.simulate(sys, T_SHORT, key=key, **kw)


# ------------------------------------------------------------------------------------------
# plant
# ------------------------------------------------------------------------------------------


def _rotation(quat):
    """Body-to-inertial rotation matrix of the unit quaternion (q0, q)."""
    q0, q = quat[0], quat[1:]
    S = np.array([[0, -q[2], q[1]], [q[2], 0, -q[0]], [-q[1], q[0], 0]])
    return (q0**2 - q @ q) * np.eye(3) + 2 * np.outer(q, q) + 2 * q0 * S


def _free_motion(plant, s0, n_steps, dt=DT):
    """Open-loop RK4 trajectory with zero input."""
    u = jnp.zeros(3)

    def body(s, _):
        s = rk4_step(plant.vector_field, 0.0, s, u, dt, 1)
        return s, s

    _, traj = jax.lax.scan(body, s0, None, length=n_steps)
    return np.asarray(jnp.concatenate([s0[None], traj]))


def test_vector_field_solves_the_coupled_equations():
    """(2.75)–(2.76) hold with the mass matrix [[J, δᵀ], [δ, I]] (independent NumPy solve)."""
    plant = Spacecraft(delta=DELTA_CH4)
    rng = np.random.default_rng(0)
    s = np.concatenate([[0.6], rng.normal(size=12)])
    s[:4] /= np.linalg.norm(s[:4])
    u = rng.normal(size=3)
    ds = np.asarray(plant.vector_field(0.0, jnp.asarray(s), jnp.asarray(u)))
    J, dl = np.array(INERTIA), np.array(DELTA_CH4)
    w, eta, deta = s[4:7], s[7:10], s[10:13]
    K = np.diag(np.array(MODE_FREQUENCIES) ** 2)
    Cm = np.diag(2 * np.array(MODE_DAMPING) * np.array(MODE_FREQUENCIES))
    mass = np.block([[J, dl.T], [dl, np.eye(3)]])
    rhs = np.concatenate([u - np.cross(w, J @ w + dl.T @ deta), -Cm @ deta - K @ eta])
    acc = np.linalg.solve(mass, rhs)
    np.testing.assert_allclose(ds[4:7], acc[:3], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ds[10:13], acc[3:], rtol=1e-12, atol=1e-14)
    q0, q = s[0], s[1:4]
    np.testing.assert_allclose(ds[0], -0.5 * q @ w, rtol=1e-13)
    np.testing.assert_allclose(ds[1:4], 0.5 * (np.cross(q, w) + q0 * w), rtol=1e-13)


def test_quaternion_norm_drift_and_conservation_laws():
    """Free, undamped tumbling for 60 s at dt = 0.005: the quaternion norm drifts < 1e-11
    (no renormalisation), and the inertial angular momentum R(q)(Jω + δᵀη̇) and the energy
    ½ωᵀJω + ωᵀδᵀη̇ + ½|η̇|² + ½ηᵀKη are conserved (independent checks of (2.74)–(2.76))."""
    plant = Spacecraft(delta=DELTA_CH4, mode_damping=(0.0, 0.0, 0.0))
    s0 = plant.initial_state((0.3, -0.2, 0.5), omega=(0.2, -0.3, 0.25), eta=(0.1, -0.05, 0.02))
    traj = _free_motion(plant, s0, 12000)
    norm_err = np.abs(np.sum(traj[:, :4] ** 2, axis=1) - 1.0)
    assert norm_err.max() < 1e-11, norm_err.max()
    J, dl = np.array(INERTIA), np.array(DELTA_CH4)
    K = np.array(MODE_FREQUENCIES) ** 2

    def invariants(s):
        w, eta, deta = s[4:7], s[7:10], s[10:13]
        h = _rotation(s[:4]) @ (J @ w + dl.T @ deta)
        e = 0.5 * w @ J @ w + w @ dl.T @ deta + 0.5 * deta @ deta + 0.5 * eta @ (K * eta)
        return h, e

    h0, e0 = invariants(traj[0])
    for s in traj[::1000]:
        h, e = invariants(s)
        np.testing.assert_allclose(h, h0, rtol=0, atol=1e-9 * np.linalg.norm(h0))
        assert abs(e - e0) < 1e-9 * e0


def test_linearisation_is_the_design_model():
    """At q0 = 1, ω = 0 the Jacobian of the modeled-state dynamics is (A, B) of the derived
    design model, for the torque input (B = [0; J⁻¹]) and the pseudo-control (B = [0; I])."""
    for control in ("torque", "pseudo"):
        plant = Spacecraft(delta=np.zeros((3, 3)), control=control)
        A, B, _ = plant.nominal_model()
        s0 = plant.initial_state((1.0, 0.0, 0.0, 0.0))

        def xdot(s, u, plant=plant):
            return jax.jvp(plant.modeled_state, (s,), (plant.vector_field(0.0, s, u),))[1]

        dx_ds, dx_du = jax.jit(jax.jacfwd(xdot, argnums=(0, 1)))(s0, jnp.zeros(3))
        # x = [q; Q̄ω] depends on s through (q, ω) at the equilibrium
        dx_dx = np.asarray(dx_ds)[:, 1:7]
        np.testing.assert_allclose(dx_dx, A, atol=1e-14)
        np.testing.assert_allclose(np.asarray(dx_du), B, atol=1e-14)


def test_model_inversion_gives_lambda_times_pseudo_control():
    """Ch. 4 (4.50)–(4.51): for the rigid body at rest, ż₂ = Λ u₁ at any attitude."""
    lam = np.array(LAMBDA_FIG22)
    plant = Spacecraft(delta=np.zeros((3, 3)), Lambda=lam, control="pseudo")
    s = plant.initial_state((-0.5, -0.2, 0.8))
    u1 = jnp.array([0.3, -1.2, 0.7])
    zdot = jax.jvp(plant.modeled_state, (s,), (plant.vector_field(0.0, s, u1),))[1]
    np.testing.assert_allclose(np.asarray(zdot[3:]), lam * np.asarray(u1), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(zdot[:3]), 0.0, atol=1e-15)


def test_modeled_state_is_q_and_twice_qdot():
    plant = Spacecraft()
    s = plant.initial_state((0.2, -0.4, 0.1), omega=(0.3, 0.1, -0.2))
    qdot = plant.vector_field(0.0, s, jnp.zeros(3))[1:4]
    x = plant.modeled_state(s)
    np.testing.assert_allclose(np.asarray(x[3:]), 2 * np.asarray(qdot), rtol=1e-13)


# ------------------------------------------------------------------------------------------
# nominal design
# ------------------------------------------------------------------------------------------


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
    assert 5.2 < mb4 < 5.3
    sys4 = system(chapter=4)
    np.testing.assert_allclose(np.asarray(sys4.adaptive.M), M0)


# ------------------------------------------------------------------------------------------
# sensor noise
# ------------------------------------------------------------------------------------------


def test_noise_variance_equals_psd_over_dt():
    """Per-sample variance PSD/dt = 0.04 on each axis.

    With n = 40000 samples per axis the sample variance has relative standard deviation
    sqrt(2/(n-1)) = 0.71 %; the band ±4 % is 5.7 standard deviations, a false-failure rate
    below 1.2e-8 per axis (3.6e-8 for the three axes) over seeds. The seed is fixed (1234).
    """
    noise = system(chapter=3).noise
    n = 40000
    key = jax.random.key(1234)
    v = np.asarray(jax.vmap(lambda k: noise.sample(key, k, DT))(jnp.arange(n)))
    assert v.shape == (n, 3)
    var = v.var(axis=0, ddof=1)
    np.testing.assert_allclose(var, 2e-4 / DT, rtol=0.04)
    # zero mean: |mean| < 5.7 sigma/sqrt(n)
    assert np.all(np.abs(v.mean(axis=0)) < 5.7 * np.sqrt(0.04 / n))
    # white: lag-1 correlation and cross-axis correlation within 5.7/sqrt(n)
    for i in range(3):
        assert abs(np.corrcoef(v[1:, i], v[:-1, i])[0, 1]) < 5.7 / np.sqrt(n)
    assert np.all(np.abs(np.corrcoef(v.T) - np.eye(3)) < 5.7 / np.sqrt(n))


def test_noise_determinism_and_independence_in_the_loop():
    """The measured y of a noisy run is y_r + v_k with v_k = noise.sample(key, k, dt): the same
    key reproduces it exactly, a different key gives an uncorrelated sequence."""
    sys = system(chapter=4, noise=True)
    k1, k2 = jax.random.key(7), jax.random.key(8)
    r1, r1b, r2 = _sim(sys, k1), _sim(sys, k1), _sim(sys, k2)
    np.testing.assert_array_equal(np.asarray(r1.y), np.asarray(r1b.y))
    n1 = np.asarray(r1.y - r1.y_r)
    expect = np.asarray(jax.vmap(lambda k: sys.noise.sample(k1, k, DT))(jnp.arange(n1.shape[0])))
    np.testing.assert_allclose(n1, expect, rtol=0, atol=1e-14)
    n2 = np.asarray(r2.y - r2.y_r)
    assert not np.allclose(n1, n2)
    rho = np.corrcoef(n1.ravel(), n2.ravel())[0, 1]
    assert abs(rho) < 5.7 / np.sqrt(n1.size)  # false-failure rate < 1.2e-8


# ------------------------------------------------------------------------------------------
# adaptive laws
# ------------------------------------------------------------------------------------------


@eqx.filter_jit
def _step_weights(element, W, z, e, dt):
    return element.step_weights(W, z, e, dt)


def test_euler_rule_is_forward_euler_of_the_printed_law():
    """`weight_rule="euler"`: W + dt·γ[ζeᵀ − σW − ζζᵀW/(2μ)] of (2.23), written out in NumPy."""
    a = system(chapter=2, weight_rule="euler").adaptive
    rng = np.random.default_rng(1)
    W = tuple(jnp.asarray(rng.normal(size=w.shape)) for w in a.init_weights())
    z = (jnp.asarray(rng.uniform(-1, 1, size=W[0].shape[0])),)
    e = jnp.asarray(rng.normal(size=3))
    c, Wn, zn, en = a.channels[0], np.asarray(W[0]), np.asarray(z[0]), np.asarray(e)
    g, sg, mu = float(c.gamma), float(c.sigma), float(a.mu)
    ref = Wn + DT * g * (np.outer(zn, en) - sg * Wn - np.outer(zn, zn) @ Wn / (2 * mu))
    (mine,) = _step_weights(a, W, z, e, DT)
    np.testing.assert_allclose(np.asarray(mine), ref, rtol=1e-13, atol=1e-13)


def test_zoh_rule_is_the_exact_solution_over_the_sample():
    """The "zoh" step equals expm of the held linear law (independent: scipy expm) for a full
    and a diagonal channel, and agrees with Euler to O(dt²)."""
    a = system(chapter=4).adaptive
    assert a.weight_rule == "zoh"
    rng = np.random.default_rng(2)
    W = tuple(jnp.asarray(rng.normal(size=w.shape)) for w in a.init_weights())
    W = W[:2] + (jnp.diag(jnp.diagonal(W[2])),)
    z = (
        jnp.asarray(rng.uniform(-1, 1, size=W[0].shape[0])),
        jnp.asarray(rng.uniform(-1, 1, size=3)),
        jnp.asarray([-15.8, -6.3, 25.3]),
    )
    e = jnp.asarray(rng.normal(size=3))
    W_next = _step_weights(a, W, z, e, DT)
    for c, Wb, zb, Wn in zip(a.channels, W, z, W_next):
        g, s = float(c.gamma), float(c.sigma)
        cm = float(c.mu_divisor) * float(a.mu)
        zz = np.asarray(zb)
        if c.diagonal:
            lam = g * s + g * zz**2 / cm
            ref = np.diag(
                np.exp(-lam * DT) * np.diag(np.asarray(Wb))
                + (1 - np.exp(-lam * DT)) / lam * g * zz * np.asarray(e)
            )
        else:
            G = g * s * np.eye(zz.size) + g * np.outer(zz, zz) / cm
            F = g * np.outer(zz, np.asarray(e))
            n = zz.size  # augmented expm for Ẇ = −G W + F with F held
            aug = np.zeros((2 * n, 2 * n))
            aug[:n, :n], aug[:n, n:] = -G, np.eye(n)
            E = scipy.linalg.expm(aug * DT)
            ref = E[:n, :n] @ np.asarray(Wb) + E[:n, n:] @ F
        np.testing.assert_allclose(np.asarray(Wn), ref, rtol=1e-10, atol=1e-12)
    # O(dt^2) agreement with Euler for a mild channel
    euler = dataclasses.replace(a, weight_rule="euler")
    errs = []
    for h in (1e-3, 5e-4):
        d_z = _step_weights(a, W, z, e, h)[1]
        d_e = _step_weights(euler, W, z, e, h)[1]
        errs.append(float(jnp.max(jnp.abs(d_z - d_e))))
    assert a.channels[1].diagonal is False and 3.5 < errs[0] / errs[1] < 4.5


def test_ch4_law_reduces_to_ch2_law():
    """With γ_W2 = γ_d = 0 and Λ = I the three-channel law (4.10), (4.18)–(4.20) gives the same
    trajectories as the single delay-line channel of (2.23) with the same numbers (with
    sensor noise on, same key)."""
    sys4 = system(chapter=4, noise=True, gamma_W2=0.0, gamma_d=0.0)
    a = sys4.adaptive
    single = AdaptiveElement(
        a.channels[:1], M=a.M, mu=a.mu, weight_rule=a.weight_rule, delay_line=a.delay_line
    )
    sys2 = eqx.tree_at(lambda s: s.adaptive, sys4, single)
    key = jax.random.key(11)
    r4, r2 = _sim(sys4, key), _sim(sys2, key)
    np.testing.assert_allclose(np.asarray(r4.y), np.asarray(r2.y), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(r4.u), np.asarray(r2.u), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(r4.W[0]), np.asarray(r2.W[0]), rtol=0, atol=1e-12)
    assert float(jnp.max(jnp.abs(r4.W[1]))) == 0.0 and float(jnp.max(jnp.abs(r4.W[2]))) == 0.0
    assert float(jnp.max(jnp.abs(r4.u_ad))) > 1e-4  # the adaptive element is active


def test_filtered_law_tends_to_unfiltered_as_tau_to_zero():
    """(3.1)–(3.2) → (2.23) as τ → 0 (Theorem 3.4.1, O(τ)): for τ ≫ dt the deviation of the
    weights shrinks ~linearly in τ (×4 per quartering), and for τ ≪ dt the discrete filter
    passes ỹ through."""
    base = _sim(system(chapter=2), save=False)
    filt = system(chapter=2, filtered=True, tau=0.5)
    devs = []
    for tau in (0.4, 0.1, 0.025, 1e-5):
        r = _sim(eqx.tree_at(lambda s: s.adaptive.tau, filt, jnp.asarray(tau)), save=False)
        devs.append(float(jnp.max(jnp.abs(r.final_W[0] - base.final_W[0]))))
        devs_ise = float(jnp.abs(r.metrics.ise - base.metrics.ise))
    assert devs[0] > devs[1] > devs[2] > devs[3]
    assert 2.5 < devs[0] / devs[1] < 6 and 2.5 < devs[1] / devs[2] < 6
    assert devs[3] < 1e-12 and devs_ise < 1e-15


def test_vmap_over_lambda_and_keys_equals_a_loop():
    sys = system(chapter=4, noise=True)
    lams = jnp.array([[1.0, 1.0, 1.0], [1.2, 0.6, 1.2], [0.8, 1.1, 0.9], [1.5, 0.7, 1.0]])
    keys = jax.random.split(jax.random.key(3), 4)

    def run(lam, key):
        return _sim(eqx.tree_at(lambda m: m.plant.Lambda, sys, lam), key)

    batch = jax.vmap(run)(lams, keys)
    for i in range(4):
        one = run(lams[i], keys[i])
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(batch)):
            assert b.shape == (4,) + a.shape and b.dtype == a.dtype
            np.testing.assert_allclose(np.asarray(b[i]), np.asarray(a), rtol=1e-11, atol=1e-13)
    assert len(set(np.asarray(batch.metrics.ise).round(12).tolist())) == 4


def test_grad_wrt_tau_matches_central_differences():
    """d ISE / dτ through the whole closed loop (filtered law (3.1)–(3.2), no noise)."""
    sys = system(chapter=2, filtered=True, tau=0.5)

    def loss(tau):
        s = eqx.tree_at(lambda m: m.adaptive.tau, sys, tau)
        r = jm.simulate(s, T_SHORT, save=False)
        return r.metrics.ise + jnp.sum(r.final_W[0] ** 2)

    tau0 = jnp.asarray(0.5)
    g = float(jax.grad(loss)(tau0))
    h = 1e-4
    fd = (float(loss(tau0 + h)) - float(loss(tau0 - h))) / (2 * h)
    assert np.isfinite(g) and g != 0.0
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_float32_agrees_with_float64():
    """The library respects the active precision: built and run in float32, the Ch. 2 loop
    agrees with float64 to 1 % in the ISE (4.8e-7: it is the integral of tracking errors of
    ~1e-4, where float32 round-off of q ~ 0.8 is 1e-7) and to 1e-4 in the weights (2 s)."""
    r64 = _sim(system(chapter=2), save=False)
    with jax.enable_x64(False):
        r32 = _sim(spacecraft(2), save=False)
        assert r32.final_W[0].dtype == jnp.float32 and r32.metrics.ise.dtype == jnp.float32
    np.testing.assert_allclose(float(r32.metrics.ise), float(r64.metrics.ise), rtol=1e-2)
    np.testing.assert_allclose(
        np.asarray(r32.final_W[0], float), np.asarray(r64.final_W[0]), rtol=0, atol=1e-4
    )


# ------------------------------------------------------------------------------------------
# bad input
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("lam", [(1.0, 0.0, 1.0), (1.2, -0.6, 1.2), (np.nan, 1.0, 1.0)])
def test_lambda_must_be_positive(lam):
    with pytest.raises(ValueError, match="Lambda entries must be finite and > 0"):
        spacecraft(4, Lambda=lam)
    with pytest.raises(ValueError, match="Lambda entries must be finite and > 0"):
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
    with pytest.raises(ValueError, match="noise PSD must be finite and >= 0"):
        spacecraft(3, noise=-2e-4)
    with pytest.raises(ValueError, match="noise PSD must be finite and >= 0"):
        spacecraft(4, noise=(2e-4, -1e-4, 2e-4))
    with pytest.raises(ValueError, match="psd must be finite and >= 0"):
        jm.sim.BandLimitedWhiteNoise(-1.0)


@pytest.mark.parametrize("tau", [0.0, -0.3])
def test_tau_must_be_positive(tau):
    with pytest.raises(ValueError, match="tau must be a finite number > 0"):
        spacecraft(3, tau=tau)


def test_wrong_torque_and_attitude_shapes():
    plant = Spacecraft()
    s = plant.initial_state((1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"input .* must have shape \(3,\)"):
        plant.vector_field(0.0, s, jnp.zeros(2))
    with pytest.raises(ValueError, match=r"input .* must have shape \(3,\)"):
        jax.jit(lambda s, u: plant.vector_field(0.0, s, u))(s, jnp.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"state must have shape \(13,\)"):
        plant.vector_field(0.0, s[:12], jnp.zeros(3))
    with pytest.raises(ValueError, match="attitude must be a unit quaternion of shape"):
        spacecraft(2, attitude0=(1.0, 0.0))
    with pytest.raises(ValueError, match="must have unit norm"):
        spacecraft(2, attitude0=(1.0, 0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"\|q\| <= 1"):
        plant.initial_state((0.9, 0.9, 0.0))
    with pytest.raises(ValueError, match=r"r must be the commanded quaternion vector part"):
        spacecraft(2, r=(0.5, 0.2))
    with pytest.raises(ValueError, match=r"\|r\| < 1"):
        spacecraft(2, r=(0.8, 0.8, 0.0))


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


def test_noise_draws_are_standard_normal_in_both_precisions():
    """draw="float32" (default): N(0, 1) to float32 rounding. Tail fractions of 400 000 samples
    against the normal's (binomial bands of 5.7 sigma); the largest |z| below 5.33 (its
    construction). draw="float64" is `jax.random.normal` of `fold_in(key, k)`."""
    from scipy import stats

    from jaxmrac.sim.sensors import standard_normal

    n = 400_000
    key = jax.random.key(5)
    z = np.asarray(
        jax.jit(jax.vmap(lambda k: standard_normal(jax.random.fold_in(key, k), 4)))(
            jnp.arange(n // 4)
        )
    ).ravel()
    assert z.dtype == np.float32 and np.max(np.abs(z)) < 5.33
    for c in (1.0, 2.0, 3.0):
        p = 2 * stats.norm.sf(c)
        assert abs(np.mean(np.abs(z) > c) - p) < 5.7 * np.sqrt(p * (1 - p) / n), c
    noise = jm.sim.BandLimitedWhiteNoise([2e-4] * 3, draw="float64")
    v = noise.sample(key, 7, DT)
    want = np.sqrt(2e-4 / DT) * jax.random.normal(jax.random.fold_in(key, 7), (3,), jnp.float64)
    np.testing.assert_allclose(v, want, rtol=1e-15)
    with pytest.raises(ValueError, match="draw must be one of"):
        jm.sim.BandLimitedWhiteNoise([2e-4], draw="half")
