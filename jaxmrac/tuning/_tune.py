r"""`tune`: gradient descent (optax) on named gains through a batch of closed-loop runs.

One training step is one compiled program (`jax.jit` of the loss, its gradient by reverse mode
through the block-checkpointed scan, and the optimiser's update), compiled once for the whole
loop: the sampled values and noise keys are its arguments, the gains its unconstrained
variables $z$ (`jaxmrac.tuning._constraints`). Every `validate_every` steps the current gains
are evaluated on a held-out set (fresh uncertainty draws and noise keys), and at the end both
the starting and the tuned system are reported on it.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import NamedSharding, PartitionSpec

from .. import _validate
from .. import design as _design
from .._params import label
from ..montecarlo._samplers import Sampler, grid
from ..montecarlo._study import draw, run_keys, wilson
from ..sim._batch import compile_batch
from ..sim.status import Status
from ..sim.system import ClosedLoop
from . import _constraints as C
from ._costs import Cost
from ._designs import Design

#: in reverse mode, the largest plant state that runs in the batch-trailing layout: measured
#: (docs/tuning.md, 64 runs x 6000 steps, 2 cores) 106 ms trailing vs 167 ms vmap for the
#: 4-state wing rock, 3.2 s vs 1.0 s for the 13-state spacecraft
GRAD_TRAILING_MAX_STATES = 8

#: forward mode up to this many tuned scalars: measured (docs/tuning.md, 64 runs x 6000 steps,
#: 2 cores) 16 tangents cost 17x the wing rock's forward pass and 34x the spacecraft's, a
#: reverse-mode gradient 15x (wing rock, trailing) and 35x (spacecraft, vmap)
FORWARD_MAX_SCALARS = 12

#: the names μ̄ of (2.24) depends on: the observer gain and the output map
MU_BAR_INPUTS = ("L", "M")

MODES = ("auto", "forward", "reverse")
KEEP = ("best", "last")

#: seed offset of the held-out set (its uncertainty draws and its noise keys)
VALIDATION_SEED_OFFSET = 1_000_003


class _Make:
    """``make(p) = system.replace(**p)``, one object per problem (compiled once for it)."""

    def __init__(self, system: ClosedLoop):
        self.system = system

    def __call__(self, p):
        return self.system.replace(**p)


@dataclasses.dataclass
class TuneResult:
    """What `tune` returns.

    Attributes:
        system: the tuned `ClosedLoop`: with ``keep="best"`` (the default) the point of
            lowest *training* cost among those evaluated (every step's point and the last
            iterate; ``settings["kept_step"]``, and ``settings["last_step"]`` the step of the
            last iterate: `steps`, or the point before a stop), with
            ``keep="last"`` the last iterate; never selected on the held-out set, so that its
            report is unbiased. Where a step reached a point whose cost or gradient is not
            finite, the loop stops there (``settings["stopped_at"]``) and the points after
            it are not candidates.
        values, initial: the tuned and the starting values by name.
        history: per step: ``cost`` (training), the cost's terms, the values by name,
            ``grad_norm``, ``finite`` (whether the step was applied: `optax.apply_if_finite`),
            ``stopped`` (fraction of training runs stopped); ``validation_step`` and
            ``validation_cost`` every `validate_every` steps (NumPy arrays).
        report: the held-out evaluation of ``"initial"`` and ``"tuned"`` (the keys of an
            `Evaluator` report; the values named as tuned, a `Design` by its own name, where
            `evaluate` names the parameters it sets).
        settings: the arguments (names, n, seed, horizon, layout, steps, seconds), and
            ``last_point``: the last iterate, which the last update reached after `history`'s
            last step (its step, training cost and values; None where the loop stopped).
        parameters: the system's parameters that the tuned values set (a `Design`'s value
            replaced by what it sets: κ by the observer gain L), so that
            ``system.replace(**result.parameters)`` rebuilds `system` from the starting one
            (``jaxmrac tune`` writes them to its JSON).
    """

    system: ClosedLoop
    values: dict
    initial: dict
    history: dict
    report: dict
    settings: dict
    parameters: dict = dataclasses.field(default_factory=dict)

    def __str__(self):
        st = self.settings
        if "budget" in st:  # (random_search: candidates, not steps)
            head = (f"searched {', '.join(self.values)} over {st['steps']} candidates "
                    f"({st['seconds']:.1f} s, random search, layout {st['layout']}):")  # fmt: skip
        else:
            head = (f"tuned {', '.join(self.values)} in {st['steps']} steps "
                    f"({st['seconds']:.1f} s, {st['mode']}, layout {st['layout']}):")  # fmt: skip
        lines = [head]
        if st.get("keep") == "best" and st["kept_step"] != st["last_step"]:
            lines.append(f"  (the point of lowest training cost, step {st['kept_step']}; the "
                         f"last iterate is step {st['last_step']})")  # fmt: skip
        for k in self.values:
            lines.append(f"  {k:12s} {_fmt(self.initial[k])} -> {_fmt(self.values[k])}")
        mb0, mb1 = self.settings.get("mu_bar"), self.settings.get("mu_bar_tuned")
        if mb0 is not None and mb1 is not None and mb1 != mb0:  # the observer was tuned
            lines.append(f"  {'(mu_bar)':12s} {_fmt(mb0)} -> {_fmt(mb1)} (of the tuned observer)")
        if self.report:
            lines.append(f"held-out ({self.settings['n_validation']} runs):")
            lines.append(format_report(self.report))
        return "\n".join(lines)

    def plot(self, path=None):
        """Training and validation cost per step, and the tuned values (a figure; saved to
        `path` when given)."""
        kept = self.settings.get("kept_step")
        if kept is not None and kept == self.settings.get("last_step"):
            kept = None
        return plot_history(self.history, path, kept, units=self.system.units(),
                            final=self.settings.get("last_point"))  # fmt: skip


def _fmt(v):
    a = np.asarray(v)
    return f"{float(a):.5g}" if a.ndim == 0 else np.array2string(a, precision=4)


def tune(
    system: ClosedLoop,
    params=("gamma", "sigma", "mu"),
    *,
    t_final: float,
    samples: dict | None = None,
    n: int = 32,
    seed: int = 0,
    cost: Cost | None = None,
    optimizer: optax.GradientTransformation | None = None,
    steps: int = 100,
    validation: int | None = None,
    validate_every: int = 10,
    constraints: dict | None = None,
    bounds: dict | None = None,
    mu_bar: float | None = None,
    Q0=None,
    block: int | None = None,
    layout: str = "auto",
    mode: str = "auto",
    devices=None,
    progress: bool = True,
    callback: Callable | None = None,
    keep: str = "best",
) -> TuneResult:
    r"""Tune the named parameters of `system` by gradient descent through the simulation.

    The training batch is `n` runs of `samples` (as for `jaxmrac.montecarlo.run`: samplers drawn
    with `seed`, one noise key per run); the cost is `cost` (`Cost`: tracking by default, with
    the stopped-run treatment that keeps it continuous) aggregated over the batch; each step is
    ``optimizer`` (default ``adam(0.05)`` on the unconstrained variables) guarded by
    ``optax.apply_if_finite``: a step whose gradient is not finite is skipped, never applied.

    Arguments:
        system: the closed loop to tune (its values are the starting point).
        params: names of ``system.parameters()`` to tune (γ, σ, μ, τ, γ_W2, L, …), and
            `Design` values that set some of them (the observer speed-up κ of §2.4:
            ``jaxmrac.scenarios.wing_rock_observer_speed()``, which sets L(κ)).
        t_final: the horizon of every run (s).
        samples: ``{name: sampler or values}`` of the uncertainty (None: `n` runs of the
            system itself, differing by their noise keys only).
        n: training runs per step.
        seed: seeds the training draws and keys; the held-out set uses
            ``seed + VALIDATION_SEED_OFFSET``.
        cost: a `Cost` (default ``Cost()``: the mean tracking term).
        optimizer: an optax transformation of the unconstrained variables. Its update gets
            ``value`` (the batch cost), ``grad`` and ``value_fn`` (the cost of other points on
            the same batch) as extra arguments, so ``optax.lbfgs()`` (its line search runs
            more simulations per step) and ``optax.contrib.reduce_on_plateau`` work too.
        steps: optimiser steps.
        validation: held-out runs (default `n`; 0 for none).
        validate_every: evaluate the held-out cost every so many steps (and at the end).
        constraints: ``{name: Constraint}`` instead of the defaults (`BelowMuBar` for μ, `Log`
            for gains, `Affine` for real parameters).
        bounds: ``{name: (lo, hi)}``, short for ``Interval(lo, hi)``.
        mu_bar: μ̄ of the design for `BelowMuBar` (default: computed from the system's
            observer and output map with `Q0`, `jaxmrac.design.mu_bar`; by
            `jaxmrac.design.mu_bar_jax` in every step when ``"L"`` is tuned).
        Q0: $Q_0$ of (2.24) for μ̄ (default the identity).
        block: the checkpoint block (samples); default a divisor of the horizon near 50.
        layout: the batch layout of the training runs (``"auto"``: trailing in forward mode
            and, in reverse mode, for plants of at most `GRAD_TRAILING_MAX_STATES` states; vmap
            otherwise: measured in docs/tuning.md).
        mode: how the gradient is computed: ``"forward"`` (`jax.jacfwd`: one tangent per
            tuned scalar, memory flat in the horizon), ``"reverse"`` (`jax.grad` through the
            block-checkpointed scan: cost independent of the number of scalars, memory in the
            number of blocks) or ``"auto"`` (forward for at most `FORWARD_MAX_SCALARS` scalars).
        devices: devices to shard the batch over (default all).
        progress: a tqdm bar (step, cost, held-out cost).
        callback: called as ``callback(step, values, cost)`` after each step, with the values
            the step's cost and gradient were computed at (before its update), as `history`.
        keep: ``"best"``: return the point of lowest training cost seen (a step that made the
            cost worse, such as Adam's momentum carrying the gains past a cliff, is not
            returned); ``"last"``: the last iterate.

    Returns:
        A `TuneResult`.
    """
    if keep not in KEEP:
        raise ValueError(f"keep must be one of {KEEP}, got {keep!r}")
    progress = _validate.flag("progress", progress)
    if not isinstance(params, (str, Design)) and np.iterable(params) and len(params) == 0:
        raise ValueError("params must name at least one parameter to tune")
    if optimizer is not None and not (
        callable(getattr(optimizer, "init", None)) and callable(getattr(optimizer, "update", None))
    ):
        raise ValueError(
            f"optimizer must be an optax transformation (e.g. optax.adam(0.05), called), got "
            f"{optimizer!r}"
        )
    if callback is not None and not callable(callback):
        raise ValueError(f"callback must be a function (step, values, cost), got {callback!r}")
    prob = _Problem(system, params, t_final, samples, n, seed, cost, constraints, bounds,
                    mu_bar, Q0, block, layout, devices, mode)  # fmt: skip
    if prob.mu_bounded and prob.moves_mu_bar:
        warnings.warn("mu has bounds (or an Interval), which replace BelowMuBar: nothing keeps "
                      "mu below the mu_bar of the tuned L or M (Lemma 2.2.1); leave mu's "
                      "constraint out to keep it there", RuntimeWarning, stacklevel=2)  # fmt: skip
    if prob.sampled_mu_bar and "mu" in prob.names and not prob.mu_bounded:
        warnings.warn(f"{prob.sampled_mu_bar} are sampled, so each run has its own mu_bar: "
                      "BelowMuBar keeps mu below the mu_bar of the system's own "
                      f"{'/'.join(prob.sampled_mu_bar)} only", RuntimeWarning, stacklevel=2)  # fmt: skip
    steps = _validate.integer("steps", steps, 0)
    validate_every = _validate.integer("validate_every", validate_every, 1)
    n_val = n if validation is None else _validate.integer("validation", validation, 0)

    train = prob.batch(seed, prob.n)
    val = prob.batch(seed + VALIDATION_SEED_OFFSET, n_val, held_out=True) if n_val else None
    val_loss = prob.forward_loss(n_val) if n_val else None
    # never apply a non-finite update (optax applies one after `max_consecutive_errors`)
    opt = optax.apply_if_finite(optax.adam(0.05) if optimizer is None else optimizer, 2**30)

    @jax.jit
    def step(z, state, batch):
        value, aux, g = prob.value_and_grad(z, batch)
        # a non-finite cost makes the whole gradient non-finite, so the step is not applied
        g = jax.tree_util.tree_map(lambda x: jnp.where(jnp.isfinite(value), x, jnp.nan), g)
        # in the variables' dtype (a float32 system's forward-mode gradient came back float64
        # under x64, and optax's finite-step guard refused the mix)
        g = jax.tree_util.tree_map(lambda x, v: x.astype(v.dtype), g, z)
        # the cost and a function of it for transformations that use them
        # (`optax.contrib.reduce_on_plateau`, `optax.lbfgs`'s line search); others ignore them
        updates, state = opt.update(g, state, z, value=value, grad=g,
                                    value_fn=lambda z_: prob.loss(z_, batch)[0])  # fmt: skip
        gnorm = jnp.sqrt(sum(jnp.sum(x * x) for x in jax.tree_util.tree_leaves(g)))
        new = optax.apply_updates(z, updates)
        return new, state, value, aux, gnorm

    # the variables live where the compiled step leaves them (replicated on the runner's
    # mesh), from the start: otherwise the second step compiles again for the new placement
    z = z_start = z_good = jax.device_put(prob.z0, prob.replicated)
    state = jax.device_put(jax.jit(opt.init)(z), prob.replicated)
    hist = {"cost": [], "grad_norm": [], "finite": [], "stopped": []}
    hist.update({f"term_{k}": [] for k in prob.cost.terms_used()})
    hist.update({f"value_{k}": [] for k in prob.names})
    vsteps, vcost = [], []
    bar = _bar(progress, steps)
    t_start = time.perf_counter()
    stopped_at = None
    best = (np.inf, 0, z)  # (training cost, step, point)
    for i in range(steps):
        if val is not None and i % validate_every == 0:
            vsteps.append(i)
            vcost.append(float(val_loss(z, val)))
        new, state, value, aux, gnorm = step(z, state, train)
        values = {k: np.asarray(v) for k, v in aux["values"].items()}
        finite_cost = bool(np.isfinite(float(value)) and np.isfinite(float(gnorm)))
        finite = finite_cost and _all_finite(values.values())
        hist["cost"].append(float(value))
        hist["grad_norm"].append(float(gnorm))
        hist["finite"].append(finite)
        hist["stopped"].append(float(aux["stopped"]))
        for k in prob.cost.terms_used():
            hist[f"term_{k}"].append(float(aux[k]))
        for k in prob.names:
            hist[f"value_{k}"].append(values[k])
        if bar is not None:
            post = {"cost": f"{float(value):.4g}"}
            if vcost:
                post["held-out"] = f"{vcost[-1]:.4g}"
            bar.set_postfix(post, refresh=False)
            bar.update(1)
        if callback is not None:
            callback(i, values, float(value))
        if not finite:
            # the batch is fixed, so the same point would fail again: stop here, at the last
            # point with a finite cost and gradient (e.g. a tuned observer gain that made
            # A - LC unstable, where mu_bar does not exist)
            stopped_at = i
            _stop_warning(i, finite_cost, z, values)
            z = z_good
            break
        if float(value) < best[0]:
            best = (float(value), i, z)
        z_good, z = z, new
    if bar is not None:
        bar.close()
    seconds = time.perf_counter() - t_start
    last_step = steps if stopped_at is None else max(stopped_at - 1, 0)  # the step of z
    last_point = None  # (the last iterate's training cost and values, where history lacks it)
    if stopped_at is None and steps:
        # the last update was not evaluated: if it left the set where the cost exists,
        # report the point before it
        last = float(prob.forward_loss(prob.n)(z, train))
        at = {k: np.asarray(v) for k, v in prob.values_of(z).items()}
        if not np.isfinite(last) or not _all_finite(at.values()):
            _stop_warning(steps, np.isfinite(last), z, at, evaluated=False)
            stopped_at, z, last_step = steps, z_good, steps - 1
        else:
            last_point = {"step": steps, "cost": last,
                          "values": {k: v.tolist() for k, v in at.items()}}  # fmt: skip
            if last < best[0]:
                best = (last, steps, z)
    if val is not None:  # the held-out curve follows the path to its last point
        vsteps.append(last_step)
        vcost.append(float(val_loss(z, val)))
    kept = last_step
    if keep == "best" and steps and np.isfinite(best[0]):
        _, kept, z = best
    final = prob.ordered(prob.values_of(z))
    history = {k: np.asarray(v) for k, v in hist.items()}
    history["validation_step"] = np.asarray(vsteps, dtype=int)
    history["validation_cost"] = np.asarray(vcost, dtype=float)
    tuned = prob.tuned_system(final)
    report = {}
    if val is not None:
        report = {"initial": _report(prob, z_start, val, n_val),
                  "tuned": _report(prob, z, val, n_val)}  # fmt: skip
    settings = dict(
        names=list(prob.names), n=prob.n, seed=seed, t_final=t_final, steps=steps,
        stopped_at=stopped_at, keep=keep, kept_step=kept, last_step=last_step,
        last_point=last_point, n_validation=n_val, validate_every=validate_every,
        layout=prob.training_layout, mode=prob.mode,
        block=prob.block if prob.mode == "reverse" else None,
        optimizer="adam(0.05)" if optimizer is None else repr(optimizer),
        samples={k: repr(v) for k, v in prob.samples.items()},
        constraints={k: repr(c) for k, c in prob.constraints.items()},
        mu_bar=prob.mu_bar, seconds=seconds, cost=_cost_settings(prob.cost),
        mu_bar_tuned=(float(mu_bar_of(tuned, Q0)) if prob.moves_mu_bar and prob.mu_bar
                      is not None else prob.mu_bar),
    )  # fmt: skip
    initial = prob.ordered(prob.values_of(z_start))
    return TuneResult(tuned, final, initial, history, report, settings, prob.parameters(final))


def _check_given_mu_bar(system, Q0, given: float) -> None:
    """Warn where a given μ̄ is above the μ̄ of the system's design with `Q0` (the identity
    when None): μ could then leave Lemma 2.2.1's interval."""
    try:
        own = float(mu_bar_of(system, Q0))
    except ValueError:  # (no output map M, or shapes mu_bar cannot use: nothing to compare)
        return
    if np.isfinite(own) and given > own * (1 + 1e-9):
        q0 = "the identity" if Q0 is None else "the Q0 given"
        warnings.warn(
            f"mu_bar={given:g} is above the mu_bar of the system's design with Q0 = {q0} "
            f"({own:.5g}): mu may leave (0, mu_bar) of Lemma 2.2.1; give the Q0 your mu_bar "
            "is computed with (Q0=...) to check it",
            RuntimeWarning,
            stacklevel=4,
        )


