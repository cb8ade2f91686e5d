"""The transform contract and invariants of `jaxmrac.simulate`: jit, vmap and grad over the whole
closed loop, precision, the integrators, divergence, and bad input."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import T_SHORT, LinearPlant, spacecraft

import jaxmrac as jm


@pytest.fixture(scope="module")
def stable():
    # μ = 85 stays bounded (see docs/wing_rock.md); short horizons are far from the edge anyway.
    return jm.scenarios.wing_rock(mu=85.0)


def _set(system, where, value):
    return eqx.tree_at(where, system, jnp.asarray(value, dtype=float))


GAMMA = lambda s: s.adaptive.channels[0].gamma
SIGMA = lambda s: s.adaptive.channels[0].sigma
MU = lambda s: s.adaptive.mu


def test_jit_equals_eager(stable):
    res = jm.simulate(stable, 0.1)
    with jax.disable_jit():
        eager = jm.simulate(stable, 0.1)
    np.testing.assert_allclose(res.y, eager.y, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(res.W[0], eager.W[0], rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize(
    "where,values",
    [
        (GAMMA, [500.0, 1000.0, 1500.0]),
        (SIGMA, [0.0, 5e-5, 1e-2]),
        (MU, [60.0, 70.0, 85.0]),
        (lambda s: s.plant.d0, [0.6, 1.0, 1.4]),  # control effectiveness Λ of the wing rock
    ],
)
def test_vmap_over_scalar_leaf_equals_loop(stable, where, values):
    batched = jax.vmap(lambda v: jm.simulate(_set(stable, where, v), T_SHORT).y)(
        jnp.asarray(values)
    )
    for i, v in enumerate(values):
        single = jm.simulate(_set(stable, where, v), T_SHORT).y
        np.testing.assert_allclose(batched[i], single, rtol=1e-10, atol=1e-12)


def test_vmap_over_b_coefficients_equals_loop(stable):
    scales = jnp.array([0.8, 1.0, 1.2])
    bs = stable.plant.b[None, :] * scales[:, None]
    batched = jax.vmap(
        lambda b: jm.simulate(eqx.tree_at(lambda s: s.plant.b, stable, b), T_SHORT).y
    )(bs)
    for i in range(3):
        single = jm.simulate(eqx.tree_at(lambda s: s.plant.b, stable, bs[i]), T_SHORT).y
        np.testing.assert_allclose(batched[i], single, rtol=1e-10, atol=1e-12)


def test_vmap_over_noise_keys_equals_loop():
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    keys = jax.random.split(jax.random.key(7), 3)
    batched = jax.vmap(lambda k: jm.simulate(noisy, T_SHORT, key=k).y)(keys)
    for i in range(3):
        np.testing.assert_allclose(
            batched[i], jm.simulate(noisy, T_SHORT, key=keys[i]).y, rtol=1e-10, atol=1e-12
        )
    # and the runs differ from each other: the keys are used
    assert float(jnp.max(jnp.abs(batched[0] - batched[1]))) > 1e-4


def _cost(system, T=4.0):
    return jm.simulate(system, T, save=False, save_every=40, checkpoint=True).metrics.ise


@pytest.mark.parametrize(
    "where,v0,h", [(GAMMA, 1000.0, 1.0), (SIGMA, 5e-5, 1e-6), (MU, 85.0, 0.05)]
)
def test_grad_matches_central_differences(stable, where, v0, h):
    f = jax.jit(lambda v: _cost(_set(stable, where, v)))
    g = float(jax.grad(f)(jnp.asarray(v0)))
    fd = (float(f(v0 + h)) - float(f(v0 - h))) / (2 * h)
    assert np.isfinite(g)
    assert abs(g - fd) <= 1e-5 * abs(fd) + 1e-10, (g, fd)


def test_checkpointed_grad_equals_plain_grad(stable):
    f_ck = lambda v: (
        jm.simulate(_set(stable, GAMMA, v), 0.5, save=False, save_every=20, checkpoint=True).ise
    )
    f_pl = lambda v: jm.simulate(_set(stable, GAMMA, v), 0.5, save=False).ise
    np.testing.assert_allclose(jax.grad(f_ck)(1000.0), jax.grad(f_pl)(1000.0), rtol=1e-10)


def test_float32_agrees_with_float64(stable):
    r64 = jm.simulate(stable, 10.0)
    r32 = jm.simulate(jm.sim.astype(stable, jnp.float32), 10.0)
    assert r32.y.dtype == jnp.float32 and r32.W[0].dtype == jnp.float32
    # stated tolerance: 1e-4 rad on the roll angle over 10 s (float32 eps ~ 1.2e-7, 2000 steps)
    np.testing.assert_allclose(r32.y, r64.y, atol=1e-4)


def test_zero_uncertainty_gives_zero_output_error_and_weights():
    # g ≡ 0 and x̂(0) = x(0): the observer reproduces the plant exactly (up to the RK4 error of
    # the plant, since the 'zoh' observer is the exact discretisation), so ỹ = 0 and Ŵ = 0.
    s = jm.scenarios.wing_rock(uncertainty=False, unmodeled=False, observer_rule="zoh")
    res = jm.simulate(s, 10.0)
    assert float(jnp.max(jnp.abs(res.y_tilde))) < 1e-9
    assert float(jnp.max(jnp.abs(res.final_W[0]))) < 1e-8
    # then the loop is the sampled-data linear loop x_{k+1} = Φx_k + Γ(-K_x x_k + K_r r),
    # computed here independently with scipy's expm
    import scipy.linalg

    d = jm.scenarios.wing_rock_design(8.0)
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = d["A"], d["B"]
    E = scipy.linalg.expm(M * s.dt)
    Phi, Gam = E[:2, :2], E[:2, 2:]
    x, ys = np.zeros(2), []
    for _ in range(res.y.shape[0]):
        ys.append(x[0])
        x = Phi @ x + Gam @ (-d["Kx"] @ x + d["Kr"] @ np.radians([60.0]))
    np.testing.assert_allclose(res.y[:, 0], ys, atol=1e-9)


def test_nominal_without_uncertainty_tracks_step():
    res = jm.simulate(
        jm.scenarios.wing_rock(uncertainty=False, unmodeled=False, adaptive=False), 20.0
    )
    assert abs(float(res.y[-1, 0]) - np.radians(60.0)) < 1e-3
    assert not bool(res.diverged)


def test_rk4_is_fourth_order_against_expm():
    import scipy.linalg

    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B = np.array([[0.0], [1.0]])
    plant = LinearPlant(jnp.asarray(A), jnp.asarray(B))
    s0, u, T = np.array([1.0, 0.0]), np.array([0.5]), 1.0
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = A, B
    exact = (scipy.linalg.expm(M * T) @ np.concatenate([s0, u]))[:2]
    errs, hs = [], []
    for n in (4, 8, 16, 32):
        s = jm.sim.rk4_step(plant.vector_field, 0.0, jnp.asarray(s0), jnp.asarray(u), T, n)
        errs.append(np.max(np.abs(np.asarray(s) - exact)))
        hs.append(T / n)
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert 3.8 < order < 4.3, order


def test_diffrax_solver_agrees_with_rk4():
    base = jm.scenarios.wing_rock(mu=85.0, n_substeps=2)
    dfx = jm.scenarios.wing_rock(mu=85.0, n_substeps=2, integrator=diffrax.Tsit5())
    a, b = jm.simulate(base, 5.0), jm.simulate(dfx, 5.0)
    np.testing.assert_allclose(a.y, b.y, atol=1e-8)


def test_diverging_run_is_flagged_frozen_and_does_not_poison_batch(stable):
    # b5 (the φ³ coefficient) scaled ×40 drives a run unstable; the others stay finite.
    scales = jnp.array([1.0, 40.0, 1.0])

    def run(sc, gamma):
        s = eqx.tree_at(lambda s: s.plant.b, stable, stable.plant.b.at[5].multiply(sc))
        s = eqx.tree_at(
            lambda s: s.plant.delta_gain, s, jnp.asarray(8.0 * (sc > 1) + 1.0 * (sc <= 1))
        )
        s = _set(s, GAMMA, gamma)
        return jm.simulate(s, 10.0, save=False, save_every=50, checkpoint=True).metrics

    mets = jax.vmap(run, in_axes=(0, None))(scales, 1000.0)
    assert list(np.asarray(mets.diverged)) == [False, True, False]
    assert np.isfinite(float(mets.t_diverged[1])) and np.isinf(float(mets.t_diverged[0]))
    assert np.all(np.isfinite(np.asarray(mets.ise)))
    g = jax.grad(lambda gm: jnp.sum(jax.vmap(run, in_axes=(0, None))(scales, gm).ise))(1000.0)
    assert np.isfinite(float(g))


def test_noise_is_deterministic_per_key():
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-6)
    a = jm.simulate(noisy, 1.0, key=jax.random.key(3)).y
    b = jm.simulate(noisy, 1.0, key=jax.random.key(3)).y
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------------- bad input


def test_delay_not_whole_samples():
    with pytest.raises(ValueError, match="delay=0.152 must be a positive whole number of samples"):
        jm.scenarios.wing_rock(delay=0.152)


def test_mu_above_mu_bar_is_an_error_with_override():
    with pytest.raises(ValueError, match=r"mu=90.0 must be < mu_bar=87.5"):
        jm.scenarios.wing_rock(mu=90.0)
    s = jm.scenarios.wing_rock(mu=90.0, allow_mu_above_mu_bar=True)
    assert float(s.adaptive.mu) == 90.0


def test_wrong_reference_shape(stable):
    with pytest.raises(ValueError, match=r"reference must return shape \(1,\)"):
        jm.ClosedLoop(
            stable.plant,
            stable.nominal,
            stable.observer,
            jm.sim.Step([1.0, 2.0]),
            stable.Cr,
            stable.x0,
            stable.xhat0,
            stable.dt,
        )


def test_overflowing_step_does_not_poison_the_gradient():
    # With divergence_bound = 1e100 the diverging nominal wing rock reaches |φ| ~ 1e100, where
    # an unguarded RK4 stage overflows (φ³ of the stage state ~ (1e297)³ = inf) and the
    # zero-weighted cotangent of the flagged step gives 0 · inf = NaN in the gradient (checked
    # by hand without the clip: NaN). The vector field sees the state clipped to the bound, so
    # the step stays finite and so does the gradient (review finding B1).
    def cost(b5):
        s = jm.scenarios.wing_rock(adaptive=False, divergence_bound=1e100)
        s = eqx.tree_at(lambda s: s.plant.b, s, s.plant.b.at[5].set(b5))
        res = jm.simulate(s, 12.0, save=False, save_every=100)
        return res.ise, res.diverged

    (_, diverged), g = jax.value_and_grad(cost, has_aux=True)(0.3218)
    assert bool(diverged) and np.isfinite(float(g))


def test_t_final_not_whole_samples(stable):
    with pytest.raises(ValueError, match="is not a whole number of samples"):
        jm.simulate(stable, 1.0023)
    # (a horizon below the tolerance of that check: zero steps, every metric 0, before)
    with pytest.raises(ValueError, match="shorter than one controller period"):
        jm.simulate(stable, 1e-9)


def test_noise_needs_key():
    with pytest.raises(ValueError, match="pass key=jax.random.key"):
        jm.simulate(jm.scenarios.wing_rock(noise_psd=1e-6, mu=85.0), 1.0)


def test_error_bound_flags_a_run_that_loses_the_command(stable):
    # the nominal loop with Δ and x_d drifts away; an error bound of 10° flags it well before
    # the state bound does, and at the first sample where |y_r - y_m| > 10°
    s = jm.scenarios.wing_rock(adaptive=False)
    free = jm.simulate(s, 10.0)
    bounded = jm.simulate(eqx.tree_at(lambda s: s.error_bound, s, jnp.radians(10.0)), 10.0)
    err = np.abs(np.asarray(free.y_r - free.y_m)[:, 0])
    k = int(np.argmax(err > np.radians(10.0)))
    assert bool(bounded.diverged)
    assert float(bounded.t_diverged) == pytest.approx(k * s.dt)
    assert float(bounded.t_diverged) < float(free.t_diverged)


# --- the delay line storing activations (one potential per signal)


def test_per_signal_potentials_equal_per_regressor_potentials(stable):
    """The default wing rock gives one potential per signal, so the delay line stores the
    activations; the same potentials given per regressor (raw records, every tap activated when
    read) give the same numbers: the same operations on the same values."""
    assert stable.adaptive.cached_channel == 0
    assert stable.adaptive.channels[0].basis.n_inputs == 2
    assert stable.adaptive.init_weights()[0].shape == (7, 1)
    per_reg = jm.scenarios.wing_rock(mu=85.0, potentials=[0.82] * 4 + [5.0] * 2)
    assert per_reg.adaptive.cached_channel is None
    a = jm.simulate(stable, T_SHORT)
    b = jm.simulate(per_reg, T_SHORT)
    np.testing.assert_array_equal(np.asarray(a.u), np.asarray(b.u))
    np.testing.assert_array_equal(np.asarray(a.W[0]), np.asarray(b.W[0]))
    assert float(jnp.max(jnp.abs(a.W[0]))) > 1e-3


def test_n_signals_equal_to_n_regressors_stays_per_regressor():
    """Taps (2, 0) of (φ, u) give 2 regressors from 2 signals: the basis is per regressor (its
    second potential belongs to the second φ tap), so the delay line must not cache."""
    kw = dict(mu=85.0, n_y_taps=2, n_u_taps=0)
    a = jm.scenarios.wing_rock(potentials=[0.82, 0.2], **kw)
    b = jm.scenarios.wing_rock(potentials=[0.82, 0.5], **kw)
    assert a.adaptive.cached_channel is None
    ra, rb = jm.simulate(a, T_SHORT, save=False), jm.simulate(b, T_SHORT, save=False)
    assert abs(float(ra.ise) - float(rb.ise)) > 1e-9  # the second potential is used


def test_legacy_raw_keys_work_like_typed_keys():
    noisy = jm.scenarios.wing_rock(mu=85.0, noise_psd=1e-5)
    a = jm.simulate(noisy, 0.5, jax.random.PRNGKey(3), save=False)
    b = jm.simulate(noisy, 0.5, jax.random.key(3), save=False)
    assert float(a.ise) == float(b.ise)
    raw = jm.sim.simulate_batch(noisy, 0.5, jax.random.split(jax.random.PRNGKey(3), 3))
    typed = jm.sim.simulate_batch(noisy, 0.5, jax.random.split(jax.random.key(3), 3))
    np.testing.assert_array_equal(np.asarray(raw.ise), np.asarray(typed.ise))


def test_simulate_inside_a_users_jit_with_closed_over_system(stable):
    """A top-level `simulate` compiles with its single-run options; inside a user's trace it
    must fall back to a plain nested jit (JAX refuses compiler options there), also when the
    system's arrays are concrete constants of that trace."""
    want = jm.simulate(stable, 0.5, save=False).ise
    got = jax.jit(lambda: jm.simulate(stable, 0.5, save=False).ise)()
    np.testing.assert_allclose(got, want, rtol=1e-12)


