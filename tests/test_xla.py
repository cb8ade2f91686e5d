"""`jaxmrac.configure_cpu`: the XLA:CPU flags it sets and when it may be called."""

import os

import jax.numpy as jnp
import pytest

import jaxmrac as jm
from jaxmrac import _xla


def test_configure_cpu_merges_flags(monkeypatch):
    monkeypatch.setattr(_xla, "_backend_initialised", lambda: False)
    monkeypatch.setenv(
        "XLA_FLAGS",
        "--xla_dump_hlo_as_text --xla_force_host_platform_device_count=8 "
        "--xla_backend_extra_options=foo=1",
    )
    flags = jm.configure_cpu(n_devices=2).split()
    assert os.environ["XLA_FLAGS"].split() == flags
    assert "--xla_dump_hlo_as_text" in flags  # the user's flags are kept
    assert "--xla_force_host_platform_device_count=2" in flags  # replaced, not duplicated
    assert sum(f.startswith("--xla_force_host_platform_device_count") for f in flags) == 1
    assert (
        "--xla_backend_extra_options=foo=1,xla_cpu_small_while_loop_byte_threshold=" + str(10**15)
    ) in flags
    assert "--xla_cpu_prefer_vector_width=512" in flags
    assert "--xla_cpu_experimental_ynn_fusion_type=" in flags
    with pytest.raises(ValueError, match="n_devices must be a positive int"):
        jm.configure_cpu(n_devices=0)


def test_configure_cpu_after_backend_start_is_an_error():
    jnp.zeros(1).block_until_ready()  # the backend is running now
    with pytest.raises(RuntimeError, match="before JAX initialises its backend"):
        jm.configure_cpu()