def _all_finite(arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a))) for a in arrays)


def _stop_warning(step, finite_cost, z, values, evaluated=True):
    """Why `tune` stops at `step` (the result is the point before it)."""
    if not finite_cost:
        why = "the cost or its gradient is not finite"
    elif not _all_finite(jax.tree_util.tree_leaves(z)):
        why = "the optimiser's update made the variables not finite (a NaN or infinite step?)"
    else:  # (finite variables, values that are not: a design without a mu_bar, an overflow)
        why = ("the values left the design space (e.g. the tuned observer gain has no mu_bar: "
               "A - LC not Hurwitz)")  # fmt: skip
    where = f"step {step}" if evaluated else f"the point after the last step ({step})"
    warnings.warn(
        f"tune stopped at {where}: {why}, at {_values_text(values)}; the result is the point "
        "before",
        RuntimeWarning,
        stacklevel=3,
    )


def _name(k) -> str:
    """The name of a `constraints`/`bounds` key (a name or a `Design`)."""
    return k.name if isinstance(k, Design) else k


def _values_text(values: dict) -> str:
    return ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())


def _cost_settings(cost: Cost) -> dict:
    return {f.name: getattr(cost, f.name) for f in dataclasses.fields(cost)}


def _bar(progress, steps):
    if not progress or steps == 0:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=steps, desc="tune", unit="step")


