"""Basis functions (1.6)–(1.8), (2.72) against their literal formulas."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmrac.control import Activation, bipolar_sigmoid


def test_bipolar_sigmoid_equals_literal_form_and_does_not_overflow():
    z = np.linspace(-30, 30, 121)
    np.testing.assert_allclose(
        bipolar_sigmoid(z), (1 - np.exp(-z)) / (1 + np.exp(-z)), rtol=1e-12, atol=1e-15
    )
    # the literal form overflows at z = -1000 (exp(1000) = inf -> nan); ours gives -1
    assert float(bipolar_sigmoid(jnp.asarray(-1000.0))) == -1.0


def test_activation_sigmoid_with_potentials_scale_and_bias():
    a, s = np.array([0.82, 5.0]), np.array([np.pi / 2, 1.0])
    xi = np.array([0.7, -0.3])
    z = a * xi / s
    want = np.concatenate([[1.0], (1 - np.exp(-z)) / (1 + np.exp(-z))])
    np.testing.assert_allclose(Activation(a, s)(jnp.asarray(xi)), want, rtol=1e-12)


def test_activation_tanh_rbf_linear():
    xi = jnp.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(
        Activation([2.0] * 3, kind="tanh", bias=False)(xi), np.tanh(2 * np.asarray(xi)), rtol=1e-12
    )
    rbf = Activation([1.0] * 3, kind="rbf", bias=False, centres=0.5, widths=2.0)(xi)
    np.testing.assert_allclose(rbf, np.exp(-((np.asarray(xi) - 0.5) ** 2) / 2.0), rtol=1e-12)
    assert np.all(
        (np.asarray(rbf) > 0) & (np.asarray(rbf) <= 1)
    )  # bounded, unlike (1.8) as printed
    np.testing.assert_allclose(
        Activation([3.0] * 3, kind="linear", bias=False)(xi), 3 * np.asarray(xi)
    )


def test_activation_bad_input():
    with pytest.raises(ValueError, match="kind must be one of"):
        Activation([1.0], kind="relu")
    with pytest.raises(ValueError, match=r"scale must be a scalar or have shape \(2,\)"):
        Activation([1.0, 1.0], scale=[1.0, 2.0, 3.0])
