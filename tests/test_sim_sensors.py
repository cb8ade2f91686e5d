"""Sensor noise: band-limited white noise (Simulink semantics), its draws and its use in the loop."""

import helpers
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import T_SHORT

import jaxmrac as jm

DT = 0.005


def test_noise_variance_equals_psd_over_dt():
    """Per-sample variance PSD/dt = 0.04 on each axis.

    With n = 40000 samples per axis the sample variance has relative standard deviation
    sqrt(2/(n-1)) = 0.71 %; the band ±4 % is 5.7 standard deviations, a false-failure rate
    below 1.2e-8 per axis (3.6e-8 for the three axes) over seeds. The seed is fixed (1234).
    """
    noise = helpers.spacecraft(3).noise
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
    sys = helpers.spacecraft(4, noise=True)
    k1, k2 = jax.random.key(7), jax.random.key(8)
    r1, r1b, r2 = (jm.simulate(sys, T_SHORT, key=k) for k in (k1, k1, k2))
    np.testing.assert_array_equal(np.asarray(r1.y), np.asarray(r1b.y))
    n1 = np.asarray(r1.y - r1.y_r)
    expect = np.asarray(jax.vmap(lambda k: sys.noise.sample(k1, k, DT))(jnp.arange(n1.shape[0])))
    np.testing.assert_allclose(n1, expect, rtol=0, atol=1e-14)
    n2 = np.asarray(r2.y - r2.y_r)
    assert not np.allclose(n1, n2)
    rho = np.corrcoef(n1.ravel(), n2.ravel())[0, 1]
    assert abs(rho) < 5.7 / np.sqrt(n1.size)  # false-failure rate < 1.2e-8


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