# --- the spacecraft's laws through the loop (Chapters 2-4)


def _sim_sc(sys, key=None, **kw):
    return jm.simulate(sys, T_SHORT, key=key, **kw)


def test_ch4_law_reduces_to_ch2_law():
    """With γ_W2 = γ_d = 0 and Λ = I the three-channel law (4.10), (4.18)–(4.20) gives the same
    trajectories as the single delay-line channel of (2.23) with the same numbers (with
    sensor noise on, same key)."""
    sys4 = spacecraft(chapter=4, noise=True, gamma_W2=0.0, gamma_d=0.0)
    a = sys4.adaptive
    single = jm.control.AdaptiveElement(
        a.channels[:1], a.error, a.mu, weight_rule=a.weight_rule, delay_line=a.delay_line
    )
    sys2 = eqx.tree_at(lambda s: s.adaptive, sys4, single)
    key = jax.random.key(11)
    r4, r2 = _sim_sc(sys4, key), _sim_sc(sys2, key)
    np.testing.assert_allclose(np.asarray(r4.y), np.asarray(r2.y), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(r4.u), np.asarray(r2.u), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(r4.W[0]), np.asarray(r2.W[0]), rtol=0, atol=1e-12)
    assert float(jnp.max(jnp.abs(r4.W[1]))) == 0.0 and float(jnp.max(jnp.abs(r4.W[2]))) == 0.0
    assert float(jnp.max(jnp.abs(r4.u_ad))) > 1e-4  # the adaptive element is active


