r"""`simulate`: the sampled-data closed loop as one `lax.scan` over controller samples.

The step itself, its carry and the freeze of diverged runs are the kernel's
(`jaxmrac.sim._kernel`, pictured in `docs/architecture.md`); this module checks the arguments
before anything is traced, compiles one run and returns a `SimulationResult`. A CPU process
should call `jaxmrac.configure_cpu` before anything else (`docs/performance.md`).
"""

from __future__ import annotations

import functools
import weakref

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .. import _programs, _validate
from .._validate import flag, number, positive_int
from . import _kernel
from .metrics import Metrics, check_user_metrics, check_windows
from .signals import DEFAULT_SIGNALS, SaveAt, Signals
from .system import ClosedLoop, input_ok


class SimulationResult(eqx.Module):
    """What `simulate` returns.

    Histories (`t`, `y`, `y_r`, `y_m`, `u`, `u_ad`, `u_n`, `r`, `x`, `xhat`, `y_tilde`, `W`,
    `u_prev`: the fields of `Signals`) hold one row per saved sample $t_k$ (every `every`-th
    sample from 0); a signal that was not saved (`SaveAt`, or ``save=False``) is None. After
    divergence a run is frozen: its state no longer advances, and its histories past
    `t_diverged` are recomputed from the frozen state (noise and delay line stale) and carry no
    meaning; plots should mask them.

    Attributes:
        histories: the `Signals` of the saved samples (None where not saved).
        metrics: the streaming `Metrics` (and the user's, `metrics["name"]`).
        final_W: the weights at the end (or at the freeze), one array per weight block.
    """

    histories: Signals
    metrics: Metrics
    final_W: tuple

    @property
    def diverged(self):
        return self.metrics.diverged

    @property
    def t_diverged(self):
        return self.metrics.t_diverged

    @property
    def status(self):
        return self.metrics.status

    @property
    def ise(self):
        return self.metrics.ise


def _history(name):
    return property(lambda self: getattr(self.histories, name), doc=f"history of `{name}`")


for _name in Signals._fields:  # res.t, res.y, ...: the one list of signals is `Signals`
    setattr(SimulationResult, _name, _history(_name))


def simulate(
    system: ClosedLoop,
    t_final: float,
    key: Array | None = None,
    *,
    save: bool | SaveAt = True,
    save_every: int = 1,
    checkpoint: bool = False,
    metrics: dict | None = None,
) -> SimulationResult:
    r"""Simulate the closed loop from $t = 0$ to `t_final`.

    Arguments:
        system: the `ClosedLoop` (e.g. from `jaxmrac.scenarios.wing_rock()`).
        t_final: horizon in seconds; must be a whole number of samples $\Delta t$.
        key: `jax.random` key for the sensor noise (required when `system.noise` is set).
        save: True records every signal but ``u_prev`` every `save_every`-th sample; a
            `SaveAt` chooses the signals (and the interval); False records none (metrics only,
            memory independent of the horizon).
        save_every: record every `save_every`-th sample; it must divide the number of steps.
            It is also the block length of the nested scan, which `checkpoint` rematerialises.
        checkpoint: wrap each block of `save_every` steps in `jax.checkpoint`, so reverse-mode
            memory scales with the number of blocks, not steps (use with ``save=False``).
        metrics: extra streaming metrics by name, e.g.
            ``{"ise_20": jm.sim.metrics.ISE(t0=20.0)}`` (`jaxmrac.sim.metrics`); their values
            are ``res.metrics["ise_20"]``.

    Returns:
        A `SimulationResult`. `jit`, `vmap` and `grad` apply to this function as a whole.
    """
    if not isinstance(system, ClosedLoop):
        raise ValueError(f"system must be a jaxmrac ClosedLoop, got {type(system).__name__}")
    saved, every = _saving(save, save_every)
    n_steps = _n_steps(t_final, system.dt, every)
    if system.noise is not None and key is None:
        raise ValueError("system has sensor noise: pass key=jax.random.key(seed)")
    key = check_key(key)
    user = check_user_metrics(metrics)
    check_windows(user, float(t_final), system.dt)
    checkpoint = flag("checkpoint", checkpoint)
    return _dispatch(system, user, key, (n_steps, every, saved, checkpoint))


def check_key(key, n: int | None = None):
    """`key` checked: a typed `jax.random` key (shape ``()``, or ``(n,)`` for `n` runs) or
    the raw uint32 key data of the default implementation (``(2,)`` or ``(n, 2)``), which is
    returned wrapped as typed keys (the same random numbers, and one compiled program for
    both forms)."""
    if key is None:
        return None
    name, shape = ("key", ()) if n is None else ("keys", (n,))
    example = "jax.random.key(seed)" if n is None else "jax.random.split(key, N)"
    try:
        dtype, got = key.dtype, key.shape
    except AttributeError:
        raise ValueError(
            f"{name} must be a jax.random key array, e.g. {example}; got {key!r}"
        ) from None
    if jnp.issubdtype(dtype, jax.dtypes.prng_key):
        if got[: len(shape)] != shape or len(got) != len(shape):
            raise ValueError(
                f"{name} must be a typed jax.random key array of shape {shape}, e.g. {example}; "
                f"got shape {got}"
            )
        return key
    raw = _raw_key_shape(jax.config.jax_default_prng_impl)
    if dtype != jnp.uint32 or got != shape + raw:
        raise ValueError(
            f"{name} must be a typed jax.random key array of shape {shape} ({example}) or raw uint32 "
            f"key data of shape {shape + raw}; got dtype {dtype}, shape {got}"
        )
    return jax.random.wrap_key_data(key)


