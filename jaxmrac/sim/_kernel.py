r"""The loop: one step of the sampled-data closed loop, its carry, and the scan over time.

At sample $k$ ($t_k = k\Delta t$), with $s_k$ the plant state (the picture: `docs/architecture.md`):

1. measure $y_k = C s_k + v_k$ ($v_k$ band-limited white noise, drawn one step ahead);
2. the nominal controller: $u_{n,k}$ (2.11) (and its integrator, if it has one (5.8));
3. the delay line: $\xi_k$ from the buffer and the new record $(y_k, u_{k-1})$ (2.9), read
   before it is written ($y_k$: what the observer measures, with the integrator of (5.12)
   if the nominal controller has an observed one);
4. the adaptive element: $u_{ad,k} = \sum_b \hat W_{b,k}^T\zeta_b$ (2.15), the error signal
   (2.17)/(3.2) and $\hat W_{k+1}$ by its rule; $u_k = u_{n,k} - u_{ad,k}$ (2.14);
5. hold $u_k$ over $[t_k, t_{k+1})$ and integrate the plant (RK4 with `n_substeps`, or diffrax);
6. the observer (2.12) and the reference model (2.13) advance to $k + 1$;
7. the metrics take the `Signals` of sample $k$ ($t_k = k\Delta t$ from the integer $k$);
   the divergence check: a run whose tracking error exceeds `error_bound` (at $t_k$), whose
   new state leaves `divergence_bound` or whose state, estimate, control or weights turn
   non-finite is flagged and frozen at its last good
   carry (one select per leaf; the delay line's one written slot only), so it cannot poison a
   vmapped batch or its gradient. Why it stopped (its `Status`) is found after the loop, from
   that carry (`status`), so that the loop carries nothing more than the flag needs.

A run whose *inputs* are not finite (a NaN anywhere in the system, an infinity outside the
parameters that allow one, such as ``mu``) is stopped before it starts (`screen`): its
non-finite entries are replaced by 1, it is frozen at $t = 0$ and its status is
`Status.non_finite_input`, so that neither its values nor its cotangents reach the other runs
of a batch (the double-`where` pattern).

The same code runs on one run's arrays and on the batch-trailing arrays of `simulate_batch`
(`jaxmrac.ops`). The components step themselves (`jaxmrac.control`); the kernel owns the order,
the carry and the freeze, and the few performance devices that belong to the loop: the noise of
the next sample drawn into the carry (so XLA does not recompute the generator in every
consumer of $y$), $u$ and the freeze predicate computed once per step (`ops.materialize`).
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ..control.delay_line import DelayLineState
from ..control.laws import AdaptiveInputs, AdaptiveState
from ..control.nominal import ObserverState, ReferenceModel, ReferenceModelState
from ..ops import after, all_finite, materialize, matvec, max0
from .integrators import integrate
from .metrics import DEFAULTS, Metrics
from .signals import Signals
from .status import Status


class Stop(NamedTuple):
    """Whether and when the run was stopped (why: `status`, after the loop)."""

    diverged: Array  # bool
    t_diverged: Array  # time of the flag (inf if none)


class Carry(NamedTuple):
    """The loop's state between samples: the components' states and the loop's own."""

    plant: Array  # s_k
    nominal: NamedTuple  # the controller's state (empty for (2.11))
    observer: ObserverState
    adaptive: AdaptiveState | tuple  # () without an adaptive element
    delay_line: DelayLineState | tuple  # () without a delay line
    u_prev: Array  # u_{k-1}
    reference_model: ReferenceModelState
    noise: Array  # the sensor noise v_k, drawn one step ahead, or an empty array
    metrics: dict  # name -> metric state (defaults and the user's)
    stop: Stop


class Consts(NamedTuple):
    """What the step needs that does not change over time: the components discretised once."""

    observer: NamedTuple  # `DiscreteObserver`
    reference_model: NamedTuple  # `DiscreteReferenceModel`
    adaptive: Array | None  # the error filter's pole, if any