def _divisor_near(n: int, target: int = 50) -> int:
    """The divisor of `n` nearest `target` (the checkpoint block length)."""
    divs = [d for d in range(1, min(n, 4 * target) + 1) if n % d == 0]
    return min(divs, key=lambda d: (abs(d - target), -d))


def _one_name_per_leaf(system: ClosedLoop, params, samples: dict) -> None:
    """An error where two of `params` and the sampled names reach one leaf (``gamma`` and
    ``gamma_W1``, ``Lambda`` and ``d0``, or a name both in params and sampled)."""
    specs = system.parameter_specs()
    named = [(k, "params") for k in params if k in specs]  # (unknown names: _Problem's error)
    named += [(k, "samples") for k in samples if k in specs]
    seen = {}
    for (name, where), leaf in zip(named, system._leaf_index([k for k, _ in named])):
        if leaf in seen:
            first, was = seen[leaf]
            why = " (a value the systems differ in cannot be sampled too)" if (
                "samples" in (was, where)
            ) else ""  # fmt: skip
            raise ValueError(
                f"{first} ({was}) and {name} ({where}) name the same value of the loop: give "
                f"it once{why}"
            )
        seen[leaf] = (name, where)


class _Problem:
    """The checked pieces of a tuning problem: names, constraints, batches, runners, loss."""

    def __init__(self, system, params, t_final, samples, n, seed, cost, constraints, bounds,
                 mu_bar, Q0, block, layout, devices, mode="auto", evaluation=False):  # fmt: skip
        """(`evaluation`: for `Evaluator`, whose variables are the values themselves: no
        start inside a constraint is needed, and tuning's warnings do not apply.)"""
        if not isinstance(system, ClosedLoop):
            raise ValueError(f"system must be a jaxmrac ClosedLoop, got {type(system).__name__}")
        if not isinstance(params, (str, Design)) and not np.iterable(params):
            raise ValueError(
                f"params must be a name, a jm.tuning.Design, or a tuple of them, got {params!r}"
            )
        params = (params,) if isinstance(params, (str, Design)) else tuple(params)
        specs = system.parameter_specs()
        self.designs = {p.name: p for p in params if isinstance(p, Design)}
        bad = [p for p in params if not isinstance(p, (str, Design))]
        if bad:
            raise ValueError(f"params must be parameter names or jm.tuning.Design, got {bad}")
        self.names = tuple(_name(p) for p in params)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"params names a value twice: {list(self.names)}")
        unknown = [k for k in self.names if k not in specs and k not in self.designs]
        if unknown:
            hint = ""
            if "kappa" in unknown:
                hint = (" (an observer speed-up is a design, not a parameter: for the wing rock "
                        "pass jm.scenarios.wing_rock_observer_speed() in params)")  # fmt: skip
            raise ValueError(
                f"unknown parameter(s) {unknown}; this system has: {sorted(specs)}{hint}"
            )
        self.system = system
        self.t_final = _validate.number("t_final", t_final, what="the horizon (s)")
        self.n = _validate.integer("n", n, 1)
        self.seed = _validate.integer("seed", seed, 0)
        if self.seed >= 2**63 - VALIDATION_SEED_OFFSET:
            raise ValueError(
                f"seed must be below 2**63 - {VALIDATION_SEED_OFFSET} (the held-out set is drawn "
                f"with seed + {VALIDATION_SEED_OFFSET}), got {seed}"
            )
        self.samples = dict(samples or {})
        clash = [k for k in self.samples if k in self.names]
        if clash:
            raise ValueError(f"{clash} are both sampled and tuned: a name is one or the other")
        _one_name_per_leaf(system, [k for k in self.names if k not in self.designs], self.samples)
        self.fixed = [k for k, v in self.samples.items()
                      if not isinstance(v, Sampler) or isinstance(v, grid)]  # fmt: skip
        self.cost = Cost() if cost is None else cost
        if not isinstance(self.cost, Cost):
            raise ValueError(f"cost must be a jaxmrac.tuning.Cost, got {type(self.cost).__name__}")
        self.cost.check(system, self.t_final)
        self.level = self.cost.level(system) if self.cost.barrier > 0 else 0.0
        n_steps = round(self.t_final / system.dt)
        if not math.isclose(n_steps * system.dt, self.t_final, rel_tol=1e-9):
            raise ValueError(f"t_final={t_final} must be a whole number of samples dt={system.dt}")
        self.block = (
            _divisor_near(n_steps) if block is None else _validate.integer("block", block, 1)
        )
        if n_steps % self.block:
            raise ValueError(f"block={self.block} must divide the {n_steps} samples of t_final")
        if self.block < 10 and n_steps > 100 and not evaluation:
            warnings.warn(f"the horizon's {n_steps} samples have no divisor near 50: reverse "
                          f"mode checkpoints every {self.block} samples (slow); choose a "
                          "horizon with a round number of samples", RuntimeWarning, stacklevel=3)  # fmt: skip
        self.noise = system.noise is not None
        x0 = dict(system.parameters())
        self._check_designs(specs, x0)
        # μ̄ of (2.24) moves with the observer gain L and the output map M (C_e = M C): when
        # either is tuned or set by a design, every step computes it anew
        self.moves_mu_bar = any(
            p in self.names or any(p in s for s in self.sets.values()) for p in MU_BAR_INPUTS
        )
        self.sampled_mu_bar = [p for p in MU_BAR_INPUTS if p in self.samples]
        for k, d in self.designs.items():
            specs[k], x0[k] = d, np.asarray(d.value, dtype=float)
        self.constraints = {}
        for arg, given in (("constraints", constraints), ("bounds", bounds)):
            if given is not None and not isinstance(given, dict):
                raise ValueError(f"{arg} must be a dict {{name: ...}}, got {given!r}")
        constraints = {_name(k): c for k, c in dict(constraints or {}).items()}
        constraints_given = set(constraints)
        for k, b in {_name(k): b for k, b in dict(bounds or {}).items()}.items():
            if k in constraints:
                raise ValueError(f"{k} has both a constraint and bounds: give one")
            if isinstance(b, (str, bytes)) or np.shape(b) != (2,):
                raise ValueError(f"the bounds of {k} must be a pair (lo, hi), got {b!r}")
            constraints[k] = C.Interval(
                _validate.number(f"the lower bound of {k}", b[0], "real"),
                _validate.number(f"the upper bound of {k}", b[1], "real"),
            )
        for k in constraints:
            if k not in self.names:
                raise ValueError(f"constraint for {k!r}, which is not tuned (params={self.names})")
        for k in self.names:
            c = constraints.get(k) or C.default(k, specs[k], x0[k])
            if not isinstance(c, C.Constraint):
                raise ValueError(f"constraints[{k!r}] must be a jaxmrac.tuning constraint")
            rng = getattr(specs[k], "range", "real")
            if isinstance(c, C.Interval) and rng in ("positive", "nonnegative") and c.lo < 0:
                raise ValueError(
                    f"the bounds of {k} ({c.lo:g}, {c.hi:g}) reach below its range ({k} >= 0): "
                    "give a lower bound of at least 0"
                )
            if isinstance(c, C.BelowMuBar) and k != "mu":
                raise ValueError(
                    f"constraints[{k!r}] is BelowMuBar, which bounds mu by mu_bar (Lemma 2.2.1); "
                    f"give {k} another constraint (e.g. Interval, Log)"
                )
            self.constraints[k] = C.resolve(c, x0[k])
            # (inside the optimiser's trace no range is checked: a step below 0 would
            # simulate a loop the thesis does not define)
            if isinstance(c, C.Affine) and rng == "positive" and not evaluation:
                raise ValueError(
                    f"constraints[{k!r}] is Affine, which lets {k} leave its range ({k} > 0): "
                    "give Log (the default) or Softplus, or Interval(lo, hi) with lo >= 0"
                )
            if isinstance(c, C.Affine) and rng == "nonnegative" and not evaluation:
                warnings.warn(f"constraints[{k!r}] is Affine, which lets {k} go below 0 (its "
                              f"range is {k} >= 0); Log, Softplus or Interval(0, hi) keep it "
                              "there once it starts above 0", RuntimeWarning,
                              stacklevel=3)  # fmt: skip
        self.mu_bounded = "mu" in self.names and isinstance(self.constraints["mu"], C.Interval)
        if self.mu_bounded and not self.moves_mu_bar and "mu" not in constraints_given:
            self._check_mu_bounds(system, Q0)
        if Q0 is not None:
            Q0 = _validate.numeric("Q0", Q0, "a matrix of numbers (the Q0 of (2.24))")
        self.Q0 = Q0
        self.mu_bar = None
        if any(isinstance(c, C.BelowMuBar) for c in self.constraints.values()):
            if self.moves_mu_bar and mu_bar is not None:
                raise ValueError("mu_bar= is computed in every step when L or M is tuned (or "
                                 "set by a design); leave it out")  # fmt: skip
            if self.moves_mu_bar:  # the value every step computes, at the starting L and M
                self.mu_bar = float(mu_bar_of(system, Q0, L=jnp.asarray(system.observer.L)))
            else:
                self.mu_bar = (
                    _validate.number("mu_bar", mu_bar, what="the limit of (2.24)")
                    if mu_bar is not None else mu_bar_of(system, Q0)
                )  # fmt: skip
                if mu_bar is not None:
                    _check_given_mu_bar(system, Q0, self.mu_bar)
        if self.moves_mu_bar and "mu" in specs and "mu" not in self.names and not evaluation:
            warnings.warn("the observer gain L or the output map M is tuned (or set by a "
                          "design) but mu is not: nothing keeps mu below the mu_bar of the "
                          "tuned design (Theorem 2.3.1); tune mu too", RuntimeWarning,
                          stacklevel=3)  # fmt: skip
        self.z0 = {}
        for k in self.names:
            try:
                self.z0[k] = jnp.asarray(
                    self.constraints[k].start(np.asarray(x0[k], float), self.mu_bar)
                )
            except ValueError as err:
                if not isinstance(self.constraints[k], C.Interval):
                    raise
                raise ValueError(
                    f"{k}: {err}. The system's own value (where tune starts, and what tune "
                    "and random_search report as 'initial') must lie inside the bounds: give "
                    f"bounds that contain it, or start elsewhere with system.replace({k}=...)"
                ) from None
        for k, v in self.z0.items():
            if not evaluation and not np.all(np.isfinite(np.asarray(v))):
                raise ValueError(
                    f"{k} = {x0[k]} is not inside its constraint {self.constraints[k]}"
                )
        n_scalars = sum(int(np.size(v)) for v in self.z0.values())
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if evaluation:
            mode = "forward"  # (no gradient: the layout is compile_batch's "auto")
        elif mode == "auto":
            mode = "forward" if n_scalars <= FORWARD_MAX_SCALARS else "reverse"
        self.mode = mode
        if layout == "auto" and mode == "reverse" and system.x0.size > GRAD_TRAILING_MAX_STATES:
            layout = "vmap"  # (else "auto": trailing where every component allows it)
        self.runner_layout = layout
        self.metrics = self.cost.metrics(system)
        self.make = _Make(system)
        self._forward, self._forward_loss = {}, {}
        self.runner = compile_batch(self.make, self.t_final, chunk_size=self.n,
                                    checkpoint=True, save_every=self.block, metrics=self.metrics,
                                    devices=devices, layout=layout)  # fmt: skip
        self.devices = devices
        self.replicated = NamedSharding(self.runner._mesh, PartitionSpec())
        self.values_of = jax.jit(self.values)

    def batch(self, seed: int, n: int, held_out: bool = False, *, instead="validation=0",
              stacklevel=3):  # fmt: skip
        """(sampled values, keys) of `n` runs drawn with `seed`; for a held-out set, an error
        where given samples would repeat (`instead`: the argument that turns it off)."""
        if held_out and self.fixed:
            raise ValueError(
                f"samples {self.fixed} are given values or grids, which a held-out set would "
                f"repeat: give them as random samplers (jm.montecarlo.uniform, ...), or {instead}"
            )
        if held_out and not self.samples and not self.noise:
            warnings.warn("no samples and no noise: the held-out runs are the training runs",
                          RuntimeWarning, stacklevel=stacklevel)  # fmt: skip
        vals = {}
        if self.samples:
            vals, n2 = draw(self.system, self.samples, n, seed)
            if n2 != n:
                raise ValueError(f"samples give {n2} runs, tuning asks for {n}")
        vals = {k: jnp.asarray(v) for k, v in vals.items()}
        # (keys also where nothing is sampled: they give the batch its n runs, which a
        # noise-free loop then runs alike)
        keys = run_keys(seed, n) if self.noise or not vals else None
        return vals, keys

    def _check_designs(self, specs, x0):
        """The parameters each `Design` sets: names of the system, tuned or sampled by nothing
        else, and equal to the system's own values at the design's starting value."""
        self.sets = {}
        for k, d in self.designs.items():
            if k in specs:
                raise ValueError(f"Design {k!r} is also a parameter of the system: rename it")
            start = d.parameters(d.value)
            bad = [p for p in start if p not in specs]
            if bad:
                raise ValueError(f"Design {k!r} sets unknown parameter(s) {bad}")
            taken = [p for p in start if p in self.names or p in self.samples
                     or any(p in s for s in self.sets.values())]  # fmt: skip
            if taken:
                raise ValueError(f"Design {k!r} sets {taken}, which are tuned, sampled or set "
                                 "by another design: a name is one or the other")  # fmt: skip
            for p, v in start.items():
                have = np.asarray(x0[p], dtype=float)
                if np.shape(v) != have.shape or not np.allclose(v, have, rtol=1e-6, atol=1e-12):
                    raise ValueError(
                        f"Design {k!r} = {d.value} sets {p} = {np.asarray(v).tolist()}, but the "
                        f"system has {p} = {have.tolist()}: start the design at the value the "
                        "system was designed with"
                    )
            self.sets[k] = tuple(start)

    def _check_mu_bounds(self, system, Q0):
        """Bounds on μ (`bounds=`, random search's ranges) must stay below the μ̄ of the fixed
        observer (Lemma 2.2.1), which they replace `BelowMuBar` for."""
        try:
            mb = mu_bar_of(system, Q0)
        except ValueError:  # (no output map M: no μ̄ of (2.24) to keep)
            return
        hi = self.constraints["mu"].hi
        if hi >= mb:
            raise ValueError(
                f"the bounds of mu reach {hi:g}, at or above mu_bar = {mb:.6g} of the system's "
                "observer (Lemma 2.2.1: the mu-term needs mu < mu_bar): give an upper bound "
                "below it"
            )

    def mu_bar_at(self, values: dict):
        """μ̄ at tuned `values` (traced): of the L and M they set, the system's own otherwise."""
        sv = self.system_values(values)
        return mu_bar_of(self.system, self.Q0, L=sv.get("L", self.system.observer.L),
                         M=sv.get("M"))  # fmt: skip

    def values(self, z):
        """The tuned values (by tuned name) of the unconstrained variables `z`; μ below the
        μ̄ of the observer gain they give (when L is tuned or set by a design)."""
        out = {k: self.constraints[k].value(z[k]) for k in self.names
               if not isinstance(self.constraints[k], C.BelowMuBar)}  # fmt: skip
        mb = self.mu_bar
        if self.moves_mu_bar and mb is not None:
            mb = self.mu_bar_at(out)
        for k in self.names:
            if k not in out:
                out[k] = self.constraints[k].value(z[k], mb)
        return {k: out[k] for k in self.names}

    def ordered(self, values: dict) -> dict:
        """`values` as NumPy arrays in the order the names were given (a jitted function
        returns its dict sorted by key)."""
        return {k: np.asarray(values[k]) for k in self.names}

    @property
    def training_layout(self) -> str:
        """The batch layout the training runs use (``"auto"`` resolved once they ran)."""
        r = (
            self.forward_runner(self.n, self.runner_layout)
            if self.mode == "forward"
            else self.runner
        )
        return getattr(r, "layout", self.runner_layout)

    def system_values(self, values: dict) -> dict:
        """The system parameters of tuned `values`: each `Design` replaced by what it sets."""
        out = {k: v for k, v in values.items() if k not in self.designs}
        for k, d in self.designs.items():
            if k in values:
                out.update(d.parameters(values[k]))
        return out

    def parameters(self, values: dict) -> dict:
        """`system_values` as NumPy arrays (`TuneResult.parameters`)."""
        return {k: np.asarray(v) for k, v in self.system_values(values).items()}

    def tuned_system(self, values: dict) -> ClosedLoop:
        """The system with tuned `values` (NumPy arrays; designs replaced by what they set)."""
        p = self.system_values(values)
        return self.system.replace(**{k: np.asarray(v) for k, v in p.items()})

    def _run(self, runner, z, batch, n):
        """(result, per-run terms, the values) of the runs of `batch` at `z`."""
        vals, keys = batch
        values = self.values(z)
        p = dict(vals)
        for k, v in self.system_values(values).items():
            p[k] = jnp.broadcast_to(v, (n,) + jnp.shape(v))
        res = runner(p, keys)
        eb = p["error_bound"] if "error_bound" in p else self.system.error_bound
        terms = self.cost.terms(res.metrics, eb, self.t_final, self.system.dt, self.level)
        return res, terms, values

    def value_and_grad(self, z, batch):
        """(cost, aux, gradient) at `z`: forward mode (`jax.jacfwd`, one tangent per scalar,
        no checkpointing needed) or reverse mode (through the block-checkpointed scan)."""
        if self.mode == "forward":
            fwd = self.forward_runner(self.n, self.runner_layout)

            def f(z):
                value, aux = self.loss(z, batch, fwd)
                return value, (value, aux)

            g, (value, aux) = jax.jacfwd(f, has_aux=True)(z)
            return value, aux, g
        (value, aux), g = jax.value_and_grad(self.loss, has_aux=True)(z, batch)
        return value, aux, g

    def loss(self, z, batch, runner=None):
        """(batch cost, aux: the terms' means, the fraction stopped, the values) at `z`."""
        res, terms, values = self._run(runner or self.runner, z, batch, self.n)
        aux = {k: jnp.mean(v) for k, v in terms.items()}
        aux["stopped"] = jnp.mean(res.metrics.status != Status.ok)
        aux["values"] = jax.lax.stop_gradient(values)
        return self._batch_cost(terms, values), aux

    def _batch_cost(self, terms, values):
        """The batch cost of the per-run `terms`; NaN where a tuned observer has no μ̄ (A - LC
        not Hurwitz): the point is outside the design space, and its cost is not the finite
        price of runs stopped for a NaN μ."""
        value = self.cost.reduce(self.cost.per_run(terms))
        if self.moves_mu_bar and self.mu_bar is not None:
            finite = [jnp.all(jnp.isfinite(v)) for k, v in values.items()
                      if isinstance(self.constraints[k], C.BelowMuBar)]  # fmt: skip
            value = jnp.where(jnp.all(jnp.asarray(finite)), value, jnp.nan)
        return value

    def forward_runner(self, n: int, layout: str = "auto"):
        """A runner of `n` runs without checkpointing (the held-out set, forward mode), made
        once per size and layout."""
        if (n, layout) not in self._forward:
            self._forward[n, layout] = compile_batch(self.make, self.t_final, chunk_size=n,
                                                     metrics=self.metrics, devices=self.devices,
                                                     layout=layout)  # fmt: skip
        return self._forward[n, layout]

    def forward_loss(self, n: int):
        """The batch cost of `n` runs, jitted once per size (the held-out curve, the check
        of the last point, random search)."""
        if n not in self._forward_loss:
            runner = self.forward_runner(n, self.runner_layout)

            @jax.jit
            def f(z, batch):
                _, terms, values = self._run(runner, z, batch, n)
                return self._batch_cost(terms, values)

            self._forward_loss[n] = f
        return self._forward_loss[n]


