r"""Many closed-loop runs at once: `compile_batch` (a chunk runner) and `simulate_batch`.

The result is that of ``jax.vmap`` of `simulate` over the batch (every leaf gets a leading
batch axis), computed the fast way on XLA:CPU (`docs/performance.md`):

- the runs are split evenly over all devices with `jax.shard_map` (on a CPU configured by
  `jaxmrac.configure_cpu`, one device per core); the same code runs on a multi-host mesh under
  `jax.distributed`;
- on each device, `lax.map` runs chunks of `device_chunk` runs one after the other (64 in the
  trailing layout, 256 with vmap by default), so that a chunk's carry stays in cache;
- a batch is padded to a whole number of chunks by repeating its last run; the padding is
  dropped from the result;
- inside a chunk the time loop runs in the **batch-trailing layout** (``layout="trailing"``,
  the default where every component declares it, `jaxmrac.sim._layout`): the batch on the
  last axis, leaves that do not vary over the batch with a trailing axis of length 1.
  ``layout="vmap"`` is the plain ``vmap`` of `simulate`.

`compile_batch` gives a runner of one host-side chunk at a time, compiled once for its
lifetime: the unit of a Monte Carlo study (write a chunk, tick a progress bar, resume).
`simulate_batch` runs a whole batch as one such chunk.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax._src.interpreters import ad, batching  # (JVPTracer, BatchTracer: no public names)
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .. import _programs, _validate
from .._validate import flag, positive_int
from . import _layout
from ._simulate import (
    SimulationResult,
    _n_steps,
    _saving,
    _simulate,
    check_key,
    check_t_final,
)
from ._simulate import _check_ranges as _check_leaf_ranges
from .metrics import check_user_metrics, check_windows
from .status import Status
from .system import ClosedLoop

_AXIS = "batch"


class BatchRunner:
    """A compiled runner of one chunk of closed-loop runs (from `compile_batch`).

    ``runner(params, keys=None)`` runs the runs of `params` (a PyTree of arrays with a leading
    axis of at most `chunk_size`; a shorter chunk is padded, not recompiled) with one noise
    key per run, and returns a `SimulationResult` with that leading axis, on one device (the
    first of `devices`), so that whatever runs next on it (an optimiser step) compiles once.
    Under a `jax.grad` of the caller it is differentiable as `simulate` is.

    Attributes:
        chunk_size: the most runs per call.
        padded_size: the runs one call computes (`chunk_size` rounded up to a whole number of
            device chunks on every device).
        t_final, n_steps, layout: the horizon, its number of samples, and the layout used
            (``"trailing"`` or ``"vmap"``).

    `padded_size`, `n_steps` and `layout` are known once the runner has seen its system: after
    the first call (reading them before is an `AttributeError` that says so).
    """

    _AFTER_FIRST_CALL = ("padded_size", "n_steps", "layout")

    def __getattr__(self, name):  # (only for attributes not set yet)
        if name in BatchRunner._AFTER_FIRST_CALL:
            raise AttributeError(
                f"runner.{name} is known after the runner's first call, which builds the "
                "system and chooses the layout; call it once first"
            )
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __init__(self, make, t_final, chunk_size, device_chunk, save, save_every, checkpoint,
                 metrics, devices, layout):  # fmt: skip
        self._make = make
        check_t_final(t_final)  # (its samples are counted once the system is known)
        self.t_final = t_final
        self.chunk_size = positive_int("chunk_size", chunk_size)
        self._device_chunk = (
            None if device_chunk is None else positive_int("device_chunk", device_chunk)
        )
        self._saved, self._every = _saving(save, save_every)
        self._checkpoint = flag("checkpoint", checkpoint)
        self._user = check_user_metrics(metrics)
        if isinstance(devices, (str, jax.Device)) or not (devices is None or np.iterable(devices)):
            raise ValueError(
                f"devices must be a list of jax devices (e.g. jax.devices()[:2], or "
                f"[jax.devices()[0]] for one), or None for all; got {devices!r}"
            )
        self.devices = list(jax.devices() if devices is None else devices)
        if not self.devices:
            raise ValueError("devices must hold at least one device (or be None for all)")
        bad = [d for d in self.devices if not isinstance(d, jax.Device)]
        if bad:
            raise ValueError(
                f"devices must be a list of jax devices (from jax.devices()), got {bad[0]!r} in it"
            )
        self._layout_asked = layout
        _layout.check_layout(layout)
        self._mesh = Mesh(np.asarray(self.devices), (_AXIS,))
        self._ready = False

    def _prepare(self, shared, params):
        """Probe the system (once): its horizon, noise, layout and the padded size."""
        probe = jax.eval_shape(lambda s, b: self._make(s, _layout.first(b)), shared, params)
        if not isinstance(probe, ClosedLoop):
            got = type(probe).__name__
            if isinstance(probe, jax.ShapeDtypeStruct):  # (an array or a number, traced)
                got = f"an array or a number ({probe.dtype}{list(probe.shape)})"
            raise ValueError(f"system(params) must return a ClosedLoop, got {got}")
        self.probe = probe  # (its shapes: `jaxmrac.montecarlo` reads the units off it)
        _check_batch_integrator(probe.integrator)
        self.n_steps = _n_steps(self.t_final, probe.dt, self._every)
        check_windows(self._user, float(self.t_final), probe.dt)
        self._noise = probe.noise is not None
        trailing = _layout.use_trailing(probe, self._user, self._layout_asked)
        if trailing:
            try:
                with _validate.unchecked():  # (every run is checked alike: `_check_ranges`)
                    system = self._make(shared, _layout.first(params))
                _layout.check_trailing_plant(system.plant, system.x0)
                _layout.check_trailing_reference(system.reference)
                _layout.check_trailing_metrics(system, self._user)
                _layout.check_trailing_error(system)
            except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
                pass  # built under a transform: the user's plant was checked when concrete
        self.layout = "trailing" if trailing else "vmap"
        n_dev = len(self.devices)
        dc = self._device_chunk or (64 if trailing else 256)
        self._chunk = min(dc, math.ceil(self.chunk_size / n_dev))
        self._n_chunks = math.ceil(self.chunk_size / (n_dev * self._chunk))
        self.padded_size = n_dev * self._n_chunks * self._chunk
        self._ready = True

    def _check_ranges(self, shared, params, n: int, first_run: int = 0):
        """A `ValueError` naming the run and the parameter if a concrete run's parameter is
        outside its range (a negative γ, a Λ ≤ 0): `replace` checks concrete values, but
        `make` runs under `vmap`, where they are traced. On the padded, placed chunk (one
        compiled check per runner); NaN and infinities are left to the screen
        (`Status.non_finite_input`). `first_run`: the chunk's first run in a study."""
        ranged = self.probe.ranged_leaves()
        if not ranged:
            return
        values = _ranged_values(self._make, tuple(ns[0] for _, ns, _ in ranged), shared, params)
        if any(isinstance(v, jax.core.Tracer) for v in values):
            return  # (inside a user's jit, with the params closed over: left to the screen)
        if not all(v.is_fully_addressable for v in values):
            return  # (a multi-host mesh: each host sees its own runs only; left to the screen)
        for (_, names, spec), v in zip(ranged, values):
            v = np.asarray(v)[:n]
            inside = _validate.RANGES[spec.range][0](v)
            skip = ~np.isfinite(v) if spec.finite else np.isnan(v)
            bad = np.any((~inside & ~skip).reshape(n, -1), axis=1)
            if not np.any(bad):
                continue
            runs = np.flatnonzero(bad)
            more = ", ".join(str(first_run + i) for i in runs[1:6])
            more += ", ..." if len(runs) > 6 else ""
            more = f" (and {len(runs) - 1} more: {more})" if len(runs) > 1 else ""
            where = f"run {first_run + runs[0]} of the batch"
            try:
                value = np.where(skip[runs[0]], 1.0, v[runs[0]])  # (the screen's, not ours)
                _validate.check("/".join(names), value, spec.range, finite=spec.finite,
                                what=spec.doc)  # fmt: skip
            except ValueError as err:
                raise ValueError(f"{where}{more}: {err}") from None
            raise ValueError(f"{where}{more}: {'/'.join(names)} is outside {spec.range!r}")

    def _placed(self, shared, params, keys):
        """`shared` on every device, `params` and `keys` padded and placed on the mesh
        explicitly: the transpose of that placement brings a gradient back to where the
        caller's values were (one leaf at a time: the transpose of a multi-leaf device_put
        mixes up its cotangents)."""
        on_mesh = NamedSharding(self._mesh, PartitionSpec(_AXIS))
        put = lambda x: _place(_pad(x, self.padded_size), on_mesh)
        params = jax.tree_util.tree_map(put, params)
        keys = None if keys is None else put(keys)
        everywhere = NamedSharding(self._mesh, PartitionSpec())
        shared = jax.tree_util.tree_map(
            lambda x: jax.device_put(x, everywhere) if eqx.is_array(x) else x, shared
        )
        return shared, params, keys

    def _screen(self, shared, params, first_run: int = 0) -> None:
        """`_check_ranges` of a chunk of concrete `params` alone, nothing simulated: a study
        checks every chunk before its first run."""
        if not self._ready:
            self._prepare(shared, params)
        n = _batch_size(params, None)
        shared, params, _ = self._placed(shared, params, None)
        self._check_ranges(shared, params, n, first_run)

    def __call__(self, params, keys=None) -> SimulationResult:
        return self._call(None, params, keys)

    def _call(self, _shared, params, keys, first_run: int = 0) -> SimulationResult:
        """A chunk, with `shared`: the part of the systems that all runs share (what
        `simulate_batch`'s single-system form passes to its builder); `first_run`: the
        chunk's first run in a study (for messages)."""
        n = _batch_size(params, keys)
        if not self._ready:
            self._prepare(_shared, params)
        if n > self.chunk_size:
            raise ValueError(
                f"this runner takes at most chunk_size={self.chunk_size} runs per call, got {n}; "
                f"split the batch, or compile_batch(..., chunk_size={n})"
            )
        if self._noise and keys is None:
            raise ValueError("system has sensor noise: pass keys=jax.random.split(key, N)")
        keys = check_key(keys, n)
        _shared, params, keys = self._placed(_shared, params, keys)
        concrete = not any(isinstance(x, jax.core.Tracer)
                           for x in jax.tree_util.tree_leaves((_shared, params)))  # fmt: skip
        if concrete and jax.tree_util.tree_leaves(params):
            self._check_ranges(_shared, params, n, first_run)
        elif concrete and isinstance(_shared, ClosedLoop):  # (one system for every key:
            # checked as `simulate` checks it, a leaf set by tree_at too)
            _check_leaf_ranges(_shared, jax.tree_util.tree_leaves(_shared))
        opts = (self.n_steps, self._every, self._saved, self._checkpoint, self.layout == "trailing")
        arrays, user_static = eqx.partition(self._user, eqx.is_array)
        out = NotImplemented
        if concrete and _programs.enabled():  # (a program kept on disk: `jaxmrac._programs`)
            shared_arrays, shared_static = eqx.partition(_shared, eqx.is_array)
            static = (self._make, shared_static, user_static, self._mesh, self._n_chunks,
                      self._chunk, opts)  # fmt: skip
            out = _programs.call("simulate_batch", _run_static, static,
                                 (shared_arrays, params, keys, arrays))  # fmt: skip
        if out is NotImplemented:
            out = _run(self._make, _shared, params, keys, arrays, user_static, self._mesh,
                       self._n_chunks, self._chunk, opts)  # fmt: skip
        if n < self.padded_size:
            out = _first(out, n)
        dev = self.devices[0]  # (one leaf at a time, as in `_placed`)
        out = jax.tree_util.tree_map(lambda x: jax.device_put(x, dev), out)
        _warn_non_finite_inputs(out.metrics.status)
        return out


