"""The flexible spacecraft plant (thesis §2.5, (2.74)–(2.86); §4.4, (4.50)–(4.56)) against
independent references: a NumPy mass-matrix solve, conservation laws, the design model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmrac.plants.spacecraft import (
    DELTA_CH4,
    INERTIA,
    MODE_DAMPING,
    MODE_FREQUENCIES,
    Spacecraft,
)
from jaxmrac.scenarios import LAMBDA_FIG22, spacecraft
from jaxmrac.sim.integrators import rk4_step

DT = 0.005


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
