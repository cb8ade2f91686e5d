r"""Held-out evaluation: systems that differ in named parameters, reported on one set of runs.

`Evaluator` fixes the runs (the uncertainty draws of `samples` and one noise key per run, drawn
with ``seed + VALIDATION_SEED_OFFSET`` for the held-out set that `tune` and `random_search`
report on, or with ``seed`` for their training set) and the cost, and compiles one forward
runner for them; each call reports one system, a `TuneResult` or a dict of values on those
runs. `evaluate` reports several systems ("arms") on the same runs, so that their differences
are the arms' and not the draws': the thesis' gains against `tune`'s, random search's and
Optuna's at the same budget (`benchmarks/bench_tuning.py`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate
from ..montecarlo._study import METRICS, Study, _hash_arrays, _metrics_of, _typed
from ..sim.system import ClosedLoop
from . import _constraints as C
from ._costs import Cost
from ._tune import VALIDATION_SEED_OFFSET, TuneResult, _one_name_per_leaf, _Problem, _report


class Evaluator:
    r"""One fixed set of runs and a cost, compiled once, on which systems are reported.

        ev = jm.tuning.Evaluator(system, ("gamma", "mu"), t_final=30.0, n=512,
                                 samples={"delta_gain": jm.montecarlo.uniform(0.8, 1.2)})
        ev(system)                      # the report of the starting gains
        ev({"gamma": 2000.0})           # of the system with gamma = 2000
        ev.cost({"gamma": 2000.0})      # only the batch cost (a float): for black-box search

    Arguments:
        system: the loop every evaluated system is a copy of.
        params: the names (of ``system.parameters()``) in which the evaluated systems may
            differ from `system`; they are the compiled runner's arguments, so evaluating
            another value does not compile again. At most one name per leaf (``gamma`` or
            ``gamma_W1``), none of them sampled.
        t_final: the horizon of every run (s).
        samples: ``{name: sampler or values}`` as for `jaxmrac.montecarlo.run` (None: `n` runs
            of the system, differing by their noise keys only).
        n: the number of runs.
        seed: the seed of `tune`'s (or `random_search`'s) training set; the runs are those of
            its held-out set (``seed + VALIDATION_SEED_OFFSET``) unless ``held_out=False``.
        cost: a `Cost` (default ``Cost()``, as `tune`'s).
        held_out: True: the held-out runs (given values and grids in `samples` are an error:
            a held-out set would repeat them); False: the training runs of `seed`.
        layout: the batch layout of the runs (``"auto"``, ``"trailing"``, ``"vmap"``;
            `jaxmrac.sim.compile_batch`). The reports of two layouts agree to rounding;
            ``layout=result.settings["layout"]`` runs `tune`'s.
        devices: devices to shard the runs over (default all).

    Attributes: ``draws`` (the sampled values of the runs by name, NumPy arrays) and ``keys``
    (their noise keys; None without noise) say which runs they are, ``seed`` the seed they
    were drawn with (``seed + VALIDATION_SEED_OFFSET`` for the held-out set).

    A report (a dict) holds the evaluated ``values`` (by name of `params`), the batch ``cost``
    and the mean of each of its ``terms``, the fraction of runs ``stopped`` with its Wilson
    95 % interval (``stopped_ci``) and the count ``by_cause``, the mean tracking term
    (``mean_tracking``, all runs), over the bounded runs the mean ISE of the cost's window
    (``mean_ise_bounded``) and the mean RMS control rate (``control_rate_rms``), the number
    of runs ``n``, and per run ``per_run_cost``, ``ise`` and ``status`` (NumPy arrays).
    """

    def __init__(
        self,
        system: ClosedLoop,
        params=(),
        *,
        t_final: float,
        samples: dict | None = None,
        n: int = 32,
        seed: int = 0,
        cost: Cost | None = None,
        held_out: bool = True,
        layout: str = "auto",
        devices=None,
        _stacklevel: int = 2,
    ):
        if not isinstance(system, ClosedLoop):
            raise ValueError(f"system must be a jaxmrac ClosedLoop, got {type(system).__name__}")
        if not isinstance(params, str) and not np.iterable(params):
            params = (params,)  # (None, a Design: the message below)
        params = (params,) if isinstance(params, str) else tuple(params)
        bad = [p for p in params if not isinstance(p, str)]
        if bad:
            raise ValueError(
                f"params must be parameter names of the system, got {bad} (a jm.tuning.Design "
                "sets parameters: evaluate the system it gives, TuneResult.system)"
            )
        held_out = _validate.flag("held_out", held_out)
        seed = _validate.integer("seed", seed, 0)
        samples = dict(samples or {})
        _one_name_per_leaf(system, params, samples)
        cost = Cost() if cost is None else cost
        if (
            isinstance(cost, Cost) and cost.barrier > 0 and cost.barrier_level is None
            and "error_bound" in set(params) | set(samples)
        ):  # fmt: skip
            raise ValueError(
                "the barrier's level defaults to half the system's error_bound, which differs "
                "between the evaluated systems here: give Cost(barrier_level=...) so that "
                "every system is priced alike"
            )
        # the identity parameterisation: the runner's argument z is the value itself
        ident = {k: C.Affine(offset=0.0, scale=1.0) for k in params}
        self._prob = prob = _Problem(system, params, t_final, samples, n, seed, cost, ident,
                                     None, None, None, None, layout, devices,
                                     evaluation=True)  # fmt: skip
        self.system, self.names, self.n = system, prob.names, prob.n
        self.held_out = bool(held_out)
        self.seed = seed + VALIDATION_SEED_OFFSET if self.held_out else seed
        self._batch = prob.batch(self.seed, prob.n, self.held_out, stacklevel=_stacklevel + 1,
                                 instead="held_out=False (the training runs of seed)")  # fmt: skip
        self.draws = {k: np.asarray(v) for k, v in self._batch[0].items()}
        self.keys = self._batch[1]
        self._x0 = {k: np.asarray(v) for k, v in system.parameters().items() if k in self.names}

    def values_of(self, arm) -> dict:
        """The values of `params` that `arm` (a `ClosedLoop` or `TuneResult` that differs from
        the evaluator's system at most in them, or a dict of some of them) sets, as arrays."""
        if isinstance(arm, TuneResult):
            arm = arm.system
        if isinstance(arm, ClosedLoop):
            _same_but(self.system, arm, self.names)
            values = {k: np.asarray(v) for k, v in arm.parameters().items() if k in self.names}
        elif isinstance(arm, dict):
            unknown = [k for k in arm if k not in self.names]
            if unknown:
                raise ValueError(
                    f"{unknown} are not among the evaluator's params {list(self.names)}: give "
                    "them in params= (the runner takes those names as arguments)"
                )
            arm = self.system.replace(**arm)  # the shapes and ranges, before tracing
            values = {k: np.asarray(v) for k, v in arm.parameters().items() if k in self.names}
        else:
            raise ValueError(
                f"an arm is a ClosedLoop, a TuneResult or a dict of values, got {type(arm).__name__}"
            )
        self._prob.cost.check(arm, self._prob.t_final)  # (its error_bound: a finite price)
        return values

    def _z(self, arm):
        values = self.values_of(arm)
        z = {k: jnp.asarray(values[k], dtype=jnp.asarray(self._x0[k]).dtype) for k in self.names}
        return jax.device_put(z, self._prob.replicated)

    def __call__(self, arm) -> dict:
        """The report of `arm` on the evaluator's runs (see the class)."""
        return _report(self._prob, self._z(arm), self._batch, self.n)

    def study(self, arm) -> Study:
        """`arm`'s runs as a `jaxmrac.montecarlo.Study`: the draws as its samples; the built-in
        metrics (`jaxmrac.montecarlo.METRICS`), the cost's streaming metrics and each run's
        ``cost``; settings that say which runs these are (the seed, keys, horizon), so that
        `jaxmrac.montecarlo.compare` pairs the studies of two arms run by one evaluator, and
        `Study.summary` and `jaxmrac.plotting` (``cdf``, ``scatter`` over a drawn name) take
        them as they take a study of `jaxmrac.montecarlo.run`."""
        prob = self._prob
        z = self._z(arm)
        runner = prob.forward_runner(self.n, prob.runner_layout)
        res, terms, values = prob._run(runner, z, self._batch, self.n)
        names = METRICS + tuple(k for k in prob.metrics if k not in METRICS)
        metrics = _metrics_of(res.metrics, names)
        metrics["cost"] = np.asarray(prob.cost.per_run(terms), dtype=float)
        keys = None
        if self.keys is not None:  # (as montecarlo.run's specification: a hash of the keys)
            keys = _hash_arrays([jax.random.key_data(self.keys) if _typed(self.keys)
                                 else self.keys])  # fmt: skip
        settings = {
            "n": self.n, "seed": self.seed, "keys": keys, "t_final": prob.t_final,
            "names": list(self.draws), "held_out": self.held_out,
            "values": {k: np.asarray(v).tolist() for k, v in values.items()},
        }  # fmt: skip
        known = self.system.units()
        cols = (*self.draws, *(k for k in metrics if k in METRICS))  # (not a user's metric)
        units = {k: known[k] for k in cols if known.get(k)}
        return Study(dict(self.draws), metrics, settings, units)

    def cost(self, arm) -> float:
        """The batch cost of `arm` on the evaluator's runs (the report's ``cost``). The first
        call compiles a program of its own (the cost alone); each call after it runs only
        that, without the report's host-side work."""
        return float(self._prob.forward_loss(self.n)(self._z(arm), self._batch))


def evaluate(
    arms: dict,
    *,
    t_final: float,
    samples: dict | None = None,
    n: int = 32,
    seed: int = 0,
    cost: Cost | None = None,
    held_out: bool = True,
    layout: str = "auto",
    devices=None,
) -> dict:
    """Report several systems on the same runs: ``{label: report}`` (`Evaluator`'s reports).

        jm.tuning.evaluate({"thesis": system, "tuned": result}, t_final=30.0, n=512,
                           samples=samples, cost=cost)

    `arms` maps labels to systems (a `ClosedLoop` or a `TuneResult`) of one loop that differ
    only in named parameters (those are found and become the runner's arguments: one compilation for
    all arms). With `tune`'s `samples`, `seed` and `cost` and ``n`` its number of held-out runs,
    the runs are its held-out set, and the reports of its starting and tuned systems are its
    ``report`` (to rounding: `tune` reaches its values through a parameterisation, and its
    held-out runs use its layout, ``layout=result.settings["layout"]``), with the values by
    system parameter (a design's κ as the L it sets). Every arm is checked before any runs.
    The other arguments are `Evaluator`'s.
    """
    if not isinstance(arms, dict) or not arms:
        raise ValueError("arms must be a non-empty dict {label: ClosedLoop or TuneResult}")
    systems = {}
    for label, arm in arms.items():
        s = arm.system if isinstance(arm, TuneResult) else arm
        if not isinstance(s, ClosedLoop):
            raise ValueError(
                f"arms[{label!r}] must be a ClosedLoop or a TuneResult, got {type(arm).__name__}"
            )
        systems[label] = s
    base = next(iter(systems.values()))
    names = set()
    for s in systems.values():
        names |= set(_differing(base, s))
    order = [k for k in base.parameters() if k in names]
    ev = Evaluator(base, order, t_final=t_final, samples=samples, n=n, seed=seed, cost=cost,
                   held_out=held_out, layout=layout, devices=devices, _stacklevel=3)  # fmt: skip
    for s in systems.values():  # every arm's errors before any runs
        ev.values_of(s)
    return {label: ev(s) for label, s in systems.items()}


def _differing(base: ClosedLoop, other: ClosedLoop) -> list[str]:
    """One name per leaf in which `other` differs from `base` (of the names of one leaf, the
    one `parameters()` lists last: ``gamma`` over ``gamma_W1``, ``Lambda`` over ``d0``); an
    error where it differs in anything else."""
    leaves = _leaves(base, other)
    differ = [i for i, (a, b) in enumerate(leaves) if not _equal(a, b)]
    if not differ:
        return []
    names = list(base.parameters())
    by_leaf = {}
    for name, leaf in zip(names, base._leaf_index(names)):
        by_leaf[leaf] = name
    unnamed = [i for i in differ if i not in by_leaf]
    if unnamed:
        paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(base)[0]]
        raise ValueError(
            f"the arms differ in {[paths[i] for i in unnamed]}, which is not a named parameter "
            "(system.parameters() lists those): evaluate them separately"
        )
    return [by_leaf[i] for i in differ]


def _same_but(base: ClosedLoop, other: ClosedLoop, names) -> None:
    """An error unless `other` differs from `base` at most in the leaves of `names`."""
    allowed = set(base._leaf_index(list(names))) if names else set()
    leaves = _leaves(base, other)
    bad = [i for i, (a, b) in enumerate(leaves) if i not in allowed and not _equal(a, b)]
    if bad:
        extra = [k for k in _differing(base, other) if k not in names]
        raise ValueError(
            f"this system differs from the evaluator's in {extra}, which are not among its "
            f"params {list(names)}: add them to params= (or use jm.tuning.evaluate, which finds "
            "them)"
        )


def _leaves(base: ClosedLoop, other: ClosedLoop):
    la, ta = jax.tree_util.tree_flatten(base)
    lb, tb = jax.tree_util.tree_flatten(other)
    if ta != tb:
        raise ValueError(
            "the systems are not one loop with different values (their components, sizes or "
            "settings differ): evaluate them separately"
        )
    return list(zip(la, lb))


def _equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=True))
