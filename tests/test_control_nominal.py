"""The nominal controller (2.11), its integral variant (5.8), the observer (2.12) with the
reference input of (5.15), and the reference model (2.13)."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxmrac as jm
from jaxmrac.control import IntegralController, NominalController, Observer

A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0]])
R0 = 0.5  # the command
B0 = 0.3  # a constant disturbance torque (the wing rock's b0 of (2.68)), unknown to the design


def _plant():
    """φ̈ = b0 + u: the wing rock without Δ's state terms and without x_d."""
    return jm.plants.WingRock(b=(B0, 0, 0, 0, 0, 0), xd_gain=0.0)


def _loop(nominal, observer):
    return jm.ClosedLoop(
        _plant(), nominal, observer, jm.sim.Step([R0]), C, np.zeros(4), np.zeros(2), 0.005
    )


def _pi_design():
    """LQR on the double integrator augmented with x_int' = r - φ: u = -Kx x - Ki x_int."""
    Aa = np.block([[A, np.zeros((2, 1))], [-C, np.zeros((1, 1))]])
    Ba = np.vstack([B, [[0.0]]])
    K, _, E = jm.design.lqr(Aa, Ba, np.diag([10.0, 1.0, 5.0]), [[1.0]])
    assert np.all(E.real < 0)
    L = jm.design.observer_gain(A, C, [-8.0, -9.0])
    return K, L, Aa, Ba


def test_integral_controller_removes_the_steady_state_error_of_a_disturbance():
    """(5.8): with a constant disturbance b0 the stateless (2.11) loop settles off the command by
    an amount the linear algebra predicts; the PI loop settles on it."""
    K, L, _, _ = _pi_design()
    obs = Observer(jnp.asarray(A), jnp.asarray(B), jnp.asarray(C), jnp.asarray(L))
    Kx, Ki = K[:, :2], K[:, 2:]
    pi = IntegralController(Kx=Kx, Ki=Ki, Kr=np.zeros((1, 1)), Ci=np.eye(1))
    Kr = -np.linalg.inv(C @ np.linalg.solve(A - B @ Kx, B))
    p_only = NominalController(Kx=jnp.asarray(Kx), Kr=jnp.asarray(Kr))
    T = 60.0
    res_pi = jm.simulate(_loop(pi, obs), T)
    res_p = jm.simulate(_loop(p_only, obs), T)
    assert int(res_pi.status) == int(jm.sim.Status.ok) == int(res_p.status)
    assert abs(float(res_pi.y[-1, 0]) - R0) < 1e-6
    # the stateless loop's steady state, independently: plant and observer at rest,
    # 0 = A x + B(b0 + u), 0 = A x̂ + B u + L(C x - C x̂), u = Kr r - Kx x̂ (a linear solve)
    M = np.block([[A, -B @ Kx], [L @ C, A - L @ C - B @ Kx]])
    rhs = -np.concatenate([B[:, 0] * (B0 + Kr[0, 0] * R0), B[:, 0] * Kr[0, 0] * R0])
    phi_ss = np.linalg.solve(M, rhs)[0]
    assert abs(phi_ss - R0) > 0.01  # a real offset
    assert float(res_p.y[-1, 0]) == pytest.approx(phi_ss, abs=1e-6)
    # the PI loop's reference model is the augmented closed loop: it settles on r as well
    assert float(res_pi.y_m[-1, 0]) == pytest.approx(R0, abs=1e-6)
    # and in float32 (the controller's and the reference model's matrices follow the dtype)
    r32 = jm.simulate(jm.sim.astype(_loop(pi, obs), jnp.float32), T)
    assert r32.y.dtype == jnp.float32
    assert float(r32.y[-1, 0]) == pytest.approx(R0, abs=1e-4)


def test_observed_integrator_with_the_reference_input_of_5_15():
    """The Ch. 5 structure (5.9)–(5.16): the integrator is a state of the observer's design
    model, driven by the reference input B_r r, and measured (y_s = [y; x_int]); the gain acts
    on the estimate. The loop again settles on the command despite the disturbance."""
    K, _, Aa, Ba = _pi_design()
    Cs = np.block([[C, np.zeros((1, 1))], [np.zeros((1, 2)), np.eye(1)]])
    Br = np.array([[0.0], [0.0], [1.0]])
    La = jm.design.observer_gain(Aa, Cs, [-8.0, -9.0, -10.0])
    obs = Observer(*(jnp.asarray(x) for x in (Aa, Ba, Cs, La)), Br=jnp.asarray(Br), rule="zoh")
    ctrl = IntegralController(
        Kx=K, Ki=np.zeros((1, 1)), Kr=np.zeros((1, 1)), Ci=np.eye(1), observed=True
    )
    loop = jm.ClosedLoop(
        _plant(), ctrl, obs, jm.sim.Step([R0]), np.array([[1.0, 0, 0]]), np.zeros(4),
        np.zeros(3), 0.005,
    )  # fmt: skip
    res = jm.simulate(loop, 60.0)
    assert abs(float(res.y[-1, 0]) - R0) < 1e-6
    with pytest.raises(ValueError, match=r"observer.C must have shape \(2, 3\)"):
        jm.ClosedLoop(
            _plant(), ctrl, Observer(*(jnp.asarray(x) for x in (Aa, Ba, Cs[:1], La[:, :1]))),
            jm.sim.Step([R0]), np.array([[1.0, 0, 0]]), np.zeros(4), np.zeros(3), 0.005,
        )  # fmt: skip


@pytest.mark.parametrize("rule", ["euler", "zoh"])
def test_observer_discretisation_with_reference_input(rule):
    """x̂_{k+1} = Φx̂_k + Γ_u u_n + Γ_y y + Γ_r r: against forward Euler of (5.15) and, for zoh,
    against scipy's expm of the held system."""
    rng = np.random.default_rng(0)
    Ao, Bo, Co = rng.normal(size=(3, 3)), rng.normal(size=(3, 2)), rng.normal(size=(2, 3))
    Lo, Br = rng.normal(size=(3, 2)), rng.normal(size=(3, 1))
    obs = Observer(*(jnp.asarray(x) for x in (Ao, Bo, Co, Lo)), Br=jnp.asarray(Br), rule=rule)
    dt = 0.01
    d = obs.discretise(dt)
    x, u, y, r = rng.normal(size=3), rng.normal(size=2), rng.normal(size=2), rng.normal(size=1)
    got = np.asarray(obs.step(d, obs.init(jnp.asarray(x)), u, y, r).xhat)
    if rule == "euler":
        want = x + dt * (Ao @ x + Bo @ u + Lo @ (y - Co @ x) + Br @ r)
    else:  # the innovation, u_n and r held over the sample
        G = np.hstack([Bo, Lo, Br])
        Mx = np.zeros((3 + 5, 3 + 5))
        Mx[:3, :3], Mx[:3, 3:] = Ao, G
        E = scipy.linalg.expm(Mx * dt)
        want = E[:3, :3] @ x + E[:3, 3:] @ np.concatenate([u, y - Co @ x, r])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)
