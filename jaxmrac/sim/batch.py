r"""`simulate_batch`: many closed-loop runs at once, chunked and sharded over devices.

The result is that of ``jax.vmap`` of `simulate` over the batch (every leaf gets a leading batch
axis), computed the fast way on XLA:CPU (DESIGN.md §6):

- the batch is split evenly over all devices with `jax.shard_map` (on a CPU configured by
  `jaxmrac.configure_cpu`, one device per core: the full 2× from two cores, where the default
  runtime gains ~1.4×); the same code runs on a multi-host mesh under `jax.distributed`;
- on each device, `lax.map` runs chunks of `chunk_size` runs one after the other (64 in the
  trailing layout, 256 with vmap by default): a chunk's carry stays in cache (one 8192-wide
  vmap was ~1.7× slower than chunks of 256);
- the batch is padded to a whole number of chunks per device by repeating its last run; the
  padding is dropped from the result;
- inside a chunk the time loop runs in the **batch-trailing layout** (``layout="trailing"``,
  the default where every component supports it): each run's small vectors lie along the
  *last* axis, so that a state component, a weight or a delay-line tap of all the chunk's runs
  is one contiguous vector (SIMD), where ``vmap`` would put the batch first and walk every
  run's vectors with a stride. The step is the same code as a single run's (`jaxmrac._ops`
  states the convention); leaves that do not vary over the batch keep a trailing axis of
  length 1 instead of being copied per run. ``layout="vmap"`` is the plain ``vmap`` of
  `simulate`, for plants or references that index their last axis.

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

from .reference import PiecewiseConstant, Step
from .sensors import BandLimitedWhiteNoise
from .simulate import SimulationResult, _init, _n_steps, _result, _scan, _simulate
from .system import ClosedLoop

_AXIS = "batch"
LAYOUTS = ("auto", "trailing", "vmap")


def simulate_batch(
    system: ClosedLoop | Callable[[Any], ClosedLoop],
    t_final: float,
    keys: jax.Array | None = None,
    *,
    params: Any = None,
    chunk_size: int | None = None,
    save: bool = False,
    save_every: int = 1,
    checkpoint: bool = False,
    devices: Sequence[jax.Device] | None = None,
    layout: str = "auto",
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
        chunk_size: runs per chunk on a device (smaller when the batch is smaller); default
            64 in the trailing layout, 256 with vmap (the best measured on XLA:CPU for the
            wing rock, docs/performance.md).
        save, save_every, checkpoint: as for `simulate`. `save` defaults to False here: a batch's
            histories take N × steps × outputs of memory; metrics stream in the carry.
        devices: devices to shard over (default: all of `jax.devices()`).
        layout: ``"trailing"`` (the batch on the last axis inside each chunk, module
            docstring), ``"vmap"`` (``vmap`` of `simulate`), or ``"auto"``: trailing when the
            plant declares `batch_trailing`, the reference is a `Step` or `PiecewiseConstant`
            and the integrator is ``"rk4"``, else vmap. Both give the same numbers (up to the
            rounding of reordered sums).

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
    if chunk_size is not None and not (isinstance(chunk_size, int) and chunk_size >= 1):
        raise ValueError(f"chunk_size must be a positive int, got {chunk_size!r}")
    trailing = _use_trailing(probe, layout)
    if trailing:
        _check_trailing_plant(make, shared, batched)
    if chunk_size is None:
        chunk_size = 64 if trailing else 256
    devices = list(jax.devices() if devices is None else devices)
    n_dev = len(devices)
    # runs per chunk and chunks per device, so that n_dev * n_chunks * chunk >= n
    chunk = min(chunk_size, math.ceil(n / n_dev))
    n_chunks = math.ceil(n / (n_dev * chunk))
    n_pad = n_dev * n_chunks * chunk
    batched = jax.tree_util.tree_map(lambda x: _pad(x, n_pad), batched)
    keys = None if keys is None else _pad(keys, n_pad)
    mesh = Mesh(np.asarray(devices), (_AXIS,))
    opts = (n_steps, save, save_every, checkpoint, trailing)
    out = _run(make, shared, batched, keys, mesh, n_chunks, chunk, opts)
    return jax.tree_util.tree_map(lambda x: x[:n], out)


@eqx.filter_jit
def _run(make, shared, batched, keys, mesh, n_chunks, chunk, opts):
    n_steps, save, save_every, checkpoint, trailing = opts

    def per_device(shared, batched, keys):
        def one(b, key):
            key = jax.random.key(0) if key is None else key
            return _simulate(make(shared, b), key, n_steps, save, save_every, checkpoint)

        def chunk_fn(bk):
            if trailing:
                return _trailing_chunk(make, shared, *bk, opts[:4])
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
        in_specs=(replicated, batch, batch),
        out_specs=batch,
        check_vma=False,
    )(shared, batched, keys)


# --- the batch-trailing layout


def _use_trailing(probe: ClosedLoop, layout: str) -> bool:
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if layout == "vmap":
        return False
    why = []
    if not getattr(type(probe.plant), "batch_trailing", False):
        why.append(f"the plant {type(probe.plant).__name__} does not declare batch_trailing = True")
    if not isinstance(probe.reference, (Step, PiecewiseConstant)):
        why.append(f"the reference is a {type(probe.reference).__name__}, not a Step or "
                   f"PiecewiseConstant")  # fmt: skip
    if probe.noise is not None and not isinstance(probe.noise, BandLimitedWhiteNoise):
        why.append(f"the noise is a {type(probe.noise).__name__}")
    if probe.integrator != "rk4":
        why.append("the integrator is not 'rk4'")
    if layout == "trailing" and why:
        raise ValueError(f"layout='trailing' is not available: {'; '.join(why)}; use 'vmap'")
    return not why


def _check_trailing_plant(make, shared, batched):
    """A plant class of the user's that declares `batch_trailing` must treat trailing axes as a
    batch: check its methods on two states at once against one at a time (eagerly, a few ms;
    skipped for the library's own plants, which the tests cover, and under a transform)."""
    from ..plants.spacecraft import Spacecraft
    from ..plants.wing_rock import WingRock

    try:
        system = make(shared, _first(batched))
        if type(system.plant) in (WingRock, Spacecraft):
            return
        plant = system.plant
        x0 = np.asarray(system.x0, dtype=float)
        m = plant.n_u
        s2 = np.stack([x0, x0 + 0.01 * (1.0 + np.arange(x0.shape[0]))], axis=-1)
        u2 = np.stack([np.full(m, 0.1), np.full(m, -0.2)], axis=-1)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return
    wide = jax.tree_util.tree_map(lambda x: x[..., None] if eqx.is_array(x) else x, plant)
    name = type(plant).__name__
    checks = {
        "vector_field": (lambda p, s, u: p.vector_field(0.0, s, u)),
        "output": (lambda p, s, u: p.output(s)),
        "regulated_output": (lambda p, s, u: p.regulated_output(s)),
        "modeled_state": (lambda p, s, u: p.modeled_state(s)),
    }
    for method, f in checks.items():
        one = [np.asarray(f(plant, jnp.asarray(s2[:, i]), jnp.asarray(u2[:, i]))) for i in (0, 1)]
        try:
            both = np.asarray(f(wide, jnp.asarray(s2), jnp.asarray(u2)))
            same = both.shape == one[0].shape + (2,) and np.allclose(
                both, np.stack(one, axis=-1), rtol=1e-6, atol=1e-9, equal_nan=True
            )
        except Exception:  # e.g. a shape error from indexing the last axis
            same = False
        if not same:
            raise ValueError(
                f"the plant {name} declares batch_trailing = True, but {name}.{method} does "
                f"not treat trailing axes as a batch (two states at once differ from one at a "
                f"time): index and reduce the leading axes only (see AbstractPlant), or pass "
                f"layout='vmap' (or set batch_trailing = False)"
            )


def _trailing_chunk(make, shared, b, keys, opts):
    """One chunk of runs (`b`: leaves with a leading chunk axis) in the batch-trailing layout.

    The systems and the discretised constants are built by `vmap` (batch first, once per
    chunk); every leaf is then moved to the last axis, or given a trailing axis of length 1
    where it is the same for all runs (found from the jaxpr: it does not depend on `b`); the
    time loop runs on that layout; the results get their batch axis back in front.
    """
    n_steps, save, save_every, checkpoint = opts
    size = jax.tree_util.tree_leaves((b, keys))[0].shape[0]
    b0 = _first(b)
    system0 = make(shared, b0)  # (traced once, only for the structure)
    arrays0, static = eqx.partition(system0, eqx.is_array)
    sys_dep = _depends(lambda bb: eqx.filter(make(shared, bb), eqx.is_array), b0)
    sys_axes = _axes_tree(arrays0, sys_dep)
    arrays = jax.vmap(
        lambda bb: eqx.filter(make(shared, bb), eqx.is_array), out_axes=sys_axes, axis_size=size
    )(b)
    key0 = jax.random.key(0)  # (the constants do not depend on the key)
    consts_dep = _depends(
        lambda arr: _init(eqx.combine(arr, static), key0)[1], arrays0, mask=sys_dep
    )
    consts0 = _init(system0, key0)[1]
    carry0, consts = jax.vmap(
        lambda arr, kk: _init(eqx.combine(arr, static), key0 if kk is None else kk),
        in_axes=(sys_axes, None if keys is None else 0),
        out_axes=(0, _axes_tree(consts0, consts_dep)),
        axis_size=size,
    )(arrays, keys)
    system = eqx.combine(_to_trailing(arrays, sys_dep), static)
    consts = _to_trailing(consts, consts_dep)
    carry0 = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, -1), carry0)
    key = jax.random.key(0) if keys is None else keys
    carry, recs = _scan(system, consts, carry0, key, n_steps, save, save_every, checkpoint)
    front = lambda x: jnp.moveaxis(x, -1, 0)
    carry = carry._replace(W=jax.tree_util.tree_map(front, carry.W))
    return _result(carry, jax.tree_util.tree_map(front, recs) if save else {})


