"""The batch-trailing layout: who may run in it, and one chunk of runs in it.

Inside a chunk the time loop can run with each run's small vectors along the *last* axis
(`jaxmrac.ops` states the convention), so that a state component, a weight or a delay-line tap
of all the chunk's runs is one contiguous vector (SIMD), where ``vmap`` puts the batch first and
walks every run's vectors with a stride. Eligibility is declared by the component classes that
a user may write (plants, references, noise models, metrics: a `batch_trailing` class
attribute) and checked here in one place.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _kernel

LAYOUTS = ("auto", "trailing", "vmap")


def trailing_reasons(system, metrics: dict) -> list[str]:
    """Why `system` (with `metrics`) cannot run in the batch-trailing layout; [] if it can."""
    why = []
    parts = [("plant", system.plant), ("reference", system.reference)]
    if system.noise is not None:
        parts.append(("noise", system.noise))
    a = system.adaptive
    if a is not None:  # the error signal of the law, and the one inside a filter
        err = a.error
        parts.append(("error signal", err))
        if hasattr(err, "error") and isinstance(err.error, eqx.Module):
            parts.append(("filtered error signal", err.error))
    parts += [(f"metric {name!r}", m) for name, m in metrics.items()]
    for what, part in parts:
        if not getattr(type(part), "batch_trailing", False):
            why.append(f"the {what} ({type(part).__name__}) does not declare batch_trailing = True")
    if system.integrator != "rk4":
        why.append("the integrator is not 'rk4'")
    return why


def check_layout(layout: str):
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")


def use_trailing(system, metrics: dict, layout: str) -> bool:
    """Whether a batch of `system` runs in the trailing layout, for the `layout` asked for."""
    check_layout(layout)
    if layout == "vmap":
        return False
    why = trailing_reasons(system, metrics)
    if layout == "trailing" and why:
        raise ValueError(f"layout='trailing' is not available: {'; '.join(why)}; use 'vmap'")
    return not why


#: plant structures (class, static fields, leaf shapes) that passed `check_trailing_plant`
_CHECKED: set = set()


def _tested_plants() -> frozenset:
    from ..plants import FlexibleUAV, Spacecraft, WingRock

    return frozenset({FlexibleUAV, Spacecraft, WingRock})


#: the plant classes `tests/test_sim_batch.py` passes through `check_trailing_plant`
TESTED_PLANTS = _tested_plants()


def check_trailing_plant(plant, x0, *, tested_too: bool = False):
    """A plant class that declares `batch_trailing` must treat trailing axes as a batch: check
    its methods on two runs at once against one at a time (one small compiled program, once
    per plant structure per process; skipped under a transform). The two runs differ in their
    states, inputs and every floating leaf (a sampled parameter is a per-run leaf), and the
    vector field is checked at two times (t = 0 and t = 1.3 s).

    jaxmrac's own plant classes (`TESTED_PLANTS`, exactly: not a subclass) are not checked
    again in every process (0.15 s of a figure's start-up, most of it small eager
    computations); the test suite checks them (``tested_too=True``)."""
    if not tested_too and type(plant) in TESTED_PLANTS:
        return
    try:
        key = _structure(plant)
        if key in _CHECKED:
            return
        x0 = np.asarray(x0, dtype=float)
        plant1 = jax.tree_util.tree_map(_another_value, plant)  # run 1's leaves
        wide = jax.tree_util.tree_map(_two_runs, plant, plant1)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return
    m = plant.n_u
    s2 = np.stack([x0, x0 + 0.01 * (1.0 + np.arange(x0.shape[0]))], axis=-1)
    u2 = np.stack([np.full(m, 0.1), np.full(m, -0.2)], axis=-1)
    name = type(plant).__name__
    methods = {
        "vector_field": (lambda p, s, u: (p.vector_field(0.0, s, u), p.vector_field(1.3, s, u))),
        "output": (lambda p, s, u: p.output(s)),
        "regulated_output": (lambda p, s, u: p.regulated_output(s)),
        "modeled_state": (lambda p, s, u: p.modeled_state(s)),
    }

    def compare(method, f):
        one = [f(p, s2[:, i], u2[:, i]) for i, p in enumerate((plant, plant1))]
        return one, f(wide, s2, u2)

    same = functools.partial(_pair_matches, atol=1e-9)

    # (concrete even when the caller is being traced, e.g. a runner first called inside a
    # jitted optimiser step: the plant and the test states are constants)
    with jax.ensure_compile_time_eval():
        try:  # all methods in one compiled program
            outs = jax.jit(lambda: {k: compare(k, f) for k, f in methods.items()})()
            bad = [k for k, (one, both) in outs.items() if not same(one, both)]
        except Exception:  # e.g. a shape error from indexing the last axis: find which, eagerly
            bad = []
            for k, f in methods.items():
                try:
                    if not same(*compare(k, f)):
                        bad.append(k)
                except Exception:
                    bad.append(k)
    if bad:
        raise ValueError(
            f"the plant {name} declares batch_trailing = True, but {name}.{bad[0]} does "
            f"not treat trailing axes as a batch (two runs at once differ from one at a "
            f"time): index and reduce the leading axes only (see AbstractPlant), or pass "
            f"layout='vmap' (or set batch_trailing = False)"
        )
    _CHECKED.add(key)


#: reference structures that passed `check_trailing_reference`
_CHECKED_REFERENCES: set = set()


def check_trailing_reference(reference):
    """A user's reference command that declares `batch_trailing` must treat trailing axes as a
    batch: `reference(t)` of two runs at once (each leaf of its own value) against one at a
    time, at t = 0 and t = 1.3 s (eagerly, once per structure per process; skipped under a
    transform). ``jnp.sum(a * jnp.sin(w * t))`` would otherwise add up the runs of a chunk."""
    if type(reference).__module__ == __package__ + ".reference":
        return
    try:
        key = _structure(reference)
        if key in _CHECKED_REFERENCES:
            return
        ref1 = jax.tree_util.tree_map(_another_value, reference)
        wide = jax.tree_util.tree_map(_two_runs, reference, ref1)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        return
    with jax.ensure_compile_time_eval():
        try:
            ok = all(_pair_matches([r(t) for r in (reference, ref1)], wide(t)) for t in (0.0, 1.3))
        except Exception:  # (e.g. an index into the last axis)
            ok = False
    if not ok:
        name = type(reference).__name__
        raise ValueError(
            f"the reference {name} declares batch_trailing = True, but {name}(t) does not "
            "treat trailing axes as a batch (two runs at once differ from one at a time): index "
            "and reduce the leading axes only (jaxmrac.ops.sum0), or pass layout='vmap' (or set "
            "batch_trailing = False)"
        )
    _CHECKED_REFERENCES.add(key)


def _pair_matches(one, both, atol=1e-12) -> bool:
    """Whether `both` (two runs at once, trailing axis 2) is the two results `one` stacked."""
    one, both = np.asarray(one), np.asarray(both)
    return both.shape == one[0].shape + (2,) and np.allclose(
        both, np.stack(one, axis=-1), rtol=1e-6, atol=atol, equal_nan=True
    )


def _another_value(x):
    """A second run's value of a floating leaf (the same shape, other numbers); other leaves
    (integers, booleans, non-arrays) as they are."""
    if eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.inexact):
        x = np.asarray(x)
        return x * 1.07 + 0.013 * (1.0 + np.arange(x.size).reshape(x.shape) % 3)
    return x


def _two_runs(x0, x1):
    """A leaf of two runs in the trailing layout: `(*shape, 2)`, or `(*shape, 1)` where the
    runs share it."""
    if not eqx.is_array(x0):
        return x0
    if x1 is x0:
        return np.asarray(x0)[..., None]
    return np.stack([np.asarray(x0), np.asarray(x1)], axis=-1)


def _structure(tree):
    """What a check's verdict depends on: the class, static fields (in the treedef) and leaf
    shapes of a component, not its values."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple(np.shape(x) for x in leaves if eqx.is_array(x))