@functools.lru_cache
def _raw_key_shape(impl: str) -> tuple[int, ...]:
    """The shape of one raw key of the default PRNG implementation (threefry: ``(2,)``)."""
    return tuple(jax.eval_shape(lambda: jax.random.key_data(jax.random.key(0))).shape)


def _saving(save, save_every) -> tuple[tuple[str, ...], int]:
    """(the saved signals, the block length) of `save` and `save_every`, checked."""
    every = positive_int("save_every", save_every)
    if isinstance(save, SaveAt):
        if save.every is not None and every != 1 and every != save.every:
            raise ValueError(
                f"save=SaveAt(every={save.every}) and save_every={every} disagree; give one"
            )
        return save.signals, save.every or every
    if not isinstance(save, bool):
        raise ValueError(f"save must be True, False or a jaxmrac.sim.SaveAt, got {save!r}")
    return (DEFAULT_SIGNALS if save else ()), every


def _n_steps(t_final, dt, save_every=1):
    """The number of samples in `t_final`, checked, and that `save_every` divides it."""
    n = _whole_samples(t_final, dt)
    if n % save_every:
        raise ValueError(
            f"save_every (or SaveAt(every=...)) must be a positive int dividing the number "
            f"of steps ({n}), got {save_every!r}"
        )
    return n


def check_t_final(t_final) -> float:
    """`t_final` as a Python float > 0 and finite (a string or a bool is refused, though
    `float()` would take it)."""
    return number("t_final", t_final, what="the horizon in seconds")


def _whole_samples(t_final, dt):
    # a float32 horizon (np.float32(0.1) = 0.10000000149) is as whole as float32 can be
    dtype = getattr(t_final, "dtype", None)
    eps = float(np.finfo(dtype).eps) if isinstance(dtype, np.dtype) and dtype.kind == "f" else 0.0
    t_final = check_t_final(t_final)
    n = round(t_final / dt)
    if n < 1:
        raise ValueError(
            f"t_final={t_final} is shorter than one controller period dt={dt}: give at least dt"
        )
    if abs(n * dt - t_final) > max(1e-9, 4.0 * eps) * max(1.0, t_final):
        raise ValueError(
            f"t_final={t_final} is not a whole number of samples dt={dt}; use e.g. {n * dt:g}"
        )
    return n


#: the structures and leaf shapes whose sizes `ClosedLoop._check_shapes` found consistent
_SHAPES_CHECKED: set = set()


def _dispatch(system, user, key, opts):
    """`_simulate` through a plain `jax.jit` of the system's (and metrics') array leaves.

    Why: `eqx.filter_jit` re-partitions the whole PyTree on every call, a noticeable part of a
    single run's millisecond. Here the static part (tree structure and non-array leaves, as
    `filter_jit` would treat them) is a hashable static argument and the arrays go to `jax.jit`
    as they are. Every array leaf stays a traced argument, so `vmap`/`grad`/`jit` over any of
    them (Kx, Kr, L, A, B, ...) see the discretisation follow it.
    """
    leaves, treedef = jax.tree_util.tree_flatten((system, user))
    _check_finite(system, leaves, treedef)
    arrays = [x for x in leaves if eqx.is_array(x)]
    static = (treedef, tuple(None if eqx.is_array(x) else x for x in leaves))
    try:
        hash(static)
    except TypeError:  # an unhashable non-array leaf: let filter_jit deal with it
        system._check_shapes()
        key = jax.random.key(0) if key is None else key
        return _simulate(system, user, key, opts)
    shapes = (static, tuple(np.shape(x) for x in arrays))
    if shapes not in _SHAPES_CHECKED:  # (a component swapped by eqx.tree_at since the
        system._check_shapes()  # constructor's check: a two-command Step on a one-output
        _SHAPES_CHECKED.add(shapes)  # loop ran with the sum of both commands)
    args = (arrays, key, static, opts)
    if not any(isinstance(x, jax.core.Tracer) for x in [*arrays, key]):
        out = _programs.call("simulate", _simulate_static, (static, opts), (arrays, key),
                             SINGLE_RUN_COMPILER_OPTIONS)  # fmt: skip
        if out is not NotImplemented:  # (a program kept on disk: `jaxmrac._programs`)
            return out
        try:  # a top-level call: its own executable, with the single-run compiler options
            return _simulate_leaves_top(*args)
        except ValueError as err:  # inside a user's trace after all (closed-over arrays)
            if "top-level" not in str(err):
                raise
    return _simulate_leaves(*args)


#: for each structure of (system, user metrics): the leaves that may be infinite
_INFINITE: dict = {}