def all_metrics(user: dict) -> dict:
    """The default metrics followed by the user's (names checked by `check_user_metrics`)."""
    return {**DEFAULTS, **user}


def screen(system, batched=None):
    r"""`(system, bad)`: a run whose inputs are not finite is made harmless and flagged.

    `bad` is True for a run with a NaN in any floating leaf of `system`, or an infinity in a
    leaf whose parameter does not allow one (`Parameter.finite`: ``mu``, the bounds). Every
    such entry is replaced by 1 (a select per leaf, of the leaf's own entries only, so that a
    leaf all runs share stays shared under `vmap` and in the trailing layout), so the bad run,
    frozen at $t = 0$ by `init`, computes finite numbers: its cotangents are finite too, and
    zero for what the frozen loop computes (its metrics are those of $t = 0$), and none reaches
    a replaced entry (the double-`where` pattern). The gradient of a batch with a NaN run
    equals that of the batch without it. A good run's leaves are returned unchanged.

    Arguments:
        system: one run's `ClosedLoop`, or (with `batched`) a chunk of them, batch first.
        batched: for each leaf of `system` (`jax.tree_util.tree_leaves`), whether it carries
            the leading batch axis; None for one run. A shared leaf that is not finite makes
            every run bad.
    """
    leaves, treedef = jax.tree_util.tree_flatten(system)
    inf_ok = system.infinite_leaves()
    batched = [False] * len(leaves) if batched is None else list(batched)
    bad = jnp.zeros((), bool)
    out = list(leaves)
    for i, x in enumerate(leaves):
        if not (eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.inexact)):
            continue
        wrong = jnp.isnan(x) if i in inf_ok else ~jnp.isfinite(x)
        if batched[i]:
            bad = bad | jnp.any(wrong.reshape(wrong.shape[0], -1), axis=1)
        else:
            bad = bad | jnp.any(wrong)
        out[i] = jnp.where(wrong, jnp.ones((), x.dtype), x)
    return jax.tree_util.tree_unflatten(treedef, out), bad


def init(system, key, metrics: dict, bad=False):
    """The carry at $t = 0$ and the constants, for one run (`bad`: its inputs are not finite,
    `screen`; it is stopped at $t = 0$)."""
    dt = system.dt
    dtype = system.x0.dtype
    a = system.adaptive
    m = system.plant.n_u
    y0 = system.plant.output(system.x0)
    u_prev0 = jnp.zeros((m,), dtype)
    rm = system.nominal.reference_model(system.observer, system.Cr)
    nominal = system.nominal.init(dtype)
    adaptive = a.init(dtype) if a is not None else ()
    if a is None or a.delay_line is None:
        dl = ()
    else:  # the delay line stores what the observer measures: y, or [y; x_int] (5.12)
        dl = a.delay_line.init(a.record(system.nominal.measurement(nominal, y0), u_prev0))
    carry = Carry(
        plant=system.x0,
        nominal=nominal,
        observer=system.observer.init(system.xhat0),
        reference_model=rm.init(dtype),
        adaptive=adaptive,
        delay_line=dl,
        u_prev=u_prev0,
        noise=_noise(system, key, 0, y0),
        metrics={},
        stop=Stop(
            jnp.asarray(bad, bool),
            jnp.where(bad, jnp.zeros((), dtype), jnp.full((), jnp.inf, dtype)),
        ),
    )
    template = _template(system, carry, y0)
    carry = carry._replace(
        metrics={n: _widen(mt.init(template, dt), dtype) for n, mt in metrics.items()}
    )
    consts = Consts(
        observer=system.observer.discretise(dt),
        reference_model=rm.discretise(dt),
        adaptive=None if a is None else a.discretise(dt),
    )
    return carry, consts


