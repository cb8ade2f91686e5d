r"""Sensor noise: band-limited white noise (Simulink semantics).

White noise of power spectral density $P$ sampled at $\Delta t$: each sample is
$v_k \sim \mathcal N(0, P/\Delta t)$, held over $[t_k, t_k + \Delta t)$, independent across
samples. One PRNG key per run; sample $k$ uses `fold_in(key, k)`, so a run is reproducible from
its key alone and independent of how a batch is chunked.

**How the normals are drawn** (``draw="float32"``, the default): the bits of output $i$ are the
threefry hash `fold_in(fold_in(key, k), i)` (JAX's counter-based generator, 32 of its bits
used), a uniform $u \in (-1, 1)$ on the $2^{23}$ odd multiples of $2^{-23}$ (symmetric, mean
exactly 0), and $z = \sqrt2\,\mathrm{erf}^{-1}(u)$ in float32, then scaled in the run's dtype.
That is what `jax.random.normal(key, shape, jnp.float32)` does, to float32 rounding: its tails
stop at $|z| = 5.33$ (probability $1\cdot10^{-7}$ per sample). On XLA:CPU it is several times
cheaper than `jax.random.normal` in float64, whose inverse error function and logarithm are not
vectorised there (`docs/performance.md`). ``draw="float64"`` uses
`jax.random.normal(fold_in(key, k), (p,), float64)`.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from .. import _validate

DRAWS = ("float32", "float64")


class BandLimitedWhiteNoise(eqx.Module):
    """Additive noise on the measured outputs.

    Arguments:
        psd: power spectral density per output, shape `(p,)`; 0 for a noiseless output
            (thesis §3.5, §4.6: $2\\cdot10^{-4}$ on the attitude).
        draw: ``"float32"`` (default) or ``"float64"``: the precision the standard normals
            are drawn in (module docstring); the sample is then scaled in the run's dtype.
    """

    psd: Float[Array, " p"]
    draw: str = eqx.field(static=True, default="float32")

    #: one key per run or a batch of keys (`sample`): runs in the batch-trailing layout
    batch_trailing: ClassVar[bool] = True

    def __init__(self, psd, *, draw="float32"):
        psd_ = _validate.float_array(psd, 1)
        _validate.check("psd", psd_, "nonnegative", what="band-limited white noise PSD")
        if draw not in DRAWS:
            raise ValueError(f"draw must be one of {DRAWS}, got {draw!r}")
        self.psd = psd_
        self.draw = draw

    def sample(self, key, k, dt):
        """$v_k$ for one run, or for a batch-trailing layout (`jaxmrac.ops`): with a batch of
        keys, shape `(N,)`, the samples come as `(p, N)`, each run's from its own key."""
        std = jnp.sqrt(self.psd / dt)
        p = self.psd.shape[0]

        def draw(key):
            return standard_normal(jax.random.fold_in(key, k), p, self.draw).astype(std.dtype)

        # one key: a typed key of shape (), or legacy raw key data of shape (2,)
        typed = jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key)
        if jnp.ndim(key) == (0 if typed else 1):
            return std * draw(key)
        return std * jax.vmap(draw, out_axes=-1)(key)


def standard_normal(key, p: int, draw: str = "float32"):
    """`p` independent N(0, 1) samples from `key` (module docstring)."""
    if draw == "float64":
        return jax.random.normal(key, (p,), jnp.float64)
    bits = jnp.stack([jax.random.key_data(jax.random.fold_in(key, i))[0] for i in range(p)])
    # 23 random bits m, then u = (2m + 1 - 2^23) 2^-23, in integers (exact; XLA may reassociate
    # float constants, and (2u - 3) + 2^-23 became 2u - 3 = -1 under jit)
    m = (bits >> 9).astype(jnp.int32)
    u = (2 * m + (1 - 2**23)).astype(jnp.float32) * jnp.float32(2.0**-23)
    return jnp.float32(2.0**0.5) * lax.erf_inv(u)