def compile_batch(
    make: Callable[[Any], ClosedLoop],
    t_final: float,
    *,
    chunk_size: int,
    device_chunk: int | None = None,
    save: bool | Any = False,
    save_every: int = 1,
    checkpoint: bool = False,
    metrics: dict | None = None,
    devices: Sequence[jax.Device] | None = None,
    layout: str = "auto",
) -> BatchRunner:
    r"""A runner of `chunk_size` closed-loop runs at a time, compiled once for its lifetime.

    ``runner = jm.compile_batch(make, t_final, chunk_size=1024)``, then
    ``runner(params_chunk, keys_chunk)`` for each chunk: `make(p)` builds one run's
    `ClosedLoop` from its slice of `params_chunk` (a PyTree of arrays with a leading axis of at
    most `chunk_size`). The runs are sharded over `devices` and run in chunks of
    `device_chunk` on each (module docstring); a short last chunk is padded by repeating its
    last run (the same compiled code), and the result has the chunk's own length.

    Arguments:
        make: ``make(p) -> ClosedLoop``, defined once (compilation is cached per function, as
            for `jax.jit`).
        t_final: horizon in seconds, as for `simulate`.
        chunk_size: the most runs per call (the host-side chunk: what a study writes at a time).
        device_chunk: runs per `lax.map` step on a device (default 64 in the trailing layout,
            256 with vmap, the best measured on XLA:CPU); `simulate_batch` calls this its
            `chunk_size`.
        save, save_every, checkpoint, metrics: as for `simulate` (`save` defaults to False:
            a chunk's histories take chunk × steps × outputs of memory).
        devices: devices to shard over (default: all of `jax.devices()`).
        layout: ``"trailing"``, ``"vmap"`` or ``"auto"`` (trailing where every component
            declares `batch_trailing`, the integrator is ``"rk4"``; else vmap). Both give the
            same numbers up to the rounding of reordered sums.

    Returns:
        A `BatchRunner`.
    """
    if not callable(make) or isinstance(make, ClosedLoop):
        raise ValueError(f"make must be a function params -> ClosedLoop, got {type(make).__name__}")
    return BatchRunner(_Call(make), t_final, chunk_size, device_chunk, save, save_every,
                       checkpoint, metrics, devices, layout)  # fmt: skip


