r"""Constraints by parameterisation: each tuned value is a smooth map of an unconstrained
variable $z$ that the optimiser moves freely.

| constraint | value $x(z)$ | for |
|---|---|---|
| `Log(scale)` | $s\,e^{z}$ | gains that must stay positive (γ, σ, τ, the default) |
| `Softplus(scale)` | $s\,\log(1 + e^{z}) / \log 2$ | the same, linear rather than exponential far out |
| `Interval(lo, hi)` | $\ell + (h - \ell)\,\mathrm{sigmoid}(z)$, in $\log x$ when $\ell > 0$ | user bounds |
| `BelowMuBar(fraction)` | $f\,\bar\mu\,\mathrm{sigmoid}(z)$ | μ of (2.23)–(2.24), inside Lemma 2.2.1's $(0, \bar\mu)$ |
| `Affine(offset, scale)` | $o + s\,z$ (per entry, $s = |x_0|$ by default) | unconstrained (real) parameters |

`start(x)` is the inverse, so that tuning starts at the system's own value with $z$ of order
one (the scale is that value): Adam's step size is then a relative change for every gain, from
σ = 10⁻⁴ to γ = 1000 alike.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate


class Constraint(eqx.Module):
    """A map from an unconstrained $z$ to a parameter value (module docstring)."""

    def value(self, z, mu_bar=None):
        raise NotImplementedError

    def start(self, x, mu_bar=None):
        raise NotImplementedError


class Log(Constraint):
    r"""$x = s\,e^{z}$ (positive); $s$ = the starting value when None."""

    scale: float | None = None

    def value(self, z, mu_bar=None):
        return self.scale * jnp.exp(z)

    def start(self, x, mu_bar=None):
        return jnp.log(x / self.scale)


class Softplus(Constraint):
    r"""$x = s\,\mathrm{softplus}(z)/\mathrm{softplus}(0)$ (positive; $x = s$ at $z = 0$)."""

    scale: float | None = None

    def value(self, z, mu_bar=None):
        return self.scale * jax.nn.softplus(z) / np.log(2.0)

    def start(self, x, mu_bar=None):
        y = x / self.scale * np.log(2.0)
        return y + jnp.log(-jnp.expm1(-y))  # the inverse of softplus


class Interval(Constraint):
    r"""$x \in (\ell, h)$ by a sigmoid: in $\log x$ when $\ell > 0$ (gains over decades),
    linearly otherwise."""

    lo: float
    hi: float

    def __check_init__(self):
        lo = _validate.number("Interval lo", self.lo, "real", what="the lower bound")
        hi = _validate.number("Interval hi", self.hi, "real", what="the upper bound")
        if not lo < hi:
            raise ValueError(f"Interval needs finite lo < hi, got ({self.lo}, {self.hi})")

    def _ends(self):
        if self.lo > 0:
            return np.log(self.lo), np.log(self.hi), jnp.exp, jnp.log
        ident = lambda v: v
        return self.lo, self.hi, ident, ident

    def value(self, z, mu_bar=None):
        a, b, out, _ = self._ends()
        # (clipped: exp(log h) may round to one ulp above h where the sigmoid saturates)
        return jnp.clip(out(a + (b - a) * jax.nn.sigmoid(z)), self.lo, self.hi)

    def start(self, x, mu_bar=None):
        a, b, _, into = self._ends()
        if not np.all((np.asarray(x) > self.lo) & (np.asarray(x) < self.hi)):
            raise ValueError(f"the starting value {x} is not inside ({self.lo}, {self.hi})")
        p = (into(x) - a) / (b - a)
        return jnp.log(p) - jnp.log1p(-p)


class BelowMuBar(Constraint):
    r"""$\mu = f\,\bar\mu\,\mathrm{sigmoid}(z)$: inside $(0, f\bar\mu)$, with $\bar\mu$ of the
    current design (Lemma 2.2.1; recomputed by `jaxmrac.design.mu_bar_jax` in every step when
    the observer gain is tuned too)."""

    fraction: float = 0.999

    def __check_init__(self):
        _validate.number("BelowMuBar fraction", self.fraction, "positive")
        if not 0 < self.fraction <= 1:
            raise ValueError(f"fraction must be in (0, 1], got {self.fraction}")

    def value(self, z, mu_bar=None):
        return self.fraction * mu_bar * jax.nn.sigmoid(z)

    def start(self, x, mu_bar=None):
        top = self.fraction * mu_bar
        if not np.all((np.asarray(x) > 0) & (np.asarray(x) < top)):
            raise ValueError(
                f"mu = {x} is not inside (0, {self.fraction:g} mu_bar) = (0, {top:.5g}); start "
                "below mu_bar, or tune mu with another constraint (e.g. Interval)"
            )
        p = x / top
        return jnp.log(p) - jnp.log1p(-p)


class Affine(Constraint):
    r"""$x = o + s\,z$ (unconstrained)."""

    offset: float | np.ndarray | None = None
    scale: float | None = None

    def value(self, z, mu_bar=None):
        return self.offset + self.scale * z

    def start(self, x, mu_bar=None):
        return (x - self.offset) / self.scale


def _scale(x0: np.ndarray) -> np.ndarray:
    """Per entry |x0| (1 where it is 0): a step in z is a relative change of every entry."""
    a = np.abs(np.asarray(x0, dtype=float))
    return np.where(a > 0, a, 1.0)


def default(name: str, spec, x0: np.ndarray) -> Constraint:
    """The constraint a name gets unless the user gives one: `BelowMuBar` for μ, `Log` for a
    positive or nonnegative gain (scaled by its starting value), `Affine` for a real one."""
    x0 = np.asarray(x0, dtype=float)
    if name == "mu":
        return BelowMuBar()
    if spec.range in ("positive", "nonnegative"):
        if not np.all(x0 > 0):
            raise ValueError(
                f"{name} starts at {x0}: a log-parameterised gain must start above 0; set a "
                f"positive start (system.replace({name}=...)) or give constraints={{'{name}': "
                "jm.tuning.Interval(lo, hi)}"
            )
        return Log(scale=x0)
    return Affine(offset=x0, scale=_scale(x0))


def resolve(c: Constraint, x0: np.ndarray) -> Constraint:
    """`c` with its scale (or offset) filled in from the starting value where None."""
    x0 = np.asarray(x0, dtype=float)
    name = type(c).__name__
    if isinstance(c, (Log, Softplus)):
        c = type(c)(scale=x0) if c.scale is None else c
        scale = _validate.finite_array(f"{name} scale", c.scale)
        if not np.all(scale > 0):
            raise ValueError(f"{name} needs a positive scale (the start), got {c.scale}")
        return c
    if isinstance(c, Affine):
        off = x0 if c.offset is None else c.offset
        sc = _scale(x0) if c.scale is None else c.scale
        _validate.finite_array("Affine offset", off)
        if not np.all(_validate.finite_array("Affine scale", sc) != 0):
            raise ValueError(f"Affine needs a nonzero scale (x = offset + scale z), got {sc}")
        return Affine(offset=off, scale=sc)
    return c
