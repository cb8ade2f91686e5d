"""Error signals (2.17), the classical state error, and the filter cascade (3.2)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

from jaxmrac.control import AdaptiveInputs, FilteredError, OutputError, StateError

DT = 0.005


def _inputs(**kw):
    z = jnp.zeros(0)
    base = dict(delay_line=z, observer_state=z, u_x=z, u_r=z, state=z, y=z, y_hat=z, x_m=z)
    return AdaptiveInputs(**{**base, **kw})


def test_output_and_state_error():
    M = np.array([[2.0, -1.0]])
    y, yh = np.array([0.3, 0.7]), np.array([0.1, 0.2])
    _, e, e_law = OutputError(M).step(None, (), _inputs(y=jnp.asarray(y), y_hat=jnp.asarray(yh)))
    np.testing.assert_allclose(e, M @ (y - yh), rtol=1e-15)
    assert e_law is e
    E = np.array([[0.5, 1.5]])
    x, xm = np.array([1.0, -2.0]), np.array([0.5, 0.5])
    _, e, _ = StateError(E).step(None, (), _inputs(state=jnp.asarray(x), x_m=jnp.asarray(xm)))
    np.testing.assert_allclose(e, E @ (x - xm), rtol=1e-15)


@pytest.mark.parametrize("order", [1, 3])
def test_filter_cascade_is_the_discretised_first_order_section(order):
    """Each section is ỹ_f,k = a ỹ_f,k-1 + (1 - a) ỹ_k, a = exp(-dt/τ): independently,
    scipy.signal.lfilter([1 - a], [1, -a]) applied `order` times."""
    tau = 0.3
    f = FilteredError(OutputError(1.0), tau, order)
    a = float(f.discretise(DT))
    assert a == pytest.approx(np.exp(-DT / tau), rel=1e-15)
    x = np.random.default_rng(0).normal(size=200)

    def body(state, xk):
        state, e, e_law = f.step(a, state, _inputs(y=xk[None], y_hat=jnp.zeros(1)))
        return state, (e[0], e_law[0])

    _, (e, e_law) = jax.lax.scan(body, f.init(), jnp.asarray(x))
    want = x
    for _ in range(order):
        want = scipy.signal.lfilter([1 - a], [1, -a], want)
    np.testing.assert_allclose(e, x, rtol=1e-15)
    np.testing.assert_allclose(e_law, want, rtol=1e-12, atol=1e-14)


def test_filter_bad_input():
    with pytest.raises(ValueError, match="tau must be a finite number > 0"):
        FilteredError(OutputError(1.0), 0.0)
    with pytest.raises(ValueError, match=r"order \(the filter sections\) must be a positive int"):
        FilteredError(OutputError(1.0), 0.5, 0)
