"""The closed loop as one PyTree: plant, existing controller, adaptive element, sensors."""

from __future__ import annotations

from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _validate
from .._params import Parameter, within
from ..control.laws import AdaptiveElement
from ..control.nominal import IntegralController, NominalController, Observer
from ..plants._base import AbstractPlant
from .integrators import _check_integrator
from .sensors import BandLimitedWhiteNoise

if TYPE_CHECKING:  # (diffrax is imported where a solver is used: `integrators`)
    import diffrax


class ClosedLoop(eqx.Module):
    r"""Plant + nominal controller (2.11) + observer (2.12) + adaptive element (2.14)–(2.15).

    Arguments:
        plant: an `AbstractPlant`.
        nominal: the `NominalController` $(K_x, K_r)$ or an `IntegralController` (5.8).
        observer: the `Observer` $(A, B, C, L)$ of the nominal design.
        reference: the command $r(t)$ (`Step`, `PiecewiseConstant`, or any Module
            ``r(t) -> (n_r,)``).
        Cr: regulated-output matrix $C_r$ of the reference model (2.13), shape `(n_r, n_x)`.
        x0: initial plant state, shape `(plant.n_state,)`.
        xhat0: initial observer state, shape `(n_x,)`.
        dt: controller sample period $\Delta t$ (static).
        adaptive: the `AdaptiveElement`, or None for the nominal controller alone.
        noise: sensor noise on $y$, or None.
        n_substeps: plant integration substeps per sample (static).
        integrator: ``"rk4"`` or a diffrax solver instance (static).
        divergence_bound: a run whose plant state leaves $\|s\|_\infty <$ bound, or whose
            state, estimate or weights turn non-finite, is flagged and frozen.
        error_bound: a run whose tracking error $\|y_r - y_m\|_\infty$ exceeds this bound is
            flagged and frozen too (default inf). This catches runs that lose the command while
            their state stays bounded, e.g. a tumbling spacecraft ($|q| \le 1$).

    Every number a study may sample or tune has a name: `parameters()` lists them with their
    values and `replace(**values)` sets them, also under `jit`, `vmap` and `grad`.
    """

    plant: AbstractPlant
    nominal: NominalController | IntegralController
    observer: Observer
    reference: eqx.Module
    Cr: Float[Array, "n_r n_x"]
    x0: Float[Array, " n_state"]
    xhat0: Float[Array, " n_x"]
    adaptive: AdaptiveElement | None
    noise: BandLimitedWhiteNoise | None
    divergence_bound: Float[Array, ""]
    error_bound: Float[Array, ""]
    dt: float = eqx.field(static=True)
    n_substeps: int = eqx.field(static=True)
    integrator: str | diffrax.AbstractSolver = eqx.field(static=True)

    def __init__(
        self,
        plant,
        nominal,
        observer,
        reference,
        Cr,
        x0,
        xhat0,
        dt,
        *,
        adaptive=None,
        noise=None,
        n_substeps=1,
        integrator="rk4",
        divergence_bound=1e6,
        error_bound=float("inf"),
    ):
        self.plant = plant
        self.nominal = nominal
        self.observer = observer
        self.reference = reference
        self.Cr = _validate.float_array(Cr, 2)
        self.x0 = _validate.float_array(x0)
        self.xhat0 = _validate.float_array(xhat0)
        self.adaptive = adaptive
        self.noise = noise
        self.dt = _validate.number("dt", dt, what="the controller period (s)")
        for name, v in (("divergence_bound", divergence_bound), ("error_bound", error_bound)):
            what = "inf switches the check off"
            _validate.check(name, v, "positive", finite=False, what=what)
        self.divergence_bound = _validate.float_array(divergence_bound)
        self.error_bound = _validate.float_array(error_bound)
        self.n_substeps = _validate.positive_int("n_substeps", n_substeps)
        _check_integrator(integrator)
        self.integrator = integrator
        self._check_shapes()
        _check_specs(self, self.parameter_specs())  # (and two components' parameters of one
        # name: an error now, not at the first replace)

    def _check_shapes(self):
        p, ob, nom = self.plant, self.observer, self.nominal
        n_y, m = p.n_y, p.n_u
        n_x = np.shape(ob.A)[0]  # the observer's design model (the plant's n_x, or augmented)
        n_r = jax.eval_shape(p.regulated_output, self.x0).shape[0]
        r = self.reference(jnp.asarray(0.0))
        if np.shape(r) != (n_r,):
            raise ValueError(
                f"reference must return shape ({n_r},) (one command per regulated output of "
                f"{type(p).__name__}), got {np.shape(r)}"
            )
        n_meas = n_y
        expect = {
            "x0": (self.x0, (p.n_state,)),
            "observer.A": (ob.A, (n_x, n_x)),
            "xhat0": (self.xhat0, (n_x,)),
            "nominal.Kx": (nom.Kx, (m, n_x)),
            "nominal.Kr": (nom.Kr, (m, n_r)),
            "Cr": (self.Cr, (n_r, n_x)),
        }
        if isinstance(nom, IntegralController):
            expect["nominal.Ki"] = (nom.Ki, (m, n_r))
            expect["nominal.Ci"] = (nom.Ci, (n_r, n_y))
            n_meas = n_y + (n_r if nom.observed else 0)
        expect["observer.B"] = (ob.B, (n_x, m))
        expect["observer.C"] = (ob.C, (n_meas, n_x))
        expect["observer.L"] = (ob.L, (n_x, n_meas))
        if ob.Br is not None:
            expect["observer.Br"] = (ob.Br, (n_x, n_r))
        for name, (arr, shape) in expect.items():
            if np.shape(arr) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {np.shape(arr)}")
        if self.noise is not None and np.shape(self.noise.psd) != (n_y,):
            raise ValueError(
                f"noise.psd must have shape ({n_y},) (one PSD per measured output), "
                f"got {np.shape(self.noise.psd)}"
                + (": one PSD would add the same sample to every output; for independent "
                   f"noise of one PSD give jnp.full({n_y}, psd)" if n_y > 1 else "")
            )  # fmt: skip
        if self.adaptive is not None:
            n_ref = n_x
            if isinstance(nom, IntegralController) and not nom.observed:
                n_ref += n_r  # the reference model carries the integrator too
            _check_adaptive(self.adaptive, n_x, p.n_x, n_meas, m, n_ref)

    # ------------------------------------------------------------------ named parameters

    def parameter_specs(self) -> dict[str, Parameter]:
        """Every named number of the loop with its getter, range and meaning."""
        specs, owner = {}, {}

        def add(who, params, get=None):
            if not isinstance(params, dict):
                raise ValueError(
                    f"the {who}'s parameters() must return a dict {{name: jaxmrac.Parameter}}, "
                    f"got {type(params).__name__}"
                )
            bad = [k for k, p in params.items() if not isinstance(p, Parameter)]
            if bad:
                raise ValueError(
                    f"the {who}'s parameters() must map each name to a jaxmrac.Parameter(get, "
                    f"range, doc, unit=...), got {type(params[bad[0]]).__name__} for {bad[0]!r}"
                )
            params = params if get is None else within(params, get)
            taken = sorted(set(specs) & set(params))
            if taken:  # a component's own name would hide another's
                others = sorted({owner[k] for k in taken})
                raise ValueError(
                    f"parameter name(s) {taken} belong to both the {' and '.join(others)} and "
                    f"the {who}: names are unique in a closed loop; rename them in one of the "
                    "two components' parameters()"
                )
            specs.update(params)
            owner.update(dict.fromkeys(params, who))

        P = Parameter
        add("plant", self.plant.parameters(), lambda s: s.plant)
        add("nominal controller",
            {"Kx": P(lambda s: s.nominal.Kx, "real", "state feedback K_x (2.11)"),
             "Kr": P(lambda s: s.nominal.Kr, "real", "feedforward K_r (2.11)")})  # fmt: skip
        if isinstance(self.nominal, IntegralController):
            add("nominal controller",
                {"Ki": P(lambda s: s.nominal.Ki, "real", "integrator gain K_i (5.8)")})  # fmt: skip
        add("observer", {"L": P(lambda s: s.observer.L, "real", "observer gain L (2.12)")})
        if self.adaptive is not None:
            add("adaptive element", self.adaptive.parameters(), lambda s: s.adaptive)
        y_unit, r_unit = self.plant.output_unit, self.plant.command_unit
        if self.noise is not None:
            add("noise", {"noise_psd": P(lambda s: s.noise.psd, "nonnegative",
                                          "sensor noise PSD", unit=psd_unit(y_unit))})  # fmt: skip
        if hasattr(self.reference, "parameters"):
            ref = self.reference.parameters()
            # (a command is in the plant's unit of y_r where the reference gives none)
            add("reference", {k: p if p.unit or k != "r" else p._replace(unit=r_unit)
                              for k, p in ref.items()}, lambda s: s.reference)  # fmt: skip
        add("closed loop", {
            "x0": P(lambda s: s.x0, "real", "initial plant state"),
            "xhat0": P(lambda s: s.xhat0, "real", "initial observer state"),
            "divergence_bound": P(lambda s: s.divergence_bound, "positive",
                                  "state bound of the divergence flag", finite=False),
            "error_bound": P(lambda s: s.error_bound, "positive",
                             "tracking-error bound of the divergence flag", finite=False,
                             unit=r_unit),
        })  # fmt: skip
        return specs

    def units(self) -> dict[str, str]:
        """The unit of each name of `parameters()` and of each built-in metric of
        `jaxmrac.sim.Metrics` (``""`` where none is given): for axis labels and tables, from
        the components' `jaxmrac.Parameter.unit` and the plant's `command_unit` and
        `input_unit`."""
        out = {k: p.unit for k, p in self.parameter_specs().items()}
        out.update(metric_units(self.plant.command_unit, self.plant.input_unit))
        return out

    def _leaf_index(self, names) -> list[int]:
        """The position among `jax.tree_util.tree_leaves(self)` of the leaf of each name."""
        specs = self.parameter_specs()
        where = _positions(self)
        return [_index(specs[n].get(where)) for n in names]

    def infinite_leaves(self) -> set[int]:
        """The leaves (positions in `jax.tree_util.tree_leaves`) that may hold an infinity:
        those of the parameters declared ``finite=False`` (``mu = inf`` switches the μ-term
        off, an infinite bound switches its check off). Any other non-finite input stops its
        run before it starts (`Status.non_finite_input`)."""
        treedef = jax.tree_util.tree_structure(self)
        found = _INFINITE_LEAVES.get(treedef)
        if found is None:  # (once per structure: the specs take a few hundred microseconds)
            names = [n for n, p in self.parameter_specs().items() if not p.finite]
            found = _INFINITE_LEAVES[treedef] = frozenset(self._leaf_index(names))
        return set(found)

    def ranged_leaves(self) -> tuple[tuple[int, tuple[str, ...], Parameter], ...]:
        """`(leaf position, names, Parameter)` of each leaf whose parameter has a range other
        than ``"real"``: one entry a leaf, with all the names that reach it (``("gamma_W1",
        "gamma")``, the first one's spec). Once per structure, as `infinite_leaves`."""
        treedef = jax.tree_util.tree_structure(self)
        found = _RANGED_LEAVES.get(treedef)
        if found is None:
            specs = self.parameter_specs()
            names = [n for n, p in specs.items() if p.range != "real"]
            by_leaf = {}
            for name, i in zip(names, self._leaf_index(names)):
                by_leaf.setdefault(i, []).append(name)
            found = tuple((i, tuple(ns), specs[ns[0]]) for i, ns in by_leaf.items())
            _RANGED_LEAVES[treedef] = found
        return found

    def non_finite_inputs(self) -> list[str]:
        """The paths of the concrete leaves that hold a NaN, or an infinity where none is
        allowed (`infinite_leaves`); [] if none (or if the leaves are traced).

        (`simulate` calls this on every call: the all-finite case costs a few microseconds
        per leaf, the paths are found only for the message.)"""
        leaves = jax.tree_util.tree_leaves(self)
        inf_ok = self.infinite_leaves()
        bad = []
        for i, x in enumerate(leaves):
            if isinstance(x, jax.core.Tracer) or not (
                eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.inexact)
            ):
                continue
            v = np.asarray(x)
            if not input_ok(v, i in inf_ok):
                bad.append(i)
        if not bad:
            return []
        paths = [p for p, _ in jax.tree_util.tree_flatten_with_path(self)[0]]
        return ["system" + jax.tree_util.keystr(paths[i]) for i in bad]

    def parameters(self) -> dict[str, Array]:
        """The names of everything a study may sample or tune, mapped to their values.

        Several names may reach one leaf: ``gamma`` and ``gamma_W1`` (the first weight block's
        gain), and the wing rock's ``Lambda`` and ``d0``. `parameter_specs()` gives each
        name's range and meaning.
        """
        return {name: p.get(self) for name, p in self.parameter_specs().items()}

    def replace(self, **values) -> ClosedLoop:
        """A copy with the named parameters set (`parameters()` lists the names).

        Works under `jit`, `vmap` and `grad`: the values become the leaves, in the leaves'
        dtype. A value must have the leaf's shape; a concrete value outside the parameter's
        range (a negative gain, Λ ≤ 0), or values that make no plant
        (`AbstractPlant.check_values`: an inertia J that is not positive definite), is an
        error. Two names of one leaf (``gamma`` and
        ``gamma_W1``) may be given together only with the same value.
        """
        specs = self.parameter_specs()
        unknown = [n for n in values if n not in specs]
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; this system has: {sorted(specs)}")
        # which leaf each name reaches: its position among the system's leaves
        by_leaf = {}
        for name, leaf in zip(values, self._leaf_index(values)):
            first = by_leaf.setdefault(leaf, name)
            if first != name and not _same_value(values[first], values[name]):
                traced = any(_validate.concrete(values[k]) is None for k in (first, name))
                raise ValueError(
                    f"{first} and {name} name the same leaf; under a transform (jit, grad, "
                    "vmap) their values cannot be compared: give only one of them"
                    if traced
                    else f"{first} and {name} name the same leaf with different values; give one"
                )
        names = list(by_leaf.values())
        new = []
        for name in names:
            leaf = specs[name].get(self)
            if not any(
                isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(values[name])
            ):  # (strings, bools, None: refused; a list of tracers is
                _validate.numeric(name, values[name], "a number or an array of numbers")  # fine)
            v = jnp.asarray(values[name], dtype=leaf.dtype)
            if v.shape != leaf.shape:
                raise ValueError(
                    f"{name} must have shape {leaf.shape} (as the system's), got {v.shape}"
                )
            spec = specs[name]
            _validate.check(name, v, spec.range, finite=spec.finite, what=spec.doc)
            new.append(v)
        out = eqx.tree_at(lambda s: [specs[n].get(s) for n in names], self, new)
        if _validate.checking() and any(_validate.concrete(v) is not None for v in new):
            try:
                out.plant.check_values()  # (J > 0, J - δᵀδ > 0: what one range cannot say)
            except ValueError as err:
                raise ValueError(f"replace({', '.join(names)}=...): {err}") from None
        return out