def _depends(fn, x, mask=None):
    """For each array leaf of `fn(x)`: does it depend on the array leaves of `x` (those marked
    True in `mask`, a list over `x`'s array leaves; default all)? A forward pass over the
    jaxpr; calls with sub-jaxprs count as depending on all their inputs (conservative)."""
    from jax.extend.core import Literal

    leaves = [v for v in jax.tree_util.tree_leaves(x) if eqx.is_array(v)]
    mask = [True] * len(leaves) if mask is None else list(mask)

    def flat(*leaves_):
        it = iter(leaves_)
        x_ = jax.tree_util.tree_map(lambda v: next(it) if eqx.is_array(v) else v, x)
        return jax.tree_util.tree_leaves(fn(x_))

    closed = jax.make_jaxpr(flat)(*leaves)
    jaxpr = closed.jaxpr
    dep = {v for v, m in zip(jaxpr.invars, mask) if m}
    for eqn in jaxpr.eqns:
        if any(not isinstance(v, Literal) and v in dep for v in eqn.invars):
            dep.update(eqn.outvars)
    return [not isinstance(v, Literal) and v in dep for v in jaxpr.outvars]


def _axes_tree(tree, dep):
    """`tree` with its array leaves replaced by 0 (in `dep`) or None, for vmap's axes."""
    it = iter(dep)
    return jax.tree_util.tree_map(lambda v: 0 if next(it) else None, tree)


def _to_trailing(tree, dep):
    """Batched leaves (leading axis) to the last axis; shared ones get a trailing axis of 1."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    out = [jnp.moveaxis(v, 0, -1) if d else v[..., None] for v, d in zip(leaves, dep)]
    return jax.tree_util.tree_unflatten(treedef, out)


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
