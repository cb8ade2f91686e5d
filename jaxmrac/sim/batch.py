r"""`simulate_batch`: many closed-loop runs at once, chunked and sharded over devices.

The result is that of ``jax.vmap`` of `simulate` over the batch (every leaf gets a leading batch
axis), computed the fast way on XLA:CPU (DESIGN.md §6):

- the batch is split evenly over all devices with `jax.shard_map` (on a CPU configured by
  `jaxmrac.configure_cpu`, one device per core: the full 2× from two cores, where the default
  runtime gains ~1.4×); the same code runs on a multi-host mesh under `jax.distributed`;
- on each device, `lax.map` runs chunks of `chunk_size` runs one after the other, each chunk a
  `vmap` of the scan over time: a chunk's carry stays in cache (one 8192-wide vmap was ~1.7×
  slower than chunks of 256);
- the batch is padded to a whole number of chunks per device by repeating its last run; the
  padding is dropped from the result.

This is the engine a Monte Carlo study runs on: give it a function from sampled parameters to a
`ClosedLoop`, the samples, and one noise key per run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from .simulate import SimulationResult, _n_steps, _simulate
from .system import ClosedLoop

_AXIS = "batch"


def simulate_batch(
    system: ClosedLoop | Callable[[Any], ClosedLoop],
    t_final: float,
    keys: jax.Array | None = None,
    *,
    params: Any = None,
    chunk_size: int = 256,
    save: bool = False,
    save_every: int = 1,
    checkpoint: bool = False,
    devices: Sequence[jax.Device] | None = None,
) -> SimulationResult:
    r"""Simulate a batch of closed loops; the result has a leading batch axis on every leaf.

    Equal to ``jax.vmap(lambda p, k: simulate(make(p), t_final, k, ...))(params, keys)``, run as
    chunks of `chunk_size` runs per device, sharded over `devices`.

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
        chunk_size: runs per `vmap` chunk on a device (smaller when the batch is smaller).
        save, save_every, checkpoint: as for `simulate`. `save` defaults to False here: a batch's
            histories take N × steps × outputs of memory; metrics stream in the carry.
        devices: devices to shard over (default: all of `jax.devices()`).

    Returns:
        A `SimulationResult` whose leaves have a leading axis of length N.

    Compilation is cached per `make` function (and system structure), as for `jax.jit`: define
    `make` once and reuse it. A new function object each call (e.g. a lambda written inside the
    calling function) compiles again every call (~1–5 s).
    """
    make, shared, batched, n = _as_builder(system, params, keys)
    probe = jax.eval_shape(lambda s, b: make(s, _first(b)), shared, batched)
    if not isinstance(probe, ClosedLoop):
        raise ValueError(f"system(params) must return a ClosedLoop, got {type(probe).__name__}")
    n_steps = _n_steps(t_final, probe.dt, save_every)
    if probe.noise is not None and keys is None:
        raise ValueError("system has sensor noise: pass keys=jax.random.split(key, N)")
    if not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    devices = list(jax.devices() if devices is None else devices)
    n_dev = len(devices)
    # runs per chunk and chunks per device, so that n_dev * n_chunks * chunk >= n
    chunk = min(chunk_size, math.ceil(n / n_dev))
    n_chunks = math.ceil(n / (n_dev * chunk))
    n_pad = n_dev * n_chunks * chunk
    batched = jax.tree_util.tree_map(lambda x: _pad(x, n_pad), batched)
    keys = None if keys is None else _pad(keys, n_pad)
    mesh = Mesh(np.asarray(devices), (_AXIS,))
    out = _run(
        make, shared, batched, keys, mesh, n_chunks, chunk, n_steps, save, save_every, checkpoint
    )
    return jax.tree_util.tree_map(lambda x: x[:n], out)


@eqx.filter_jit
def _run(make, shared, batched, keys, mesh, n_chunks, chunk, n_steps, save, save_every, checkpoint):
    def per_device(shared, batched, keys):
        def one(b, key):
            key = jax.random.key(0) if key is None else key
            return _simulate(make(shared, b), key, n_steps, save, save_every, checkpoint)

        # (n_chunks * chunk, ...) -> (n_chunks, chunk, ...) -> lax.map over chunks of vmap
        split = lambda x: x.reshape((n_chunks, chunk) + x.shape[1:])
        xs = jax.tree_util.tree_map(split, (batched, keys))
        res = jax.lax.map(lambda bk: jax.vmap(one)(*bk), xs)
        return jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), res)

    batch, replicated = PartitionSpec(_AXIS), PartitionSpec()
    # check_vma=False: the runs are independent (no collectives), and the scan's initial carry,
    # built from replicated constants inside `simulate`, would otherwise need a pcast per leaf.
    return jax.shard_map(
        per_device,
        mesh=mesh,
        in_specs=(replicated, batch, batch),
        out_specs=batch,
        check_vma=False,
    )(shared, batched, keys)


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
    sizes = {int(np.shape(x)[0]) for x in jax.tree_util.tree_leaves(batched) if np.ndim(x) > 0}
    if any(np.ndim(x) == 0 for x in jax.tree_util.tree_leaves(batched)):
        raise ValueError("every batched leaf needs a leading batch axis; found a scalar leaf")
    if keys is not None:
        if np.ndim(keys) == 0:
            raise ValueError("keys must hold one key per run, e.g. jax.random.split(key, N)")
        sizes.add(int(np.shape(keys)[0]))
    if len(sizes) != 1:
        raise ValueError(
            f"all batched leaves (and keys) must share one leading batch size, got {sorted(sizes)}"
        )
    return make, shared, batched, sizes.pop()


def _first(tree):
    return jax.tree_util.tree_map(lambda x: x[0], tree)


def _pad(x, n):
    """Pad the leading axis to length n by repeating the last entry."""
    extra = n - x.shape[0]
    if extra == 0:
        return x
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])