def simulate_batch(
    system: ClosedLoop | Callable[[Any], ClosedLoop],
    t_final: float,
    keys: jax.Array | None = None,
    *,
    params: Any = None,
    chunk_size: int | None = None,
    save: bool | Any = False,
    save_every: int = 1,
    checkpoint: bool = False,
    metrics: dict | None = None,
    devices: Sequence[jax.Device] | None = None,
    layout: str = "auto",
) -> SimulationResult:
    r"""Simulate a batch of closed loops; the result has a leading batch axis on every leaf.

    Equal to ``jax.vmap(lambda p, k: simulate(make(p), t_final, k, ...))(params, keys)``, run as
    one `compile_batch` chunk of the whole batch: chunks of `chunk_size` runs per device,
    sharded over `devices`, inside one compiled call.

    Arguments:
        system: one of
            - a function ``make(p) -> ClosedLoop`` applied to each run's slice of `params`
              (the Monte Carlo form: only what `make` reads from `p` varies over the batch);
            - a `ClosedLoop` whose every array leaf has a leading batch axis (e.g. from
              ``eqx.filter_vmap(make)(params)``);
            - a single `ClosedLoop` (no batch axis), run once per key of `keys`.
        t_final: horizon in seconds, as for `simulate`.
        keys: one `jax.random` key per run, e.g. ``jax.random.split(key, N)`` (needed when the
            system has sensor noise); None runs every run with `simulate`'s default key.
        params: PyTree of arrays with a leading batch axis of length N, for the function form.
        chunk_size: runs per chunk on a device (the `device_chunk` of `compile_batch`).
        save, save_every, checkpoint, metrics: as for `simulate`. `save` defaults to False here:
            a batch's histories take N × steps × outputs of memory; metrics stream in the carry.
        devices: devices to shard over (default: all of `jax.devices()`).
        layout: ``"trailing"``, ``"vmap"`` or ``"auto"``, as for `compile_batch`.

    Returns:
        A `SimulationResult` whose leaves have a leading axis of length N.

    Compilation is cached per `make` function (and system structure), as for `jax.jit`: define
    `make` once and reuse it. A new function object each call (e.g. a lambda written inside the
    calling function) compiles again every call.
    """
    make, shared, batched, n = _as_builder(system, params, keys)
    if chunk_size is not None:
        positive_int("chunk_size", chunk_size)
    runner = BatchRunner(make, t_final, n, chunk_size, save, save_every, checkpoint, metrics,
                         devices, layout)  # fmt: skip
    return runner._call(shared, batched, keys)


