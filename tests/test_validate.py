"""`jaxmrac._validate`'s array converters: the same arrays as the `jnp` route, without
compiling anything for a concrete input (start-up time)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmrac import _validate

INPUTS = [
    0.5,
    3,
    True,
    [1.0, 2.0],
    [[1, 2], [3, 4]],
    np.arange(6.0).reshape(2, 3),
    np.arange(4, dtype=np.float32),
    np.arange(4, dtype=np.int64),
    np.array([True, False]),
    np.float64(2.5),
    jnp.arange(3.0),
    jnp.asarray(1.5, jnp.bfloat16),
]


@pytest.mark.parametrize("x", INPUTS, ids=lambda x: type(x).__name__)
@pytest.mark.parametrize("ndmin", [0, 1, 2])
def test_float_array_equals_the_jnp_route(x, ndmin):
    want = jnp.asarray(x, dtype=float)
    want = want.reshape((1,) * (ndmin - want.ndim) + want.shape) if want.ndim < ndmin else want
    got = _validate.float_array(x, ndmin)
    assert isinstance(got, jax.Array) and got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.parametrize("x", INPUTS, ids=lambda x: type(x).__name__)
def test_floating_keeps_a_floating_precision_as_the_jnp_route(x):
    a = jnp.asarray(x)
    want = a if jnp.issubdtype(a.dtype, jnp.floating) else a.astype(float)
    got = _validate.floating(x)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(np.asarray(got, np.float64), np.asarray(want, np.float64))


def test_concrete_inputs_compile_nothing_and_tracers_pass_through():
    compiled = []

    def listen(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(kw.get("fun_name"))

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:  # (shapes no other test uses: the jnp route would compile a conversion for each)
        _validate.float_array(np.ones((7, 13), np.int32), 2)
        _validate.float_array([[0.25] * 11] * 5)
        _validate.floating(np.ones((3, 17)))
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert compiled == []
    out = jax.jit(lambda t: _validate.float_array(t, 2) + _validate.floating(t))(jnp.arange(3.0))
    np.testing.assert_array_equal(np.asarray(out), [[0.0, 2.0, 4.0]])
    with pytest.raises(TypeError):  # (not numbers: the jnp route's own error)
        _validate.float_array(object())


@pytest.mark.parametrize(
    "x,want",
    [
        (np.float32(0.001), 0.001),
        (jnp.float32(0.005), 0.005),
        (np.float16(0.1), 0.1),
        (np.array(0.15, np.float32), 0.15),
        (np.float32(np.inf), np.inf),
        (np.float64(0.1 + 0.2), 0.1 + 0.2),  # (float64: as float() reads it)
        (3, 3.0),
    ],
)
def test_to_float_reads_a_float32_as_the_decimal_written(x, want):
    got = _validate.to_float(x)
    assert type(got) is float and got == want
    dtype = np.asarray(x).dtype  # (the same number in x's dtype: nothing but the reading)
    assert np.asarray(got, dtype) == np.asarray(x)
    assert _validate.number("x", x, "nonnegative", finite=False) == want


def test_to_float_refuses_a_tracer():
    with pytest.raises(TypeError):
        jax.jit(lambda t: _validate.to_float(t))(jnp.float32(1.0))
