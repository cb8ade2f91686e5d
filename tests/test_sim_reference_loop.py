"""`jaxmrac.simulate` against an independent plain NumPy loop of the same closed loop.

`benchmarks/baselines.py` writes the wing-rock loop of §2.4 out by hand (delay line, basis
(2.72), law (2.23), forward-Euler observer and weights, RK4 plant with u held) without importing
jaxmrac; the benchmarks time it, and this test checks that it and jaxmrac compute the same
trajectory, so the speed ratios compare like with like.
"""

import os
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmrac as jm

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
from baselines import loop_args, numpy_wing_rock  # noqa: E402

T = 4.0  # 800 samples: the adaptive law acts and the delay line wraps around several times


@pytest.fixture(scope="module")
def batch():
    system = jm.scenarios.wing_rock(mu=85.0)
    gamma = jnp.array([500.0, 1000.0, 1000.0, 2000.0])
    scale = jnp.array([1.0, 0.8, 1.2, 1.1])  # b-coefficients ±20 %
    b = system.plant.b[None, :] * scale[:, None]

    def make(g, bb):
        s = eqx.tree_at(lambda s: s.adaptive.channels[0].gamma, system, g)
        return eqx.tree_at(lambda s: s.plant.b, s, bb)

    res = jax.vmap(lambda g, bb: jm.simulate(make(g, bb), T))(gamma, b)
    kw = loop_args(system, gamma=np.asarray(gamma), b=np.asarray(b))
    phi, u, W = numpy_wing_rock(round(T / system.dt), **kw)
    return system, gamma, b, make, res, (phi, u, W)


def test_same_trajectory_as_numpy_loop(batch):
    _, _, _, _, res, (phi, u, W) = batch
    assert not np.any(np.asarray(res.diverged))
    # the adaptive element is active (the check would be vacuous with u_ad = 0)
    assert float(jnp.max(jnp.abs(res.u_ad))) > 0.05
    np.testing.assert_allclose(np.asarray(res.y[:, :, 0]), phi.T, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(res.u[:, :, 0]), u.T, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(res.final_W[0][:, :, 0]), W, rtol=0, atol=1e-10)


def test_reference_model_output_equals_its_exact_discretisation(batch):
    # y_m of (2.13) against x_m(k+1) = e^{A_m dt} x_m(k) + ∫e^{A_m s}ds B_m r, x_m(0) = 0, from
    # scipy.linalg.expm of the augmented matrix (`loop_args`); y_m = φ_m (C_m = [1, 0]). It
    # prices every run (ISE, the error bound, the tuning costs): a forward-Euler reference model
    # would be off by 1.8e-3 here
    system, *_, res, _ = batch
    kw = loop_args(system)
    n = round(T / system.dt)
    xm, ym = np.zeros(2), np.empty(n)
    for k in range(n):
        ym[k] = xm[0]
        xm = kw["Phi_m"] @ xm + kw["Gam_m"] * kw["r0"]
    got = np.asarray(res.y_m[:, :, 0])
    assert np.ptp(ym) > 0.5  # the step command is followed (not a vacuous comparison)
    np.testing.assert_allclose(got, np.broadcast_to(ym, got.shape), rtol=0, atol=1e-12)


def test_simulate_batch_same_trajectory_as_numpy_loop(batch):
    _, gamma, b, make, _, (phi, _, _) = batch
    res = jm.sim.simulate_batch(
        lambda p: make(p["gamma"], p["b"]),
        T,
        params=dict(gamma=gamma, b=b),
        chunk_size=3,
        save=True,
    )
    np.testing.assert_allclose(np.asarray(res.y[:, :, 0]), phi.T, rtol=0, atol=1e-10)