def test_filtered_law_tends_to_unfiltered_as_tau_to_zero():
    """(3.1)–(3.2) → (2.23) as τ → 0 (Theorem 3.4.1, O(τ)): for τ ≫ dt the deviation of the
    weights shrinks ~linearly in τ (×4 per quartering), and for τ ≪ dt the discrete filter
    passes ỹ through."""
    base = _sim_sc(spacecraft(chapter=2), save=False)
    filt = spacecraft(chapter=2, filtered=True, tau=0.5)
    devs = []
    for tau in (0.4, 0.1, 0.025, 1e-5):
        r = _sim_sc(filt.replace(tau=tau), save=False)
        devs.append(float(jnp.max(jnp.abs(r.final_W[0] - base.final_W[0]))))
        devs_ise = float(jnp.abs(r.metrics.ise - base.metrics.ise))
    assert devs[0] > devs[1] > devs[2] > devs[3]
    assert 2.5 < devs[0] / devs[1] < 6 and 2.5 < devs[1] / devs[2] < 6
    assert devs[3] < 1e-12 and devs_ise < 1e-15


def test_vmap_over_spacecraft_lambda_and_keys_equals_a_loop():
    sys = spacecraft(chapter=4, noise=True)
    lams = jnp.array([[1.0, 1.0, 1.0], [1.2, 0.6, 1.2], [0.8, 1.1, 0.9], [1.5, 0.7, 1.0]])
    keys = jax.random.split(jax.random.key(3), 4)

    def run(lam, key):
        return _sim_sc(eqx.tree_at(lambda m: m.plant.Lambda, sys, lam), key)

    batch = jax.vmap(run)(lams, keys)
    for i in range(4):
        one = run(lams[i], keys[i])
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(batch)):
            assert b.shape == (4,) + a.shape and b.dtype == a.dtype
            np.testing.assert_allclose(np.asarray(b[i]), np.asarray(a), rtol=1e-11, atol=1e-13)
    assert len(set(np.asarray(batch.metrics.ise).round(12).tolist())) == 4