def _widen(state, dtype):
    """A metric's initial state with its floats narrower than the run's widened to it (a
    float32 zero in a float64 run would change type in the first update; wider floats and
    other dtypes are the metric's own choice)."""

    def up(x):
        x = jnp.asarray(x)
        narrow = (
            jnp.issubdtype(x.dtype, jnp.floating)
            and jnp.finfo(x.dtype).bits < jnp.finfo(dtype).bits
        )
        return x.astype(dtype) if narrow else x

    return jax.tree_util.tree_map(up, state)


def _template(system, carry: Carry, y0) -> Signals:
    """Zeros shaped like one run's `Signals` (what a metric's `init` sees)."""
    z = jnp.zeros_like
    u = carry.u_prev
    r = system.reference(jnp.zeros((), y0.dtype))
    return Signals(
        t=jnp.zeros((), y0.dtype),
        y=z(y0),
        y_r=z(system.plant.regulated_output(system.x0)),
        y_m=z(r),
        u=z(u),
        u_ad=z(u),
        u_n=z(u),
        r=z(r),
        x=z(system.x0),
        xhat=z(system.xhat0),
        y_tilde=z(u),
        W=jax.tree_util.tree_map(z, carry.adaptive.W) if carry.adaptive else (),
        u_prev=z(u),
    )


def _noise(system, key, k, y):
    """The noise sample $v_k$ in `y`'s dtype, or an empty array without noise."""
    if system.noise is None:
        return jnp.zeros((0,) + y.shape[1:], y.dtype)
    return system.noise.sample(key, k, system.dt).astype(y.dtype)


def step(system, consts: Consts, key, k, c: Carry, metrics: dict):
    """One sample: `(carry at k + 1, Signals of sample k)` (module docstring)."""
    new, sig, checks, rec = _advance(system, consts, key, k, c, metrics)
    out, keep = _freeze(system, c, new, sig, checks)
    a = system.adaptive
    if a is not None and a.delay_line is not None:
        # A step changes one slot of the ring, so freezing selects that slot only (selecting
        # the whole ring, as for the other leaves, would copy it every step).
        old = a.delay_line.slot(c.delay_line, k)
        out = out._replace(
            delay_line=a.delay_line.write(c.delay_line, k, jnp.where(keep, rec, old))
        )
    return out, _rows(sig, c.stop.t_diverged.shape)


class _Checks(NamedTuple):
    """What the divergence check reads of a step."""

    s: Array  # the new plant state s_{k+1}
    xhat: Array  # the new estimate
    w_ok: Array  # all of W_{k+1} finite (`AdaptiveElement.advance`)


