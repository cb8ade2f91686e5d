"""XLA:CPU settings for fast closed-loop simulation (measured in `docs/performance.md`).

XLA reads `XLA_FLAGS` once, when JAX first creates its backend, so these settings must be made
before any computation (or `jax.devices()`) runs: call `configure_cpu` at the top of a script or
notebook, right after the imports.
"""

from __future__ import annotations

import os
import sys


def configure_cpu(
    n_devices: int | None = None,
    *,
    vector_width: int | None = 512,
    single_kernel_loops: bool = True,
    library_fusions: bool = False,
) -> str:
    """Set `XLA_FLAGS` for fast simulation on the CPU; returns the flags now in force.

    Arguments:
        n_devices: number of host devices XLA:CPU exposes
            (``--xla_force_host_platform_device_count``). `jaxmrac.sim.simulate_batch` shards a
            batch over all devices, one per core: the default runtime uses a second core only
            in part, sharding over host devices uses it fully. Default: the number of CPU cores
            (`os.cpu_count()`).
        vector_width: preferred SIMD width in bits (``--xla_cpu_prefer_vector_width``); 512 lets
            AVX-512 machines use their full width on batched runs. None leaves XLA's default.
        single_kernel_loops: compile each `lax.scan` over time into one kernel
            (``xla_cpu_small_while_loop_byte_threshold``). Without it XLA:CPU dispatches every
            fusion of the loop body separately on every step, which dominates a single run and
            small batches.
        library_fusions: let XLA:CPU hand dots and reductions to YNNPACK
            (``--xla_cpu_experimental_ynn_fusion_type``). Off by default: in a batched
            simulation the plants' small matrix products and the divergence check's reductions
            became YNNPACK calls, which cannot be part of a single-kernel loop. Large dense
            products, which YNNPACK speeds up, do not occur in the loop.

    The measured effect of each setting is in `docs/performance.md`.

    Flags already in `XLA_FLAGS` are kept; those set here replace earlier values of the same
    flag.

    Raises:
        RuntimeError: if the JAX backend is already initialised (the flags would be ignored);
            call `configure_cpu` before anything runs a JAX computation.
    """
    if _backend_initialised():
        raise RuntimeError(
            "configure_cpu() must be called before JAX initialises its backend (before any "
            "computation, jax.devices(), jax.device_put, ...); XLA reads XLA_FLAGS only once. "
            "Call it at the top of the script or notebook, or restart the kernel."
        )
    if n_devices is None:
        n_devices = os.cpu_count() or 1
    if not (isinstance(n_devices, int) and n_devices >= 1):
        raise ValueError(f"n_devices must be a positive int, got {n_devices!r}")
    if vector_width is not None and vector_width not in (128, 256, 512):
        raise ValueError(f"vector_width must be 128, 256, 512 or None, got {vector_width!r}")
    flags = _parse(os.environ.get("XLA_FLAGS", ""))
    flags["--xla_force_host_platform_device_count"] = str(n_devices)
    if vector_width is not None:
        flags["--xla_cpu_prefer_vector_width"] = str(vector_width)
    if single_kernel_loops:
        extra = _parse(flags.get("--xla_backend_extra_options") or "", sep=",")
        # a byte count far above any simulation's loop: every time loop becomes one kernel
        extra["xla_cpu_small_while_loop_byte_threshold"] = str(10**15)
        flags["--xla_backend_extra_options"] = _join(extra, sep=",")
    if not library_fusions:
        flags["--xla_cpu_experimental_ynn_fusion_type"] = ""  # empty list: no YNNPACK fusions
    os.environ["XLA_FLAGS"] = _join(flags, sep=" ")
    return os.environ["XLA_FLAGS"]


def _parse(text: str, sep: str = " ") -> dict[str, str | None]:
    out = {}
    for item in text.split(sep) if sep != " " else text.split():
        name, eq, value = item.partition("=")
        if name:
            out[name] = value if eq else None
    return out


def _join(flags: dict[str, str | None], sep: str) -> str:
    return sep.join(k if v is None else f"{k}={v}" for k, v in flags.items())


def _backend_initialised() -> bool:
    if "jax" not in sys.modules:
        return False
    # No public API says whether the backend exists; jax.distributed.initialize uses this one.
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()