def _check_batch_integrator(integrator):
    """Implicit diffrax solvers run in `simulate` and in a `jax.vmap` of it, but not inside
    the batch's `shard_map` (their linear solve fails there: "pytree does not match
    out_structure"); say so before anything is traced."""
    if isinstance(integrator, str):
        return
    import diffrax

    if isinstance(integrator, diffrax.AbstractImplicitSolver):
        raise ValueError(
            f"integrator={type(integrator).__name__}() is an implicit diffrax solver: it runs in "
            "jm.simulate and in jax.vmap(jm.simulate), not in simulate_batch, compile_batch, "
            "montecarlo.run or tune (its linear solve fails inside the batch's shard_map); use "
            "an explicit solver (the default 'rk4', diffrax.Tsit5(), ...) or jax.vmap(simulate)"
        )


@eqx.filter_jit
def _ranged_values(make, names, shared, params):
    """Each run's value of each name (a leading batch axis on every one)."""

    def one(b):
        values = make(shared, b).parameters()
        return [jnp.asarray(values[name]) for name in names]

    return jax.vmap(one)(params)


@eqx.filter_jit
def _run(make, shared, batched, keys, user_arrays, user_static, mesh, n_chunks, chunk, opts):
    *sim_opts, trailing = opts
    sim_opts = tuple(sim_opts)

    def per_device(shared, batched, keys, user_arrays):
        user = eqx.combine(user_arrays, user_static)

        def one(b, key):
            key = jax.random.key(0) if key is None else key
            return _simulate(make(shared, b), user, key, sim_opts)

        def chunk_fn(bk):
            if trailing:
                return _layout.trailing_chunk(make, shared, *bk, sim_opts, user)
            return jax.vmap(one)(*bk)

        # (n_chunks * chunk, ...) -> (n_chunks, chunk, ...) -> lax.map over chunks
        split = lambda x: x.reshape((n_chunks, chunk) + x.shape[1:])
        xs = jax.tree_util.tree_map(split, (batched, keys))
        res = jax.lax.map(chunk_fn, xs)
        return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), res)

    batch, replicated = PartitionSpec(_AXIS), PartitionSpec()
    # check_vma=False: the runs are independent (no collectives), and the scan's initial carry,
    # built from replicated constants inside `simulate`, would otherwise need a pcast per leaf.
    return jax.shard_map(
        per_device,
        mesh=mesh,
        in_specs=(replicated, batch, batch, replicated),
        out_specs=batch,
        check_vma=False,
    )(shared, batched, keys, user_arrays)