def _traced(tree) -> bool:
    """Whether any leaf of `tree` is being traced (its values are not known here)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _zeros_shaped(f):
    """Zeros of the shapes and dtypes of what `f()` returns (computed abstractly: concrete even
    when `f` reads values that are being traced)."""
    shapes = jax.eval_shape(f)
    with jax.ensure_compile_time_eval():
        return jax.tree_util.tree_map(lambda z: jnp.zeros(z.shape, z.dtype), shapes)


def _distinct(tmpl, c):
    """`tmpl` with every floating array plus `c` times a ramp and an offset of its own
    (distinct, nonzero test signals: two signals of one shape differ, so that a difference
    such as y_r - y_m or u - u_prev is not zero in the checks)."""
    leaves, tree = jax.tree_util.tree_flatten(tmpl)

    def fill(i, z):
        if not z.size or not jnp.issubdtype(z.dtype, jnp.floating):
            return z
        ramp = jnp.arange(1, z.size + 1, dtype=z.dtype).reshape(z.shape)
        return z + c * (ramp / z.size + 0.37 * (i + 1))

    return jax.tree_util.tree_unflatten(tree, [fill(i, z) for i, z in enumerate(leaves)])


def _two_equal_one_by_one(both, one0, one1) -> bool:
    """Whether the results of two runs at once (trailing axis 2) are those of each alone."""
    same = jax.tree_util.tree_structure(both) == jax.tree_util.tree_structure(one0)
    return same and all(
        np.shape(b) == np.shape(a0) + (2,)
        and np.allclose(b, np.stack([a0, a1], axis=-1), rtol=1e-6, atol=1e-12)
        for b, a0, a1 in zip(*(jax.tree_util.tree_leaves(x) for x in (both, one0, one1)))
    )


#: user metric structures that passed `check_trailing_metrics`
_CHECKED_METRICS: set = set()


def check_trailing_metrics(system, user: dict):
    """A user metric that declares `batch_trailing` must treat trailing axes as a batch: its
    `init`, two `update`s and `finalize` on two runs at once against one at a time (eagerly,
    once per metric structure per process; skipped under a transform). A full reduction such
    as ``jnp.sum`` would otherwise add up the runs of a chunk without an error."""
    todo = {n: m for n, m in user.items()
            if getattr(type(m), "batch_trailing", False) and type(m).__module__ != __package__ + ".metrics"}  # fmt: skip
    todo = {  # (a metric with traced leaves is checked when the runner is called eagerly)
        n: m for n, m in todo.items() if _structure(m) not in _CHECKED_METRICS and not _traced(m)
    }
    if not todo:
        return
    dt = system.dt

    def signals():  # the recorded signals at t = 0, as the kernel builds them
        carry, _ = _kernel.init(system, jax.random.key(0), {})
        return _kernel._template(system, carry, system.plant.output(system.x0))

    tmpl = _zeros_shaped(signals)

    sigs = [_distinct(tmpl, 0.3), _distinct(tmpl, 1.0)]
    pair = lambda a, b: jnp.stack([a, b], axis=-1)  # noqa: E731
    for name, m in todo.items():
        with jax.ensure_compile_time_eval():
            one = []  # (one run at a time: an error here is the metric's own, shown as it is)
            for sg in sigs:
                st = m.update(m.update(m.init(tmpl, dt), sg, 0, dt), sg, 1, dt)
                one.append(m.finalize(st, dt))
            try:
                st = jax.tree_util.tree_map(lambda x: pair(x, x), m.init(tmpl, dt))
                wide = jax.tree_util.tree_map(pair, *sigs)
                mw = trailing_metric(m)  # (as the trailing layout runs it)
                both = mw.finalize(mw.update(mw.update(st, wide, 0, dt), wide, 1, dt), dt)
                ok = _two_equal_one_by_one(both, *one)
            except Exception:  # (e.g. an index into the last axis)
                ok = False
        if not ok:
            raise ValueError(
                f"the metric {name!r} ({type(m).__name__}) declares batch_trailing = True, but "
                "its update or finalize does not treat trailing axes as a batch (two runs at "
                "once differ from one at a time): reduce the leading axes only "
                "(jaxmrac.ops.sum0, max0), or set batch_trailing = False (the vmap layout)"
            )
        _CHECKED_METRICS.add(_structure(m))


#: user error-signal structures that passed `check_trailing_error`
_CHECKED_ERRORS: set = set()


def check_trailing_error(system):
    """A user error signal that declares `batch_trailing` (the law's, or the one inside a
    `FilteredError`) must treat trailing axes as a batch: two `step`s of the law's error on two
    runs at once against one at a time (eagerly, once per structure per process; skipped under
    a transform). A ``M @ (y - y_hat)`` would otherwise mix the runs of a chunk."""
    from ..control.laws import AdaptiveInputs

    a = system.adaptive
    if a is None:
        return
    err = a.error
    parts = [err] + ([err.error] if isinstance(getattr(err, "error", None), eqx.Module) else [])
    user = [e for e in parts if type(e).__module__ != "jaxmrac.control.error"]
    if not any(getattr(type(e), "batch_trailing", False) for e in user):
        return
    if _traced(err):  # (e.g. tau under grad: checked when the runner is called eagerly)
        return
    key = _structure(err)
    if key in _CHECKED_ERRORS:
        return

    def inputs():  # the error signal's inputs at t = 0, as the kernel builds them
        carry, _ = _kernel.init(system, jax.random.key(0), {})
        y = system.nominal.measurement(carry.nominal, system.plant.output(system.x0))
        n_u = system.plant.n_u
        return AdaptiveInputs(
            delay_line=jnp.zeros((0,), y.dtype),
            observer_state=carry.observer.xhat,
            u_x=jnp.zeros((n_u,), y.dtype),
            u_r=jnp.zeros((n_u,), y.dtype),
            state=system.plant.modeled_state(system.x0),
            y=y,
            y_hat=system.observer.output(carry.observer),
            x_m=carry.reference_model.x_m,
        )

    tmpl = _zeros_shaped(inputs)

    def run(i, k):  # distinct, nonzero inputs for run i at step k
        return _distinct(tmpl, 0.3 + 0.7 * i + 0.2 * k)

    pair = lambda a, b: jnp.stack([a, b], axis=-1)  # noqa: E731

    def two_steps(e, inputs, wide=False):
        d, st, outs = e.discretise(system.dt), err.init(system.x0.dtype), []
        if wide:  # each run's own state, the runs along the last axis (as the layout holds it)
            st = jax.tree_util.tree_map(lambda x: pair(x, x), st)
        for x in inputs:
            st, ek, e_law = e.step(d, st, x)
            outs.append((st, ek, e_law))
        return outs

    with jax.ensure_compile_time_eval():
        # (one run at a time: an error here is the signal's own, shown as it is)
        one = [two_steps(err, [run(i, 0), run(i, 1)]) for i in (0, 1)]
        try:
            wide_err = jax.tree_util.tree_map(lambda x: x[..., None] if eqx.is_array(x) else x, err)
            wide = [jax.tree_util.tree_map(pair, run(0, k), run(1, k)) for k in (0, 1)]
            both = two_steps(wide_err, wide, wide=True)
            ok = _two_equal_one_by_one(both, *one)
        except Exception:  # (e.g. a matmul on the wrong axes)
            ok = False
    if not ok:
        name = type(user[0]).__name__
        raise ValueError(
            f"the error signal {name} declares batch_trailing = True, but its step does not "
            "treat trailing axes as a batch (two runs at once differ from one at a time): "
            "index and reduce the leading axes only (jaxmrac.ops.matvec instead of @), or set "
            "batch_trailing = False (the vmap layout)"
        )
    _CHECKED_ERRORS.add(key)


def trailing_chunk(make, shared, b, keys, opts, user):
    """One chunk of runs (`b`: leaves with a leading chunk axis) in the batch-trailing layout.

    The systems and the discretised constants are built by `vmap` (batch first, once per
    chunk); every leaf is then moved to the last axis, or given a trailing axis of length 1
    where it is the same for all runs (found from the jaxpr: it does not depend on `b`); the
    time loop runs on that layout; the results get their batch axis back in front.
    """
    from ._simulate import result

    n_steps, every, saved, checkpoint = opts
    metrics = _kernel.all_metrics(user)
    size = jax.tree_util.tree_leaves((b, keys))[0].shape[0]
    b0 = first(b)
    system0 = make(shared, b0)  # (traced once, only for the structure)
    arrays0, static = eqx.partition(system0, eqx.is_array)
    sys_dep = _depends(lambda bb: eqx.filter(make(shared, bb), eqx.is_array), b0)
    sys_axes = _axes_tree(arrays0, sys_dep)
    arrays = jax.vmap(
        lambda bb: eqx.filter(make(shared, bb), eqx.is_array), out_axes=sys_axes, axis_size=size
    )(b)
    # runs with non-finite inputs: made harmless and flagged (`_kernel.screen`)
    it = iter(sys_dep)
    leaf_dep = [eqx.is_array(x) and next(it) for x in jax.tree_util.tree_leaves(system0)]
    screened, bad = _kernel.screen(eqx.combine(arrays, static), leaf_dep)
    arrays = eqx.filter(screened, eqx.is_array)
    bad = jnp.broadcast_to(bad, (size,))
    key0 = jax.random.key(0)  # (the constants do not depend on the key)

    def init(arr, key, bad=False):
        return _kernel.init(eqx.combine(arr, static), key, metrics, bad)

    consts_dep = _depends(lambda arr: init(arr, key0)[1], arrays0, mask=sys_dep)
    consts0 = init(arrays0, key0)[1]
    consts_axes = _axes_tree(consts0, consts_dep)
    key_axis = None if keys is None else 0
    carry0, consts_bf = jax.vmap(
        lambda arr, kk, bb: init(arr, key0 if kk is None else kk, bb),
        in_axes=(sys_axes, key_axis, 0),
        out_axes=(0, consts_axes),
        axis_size=size,
    )(arrays, keys, bad)
    system = eqx.combine(_to_trailing(arrays, sys_dep), static)
    consts = _to_trailing(consts_bf, consts_dep)
    front = lambda tree: jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, -1, 0), tree)
    carry0 = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, -1), carry0)
    key = jax.random.key(0) if keys is None else keys
    wide = {k: trailing_metric(m) for k, m in metrics.items()}  # (a user metric's arrays)
    carry, hist = _kernel.run(system, consts, carry0, key, n_steps, every, saved, checkpoint, wide)
    # why each run stopped: its tripping step replayed, one run at a time (`_kernel.status`)
    code = jax.vmap(
        lambda arr, cs, kk, c, bb: _kernel.status(
            eqx.combine(arr, static), cs, key0 if kk is None else kk, c, bb
        ),
        in_axes=(sys_axes, consts_axes, key_axis, 0, 0),
        axis_size=size,
    )(arrays, consts_bf, keys, front(carry), bad)
    # (the metrics are finalised in the trailing layout, where they reduce leading axes)
    return front(result(carry, code, hist, wide, system.dt, tuple(user)))


def trailing_metric(m):
    """A user's metric with its array fields given a trailing axis of length 1 (shared by the
    runs, as the system's leaves are), so that a weight vector ``w`` of shape (n,) meets a
    signal of shape (n, runs) entry by entry; jaxmrac's own metrics as they are."""
    if type(m).__module__ == __package__ + ".metrics":
        return m
    return jax.tree_util.tree_map(lambda x: x[..., None] if eqx.is_array(x) else x, m)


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


def first(tree):
    """The first run of a batch (a concrete JAX array is sliced on the host: eager indexing
    compiles a slice per shape, a few ms each of a first batch)."""
    return jax.tree_util.tree_map(_first, tree)


def _first(x):
    if (
        isinstance(x, jax.Array)
        and not isinstance(x, jax.core.Tracer)
        and not jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
        and x.is_fully_addressable
    ):
        return jax.device_put(np.asarray(x)[0])
    return x[0]
