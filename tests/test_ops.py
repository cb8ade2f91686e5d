"""The written-out products of `jaxmrac.ops` against the plain formulas (NumPy), for single runs
and batch-trailing shapes, including empty and long (> UNROLL_MAX) inner dimensions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmrac import ops as _ops

jax.config.update("jax_enable_x64", True)

B = 5
# trailing batch shapes of (the matrix, the vector): a single run (none), both batched, either
# one shared by the runs (batch axis 1)
BATCHES = [((), ()), ((B,), (B,)), ((B,), (1,)), ((1,), (B,))]


@pytest.mark.parametrize("k", [0, 1, 16, 17, 49])
@pytest.mark.parametrize("bA, bx", BATCHES)
def test_products_equal_the_plain_formulas(k, bA, bx):
    rng = np.random.default_rng(k)
    n = 3
    A = rng.standard_normal((n, k) + bA)
    At = rng.standard_normal((k, n) + bA)
    x = rng.standard_normal((k,) + bx)
    y = rng.standard_normal((k,) + bA)
    xb = x[:, None]  # NumPy broadcasting of the event axes
    np.testing.assert_allclose(
        _ops.matvec(jnp.asarray(A), jnp.asarray(x)), np.sum(A * xb.swapaxes(0, 1), axis=1),
        rtol=1e-12, atol=1e-12,
    )  # fmt: skip
    np.testing.assert_allclose(
        _ops.vecmat(jnp.asarray(x), jnp.asarray(At)), np.sum(xb * At, axis=0),
        rtol=1e-12, atol=1e-12,
    )  # fmt: skip
    np.testing.assert_allclose(
        _ops.dot0(jnp.asarray(x), jnp.asarray(y)), np.sum(x * y, axis=0), rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        _ops.abs_sum0(jnp.asarray(At)), np.sum(np.abs(At), axis=0), rtol=1e-12, atol=1e-12
    )


def test_long_sums_propagate_nan_and_have_the_plain_gradient():
    rng = np.random.default_rng(0)
    z = jnp.asarray(rng.standard_normal((49, B)))
    W = jnp.asarray(rng.standard_normal((49, 3, B)))
    assert np.all(np.isnan(_ops.vecmat(z, W.at[7, 1, 2].set(jnp.nan))[1, 2]))
    assert np.isinf(_ops.abs_sum0(W.at[3, 0, 0].set(-jnp.inf))[0, 0])
    g = jax.grad(lambda W: jnp.sum(jnp.sin(_ops.vecmat(z, W))))(W)
    g_ref = jax.grad(lambda W: jnp.sum(jnp.sin(jnp.sum(z[:, None] * W, axis=0))))(W)
    np.testing.assert_allclose(g, g_ref, rtol=1e-12)
