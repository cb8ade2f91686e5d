"""Small dense products written out as multiply-adds (performance helpers of the hot loop).

Why: on XLA:CPU every `dot`, even 2×2, is emitted as its own operation (under `vmap`, a
YNNPACK custom fusion by default). Inside the simulation's `lax.scan` that is one more thing
dispatched per step and it keeps the loop from compiling into one kernel (DESIGN.md §6); with
YNNPACK off it is still a separate, unvectorised loop. Written out as a short sum of elementwise
products, a small product fuses with its neighbours: the batched wing-rock step became 1.45×
faster (116 → 80 ns per run-step, N = 512, one core).

**Batch-trailing convention.** Every helper here indexes the *leading* (event) axes only, so
that it also works on arrays with extra *trailing* batch axes, which broadcast: `matvec(A, x)`
takes `A` of shape `(n, k, *B)` and `x` of shape `(k, *B)` and returns `(n, *B)`, where a
shared operand has batch shape `(1,)`. `jaxmrac.sim.simulate_batch` runs the closed loop in
this layout (the batch on the last, contiguous axis: docs/performance.md); a single run has
no batch axes and sees the plain products.
"""

from __future__ import annotations

import jax.numpy as jnp

#: Inner dimensions up to this size are written out; larger ones use a dot (single run) or
#: a multiply-reduce over the leading axis (batch-trailing arrays).
UNROLL_MAX = 16


def matvec(A, x):
    """`A @ x` for `A` of shape `(n, k, *B)` and `x` of shape `(k, *B)`."""
    k = x.shape[0]
    if k > UNROLL_MAX:
        if A.ndim == 2 and x.ndim == 1:
            return A @ x
        return jnp.sum(A * x[None], axis=1)
    if k == 0:
        return jnp.zeros(A.shape[:1] + jnp.broadcast_shapes(A.shape[2:], x.shape[1:]),
                         jnp.result_type(A, x))  # fmt: skip
    out = A[:, 0] * x[0]
    for j in range(1, k):
        out = out + A[:, j] * x[j]
    return out


def vecmat(x, A):
    """`x @ A` (that is $A^T x$) for `x` of shape `(k, *B)` and `A` of shape `(k, n, *B)`."""
    k = x.shape[0]
    if k > UNROLL_MAX:
        if A.ndim == 2 and x.ndim == 1:
            return x @ A
        return jnp.sum(x[:, None] * A, axis=0)
    if k == 0:
        return jnp.zeros(A.shape[1:2] + jnp.broadcast_shapes(A.shape[2:], x.shape[1:]),
                         jnp.result_type(A, x))  # fmt: skip
    out = x[0] * A[0]
    for j in range(1, k):
        out = out + x[j] * A[j]
    return out


def eye_like(W):
    """The identity of `W`'s two leading axes, broadcastable against `W` (trailing axes 1)."""
    n, m = W.shape[:2]
    return jnp.eye(n, m, dtype=W.dtype).reshape((n, m) + (1,) * (W.ndim - 2))


def diagonal(W):
    """The diagonal of `W`'s two leading axes, shape `(min(n, m), *B)`."""
    return jnp.stack([W[i, i] for i in range(min(W.shape[0], W.shape[1]))])