def _advance(system, consts: Consts, key, k, c: Carry, metrics: dict, update=True):
    """The step before the freeze: `(new carry, Signals of sample k, _Checks, the delay line's
    new record)`; `update=False` leaves the weights as they are."""
    dt = system.dt
    plant, a, obs = system.plant, system.adaptive, system.observer
    tk = jnp.asarray(k * dt, c.plant.dtype)

    # 1. measurement (v_k was drawn into the carry one step ahead)
    y = plant.output(c.plant)
    if system.noise is not None:
        y = y + c.noise
    r = system.reference(tk)
    xhat = c.observer.xhat

    # 2. nominal control (the observer measures y, and the integrator if it is observed)
    nominal, u_n = system.nominal.step(c.nominal, xhat, r, y, dt)
    y_obs = system.nominal.measurement(c.nominal, y)

    # 3.-4. delay line and adaptive element
    adaptive, w_ok = c.adaptive, True
    if a is not None:
        if a.delay_line is not None:
            rec = a.record(y_obs, c.u_prev)  # what the observer measures: y, or [y; x_int]
            xi = a.delay_line.read(c.delay_line, k, rec)
            rec = after(rec, xi)  # the write after the reads, also for tangents (`after`)
        else:
            xi = jnp.zeros((0,) + y.shape[1:], y.dtype)
        inputs = AdaptiveInputs(
            delay_line=xi,
            observer_state=xhat,
            u_x=matvec(system.nominal.Kx, xhat),
            u_r=matvec(system.nominal.Kr, r),
            state=plant.modeled_state(c.plant),
            y=y_obs,
            y_hat=obs.output(c.observer),
            x_m=c.reference_model.x_m,
        )
        adaptive, out = a.step(consts.adaptive, c.adaptive, inputs, dt, update)
        u_ad, e, w_ok = out.u_ad, out.e, out.ok
    else:
        u_ad = jnp.zeros_like(u_n)
        e = jnp.zeros_like(u_n)
    u = materialize(u_n - u_ad, 1)

    # 5. plant, 6. observer and reference model
    s = integrate(
        system.integrator,
        plant.vector_field,
        tk,
        c.plant,
        u,
        dt,
        system.n_substeps,
        bound=system.divergence_bound,
    )
    observer = obs.step(consts.observer, c.observer, u_n, y_obs, r)
    reference_model, y_m = ReferenceModel.step(consts.reference_model, c.reference_model, r)

    # 7. metrics of sample k, then the divergence check and the freeze
    sig = Signals(
        t=tk,
        y=y,
        y_r=plant.regulated_output(c.plant),
        y_m=y_m,
        u=u,
        u_ad=u_ad,
        u_n=u_n,
        r=r,
        x=c.plant,
        xhat=xhat,
        y_tilde=e,
        W=c.adaptive.W if a is not None else (),
        u_prev=c.u_prev,
    )
    new_metrics = {n: mt.update(c.metrics[n], sig, k, dt) for n, mt in metrics.items()}
    new = Carry(
        plant=s,
        nominal=nominal,
        observer=observer,
        adaptive=adaptive,
        delay_line=c.delay_line,  # (written after the freeze, `step`)
        u_prev=u,
        reference_model=reference_model,
        noise=_noise(system, key, k + 1, y),
        metrics=new_metrics,
        stop=c.stop,
    )
    rec = rec if a is not None and a.delay_line is not None else None
    return new, sig, _Checks(s, observer.xhat, w_ok), rec


def _freeze(system, c: Carry, new: Carry, sig: Signals, checks: _Checks):
    """`(carry, keep)`: `new`, or `c` for a run that is (or just got) stopped, with the stop
    record updated; `keep` says which."""
    # (reductions over the leading axes only: trailing axes are a batch, `jaxmrac.ops`).
    # max|s| < bound is False for a NaN or an infinity in s too.
    ok = max0(jnp.abs(checks.s)) < system.divergence_bound
    ok = ok & all_finite(checks.xhat) & all_finite(sig.u)
    # the tracking error belongs to sample k (t_k), the state bound to the new state (t_k + dt)
    err_ok = ~(max0(jnp.abs(sig.y_r - sig.y_m)) > system.error_bound)
    ok = ok & err_ok
    ok = ok & checks.w_ok
    was = c.stop.diverged
    keep = materialize(ok & ~was, 0)
    out = jax.tree_util.tree_map(lambda n, o: jnp.where(keep, n, o), new, c)
    just = ~ok & ~was
    tk = sig.t
    stop = Stop(
        diverged=was | ~ok,
        t_diverged=jnp.where(just, jnp.where(err_ok, tk + system.dt, tk), c.stop.t_diverged),
    )
    return out._replace(stop=stop), keep