def psd_unit(unit: str) -> str:
    """The unit of a PSD of a signal in `unit` (``"rad"`` → ``"rad²/Hz"``)."""
    return "" if not unit else "1/Hz" if unit == "–" else f"{_sq(unit)}/Hz"


def metric_units(r_unit: str, u_unit: str) -> dict[str, str]:
    """The units of the built-in metrics of `jaxmrac.sim.Metrics`, given those of y_r (and of
    the tracking error) and of u (``""``: not given, and so is the metric's)."""

    def per(unit, den):  # unit / den, "–" being a pure number
        if not unit or unit == "–":
            return unit and f"1/{den}"
        bare = "/" in unit and not (unit.startswith("(") and unit.endswith(")²"))
        return f"({unit})/{den}" if bare else f"{unit}/{den}"

    return {
        "ise": "" if not r_unit else "s" if r_unit == "–" else f"{_sq(r_unit)} s",
        "max_abs_error": r_unit,
        "max_abs_u": u_unit,
        "sum_du2": per(_sq(u_unit) if u_unit != "–" else u_unit, "s²"),
        "control_rate_rms": per(u_unit, "s"),
        "t_diverged": "s",
    }


def _sq(unit: str) -> str:
    """`unit` squared: ``rad²``, ``(N m)²``, ``(1/s²)²``."""
    if not unit or unit == "–":
        return unit
    return f"{unit}²" if unit.isalpha() else f"({unit})²"


