"""The flexible-UAV models (thesis App. A, Tables 1–3) and the 45-state surrogate, against
independent references: NumPy eigenvalues of the printed matrices, the printed tables, a dense
NumPy build of the surrogate, closed-form DC gains, a loop over runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmrac as jm
from jaxmrac.figures import uav_figs as F
from jaxmrac.plants import flexible_uav as fu
from jaxmrac.plants.flexible_uav import FlexibleUAV


def _nearest_errors(computed, printed):
    computed = list(np.asarray(computed))
    out = []
    for p in printed:
        j = int(np.argmin([abs(c - p) for c in computed]))
        out.append(abs(computed.pop(j) - p))
    return np.array(out)


def test_four_state_eigenvalues_match_table_1():
    A = np.array(fu.A4)
    printed = [-2.81 + 0.142j, -2.81 - 0.142j, -0.0455 + 0.300j, -0.0455 - 0.300j]
    err = _nearest_errors(np.linalg.eigvals(A), printed)
    assert err.max() < 5e-3  # Table 1 rounds -2.805 to -2.81
    # the altitude row adds the integrator at 0 and nothing else
    A5, _, _ = fu.longitudinal_model()
    assert np.sort(np.abs(np.linalg.eigvals(A5)))[0] < 1e-12


def test_nine_state_eigenvalues_match_table_2_with_the_short_period_of_A8():
    A, _, _ = fu.modal_model()
    ev = np.linalg.eigvals(A)
    sp = [-2.76 + 0.704j, -2.76 - 0.704j]  # (A.8)
    rest = [-0.121 + 0.059j, -0.121 - 0.059j, -0.0576 + 0.298j, -0.0576 - 0.298j, -1.15, -9.64]
    assert _nearest_errors(ev, sp + rest + [0.0]).max() < 5e-4
    # Table 2's 0.740 is 0.036 away; its printed frequency 2.850 is |-2.76 + 0.704i|
    assert _nearest_errors(ev, [-2.76 + 0.740j]).max() == pytest.approx(0.036, abs=1e-6)
    assert abs(abs(-2.76 + 0.704j) - 2.850) < 2.5e-3 < abs(abs(-2.76 + 0.740j) - 2.850)


def test_surrogate_modes_are_table_3_without_its_rigid_modes():
    table3 = fu.expand_eigenvalues(fu.TABLE3)
    assert table3.size == 44 and np.sum(table3.imag == 0) == 24
    rigid = fu.expand_eigenvalues(fu.TABLE3_RIGID)
    modes = fu.expand_eigenvalues(fu.SURROGATE_MODES)
    assert modes.size == 36
    both = np.sort_complex(np.concatenate([rigid, modes]))
    np.testing.assert_allclose(both, np.sort_complex(table3), atol=0)
    # the surrogate's whole A: the 9-state model's eigenvalues and Table 3's 36 modes
    plant = FlexibleUAV.from_model("45-surrogate", coupling=0.7)
    Af, _, _ = F.plant_matrices(plant)
    assert Af.shape == (45, 45) and plant.n_state == 45
    A9, _, _ = fu.modal_model()
    want = np.concatenate([np.linalg.eigvals(A9), modes])
    assert _nearest_errors(np.linalg.eigvals(Af), want).max() < 1e-9


def test_each_mode_has_unit_dc_gain_on_its_channel():
    Ad, Bd, Cd, mos, channel = fu.surrogate_modes()
    G0 = -Cd @ np.linalg.solve(Ad, Bd)  # DC gain u -> g per mode (before k and kappa)
    counts = np.bincount(channel, minlength=3)
    np.testing.assert_allclose(G0, np.diag(counts), atol=1e-12)
    # and mode by mode, a pair's 2 x 2 block has unit DC gain
    for j in range(len(fu.SURROGATE_MODES)):
        idx = np.nonzero(mos == j)[0]
        g = -(Cd[:, idx] @ np.linalg.solve(Ad[np.ix_(idx, idx)], Bd[idx]))
        np.testing.assert_allclose(g, np.eye(3)[:, [channel[j]]] @ np.eye(3)[[channel[j]]],
                                   atol=1e-12)  # fmt: skip


def test_vector_field_equals_the_dense_linear_system():
    rng = np.random.default_rng(0)
    lam = (1.5, 0.8, 1.3)
    plant = FlexibleUAV.from_model(
        "45-surrogate", Lambda=lam, coupling=1.3, mode_gains=rng.uniform(0, 2, 29)
    )
    Af, Bf, Cf = F.plant_matrices(plant)
    s, u = rng.normal(size=45), rng.normal(size=3)
    got = np.asarray(plant.vector_field(0.0, jnp.asarray(s), jnp.asarray(u)))
    np.testing.assert_allclose(got, Af @ s + Bf @ u, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.asarray(plant.output(jnp.asarray(s))), Cf @ s, rtol=1e-12)
    # batch-trailing arrays give the same numbers (jaxmrac.ops convention)
    S2 = np.stack([s, 2 * s], axis=1)
    U2 = np.stack([u, -u], axis=1)
    lifted = jax.tree_util.tree_map(lambda x: x[..., None], plant)
    got2 = np.asarray(lifted.vector_field(0.0, jnp.asarray(S2), jnp.asarray(U2)))
    np.testing.assert_allclose(got2, Af @ S2 + Bf @ U2, rtol=1e-12, atol=1e-9)


def test_elevator_to_altitude_transfer_function_against_5_18_and_5_19():
    """(5.18): h/de = -0.32 (s + 10.26)(s^2 + 0.47 s + 0.08) / [s (s^2 + 0.11 s + 0.09)
    (s^2 + 5.53 s + 8.14)] times (5.19), the lateral factor (s + 9.64)(s + 1.15)(s^2 + 0.24 s +
    0.02) over itself, of the 9-state model (A.4)-(A.16), from SciPy's ss2tf."""
    gain, z, p = F.transfer_function_de_h()
    assert abs(gain + 0.32) < 0.01  # -0.3245, printed to two digits

    def take(roots, near):  # the root nearest `near`, removed from `roots`
        i = int(np.argmin(np.abs(roots - near)))
        return roots[i], np.delete(roots, i)

    def quadratic(roots, near):  # [b, c] of s^2 + b s + c from a conjugate pair
        r, roots = take(roots, near)
        _, roots = take(roots, np.conj(r))
        return np.array([-2 * r.real, abs(r) ** 2]), roots

    lateral = [-9.64, -1.15, complex(-0.121, 0.0587), complex(-0.121, -0.0587)]
    for lam in lateral:  # (5.19): the lateral poles, each cancelled by a zero
        zl, z = take(z, lam)
        pl, p = take(p, lam)
        assert abs(zl - pl) < 1e-4 and abs(pl - lam) < 1e-3
    z1, z = take(z, -10.26)
    assert abs(z1 + 10.26) < 0.03  # -10.242
    zq, z = quadratic(z, complex(-0.235, 0.153))
    np.testing.assert_allclose(zq, [0.47, 0.08], atol=0.005)  # s^2 + 0.471 s + 0.0788
    assert z.size == 0
    p0, p = take(p, 0.0)
    assert abs(p0) < 1e-9  # the altitude integrator
    ph, p = quadratic(p, complex(-0.058, 0.298))
    np.testing.assert_allclose(ph, [0.11, 0.09], atol=0.006)  # s^2 + 0.1152 s + 0.0921
    sp, p = quadratic(p, complex(-2.76, 0.704))
    np.testing.assert_allclose(sp, [5.53, 8.14], rtol=0.005)  # s^2 + 5.52 s + 8.113
    assert p.size == 0


