r"""Samplers of a Monte Carlo study: what a named parameter's per-run values are drawn from.

Each sampler draws `n` values of a parameter of shape `shape` (a scalar gain `()`, the
spacecraft's Λ `(3,)`): `draw(n, shape, rng) -> (n, *shape)` float64. Every argument
(`low`, `high`, `mean`, …) broadcasts against `shape`, so ``uniform(0.5, 1.5)`` gives every
entry of Λ its own independent draw and ``uniform([0.5, 0.8, 1.0], [1.5, 1.2, 1.0])`` a
box. Draws are reproducible: the study gives each name its own generator, seeded by the
study's `seed` and the name (`name_rng`), so adding a name does not change the others' values.

`grid` is the one sampler that sets the number of runs: all grid names of a study form their
full factorial (``grid(mus) × grid(kappas)`` runs, the first name slowest), for robustness maps.

`latin_hypercube` and `sobol` are designs over *all* the names that use them: the study draws
one design of dimension Σ (entries of those names) (`joint_design`) and gives each name its
columns, so that two Sobol names fill their square evenly (drawn name by name, each name's
Sobol sequence would start alike and the pairs would be strongly correlated).
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np

from .. import _validate


def name_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of parameter `name` in a study seeded `seed` (independent per name)."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode())])


class Sampler:
    """A distribution of per-run values (subclasses: `uniform`, `loguniform`, `normal`,
    `truncnormal`, `latin_hypercube`, `sobol`, `grid`)."""

    def draw(self, n: int, shape: tuple, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def spec(self) -> dict:
        """A JSON description (the study's specification, hashed by the store)."""
        d = {"sampler": type(self).__name__}
        for f in dataclasses.fields(self):
            d[f.name] = np.asarray(getattr(self, f.name), dtype=float).tolist()
        return d


def _numbers(sampler) -> None:
    """Every field of `sampler` a finite number or array of numbers (not a string or a bool,
    which NumPy would read as one), or an error naming it."""
    for f in dataclasses.fields(sampler):
        _validate.finite_array(f"{type(sampler).__name__} {f.name}", getattr(sampler, f.name))


def _b(x, shape, name):
    a = np.asarray(x, dtype=float)
    try:
        return np.broadcast_to(a, shape)
    except ValueError:
        raise ValueError(
            f"{name} has shape {a.shape}, which does not broadcast to the parameter's {shape}"
        ) from None


@dataclasses.dataclass(frozen=True)
class uniform(Sampler):
    """Independent $U[\\text{low}, \\text{high}]$ per run and entry."""

    low: object
    high: object

    def __post_init__(self):
        _numbers(self)
        _ordered(self.low, self.high)

    def draw(self, n, shape, rng):
        lo, hi = _b(self.low, shape, "low"), _b(self.high, shape, "high")
        return lo + (hi - lo) * rng.random((n, *shape))


@dataclasses.dataclass(frozen=True)
class loguniform(Sampler):
    """$\\log x \\sim U[\\log \\text{low}, \\log \\text{high}]$, `low` > 0 (gains, PSDs)."""

    low: object
    high: object

    def __post_init__(self):
        _numbers(self)
        _validate.check("low", np.asarray(self.low, dtype=float), what="loguniform needs low > 0")
        _ordered(self.low, self.high)

    def draw(self, n, shape, rng):
        lo, hi = np.log(_b(self.low, shape, "low")), np.log(_b(self.high, shape, "high"))
        return np.exp(lo + (hi - lo) * rng.random((n, *shape)))


@dataclasses.dataclass(frozen=True)
class normal(Sampler):
    """$N(\\text{mean}, \\text{std}^2)$ per run and entry."""

    mean: object
    std: object

    def __post_init__(self):
        _numbers(self)
        _validate.check("std", np.asarray(self.std, dtype=float), "nonnegative")

    def draw(self, n, shape, rng):
        m, s = _b(self.mean, shape, "mean"), _b(self.std, shape, "std")
        return m + s * rng.standard_normal((n, *shape))


@dataclasses.dataclass(frozen=True)
class truncnormal(Sampler):
    """$N(\\text{mean}, \\text{std}^2)$ truncated to $[\\text{low}, \\text{high}]$ (inverse
    CDF, `scipy.stats.truncnorm`): e.g. Λ around 1 that never reaches 0."""

    mean: object
    std: object
    low: object
    high: object

    def __post_init__(self):
        _numbers(self)
        _validate.check("std", np.asarray(self.std, dtype=float))
        _ordered(self.low, self.high, strict=True)

    def draw(self, n, shape, rng):
        import scipy.stats

        m, s = _b(self.mean, shape, "mean"), _b(self.std, shape, "std")
        a = (_b(self.low, shape, "low") - m) / s
        b = (_b(self.high, shape, "high") - m) / s
        u = rng.random((n, *shape))
        return m + s * scipy.stats.truncnorm.ppf(u, a, b)


@dataclasses.dataclass(frozen=True)
class _Box(Sampler):
    r"""A unit-cube design (`unit`) mapped onto the box $[\text{low}, \text{high}]$."""

    low: object
    high: object

    def __post_init__(self):
        _numbers(self)
        _ordered(self.low, self.high)

    def unit(self, n, d, rng) -> np.ndarray:
        raise NotImplementedError

    def draw(self, n, shape, rng):
        return self.scale(self.unit(n, _size(shape), rng), shape)

    def scale(self, u, shape):
        """Unit-cube columns `u` `(n, prod(shape))` mapped onto the box."""
        lo, hi = _b(self.low, shape, "low"), _b(self.high, shape, "high")
        return lo + (hi - lo) * u.reshape((u.shape[0], *shape))


@dataclasses.dataclass(frozen=True)
class latin_hypercube(_Box):
    r"""A Latin hypercube over the box $[\text{low}, \text{high}]$ of the parameter's entries
    (`scipy.stats.qmc.LatinHypercube`): each entry's range cut into `n` strata, one run each."""

    def unit(self, n, d, rng):
        import scipy.stats.qmc as qmc

        return qmc.LatinHypercube(d=d, rng=rng).random(n)


@dataclasses.dataclass(frozen=True)
class sobol(_Box):
    r"""A scrambled Sobol' sequence over the box $[\text{low}, \text{high}]$
    (`scipy.stats.qmc.Sobol`; balanced when `n` is a power of 2)."""

    def unit(self, n, d, rng):
        import warnings

        import scipy.stats.qmc as qmc

        with warnings.catch_warnings():  # "not a power of 2": documented above
            warnings.simplefilter("ignore", UserWarning)
            return qmc.Sobol(d=d, scramble=True, rng=rng).random(n)


@dataclasses.dataclass(frozen=True)
class grid(Sampler):
    """The given values, one axis of the study's full factorial (module docstring); for a
    parameter with entries, each value is a whole entry set (shape `(k, *shape)`). A value
    may be infinite where the parameter allows it (``mu = inf``: no μ-term); NaN is refused."""

    values: object

    def __post_init__(self):
        if isinstance(self.values, (str, bytes)) or np.asarray(self.values, dtype=object).shape[
            :1
        ] in ((), (0,)):
            raise ValueError("grid needs a non-empty sequence of values")
        try:
            np.asarray(self.values, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"grid values must be numbers, or arrays of one shape, got {self.values!r}"
            ) from None
        _validate.finite_array("grid values", self.values, inf_ok=True)

    def points(self, shape) -> np.ndarray:
        v = np.asarray(self.values, dtype=float)
        src = v.reshape(v.shape[:1] + (1,) * len(shape)) if v.ndim == 1 and shape else v
        try:
            return np.broadcast_to(src, (v.shape[0], *shape))
        except ValueError:
            raise ValueError(
                f"grid values of shape {v.shape} do not fit the parameter's shape {shape}: give "
                f"a sequence of numbers or of arrays of shape {shape}"
            ) from None


QMC = (latin_hypercube, sobol)


def joint_design(kind, n: int, shapes: dict, seed: int) -> dict:
    """One `kind` design (a `QMC` class) of dimension Σ entries over the names of `shapes`
    (name -> (sampler, shape)), split into each name's values."""
    d = sum(_size(shape) for _, shape in shapes.values())
    first = next(iter(shapes.values()))[0]
    u = first.unit(n, d, name_rng(seed, kind.__name__))
    out, j = {}, 0
    for name, (smp, shape) in shapes.items():
        k = _size(shape)
        out[name] = smp.scale(u[:, j : j + k], shape)
        j += k
    return out


def _size(shape) -> int:
    return max(int(np.prod(shape)), 1)


def _ordered(low, high, strict=False):
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"low and high must be finite, got {lo.tolist()}, {hi.tolist()}")
    try:
        a, b = np.broadcast_arrays(lo, hi)
    except ValueError:
        raise ValueError(
            f"low and high must have one shape (or broadcast), got {lo.shape} and {hi.shape}"
        ) from None
    if np.any(a > b) or (strict and np.any(a >= b)):
        word = "be below" if strict else "not exceed"
        raise ValueError(f"low must {word} high, got low={lo.tolist()}, high={hi.tolist()}")