class _Position(int):
    """A leaf's position in the system's leaves, in place of the leaf (`_positions`): an int,
    so that a user's pytree that converts its leaves on unflattening (float()) still builds,
    but told apart from a static int field, and from what a getter that computes with its
    leaf returns (``2 * p.k`` is a plain int)."""


def _positions(system):
    """`system` with each leaf replaced by its `_Position`."""
    leaves, treedef = jax.tree_util.tree_flatten(system)
    return jax.tree_util.tree_unflatten(treedef, [_Position(i) for i in range(len(leaves))])


def _index(pos):
    """The leaf index a getter returned from `_positions` (None if it returned anything else)."""
    return int(pos) if isinstance(pos, _Position) else None


def _check_specs(system, specs) -> None:
    """Each named parameter well formed (at construction, where a mistake in a component's
    `parameters()` would otherwise surface at the first `replace` or study): a known range, a
    string unit, a getter that reaches one floating array leaf."""
    for attr in ("command_unit", "input_unit", "output_unit"):
        unit = getattr(system.plant, attr, "")
        if not isinstance(unit, str):
            raise ValueError(
                f'the plant\'s {attr} must be a string ("" where none is given), got {unit!r}'
            )
    leaves, where = jax.tree_util.tree_leaves(system), _positions(system)
    for name, p in specs.items():
        if p.range not in _validate.RANGES:
            raise ValueError(
                f"parameter {name!r}: range must be one of {sorted(_validate.RANGES)}, got "
                f"{p.range!r} (Parameter(get, range, doc, unit=...))"
            )
        if not isinstance(p.unit, str):
            raise ValueError(f"parameter {name!r}: unit must be a string, got {p.unit!r}")
        try:
            pos = _index(p.get(where))
        except Exception:  # noqa: BLE001 (a getter that computes, or is not callable)
            pos = None
        if pos is None:
            raise ValueError(
                f"parameter {name!r}: its getter must return an array field of the component as "
                "it is (lambda p: p.k), not a value computed from it, a static field or a "
                "constant"
            )
        leaf = leaves[pos]
        if not (eqx.is_array(leaf) and jnp.issubdtype(leaf.dtype, jnp.inexact)):
            got = f"a {leaf.dtype} array" if eqx.is_array(leaf) else type(leaf).__name__
            raise ValueError(
                f"parameter {name!r} is {got}: make it a float array (jnp.asarray(1.0), not 1) "
                "so that values can be set, sampled and differentiated (an integer leaf would "
                "round every value given to it)"
            )