def mu_bar_of(system: ClosedLoop, Q0=None, L=None, M=None):
    r"""μ̄ (Lemma 2.2.1) of the system's design: $A_e = A - LC$ of its observer, $B$, and
    $C_e = M C$ with the output map $M$ of its error signal; $Q_0$ default the identity.
    With `L` or `M` given (traced values) it is `jaxmrac.design.mu_bar_jax`, differentiable."""
    if not isinstance(system, ClosedLoop):
        raise ValueError(f"system must be a jaxmrac ClosedLoop, got {type(system).__name__}")
    obs = system.observer
    err = getattr(system.adaptive, "error", None)
    err = getattr(err, "error", err)  # (a FilteredError (3.2): the output error it filters)
    M_sys = getattr(err, "M", None)
    if M_sys is None:
        raise ValueError(
            "this system has no output map M (no output-error signal): give mu_bar= to tune mu "
            "below it, or tune mu with constraints={'mu': jm.tuning.Interval(lo, hi)}"
        )
    n_x = obs.A.shape[0]
    if Q0 is not None and not isinstance(Q0, jax.core.Tracer):
        Q0 = _validate.numeric("Q0", Q0, "a matrix of numbers (the Q0 of (2.24))")
    Q0 = jnp.eye(n_x) if Q0 is None else jnp.asarray(Q0, dtype=float)
    Lm = obs.L if L is None else jnp.asarray(L)
    Mm = M_sys if M is None else jnp.asarray(M)
    try:
        Ae, Ce = obs.A - Lm @ obs.C, Mm @ obs.C
    except (TypeError, ValueError) as e:
        raise ValueError(f"cannot form A - LC and M C for mu_bar ({e}): give mu_bar=") from None
    if Ce.shape[0] != obs.B.shape[1]:
        raise ValueError(
            f"M C has {Ce.shape[0]} rows but B has {obs.B.shape[1]} inputs: mu_bar of (2.24) "
            "needs them equal; give mu_bar="
        )
    if L is not None or M is not None:
        # NaN where A - LC is not Hurwitz (or the search is not certified): the step's cost is
        # then NaN and `optax.apply_if_finite` skips it
        mb, ok = _design.mu_bar_jax(Ae, obs.B, Ce, Q0, return_info=True)
        return jnp.where(ok, mb, jnp.nan)
    return float(_design.mu_bar(np.asarray(Ae), np.asarray(obs.B), np.asarray(Ce), np.asarray(Q0)))


