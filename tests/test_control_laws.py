"""The adaptive element: weight-update rules (2.23), (4.18)–(4.20) against independent
formulas, the weight bound check, named blocks, and its bad input."""

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from helpers import MatmulError, spacecraft, wing_rock

import jaxmrac as jm
from jaxmrac.control import Activation, AdaptiveElement, Channel, DelayLine, OutputError

DT = 0.005


@eqx.filter_jit
def _step_weights(element, W, z, e, dt):
    return element.advance(W, z, e, dt)[0]


def test_euler_rule_is_forward_euler_of_the_printed_law():
    """`weight_rule="euler"`: W + dt·γ[ζeᵀ − σW − ζζᵀW/(2μ)] of (2.23), written out in NumPy."""
    a = spacecraft(2, weight_rule="euler").adaptive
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
    a = spacecraft(4).adaptive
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


def test_weight_bound_flags_exactly_the_non_finite_updates():
    """`advance` flags a step by a bound, not by a pass over the new weights: check it against
    the plain test on random weights, with NaN / inf / huge inputs planted."""
    a = wing_rock(mu=85.0).adaptive
    rng = np.random.default_rng(0)
    W = (jnp.asarray(rng.normal(size=(7, 1))),)
    z = (jnp.asarray(rng.uniform(-1, 1, size=7)),)
    for rule in ("euler", "zoh"):
        el = AdaptiveElement(a.channels, a.error, a.mu, delay_line=a.delay_line, weight_rule=rule)
        for e, finite in (([0.3], True), ([-2e3], True), ([np.nan], False), ([np.inf], False)):
            new, ok = el.advance(W, z, jnp.asarray(e), 0.005)
            assert bool(ok) == finite == bool(jnp.all(jnp.isfinite(new[0]))), (rule, e)
        # conservative near overflow: weights within 2**16 of the largest float count as diverged
        new, ok = el.advance(W, z, jnp.asarray([1e303]), 0.005)
        assert not bool(ok) and bool(jnp.all(jnp.isfinite(new[0])))


def test_euler_bound_covers_the_intermediates_of_the_update():
    """Forward Euler computes W + dt γ(ζqᵀ − σW): σW or ζqᵀ can overflow although
    α = 1 − dtγσ and dtγζqᵀ would not; the flag must say so (found in review)."""
    lin = Activation([1.0], kind="linear", bias=False)
    for gamma, sigma, W, z, e, dt in (
        (1e-9, 1e9, 1e300, 1.0, 0.0, 1.0),  # σW overflows, α = 0
        (1e-10, 0.0, 0.0, 1e155, 1e155, 1e-2),  # ζq overflows before the multiplication by γ
    ):
        el = AdaptiveElement([Channel(lin, gamma, sigma, source="u_r")], 1.0, jnp.inf)
        new, ok = el.advance((jnp.array([[W]]),), (jnp.array([z]),), jnp.array([e]), dt)
        assert not bool(jnp.all(jnp.isfinite(new[0]))) and not bool(ok)


def test_block_names_and_their_gain_names():
    a = spacecraft(4).adaptive
    assert a.names == ("W1", "W2", "D")
    names = set(a.parameters())
    assert {"gamma_W1", "sigma_W1", "gamma_W2", "sigma_W2", "gamma_d", "sigma_d"} <= names
    assert {"gamma", "sigma", "mu", "M"} <= names and "tau" not in names
    assert "tau" in spacecraft(3).adaptive.parameters()
    with pytest.raises(ValueError, match="channel names must be unique"):
        ch = Channel(Activation([1.0]), 1.0, 0.0, source="u_r", name="W2")
        AdaptiveElement([ch, ch], 1.0, 1.0)
    with pytest.raises(ValueError, match="name must be an identifier"):
        Channel(Activation([1.0]), 1.0, 0.0, name="W 1")


def test_per_signal_cache_only_for_one_channel():
    dl = DelayLine(n_y=1, n_u=1, n_y_taps=4, n_u_taps=2, delay_samples=30)
    chs = [Channel(Activation([0.82, 5.0]), 1000.0, 0.0), Channel(Activation([1.0] * 6), 1.0, 0.0)]
    with pytest.raises(ValueError, match="only a single delay-line channel"):
        AdaptiveElement(chs, 1.0, 70.0, delay_line=dl)


