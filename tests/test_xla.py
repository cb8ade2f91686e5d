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


CACHE_SCRIPT = """
import sys, jax
jax.config.update("jax_enable_x64", True)
import jaxmrac as jm
print(jm.enable_compilation_cache())
res = jm.simulate(jm.scenarios.wing_rock(mu=85.0), 0.5, save=False)
print(repr(float(res.metrics.ise)), repr(float(res.metrics.max_abs_u)))
"""


def _run_cache_script(tmp_path, **env):
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "JAXMRAC_NO_CACHE"} | env
    out = subprocess.run(
        [sys.executable, "-c", CACHE_SCRIPT], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.splitlines()


def test_compilation_cache_is_written_then_read_with_the_same_results(tmp_path):
    """Two processes: the first compiles and writes the cache folder, the second loads from it
    (nothing new written) and computes the same numbers bitwise; JAXMRAC_NO_CACHE=1 leaves a
    folder untouched."""
    folder = tmp_path / "xla"
    first = _run_cache_script(tmp_path, JAXMRAC_CACHE_DIR=str(folder))
    assert first[0] == str(folder)
    entries = sorted(p.name for p in folder.iterdir())
    assert entries  # the simulation's programs
    second = _run_cache_script(tmp_path, JAXMRAC_CACHE_DIR=str(folder))
    assert second == first
    assert sorted(p.name for p in folder.iterdir()) == entries  # all read, none compiled anew
    off = tmp_path / "off"
    third = _run_cache_script(tmp_path, JAXMRAC_CACHE_DIR=str(off), JAXMRAC_NO_CACHE="1")
    assert third[0] == "None" and third[1:] == first[1:] and not off.exists()


def test_compilation_cache_folder_that_cannot_be_made_warns(monkeypatch):
    monkeypatch.delenv("JAXMRAC_NO_CACHE", raising=False)
    with pytest.warns(RuntimeWarning, match="no compilation cache, cannot create /proc/x"):
        assert jm.enable_compilation_cache("/proc/x/xla") is None
    monkeypatch.setenv("JAXMRAC_NO_CACHE", "1")
    assert jm.enable_compilation_cache("/proc/x/xla") is None