def _report(prob: _Problem, z, batch, n: int | None = None) -> dict:
    """The held-out report of the gains `z` on the `n` runs of `batch` (`n` inferred from its
    keys or samples, needed when it has neither): the cost and its terms, the fraction of runs
    stopped (Wilson 95 %) and by cause, and over the bounded runs the mean ISE of the window
    and the RMS control rate (the keys: `Evaluator`)."""
    vals, keys = batch
    if n is None:
        if keys is None and not vals:
            raise ValueError("a batch without samples and keys does not say its size: give n=")
        n = len(keys) if keys is not None else len(next(iter(vals.values())))
    runner = prob.forward_runner(n, prob.runner_layout)
    res, terms, _ = prob._run(runner, z, batch, n)
    m = res.metrics
    status = np.asarray(m.status)
    ok = status == Status.ok
    per_run = np.asarray(prob.cost.per_run(terms))
    n_stop = int(np.sum(~ok))
    ise = np.asarray(prob.cost.window_ise(m))
    out = dict(
        values={k: v.tolist() for k, v in prob.ordered(prob.values(z)).items()},
        cost=float(prob.cost.reduce(jnp.asarray(per_run))),
        terms={k: float(np.mean(v)) for k, v in terms.items()},
        stopped=n_stop / len(status),
        stopped_ci=wilson(n_stop, len(status)),
        by_cause={Status(c).name: int(np.sum(status == c)) for c in np.unique(status) if c != 0},
        mean_ise_bounded=float(np.mean(ise[ok])) if ok.any() else float("nan"),
        mean_tracking=float(np.mean(np.asarray(terms["tracking"]))) if "tracking" in terms
        else float("nan"),
        control_rate_rms=float(np.mean(np.asarray(m.control_rate_rms)[ok])) if ok.any()
        else float("nan"),
        n=len(status),
    )  # fmt: skip
    out["per_run_cost"] = per_run
    out["ise"] = ise
    out["status"] = status
    return out