def test_basis_size_mismatch():
    dl = DelayLine(n_y=1, n_u=1, n_y_taps=4, n_u_taps=2, delay_samples=30)
    ch = Channel(Activation([0.82] * 5), 1000.0, 0.0)
    with pytest.raises(
        ValueError, match="delay-line basis has 5 inputs but the delay line gives 6"
    ):
        AdaptiveElement([ch], OutputError(1.0), 70.0, delay_line=dl)
    with pytest.raises(ValueError, match="a 'delay_line' channel needs delay_line"):
        AdaptiveElement([ch], 1.0, 70.0)


@pytest.mark.parametrize("name", ["gamma", "sigma"])
def test_negative_gains(name):
    kw = {"gamma": 1000.0, "sigma": 0.0, name: -1.0}
    with pytest.raises(ValueError, match=f"{name} must be a finite number >= 0"):
        Channel(Activation([0.82]), **kw)


def test_mu_and_mu_divisor_must_be_positive():
    ch = Channel(Activation([0.82, 0.82]), 1000.0, 0.0, source="observer_state")
    with pytest.raises(ValueError, match="mu_divisor must be a finite number > 0"):
        AdaptiveElement([ch], 1.0, 70.0, mu_divisor=0.0)
    with pytest.raises(ValueError, match="mu must be a number > 0"):
        AdaptiveElement([ch], 1.0, -1.0)
    with pytest.raises(ValueError, match="weight_rule must be one of"):
        AdaptiveElement([ch], 1.0, 70.0, weight_rule="rk4")


def test_a_users_error_signal_plugs_in():
    """An error-signal Module of one's own (init / discretise / step / m) is used as given: it
    gives the run of the library's `OutputError` with the map 2 M."""
    s = wing_rock(mu=85.0)
    a = s.adaptive
    mine = AdaptiveElement(a.channels, MatmulError(a.error.M, 2.0), a.mu, delay_line=a.delay_line)
    lib = AdaptiveElement(a.channels, OutputError(2.0 * a.error.M), a.mu, delay_line=a.delay_line)
    r1 = jm.simulate(eqx.tree_at(lambda m: m.adaptive, s, mine), 1.0, save=False)
    r2 = jm.simulate(eqx.tree_at(lambda m: m.adaptive, s, lib), 1.0, save=False)
    np.testing.assert_allclose(r1.final_W[0], r2.final_W[0], rtol=1e-12, atol=1e-15)
    assert float(jnp.max(jnp.abs(r1.final_W[0]))) > 1e-3


@pytest.mark.parametrize("rule", ["zoh", "euler"])
def test_carried_bound_covers_the_weights_and_flags_as_the_pass_does(rule):
    # `step` carries B_k >= sum_i |W_ij| instead of summing the weights each step: over a
    # growing, then exploding sequence of errors, it stays above the sum (to rounding) and
    # the status equals that of the pass over the weights, step by step
    a = spacecraft(4, weight_rule=rule).adaptive
    rng = np.random.default_rng(5)
    W = a.init_weights()
    bounds = a.init().bound
    assert [b is None for b in bounds] == [c.diagonal for c in a.channels]

    @eqx.filter_jit
    def both(W, bounds, z, e):
        return a.advance(W, z, e, DT), a._advance(W, z, e, DT, bounds)

    flagged = None
    for k in range(400):
        z = tuple(jnp.asarray(rng.uniform(-1, 1, size=w.shape[0])) for w in W)
        scale = 1.0 if k < 200 else 10.0 ** min(3 * (k - 200), 305)  # bounded, then huge
        e = jnp.asarray(rng.normal(size=3) * scale)
        (W_pass, ok_pass), (W_new, ok_new, bounds) = both(W, bounds, z, e)
        assert bool(ok_new) == bool(ok_pass), k
        if not bool(ok_pass):
            flagged = k
            break
        for Wb, Wp in zip(W_new, W_pass):
            np.testing.assert_array_equal(np.asarray(Wb), np.asarray(Wp))
        for c, Wb, b in zip(a.channels, W_new, bounds):
            if not c.diagonal:
                col = np.abs(np.asarray(Wb)).sum(axis=0)
                assert np.all(np.asarray(b) >= col * (1 - 1e-12)), (k, np.asarray(b), col)
                if k == 199:  # and not loose: sums of |increments| against a random walk
                    assert np.all(np.asarray(b) < 100.0 * col), (np.asarray(b), col)
        W = W_new
    assert flagged is not None and flagged > 200  # the explosion, not the bounded part