def test_grad_wrt_tau_matches_central_differences():
    """d ISE / dτ through the whole closed loop (filtered law (3.1)–(3.2), no noise)."""
    sys = spacecraft(chapter=2, filtered=True, tau=0.5)

    def loss(tau):
        s = sys.replace(tau=tau)
        r = jm.simulate(s, T_SHORT, save=False)
        return r.metrics.ise + jnp.sum(r.final_W[0] ** 2)

    tau0 = jnp.asarray(0.5)
    g = float(jax.grad(loss)(tau0))
    h = 1e-4
    fd = (float(loss(tau0 + h)) - float(loss(tau0 - h))) / (2 * h)
    assert np.isfinite(g) and g != 0.0
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_spacecraft_float32_agrees_with_float64():
    """The library respects the active precision: built and run in float32, the Ch. 2 loop
    agrees with float64 to 1 % in the ISE (4.8e-7: it is the integral of tracking errors of
    ~1e-4, where float32 round-off of q ~ 0.8 is 1e-7) and to 1e-4 in the weights (2 s)."""
    r64 = _sim_sc(spacecraft(chapter=2), save=False)
    with jax.enable_x64(False):
        r32 = _sim_sc(jm.scenarios.spacecraft(2), save=False)
        assert r32.final_W[0].dtype == jnp.float32 and r32.metrics.ise.dtype == jnp.float32
    np.testing.assert_allclose(float(r32.metrics.ise), float(r64.metrics.ise), rtol=1e-2)
    np.testing.assert_allclose(
        np.asarray(r32.final_W[0], float), np.asarray(r64.final_W[0]), rtol=0, atol=1e-4
    )