def format_report(report: dict) -> str:
    """``{label: report}`` as one line per label: cost, runs stopped, mean ISE, rate RMS."""
    if not isinstance(report, dict) or "stopped_ci" in report:
        raise ValueError(
            "format_report takes {label: report} (TuneResult.report, or what "
            "jm.tuning.evaluate returns); for one report, format_report({'arm': report})"
        )
    report = {str(k): v for k, v in report.items()}
    lines = []
    width = max([8] + [len(str(a)) for a in report])
    for arm, r in report.items():
        lo, hi = r["stopped_ci"]
        lines.append(
            f"  {arm:{width}s} cost {r['cost']:.4g}  stopped {100 * r['stopped']:.1f} % "
            f"[{100 * lo:.1f}, {100 * hi:.1f}]  mean ISE (bounded) {r['mean_ise_bounded']:.4g}  "
            f"rate RMS {r['control_rate_rms']:.4g}"
        )
    return "\n".join(lines)


def plot_history(history: dict, path=None, kept: int | None = None, units=None, final=None):
    """The training cost per step, the held-out cost, and each tuned value (log scale where
    positive); `kept`: the step of the returned point, marked where it is not the last;
    `units`: ``{name: unit}`` for the values' axes (`jaxmrac.sim.ClosedLoop.units`); `final`:
    the last iterate, after the last step (``settings["last_point"]``: its step, training
    cost and values), drawn at the end of the curves. A
    `matplotlib.figure.Figure` (no `pyplot`: no backend is chosen and no figure is kept open);
    `path`: saved there too."""
    from matplotlib.figure import Figure

    names = [k[len("value_") :] for k in history if k.startswith("value_")]
    fig = Figure(figsize=(6.4, 2.2 * (1 + len(names))), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1 + len(names), 1, sharex=True, squeeze=False)[:, 0])
    ax = axes[0]
    steps = np.arange(len(history["cost"]))
    cost = np.asarray(history["cost"], dtype=float)
    if final is not None:  # (the point the last update reached: the history ends before it)
        steps, cost = np.append(steps, final["step"]), np.append(cost, final["cost"])
    ax.plot(steps, cost, label="training")
    if len(history.get("validation_cost", [])):
        ax.plot(history["validation_step"], history["validation_cost"], "o-", label="held-out")
    ax.set_ylabel("cost (–)")
    ax.legend(frameon=False)
    for ax, k in zip(axes[1:], names):
        v = np.asarray(history[f"value_{k}"], dtype=float)
        if final is not None:
            v = np.concatenate([v.reshape(len(history["cost"]), -1),
                                np.asarray(final["values"][k], dtype=float).reshape(1, -1)])  # fmt: skip
        v = v.reshape(len(steps), -1) if v.size else np.zeros((len(steps), 1))
        ax.plot(steps, v)
        if np.all(v > 0):
            ax.set_yscale("log")
        ax.set_ylabel(label(k, (units or {}).get(k, "")))
    if kept is not None:
        for a in axes:
            a.axvline(kept, color="0.5", ls=":", lw=1)
        axes[0].annotate("kept", (kept, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                         xytext=(2, -10), textcoords="offset points")  # fmt: skip
    axes[-1].set_xlabel("optimiser step")
    if path is not None:
        import os
        from pathlib import Path

        if isinstance(path, (str, os.PathLike)):
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        elif not callable(getattr(path, "write", None)):
            raise ValueError(f"path must be a file name or a file object, got {path!r}")
        fig.savefig(path, dpi=150)
    return fig


_MU_BAR_REDRAWS = 1000


def _random_search_mu_cap(prob: _Problem):
    """μ < μ̄ (Lemma 2.2.1) for random search's candidates where μ̄ moves (L or M searched
    too): a test of each candidate, which is drawn again where it fails, as `tune`'s
    `BelowMuBar` keeps every step below the μ̄ of its own design. (With the design fixed,
    `_Problem` has checked the range of μ against its μ̄.)"""
    if "mu" not in prob.names or not prob.moves_mu_bar:
        return None
    try:
        mu_bar_of(prob.system, prob.Q0)
    except ValueError:  # (no output map M: no μ̄ of (2.24) to keep, as for tune)
        return None

    def below(z):
        out = prob.values(z)
        return bool(np.asarray(out["mu"]) < np.asarray(prob.mu_bar_at(out)))

    return below


def random_search(
    system: ClosedLoop,
    ranges: dict,
    *,
    t_final: float,
    budget: int,
    samples: dict | None = None,
    n: int = 32,
    seed: int = 0,
    cost: Cost | None = None,
    validation: int | None = None,
    devices=None,
    progress: bool = True,
) -> TuneResult:
    r"""The black-box baseline: candidates drawn log-uniformly (uniformly where the range
    includes 0 or negatives) in `ranges` ``{name or Design: (lo, hi)}``, each evaluated on
    the same `n` training runs as `tune` would use (same `samples`, `seed`), until `budget`
    forward runs are spent (``budget // n`` candidates); the best on the training cost is reported on the
    same held-out set as `tune`'s. Its `history` holds every candidate's cost and values.
    As `tune`, it keeps μ below μ̄ (Lemma 2.2.1, $Q_0 = I$): a range of ``mu`` that reaches
    the μ̄ of a fixed observer is an error; with the observer tuned, a candidate with μ at or
    above the μ̄ of its own observer is drawn again. Each range must hold the system's own
    value of its name (the search starts from the system, as `tune` does): an error names it
    otherwise."""
    if not isinstance(ranges, dict) or not ranges:
        raise ValueError("ranges must be a non-empty dict {name: (lo, hi)}")
    progress = _validate.flag("progress", progress)
    prob = _Problem(system, tuple(ranges), t_final, samples, n, seed, cost, None, ranges,
                    None, None, None, "auto", devices)  # fmt: skip
    budget = _validate.integer("budget", budget, n)
    n_val = n if validation is None else _validate.integer("validation", validation, 0)
    train = prob.batch(seed, prob.n)
    loss = prob.forward_loss(prob.n)
    cap = _random_search_mu_cap(prob)
    rng = np.random.default_rng(seed)
    n_cand = budget // prob.n
    hist = {"cost": []} | {f"value_{k}": [] for k in prob.names}
    best, best_z = np.inf, None
    bar = _bar(progress, n_cand)
    t_start = time.perf_counter()
    for _ in range(n_cand):
        for _draw in range(_MU_BAR_REDRAWS):
            z = {}
            for k in prob.names:
                c = prob.constraints[k]
                lo, hi = c.lo, c.hi
                u = rng.uniform(size=np.shape(prob.z0[k]))
                x = (
                    np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo)))
                    if lo > 0
                    else lo + u * (hi - lo)
                )
                z[k] = jax.device_put(jnp.asarray(c.start(x)), prob.replicated)
            if cap is None or cap(z):
                break
        else:
            raise ValueError(
                f"{_MU_BAR_REDRAWS} candidates in a row had mu >= the mu_bar of their observer "
                "(Lemma 2.2.1): narrow ranges['mu'] or the observer's range"
            )
        value = float(loss(z, train))
        hist["cost"].append(value)
        for k in prob.names:
            hist[f"value_{k}"].append(np.asarray(prob.constraints[k].value(z[k])))
        if value < best:
            best, best_z = value, z
        if bar is not None:
            bar.set_postfix({"best": f"{best:.4g}"}, refresh=False)
            bar.update(1)
    if bar is not None:
        bar.close()
    seconds = time.perf_counter() - t_start
    if best_z is None:
        raise ValueError(f"budget={budget} buys no candidate of n={prob.n} runs")
    values = prob.ordered(prob.values(best_z))
    start = prob.ordered(prob.values(prob.z0))
    report = {}
    if n_val:
        val = prob.batch(seed + VALIDATION_SEED_OFFSET, n_val, held_out=True)
        z0 = jax.device_put(prob.z0, prob.replicated)
        report = {"initial": _report(prob, z0, val, n_val),
                  "tuned": _report(prob, best_z, val, n_val)}  # fmt: skip
    history = {k: np.asarray(v) for k, v in hist.items()}
    settings = dict(names=list(prob.names), n=prob.n, seed=seed, t_final=t_final,
                    steps=n_cand, n_validation=n_val, layout=prob.forward_runner(prob.n).layout,
                    budget=budget, seconds=seconds, cost=_cost_settings(prob.cost))  # fmt: skip
    return TuneResult(prob.tuned_system(values), values, start, history, report, settings,
                      prob.parameters(values))  # fmt: skip