def status(system, consts: Consts, key, carry: Carry, bad=False):
    r"""The `Status` code of one run from its final carry (int32; one run's arrays, or `vmap`);
    `bad` (from `screen`) is `Status.non_finite_input`.

    Why the loop stopped is not carried through it, so that the loop stays as lean as the flag
    needs. A frozen run's carry is its last good one, the carry of the very step that tripped,
    and the cause is found from it: a tracking error above `error_bound` there (the check of
    sample $t_k$, which also set $t_{div} = t_k$) is `error_bound`; otherwise the step from
    $k = t_{div}/\Delta t - 1$ is replayed up to the new plant state (the weights are not
    advanced again): a non-finite new state or control is `non_finite`, a new state outside
    `divergence_bound` `state_bound`, and neither means the estimate or a weight was
    non-finite (`non_finite`). The replay computes the same expressions as the loop; only a
    tracking error within the last bit of `error_bound`, rounded differently by XLA in the two
    places, could be misread.
    """
    dt = system.dt
    diverged, t_div = carry.stop
    y_r = system.plant.regulated_output(carry.plant)
    y_m = matvec(consts.reference_model.C, carry.reference_model.x_m)
    err_trip = max0(jnp.abs(y_r - y_m)) > system.error_bound
    k = jnp.round(jnp.where(diverged, t_div, dt) / dt).astype(jnp.int32) - 1
    _, sig, checks, _ = _advance(system, consts, key, jnp.maximum(k, 0), carry, {}, False)
    finite = all_finite(checks.s) & all_finite(sig.u)
    out_of_bound = ~(max0(jnp.abs(checks.s)) < system.divergence_bound)
    code = jnp.where(
        err_trip,
        Status.error_bound,
        jnp.where(finite & out_of_bound, Status.state_bound, Status.non_finite),
    )
    code = jnp.where(bad, Status.non_finite_input, code)
    return jnp.where(diverged, code, Status.ok).astype(jnp.int32)


def _rows(sig: Signals, batch) -> Signals:
    """One row per run in a batch-trailing layout, also for what all runs share (t, a shared
    r): every leaf becomes `(*event, *batch)`."""
    if not batch:
        return sig
    event = lambda x: x.shape[: x.ndim - len(batch)] if x.ndim else ()
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, event(x) + batch), sig)


def run(system, consts, carry0, key, n_steps, every, saved, checkpoint, metrics):
    """The time loop: `n_steps` steps as a scan over blocks of `every` steps.

    Runs on one run's arrays or on batch-trailing ones, with `key` one key or one per run.
    Returns the final carry and the histories of the `saved` signals (a `Signals` with None
    for the others; all None if `saved` is empty)."""

    def one(k, c):
        return step(system, consts, key, k, c, metrics)

    # t is not recorded but computed as k·dt afterwards (in the widest float enabled), so a
    # float32 run's time vector is not quantised to float32's ulp of t (0.5 ms at 6000 s)
    in_scan = tuple(n for n in saved if n != "t")

    def record(sig: Signals):  # (a dict: the scan's outputs in the order of their names)
        return {n: getattr(sig, n) for n in in_scan}

    def block(carry, k0):
        carry, sig = one(k0, carry)
        if every > 1:
            ks = k0 + 1 + jnp.arange(every - 1)
            carry, _ = jax.lax.scan(lambda c, k: (one(k, c)[0], None), carry, ks)
        return carry, (record(sig) if in_scan else None)

    if checkpoint:
        block = jax.checkpoint(block)
    starts = jnp.arange(0, n_steps, every)
    carry, hist = jax.lax.scan(block, carry0, starts)
    hist = dict(hist or {})
    if "t" in saved:
        batch = carry.stop.t_diverged.shape
        t = starts * system.dt
        hist["t"] = jnp.broadcast_to(t.reshape(t.shape + (1,) * len(batch)), t.shape + batch)
    return carry, Signals(*(hist.get(n) for n in Signals._fields))


def finalize(carry: Carry, code, metrics: dict, dt: float, user: tuple) -> Metrics:
    """The `Metrics` of the final carry, with the run's `status` code."""
    vals = {n: mt.finalize(carry.metrics[n], dt) for n, mt in metrics.items()}
    sum_du2, n_rate = vals["sum_du2"]
    return Metrics(
        ise=vals["ise"],
        max_abs_error=vals["max_abs_error"],
        max_abs_u=vals["max_abs_u"],
        sum_du2=sum_du2,
        n_rate=n_rate,
        status=code,
        diverged=carry.stop.diverged,
        t_diverged=carry.stop.t_diverged,
        extra={n: vals[n] for n in user},
    )
