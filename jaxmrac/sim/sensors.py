r"""Sensor noise: band-limited white noise (Simulink semantics).

White noise of power spectral density $P$ sampled at $\Delta t$: each sample is
$v_k \sim \mathcal N(0, P/\Delta t)$, held over $[t_k, t_k + \Delta t)$, independent across
samples. One PRNG key per run; sample $k$ uses `fold_in(key, k)`, so a run is reproducible from
its key alone and independent of how a batch is chunked.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


class BandLimitedWhiteNoise(eqx.Module):
    """Additive noise on the measured outputs.

    Arguments:
        psd: power spectral density per output, shape `(p,)`; 0 for a noiseless output
            (thesis §3.5, §4.6: $2\\cdot10^{-4}$ on the attitude).
    """

    psd: Float[Array, " p"]

    def __init__(self, psd):
        psd_ = jnp.atleast_1d(jnp.asarray(psd, dtype=float))
        try:
            bad = bool(jnp.any(psd_ < 0) | ~jnp.all(jnp.isfinite(psd_)))
        except jax.errors.ConcretizationTypeError:
            bad = False
        if bad:
            raise ValueError(f"psd must be finite and >= 0, got {psd}")
        self.psd = psd_

    def sample(self, key, k, dt):
        """$v_k$ for one run, or for a batch-trailing layout (`jaxmrac._ops`): with a batch of
        keys, shape `(N,)`, the samples come as `(p, N)`, each run's from its own key."""
        std = jnp.sqrt(self.psd / dt)
        p = self.psd.shape[0]

        def draw(key):
            return jax.random.normal(jax.random.fold_in(key, k), (p,), std.dtype)

        if jnp.ndim(key) == 0:
            return std * draw(key)
        return std * jax.vmap(draw, out_axes=-1)(key)
