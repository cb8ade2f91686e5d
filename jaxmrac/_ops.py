"""Small dense products written out as multiply-adds (performance helpers of the hot loop).

Why: on XLA:CPU every `dot`, even 2×2, is emitted as its own operation (under `vmap`, a
YNNPACK custom fusion by default). Inside the simulation's `lax.scan` that is one more thing
dispatched per step and it keeps the loop from compiling into one kernel (DESIGN.md §6); with
YNNPACK off it is still a separate, unvectorised loop. Written out as a short sum of elementwise
products, a small product fuses with its neighbours: the batched wing-rock step became 1.45×
faster (116 → 80 ns per run-step, N = 512, one core). Products with a large inner dimension
keep the real dot.
"""

from __future__ import annotations

import jax.numpy as jnp

#: Inner dimensions up to this size are written out; larger ones use a dot.
UNROLL_MAX = 16


def matvec(A, x):
    """`A @ x` for a matrix `A` of shape (n, k) and a vector `x` of shape (k,)."""
    k = x.shape[-1]
    if k > UNROLL_MAX:
        return A @ x
    if k == 0:
        return jnp.zeros(A.shape[:-1], jnp.result_type(A, x))
    out = A[:, 0] * x[0]
    for j in range(1, k):
        out = out + A[:, j] * x[j]
    return out


def vecmat(x, A):
    """`x @ A` (that is $A^T x$) for `x` of shape (k,) and `A` of shape (k, n)."""
    k = x.shape[-1]
    if k > UNROLL_MAX:
        return x @ A
    if k == 0:
        return jnp.zeros(A.shape[1:], jnp.result_type(A, x))
    out = x[0] * A[0]
    for j in range(1, k):
        out = out + x[j] * A[j]
    return out
