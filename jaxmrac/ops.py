r"""Small array operations of the closed loop's hot path, and the batch-trailing convention.

**The batch-trailing convention.** Every function here indexes and reduces the *leading*
(event) axes of its arguments only, so that it works unchanged on arrays with extra *trailing*
batch axes, which broadcast: `matvec(A, x)` takes `A` of shape `(n, k, *B)` and `x` of shape
`(k, *B)` and returns `(n, *B)`; an operand that all runs share has batch shape `(1,)`. A
single run has no batch axes and sees the plain products. `jaxmrac.sim.simulate_batch` runs the
closed loop in this layout (the batch on the last, contiguous axis), so a plant, reference,
noise model or metric that follows the same rule (index `x[0]`, reduce with `sum0`/`max0`,
multiply with `matvec`/`vecmat`; never `x[..., 0]`, `@` or a full reduction) may declare
`batch_trailing = True` and run in it too.

**Why the products are written out.** On XLA:CPU a `dot`, even 2 × 2, is its own operation;
inside the simulation's `lax.scan` it is dispatched on its own every step and keeps the loop
from compiling into one kernel. Written out as a short sum of elementwise products, a small
product fuses with its neighbours. Long sums and values read by many consumers are made the
result of a `reduce` (`compute_once`), which XLA computes once instead of fusing them into
every consumer. The measurements behind each choice are in `docs/performance.md`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Inner dimensions up to this size are written out as they are; larger ones use a dot
#: (single run) or, on batch-trailing arrays, a written-out sum computed once (`_sum_terms`).
UNROLL_MAX = 16


def sum0(x):
    """The sum over the leading axis (the event axis of a batch-trailing array).

    A `reduce`, not a chain of adds: a chain is cheap enough that XLA:CPU fuses it into every
    consumer (the freeze selects every carry leaf on the finiteness sums); a reduce is computed
    once.
    """
    return jnp.sum(x, axis=0)


def max0(x):
    """The maximum over the leading axis, as `sum0` (NaN propagates)."""
    return jnp.max(x, axis=0)


def all_finite(x, n_event: int = 1):
    """Whether every entry of the `n_event` leading axes is finite, per trailing batch entry.

    Evaluated as the finiteness of their sum (`sum0`): a NaN or an infinity
    anywhere makes the sum non-finite; a sum that overflows although every entry is finite
    (entries of ~1e307) reads as non-finite too, which for a simulation is divergence anyway.
    """
    for _ in range(n_event):
        x = sum0(x)
    return jnp.isfinite(x)


def matvec(A, x):
    """`A @ x` for `A` of shape `(n, k, *B)` and `x` of shape `(k, *B)`."""
    k = x.shape[0]
    if k > UNROLL_MAX and A.ndim == 2 and x.ndim == 1:
        return A @ x
    if k == 0:
        return jnp.zeros(A.shape[:1] + jnp.broadcast_shapes(A.shape[2:], x.shape[1:]),
                         jnp.result_type(A, x))  # fmt: skip
    return _sum_terms([A[:, j] * x[j] for j in range(k)])


def vecmat(x, A):
    """`x @ A` (that is $A^T x$) for `x` of shape `(k, *B)` and `A` of shape `(k, n, *B)`."""
    k = x.shape[0]
    if k > UNROLL_MAX and A.ndim == 2 and x.ndim == 1:
        return x @ A
    if k == 0:
        return jnp.zeros(A.shape[1:2] + jnp.broadcast_shapes(A.shape[2:], x.shape[1:]),
                         jnp.result_type(A, x))  # fmt: skip
    return _sum_terms([x[j] * A[j] for j in range(k)])


def dot0(a, b):
    r"""$\sum_j a_j b_j$ over the leading axis of `a` and `b` (shapes `(k, *B)`)."""
    k = a.shape[0]
    if k > UNROLL_MAX and a.ndim == 1 and b.ndim == 1:
        return a @ b
    if k == 0:
        return jnp.zeros(jnp.broadcast_shapes(a.shape[1:], b.shape[1:]), jnp.result_type(a, b))
    return _sum_terms([a[j] * b[j] for j in range(k)])


def abs_sum0(x):
    r"""$\sum_j |x_j|$ over the leading axis (`sum0(abs(x))`; written out, `_sum_terms`, for more
    than `UNROLL_MAX` terms of an array with trailing axes)."""
    k = x.shape[0]
    if k <= UNROLL_MAX or x.ndim == 1:
        return sum0(jnp.abs(x))
    return _sum_terms([jnp.abs(x[j]) for j in range(k)])


def _sum_terms(terms):
    """The sum of `terms` (slices of the operands, so that XLA fuses each product with the
    sum), written out; with more than `UNROLL_MAX` terms (the callers take a dot or a reduce
    instead for single-run vectors), computed once (`compute_once`).

    Why slices: as a sum over the leading axis of a broadcast product, `sum0(x[:, None] * A)`,
    XLA:CPU writes the whole product to memory and reduces it in a separate loop; the
    written-out sum of sliced products is one vectorised loop over the outputs. Why once: a
    written-out sum is elementwise, so XLA would fuse it into every consumer.
    """
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    if len(terms) > UNROLL_MAX:
        out = compute_once(out)
    return out


def materialize(x, n_event: int):
    """`x`, computed once per step in a batch-trailing layout (identity without batch axes).

    Why: XLA:CPU fuses cheap elementwise producers into every consumer, and into a consumer
    that broadcasts them (the rank-one update of a weight block) it recomputes them for every
    element. A `reduce` is not fused into its consumers, so `x` goes through a sum over a pair
    `(x, -0.0)`: the same value (a -0.0 turns into +0.0), computed once.
    (`lax.optimization_barrier` does not do this on XLA:CPU: it is removed before fusion.)
    """
    if x.ndim <= n_event:
        return x
    return compute_once(x)


@jax.custom_jvp
def after(x, dep):
    r"""`x`, whose *tangent* gets a data dependence on the tangent of `dep` that XLA keeps:
    $\dot x + 0 \cdot \sum_i \dot{dep}_i$ (a sum over the leading axis of `dep`). The value,
    and so every simulation, is unchanged: `after` is the identity outside `jax.jvp`.

    Why: the delay line reads its taps from the ring buffer, then writes the new record into
    it in place. XLA:CPU writes in place only where the write comes after every read in the
    data flow, and otherwise copies the whole ring every step. The write of the values
    follows the reads (the freeze depends on the control, which depends on the taps); under
    `jax.jvp` the tangent of the record does not depend on the tangents of the taps, and the
    tangent ring was copied twice per step: more than half of a forward-mode gradient's time
    for the wing rock (`docs/tuning.md`). `lax.optimization_barrier` does not order them.
    The added term is exactly zero where the tangents of `dep` are finite (a -0.0 in the
    tangent may turn into +0.0); where they are not, the tangent of `x` is NaN too, as every
    tangent computed from `dep` already is.
    """
    return x


@after.defjvp
def _after_jvp(primals, tangents):
    x, _ = primals
    dx, ddep = tangents
    if ddep.ndim == 0:
        return x, dx
    return x, dx + jnp.zeros((), dx.dtype) * sum0(ddep).astype(dx.dtype)


def compute_once(x):
    """`x` as the result of a `reduce` (see `materialize`), whatever its shape."""
    if x.dtype == jnp.bool_:
        return jnp.any(jnp.stack([x, jnp.zeros_like(x)]), axis=0)
    if jnp.issubdtype(x.dtype, jnp.integer):
        return jnp.sum(jnp.stack([x, jnp.zeros_like(x)]), axis=0, dtype=x.dtype)
    return jnp.sum(jnp.stack([x, jnp.full_like(x, -0.0)]), axis=0)


def eye_like(W):
    """The identity of `W`'s two leading axes, broadcastable against `W` (trailing axes 1)."""
    n, m = W.shape[:2]
    return jnp.eye(n, m, dtype=W.dtype).reshape((n, m) + (1,) * (W.ndim - 2))


def diagonal(W):
    """The diagonal of `W`'s two leading axes, shape `(min(n, m), *B)`."""
    return jnp.stack([W[i, i] for i in range(min(W.shape[0], W.shape[1]))])