def test_u0_three_routes_agree_on_58_ft_per_s():
    est = F.u0_estimates()
    assert est["gravity"] == pytest.approx(32.174 / 0.5529, rel=1e-12)
    assert abs(est["gravity"] - 58.0) < 0.3
    assert abs(est["kalman"] - 58.0) < 0.01
    assert abs(est["lqr"] - 58.0) < 0.2


def test_vmap_over_the_coupling_equals_a_loop():
    base = jm.scenarios.flexible_uav("45-surrogate", adaptive=False, error_bound=float("inf"))
    ks = np.array([0.0, 0.6, 1.2])
    make = lambda k: base.replace(coupling=k)  # noqa: E731
    batch = jm.simulate_batch(make, 5.0, params=jnp.asarray(ks), save=True, save_every=50)
    for i, k in enumerate(ks):
        one = jm.simulate(make(k), 5.0, save_every=50)
        np.testing.assert_allclose(np.asarray(batch.y[i]), np.asarray(one.y), rtol=1e-10,
                                   atol=1e-12)  # fmt: skip
    # the coupling changes the response (the batch is not one run repeated)
    assert np.abs(np.asarray(batch.y[2] - batch.y[0])).max() > 1e-3


def test_bad_input_is_a_clear_error():
    A, B, C = fu.longitudinal_model()
    with pytest.raises(ValueError, match="no unstable eigenvalues"):
        FlexibleUAV(A + np.eye(5), B, C)
    with pytest.raises(ValueError, match=r"B must have shape \(5, 3\)"):
        FlexibleUAV(A, B[:, :2], C)
    with pytest.raises(ValueError, match=r"C must have shape \(3, 5\)"):
        FlexibleUAV(A, B, C[:2])
    with pytest.raises(ValueError, match="coupling"):
        FlexibleUAV.from_model("45-surrogate", coupling=-0.1)
    with pytest.raises(ValueError, match="mode_gains"):
        FlexibleUAV.from_model("45-surrogate", mode_gains=-np.ones(29))
    with pytest.raises(ValueError, match=r"mode_gains must have shape \(29,\)"):
        FlexibleUAV.from_model("45-surrogate", mode_gains=np.ones(3))
    with pytest.raises(ValueError, match="Lambda"):
        FlexibleUAV.from_model("4-state", Lambda=(1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="model must be one of"):
        FlexibleUAV.from_model("44-state")
    with pytest.raises(ValueError, match="measurement must be one of"):
        FlexibleUAV.from_model("4-state", measurement="theta")
    Ad, Bd, Cd, mos, _ = fu.surrogate_modes()
    Ad2 = Ad.copy()
    Ad2[0, 5] = 0.1
    with pytest.raises(ValueError, match="real Jordan form"):
        FlexibleUAV(*fu.modal_model(), mode_A=Ad2, mode_B=Bd, mode_C=Cd, mode_of_state=mos,
                    mode_gains=np.ones(29))  # fmt: skip
    with pytest.raises(ValueError, match="must be stable"):
        fu.surrogate_modes([complex(0.1, 2.0)])
    with pytest.raises(ValueError, match="Lambda must be diagonal"):
        FlexibleUAV(A, B, C, Lambda=np.ones((3, 3)))
    with pytest.raises(ValueError, match="B has NaN or inf entries"):
        FlexibleUAV(A, np.where(B == 0, np.nan, B), C)
    with pytest.raises(ValueError, match="mode_of_state must give each unmodeled state"):
        FlexibleUAV(*fu.modal_model(), mode_A=Ad, mode_B=Bd, mode_C=Cd, mode_of_state=mos + 1,
                    mode_gains=np.ones(30))  # fmt: skip
    with pytest.raises(ValueError, match="the length of mode_of_state"):
        FlexibleUAV(*fu.modal_model(), mode_A=Ad)


def test_jordan_pairs_from_mode_of_state_equal_those_from_the_matrix():
    """Under a transform (a traced mode_A) the pairs come from `mode_of_state`."""
    Ad, _, _, mos, _ = fu.surrogate_modes()
    got = jax.jit(lambda a: jnp.asarray(fu._partners(a, tuple(mos))))(jnp.asarray(Ad))
    assert tuple(np.asarray(got).tolist()) == fu.jordan_partners(Ad)