def _same_value(a, b) -> bool:
    """`a` is `b`, or both are concrete and equal (traced values only by identity)."""
    if a is b:
        return True
    a, b = _validate.concrete(a), _validate.concrete(b)
    return a is not None and b is not None and a.shape == b.shape and bool(np.all(a == b))


def input_ok(v: np.ndarray, inf_allowed: bool) -> bool:
    """The rule for a concrete input leaf: no NaN, and no infinity unless the leaf allows one
    (`ClosedLoop.infinite_leaves`); `jaxmrac.sim._kernel.screen` applies it under a trace."""
    return bool(np.isfinite(v).all() or (inf_allowed and not np.isnan(v).any()))


#: `ClosedLoop.infinite_leaves` by tree structure
_INFINITE_LEAVES: dict = {}
_RANGED_LEAVES: dict = {}


def _check_adaptive(a, n_x, n_mod, n_meas, m, n_ref):
    """The adaptive element's sizes against the loop's: `n_x` the observer's state, `n_mod`
    the plant's modeled state, `n_meas` what the observer measures, `n_ref` the reference
    model's state."""
    inner = getattr(a.error, "error", a.error)
    if hasattr(inner, "M") and np.shape(inner.M) != (m, n_meas):
        raise ValueError(
            f"the output map M of adaptive.error must have shape ({m}, {n_meas}), got "
            f"{np.shape(inner.M)}"
        )
    if hasattr(inner, "error_map"):
        if np.shape(inner.error_map) != (m, n_mod):
            raise ValueError(
                f"adaptive error_map must have shape ({m}, {n_mod}), got "
                f"{np.shape(inner.error_map)}"
            )
        if n_ref != n_mod:
            raise ValueError(
                f"a StateError compares the plant's modeled state ({n_mod} states) with the "
                f"reference model's ({n_ref}); they must have the same size"
            )
    dl = a.delay_line
    if dl is not None and (dl.n_y, dl.n_u) != (n_meas, m):
        raise ValueError(
            f"adaptive.delay_line must have n_y={n_meas} (what the observer measures), n_u={m}, "
            f"got {dl.n_y}, {dl.n_u}"
        )
    sizes = {"observer_state": n_x, "u_x": m, "u_r": m, "state": n_mod}
    for i, c in enumerate(a.channels):
        want = sizes.get(c.source)
        if want is not None and c.basis.n_inputs != want:
            raise ValueError(
                f"adaptive.channels[{i}] (source {c.source!r}) needs {want} basis "
                f"inputs, its basis has {c.basis.n_inputs}"
            )
        if c.diagonal and c.basis.n_basis != m:
            raise ValueError(
                f"adaptive.channels[{i}] is diagonal, so its basis must have {m} "
                f"functions, got {c.basis.n_basis}"
            )


def astype(system: ClosedLoop, dtype) -> ClosedLoop:
    """`system` with every floating-point leaf cast to `dtype` (e.g. ``jnp.float32``).

    The library follows the dtypes it is given; this is the way to run a scenario built under
    float64 in float32 (or back).
    """

    def cast(x):  # (a NumPy array is a leaf too: eqx.is_array)
        if eqx.is_array(x) and jnp.issubdtype(x.dtype, jnp.floating):
            return jnp.asarray(x, dtype)
        return x

    return jax.tree_util.tree_map(cast, system)