def _run_static(static, shared_arrays, batched, keys, user_arrays):
    """`_run` with its static arguments first (`jaxmrac._programs.call`)."""
    make, shared_static, user_static, mesh, n_chunks, chunk, opts = static
    shared = eqx.combine(shared_arrays, shared_static)
    return _run(make, shared, batched, keys, user_arrays, user_static, mesh, n_chunks, chunk, opts)


# --- the three forms of `system`, as make(shared, batched_slice) -> ClosedLoop


@dataclasses.dataclass(frozen=True)
class _Call:
    """A user function of the per-run parameters (hashable, so compiled code is reused)."""

    fn: Callable

    def __call__(self, shared, b):
        return self.fn(b)


def _batched_system(shared, b):
    return b


def _shared_system(shared, b):
    return shared


def _as_builder(system, params, keys):
    """Normalise `system` to (make, shared, batched, N)."""
    if isinstance(system, ClosedLoop):
        if params is not None:
            raise ValueError(
                "params is for the function form: pass system=make with make(params) -> "
                "ClosedLoop, or a ClosedLoop (batched or not) without params"
            )
        if system.x0.ndim == 2:  # a ClosedLoop with a batch axis on every leaf
            make, shared, batched = _batched_system, None, system
        elif keys is not None:
            make, shared, batched = _shared_system, system, None
        else:
            raise ValueError(
                "a single (unbatched) ClosedLoop needs keys=... (one run per key); to vary "
                "parameters pass system=make and params=..., or a batched ClosedLoop"
            )
    elif callable(system):
        if params is None:
            raise ValueError(
                "system is a function: pass params= (arrays with a leading batch axis)"
            )
        make, shared, batched = _Call(system), None, params
    else:
        raise ValueError(
            f"system must be a ClosedLoop or a function params -> ClosedLoop, got "
            f"{type(system).__name__}"
        )
    return make, shared, batched, _batch_size(batched, keys)