#: arrays already found finite, by id (weak: an entry goes with its array, so an id is never
#: mistaken for a later array's)
_FINITE = weakref.WeakValueDictionary()


def _check_finite(system, leaves, treedef):
    """A `ValueError` naming the leaves if a concrete input is NaN, or infinite where that
    means nothing (`ClosedLoop.infinite_leaves`). On every call, so each array is checked once
    in its life (arrays are immutable; a system reused call after call costs a lookup per
    leaf); traced leaves are left to `_kernel.screen`. The system's leaves come first in
    `leaves`."""
    inf_ok = _INFINITE.get(treedef)
    if inf_ok is None:
        inf_ok = _INFINITE[treedef] = frozenset(system.infinite_leaves())
    ok = True
    for i, x in enumerate(leaves):
        if not (isinstance(x, jax.Array) and x.dtype.kind in "fc") or _FINITE.get(id(x)) is x:
            continue
        if isinstance(x, jax.core.Tracer):
            continue
        v = np.asarray(x)
        if np.isfinite(v).all():
            _FINITE[id(x)] = x  # (an infinity where allowed is checked again each call)
        elif not input_ok(v, i in inf_ok):
            ok = False
    if not ok:
        bad = system.non_finite_inputs()
        raise ValueError(
            f"{', '.join(bad)} must be finite (NaN, or an infinity where none is allowed); "
            "inside jit/vmap/grad such a run is not raised but stopped at t = 0 with "
            "Status.non_finite_input"
        )
    _check_ranges(system, leaves, treedef)


#: (id, range) of the arrays already found inside their range (weak, as `_FINITE`)
_IN_RANGE = weakref.WeakValueDictionary()


#: `ClosedLoop.ranged_leaves` by the structure of (system, user metrics), already at hand
_RANGED: dict = {}


def _check_ranges(system, leaves, treedef=None):
    """A `ValueError` naming the parameter if a concrete leaf is outside its range (a negative
    γ set by `eqx.tree_at`, which `replace`'s check does not see); each array once. The
    system's leaves come first in `leaves`."""
    ranged = _RANGED.get(treedef) if treedef is not None else None
    if ranged is None:
        ranged = system.ranged_leaves()
        if treedef is not None:
            _RANGED[treedef] = ranged
    for i, names, spec in ranged:
        x = leaves[i]
        if isinstance(x, jax.core.Tracer) or _IN_RANGE.get((id(x), spec.range)) is x:
            continue
        _validate.check("/".join(names), x, spec.range, finite=spec.finite, what=spec.doc)
        if isinstance(x, jax.Array):
            _IN_RANGE[(id(x), spec.range)] = x


#: XLA options of a single run's executable. A single run has no batch to vectorise, and
#: XLA:CPU's 512-bit vectors (`jaxmrac.configure_cpu`, right for batches) cost its short loops
#: (`docs/performance.md`). Ignored by other backends; not used when `simulate` runs inside a
#: user's `jit`, `vmap` or `grad` (JAX takes compiler options on top-level calls only; the loop
#: is then compiled with the user's computation).
SINGLE_RUN_COMPILER_OPTIONS = {"xla_cpu_prefer_vector_width": 128}


def _simulate_leaves(arrays, key, static, opts):
    treedef, others = static
    it = iter(arrays)
    leaves = [next(it) if x is None else x for x in others]
    system, user = jax.tree_util.tree_unflatten(treedef, leaves)
    if key is None:  # made here, a constant of the trace, not a computation of its own per call
        key = jax.random.key(0)
    return _simulate_impl(system, user, key, opts)


def _simulate_static(static_opts, arrays, key):
    """`_simulate_leaves` with its static arguments first (`jaxmrac._programs.call`)."""
    static, opts = static_opts
    return _simulate_leaves(arrays, key, static, opts)


_simulate_leaves_top = jax.jit(
    _simulate_leaves, static_argnums=(2, 3), compiler_options=SINGLE_RUN_COMPILER_OPTIONS
)
_simulate_leaves = jax.jit(_simulate_leaves, static_argnums=(2, 3))


def _simulate_impl(system: ClosedLoop, user: dict, key, opts) -> SimulationResult:
    n_steps, every, saved, checkpoint = opts
    metrics = _kernel.all_metrics(user)
    system, bad = _kernel.screen(system)
    carry0, consts = _kernel.init(system, key, metrics, bad)
    carry, hist = _kernel.run(
        system, consts, carry0, key, n_steps, every, saved, checkpoint, metrics
    )
    code = _kernel.status(system, consts, key, carry, bad)
    return result(carry, code, hist, metrics, system.dt, tuple(user))


def result(carry, code, hist, metrics, dt, user) -> SimulationResult:
    """The `SimulationResult` of a final carry, its status code and its histories."""
    final_W = carry.adaptive.W if carry.adaptive else ()
    return SimulationResult(hist, _kernel.finalize(carry, code, metrics, dt, user), final_W)


# the same, for callers already inside a trace (`simulate_batch`) or with unhashable leaves
_simulate = eqx.filter_jit(_simulate_impl)
