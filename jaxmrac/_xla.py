"""XLA:CPU settings for fast closed-loop simulation (measured in `docs/performance.md`).

XLA reads `XLA_FLAGS` once, when JAX first creates its backend, so these settings must be made
before any computation (or `jax.devices()`) runs: call `configure_cpu` at the top of a script or
notebook, right after the imports.
"""

from __future__ import annotations

import os
import sys

from . import _validate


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
    n_devices = _validate.positive_int("n_devices", n_devices)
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


#: where `enable_compilation_cache` keeps compiled programs unless told otherwise
DEFAULT_CACHE_DIR = os.path.join("~", ".cache", "jaxmrac", "xla")


def enable_compilation_cache(
    path: str | os.PathLike | None = None,
    *,
    min_compile_time_s: float = 0.0,
    max_size_bytes: int = 2 * 1024**3,
) -> str | None:
    """Turn on JAX's persistent compilation cache, so that a program compiled once (a figure's
    loop, a Monte Carlo chunk runner, a gradient) is loaded from disk by the next process
    instead of compiled again (`benchmarks/bench_startup.py` measures the gain).

    The command line (`jaxmrac reproduce`) and the notebooks call this; a library import does
    not. Compiled programs depend on the JAX version, the device, `XLA_FLAGS` and the
    program itself: each combination is its own entry, so the cache is never wrong, only
    missed. Delete the folder to clear it.

    Arguments:
        path: the cache folder. Default: ``$JAXMRAC_CACHE_DIR``, else a folder JAX was
            already told (``JAX_COMPILATION_CACHE_DIR``), else ``~/.cache/jaxmrac/xla``.
        min_compile_time_s: cache programs that took at least this long to compile (JAX's
            default of 1 s would miss most of a figure's programs).
        max_size_bytes: the cache's size limit; the least recently used entries go first.

    Returns:
        The folder in use, or None where the cache is switched off: ``JAXMRAC_NO_CACHE=1``
        (or ``jaxmrac reproduce --no-cache``), or a folder that cannot be created (a warning
        says why).
    """
    import jax

    if os.environ.get("JAXMRAC_NO_CACHE", "").strip() not in ("", "0"):
        return None
    _validate.number("min_compile_time_s", min_compile_time_s, "nonnegative")
    max_size_bytes = _validate.positive_int("max_size_bytes", max_size_bytes)
    chosen = path or os.environ.get("JAXMRAC_CACHE_DIR") or jax.config.jax_compilation_cache_dir
    folder = os.path.expanduser(os.fspath(chosen or DEFAULT_CACHE_DIR))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as err:
        import warnings

        warnings.warn(
            f"jaxmrac: no compilation cache, cannot create {folder} ({err.strerror or err}); "
            "set JAXMRAC_CACHE_DIR to a writable folder",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_compilation_cache_max_size", max_size_bytes)
    return folder