def _batch_size(batched, keys) -> int:
    """The one leading size of the batched leaves and keys, checked."""
    leaves = [x for x in jax.tree_util.tree_leaves(batched) if eqx.is_array_like(x)]
    if any(np.ndim(x) == 0 for x in leaves):
        raise ValueError("every batched leaf needs a leading batch axis; found a scalar leaf")
    sizes = {int(np.shape(x)[0]) for x in leaves}
    if keys is not None:
        if np.ndim(keys) == 0:  # (the rest of the keys' form: `check_key`, per call)
            raise ValueError("keys must hold one key per run, e.g. jax.random.split(key, N)")
        sizes.add(int(np.shape(keys)[0]))
    if len(sizes) != 1:
        got = sorted(sizes) if sizes else "no batched leaves and no keys"
        raise ValueError(
            f"all batched leaves (and keys) must share one leading batch size, got {got}"
        )
    n = sizes.pop()
    if n == 0:
        raise ValueError("the batch is empty (leading size 0): give at least one run")
    return n


def _warn_non_finite_inputs(status):
    """Warn (once per call) about the runs stopped for non-finite inputs, where concrete."""
    if isinstance(status, jax.core.Tracer):
        return
    n_bad = int(np.sum(np.asarray(status) == Status.non_finite_input))
    if n_bad:
        warnings.warn(
            f"{n_bad} of {status.shape[0]} runs have non-finite inputs (a NaN, or an infinity "
            "where none is allowed); they were stopped at t = 0 with "
            "Status.non_finite_input and their metrics are those of t = 0",
            RuntimeWarning,
            stacklevel=3,
        )


@functools.partial(jax.jit, static_argnums=1)
def _first(out, n: int):
    """The first `n` runs of every leaf (one compiled program, not one slice per leaf)."""
    return jax.tree_util.tree_map(lambda x: x[:n], out)


def _place(x, sharding):
    """`x` placed with `sharding`; under `vmap` (e.g. `jax.jit(jax.jacfwd(...))` of a caller,
    as `jaxmrac.tuning` does in forward mode) left to `shard_map`, since the batching rule of
    `device_put` applies the sharding of axis 0 to the new leading (vmapped) axis and fails on
    several devices. (An eager `jax.jacfwd` has its tangents batched inside a JVP tracer.)"""
    if _batched(x):
        return x
    return jax.device_put(x, sharding)


def _batched(x) -> bool:
    """Whether `x` carries a `vmap` batch, itself or in a JVP tracer's primal or tangent."""
    if isinstance(x, batching.BatchTracer):
        return True
    if isinstance(x, ad.JVPTracer):
        return _batched(x.primal) or _batched(x.tangent)
    return False


def _pad(x, n):
    """Pad the leading axis to length n by repeating the last entry (NumPy where concrete,
    so that padding compiles nothing)."""
    extra = n - x.shape[0]
    if extra == 0:
        return x
    if not isinstance(x, jax.core.Tracer) and not jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
        x = np.asarray(x)
        return np.concatenate([x, np.repeat(x[-1:], extra, axis=0)])
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])
