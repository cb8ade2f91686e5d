"""The tapped delay line (2.9): exact past samples, read before write."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmrac.control import DelayLine


def test_taps_are_exact_past_samples_read_before_write():
    D, n_y_taps, n_u_taps = 3, 4, 2
    dl = DelayLine(n_y=2, n_u=1, n_y_taps=n_y_taps, n_u_taps=n_u_taps, delay_samples=D)
    rng = np.random.default_rng(0)
    ys, us = rng.normal(size=(30, 2)), rng.normal(size=(30, 1))
    y0, u_init = ys[0], np.zeros(1)
    state = dl.init(dl.record(jnp.asarray(y0), jnp.asarray(u_init)))
    assert state.buf.shape == (dl.n_buf, 3) == ((4 - 1) * D + 1, 3)

    def y_at(j):  # before t = 0 the line holds y(0)
        return ys[j] if j >= 0 else y0

    def u_at(j):  # u_{k-1}; before the start it holds u_{-1} = 0
        return us[j] if j >= 0 else u_init

    for k in range(30):
        u_prev = u_init if k == 0 else us[k - 1]
        rec = dl.record(jnp.asarray(ys[k]), jnp.asarray(u_prev))
        xi = np.asarray(dl.read(state, k, rec))  # before the write
        state = dl.write(state, k, rec)
        want = np.concatenate(
            [y_at(k - i * D) for i in range(n_y_taps)]
            + [u_at(k - 1 - i * D) for i in range(n_u_taps)]
        )
        np.testing.assert_array_equal(xi, want)
        np.testing.assert_array_equal(np.asarray(dl.slot(state, k)), np.asarray(rec))


def test_bad_sizes():
    with pytest.raises(ValueError, match="n_y_taps must be a non-negative int"):
        DelayLine(n_y=1, n_u=1, n_y_taps=-1, n_u_taps=2, delay_samples=3)
    with pytest.raises(ValueError, match="delay_samples must be >= 1"):
        DelayLine(n_y=1, n_u=1, n_y_taps=4, n_u_taps=2, delay_samples=0)
