r"""The tapped delay line of past outputs and inputs (thesis (2.9), §2.4).

The regressor of the delay-line basis is

$$\xi_k = [y_k^T,\ y_{k-D}^T,\ \dots,\ y_{k-(n_y-1)D}^T,\
           u_{k-1}^T,\ u_{k-1-D}^T,\ \dots,\ u_{k-1-(n_u-1)D}^T]^T,$$

with $D = d/\Delta t$ the delay in samples. Using $u_{k-1}$ (the thesis' $u(t - dt)$) in place of
$u_k$ avoids a fixed-point iteration, since $u_k$ depends on $\xi_k$.

Storage is one ring buffer of records $(y_k, u_{k-1})$, time-major with shape
`(n_buf, n_y + n_u)`, $n_{buf} = (\max(n_y, n_u) - 1) D + 1$: every tap is a whole multiple of
$D$ back from the newest record, so one write and one gather per step suffice and the buffer is
updated in place inside `lax.scan`. Before $t = 0$ the buffer holds the initial values
$(y_0, u_{-1})$, with $y_0$ the plant's noise-free output at $x_0$ (the simulation fills it
so): sample 0 itself records the measurement $y_0 + v_0$ where there is sensor noise.

A step **reads before it writes**: `read(state, k, rec)` gives $\xi_k$ from the buffer and the
new record (tap 0 *is* the new record, every other tap lies a whole multiple of $D$ back, in a
slot the write does not touch), and `write` stores the record afterwards. The simulation kernel
writes once per step, after its divergence check, so that freezing a diverged run selects one
record instead of the whole ring.
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .. import _validate
from ..ops import compute_once


class DelayLineState(NamedTuple):
    """The ring buffer of records $(y_k, u_{k-1})$, time-major: shape `(n_buf, n_y + n_u)`."""

    buf: Array


class DelayLine(eqx.Module):
    """A tapped delay line (2.9): a static description; its buffer is the `DelayLineState`.

    Arguments:
        n_y, n_u: output and input dimensions.
        n_y_taps, n_u_taps: number of taps of $y$ and of $u$ ($n_y$, $n_u$ of (2.9)).
        delay_samples: the delay $D = d / \\Delta t$ between taps, a whole number of samples.
    """

    n_y: int = eqx.field(static=True, converter=_validate.as_int)
    n_u: int = eqx.field(static=True, converter=_validate.as_int)
    n_y_taps: int = eqx.field(static=True, converter=_validate.as_int)
    n_u_taps: int = eqx.field(static=True, converter=_validate.as_int)
    delay_samples: int = eqx.field(static=True, converter=_validate.as_int)

    def __check_init__(self):
        for name in ("n_y", "n_u", "n_y_taps", "n_u_taps", "delay_samples"):
            _validate.integer(name, getattr(self, name), 0)
        if self.delay_samples < 1 and max(self.n_y_taps, self.n_u_taps) > 1:
            raise ValueError("delay_samples must be >= 1 when more than one tap is used")

    @property
    def n_buf(self) -> int:
        return (max(self.n_y_taps, self.n_u_taps, 1) - 1) * self.delay_samples + 1

    @property
    def n_regressors(self) -> int:
        return self.n_y * self.n_y_taps + self.n_u * self.n_u_taps

    def record(self, y: Float[Array, " n_y"], u_prev: Float[Array, " n_u"]) -> Array:
        """The record $(y_k, u_{k-1})$ that sample `k` stores."""
        return jnp.concatenate([y, u_prev])

    def init(self, rec0: Array) -> DelayLineState:
        """A buffer holding the record `rec0` (the initial $(y_0, u_{-1})$) in every slot."""
        return DelayLineState(jnp.broadcast_to(rec0, (self.n_buf,) + rec0.shape))

    def read(self, state: DelayLineState, k: Int[Array, ""], rec: Array) -> Float[Array, " n_xi"]:
        """$\\xi_k$ of (2.9), read *before* the record `rec` of sample `k` is written."""
        buf = state.buf
        n_taps = max(self.n_y_taps, self.n_u_taps)
        lags = jnp.arange(1, n_taps) * self.delay_samples
        slots = (k - lags) % self.n_buf
        if buf.ndim > 2:  # batch-trailing: the gather would redo the remainders per element
            slots = compute_once(slots)
        older = buf[slots]  # (n_taps - 1, n_y + n_u), newest first
        recs = jnp.concatenate([rec.astype(buf.dtype)[None], older])
        batch = recs.shape[2:]  # trailing batch axes (`jaxmrac.ops`), () for one run
        ys = recs[: self.n_y_taps, : self.n_y].reshape((-1,) + batch)
        us = recs[: self.n_u_taps, self.n_y :].reshape((-1,) + batch)
        return jnp.concatenate([ys, us])

    def write(self, state: DelayLineState, k: Int[Array, ""], rec: Array) -> DelayLineState:
        """Store the record `rec` of sample `k` in its slot `k mod n_buf`."""
        return DelayLineState(state.buf.at[k % self.n_buf].set(rec.astype(state.buf.dtype)))

    def slot(self, state: DelayLineState, k: Int[Array, ""]) -> Array:
        """The record held in the slot that sample `k` writes (before it writes)."""
        return state.buf[k % self.n_buf]
