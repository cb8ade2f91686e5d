"""The written-out products of `jaxmrac.ops` against the plain formulas (NumPy), for single runs
and batch-trailing shapes, including empty and long (> UNROLL_MAX) inner dimensions; `after`
(the identity, whose tangent orders a ring buffer's write after its reads)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import loop_copies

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


def test_after_is_the_identity_with_the_plain_tangent():
    x = jnp.asarray([1.5, -0.0, 3.0])
    dep = jnp.asarray([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(_ops.after(x, dep), x)
    for empty in (jnp.zeros((0, 3)), jnp.asarray(2.0)):  # nothing to depend on
        _, dy = jax.jvp(_ops.after, (x, empty), (x, jnp.ones_like(empty)))
        np.testing.assert_array_equal(dy, x)
    y, dy = jax.jvp(_ops.after, (x, dep), (jnp.asarray([1.0, 2.0, 3.0]), 7.0 * dep))
    np.testing.assert_array_equal(y, x)
    np.testing.assert_array_equal(dy, [1.0, 2.0, 3.0])
    gx, gdep = jax.grad(lambda x, d: jnp.sum(jnp.sin(_ops.after(x, d))), (0, 1))(x, dep)
    np.testing.assert_array_equal(gx, jnp.cos(x))
    np.testing.assert_array_equal(gdep, jnp.zeros_like(dep))


def _ring_loop(tie):
    """A delay line in miniature: read three taps of a ring, write the new record (batch
    trailing, 8 runs), as `jaxmrac.sim`'s kernel does."""
    n = 31

    def step(c, k):
        x, buf = c
        older = buf[(k - jnp.array([10, 20, 30])) % n]
        rec = jnp.stack([x, jnp.sin(x)])
        xn = x + 0.01 * jnp.tanh(jnp.sum(older, axis=(0, 1)) + rec[0])
        keep = jnp.abs(xn) < 10  # the freeze: the value written depends on the taps
        rec = jnp.where(keep, _ops.after(rec, older) if tie else rec, buf[k % n])
        return (jnp.where(keep, xn, x), buf.at[k % n].set(rec)), None

    def run(p):
        c = (p * jnp.ones(8), jnp.zeros((n, 2, 8)))
        return jnp.sum(jax.lax.scan(step, c, jnp.arange(100))[0][0])

    return run


def _ring_copies(f, p):
    hlo = jax.jit(f).lower(p).compile().as_text()
    return [s for s in loop_copies(hlo) if ",31," in s or "[31," in s]


def test_after_keeps_the_tangent_ring_in_place_under_jacfwd():
    # the ring is written in place (no copy of it in the loop) in the primal and, with the
    # tangent of the record tied to the tangents of the taps, under forward-mode AD; without
    # the tie XLA:CPU copies the tangent ring (jax 0.10.2: twice per step). If a future XLA
    # orders the write by itself, the second assertion fails and `after` can go.
    p = jnp.asarray([0.3, 0.4])
    tied, plain = _ring_loop(tie=True), _ring_loop(tie=False)
    assert not _ring_copies(lambda p: tied(p[0] * p[1]), p)
    assert not _ring_copies(jax.jacfwd(lambda p: tied(p[0] * p[1])), p)
    assert _ring_copies(jax.jacfwd(lambda p: plain(p[0] * p[1])), p)
    g = jax.jacfwd(lambda p: tied(p[0] * p[1]))(p)
    g_plain = jax.jacfwd(lambda p: plain(p[0] * p[1]))(p)
    np.testing.assert_allclose(g, g_plain, rtol=1e-14)
