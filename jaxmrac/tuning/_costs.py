r"""Tuning costs: per-run terms streamed in the carry, a robust aggregate over the batch, and a
treatment of stopped runs that keeps the cost continuous in the parameters.

**Why a treatment.** A run stopped at $t_{div}$ (`jaxmrac.sim.Status`) is frozen, and its
streaming sums cover $[0, t_{div})$ only: its truncated ISE is a staircase in the parameters
(it *drops* when the run stops earlier), and the gradient of a mean over a batch with such runs
can point the wrong way. `Cost` counts the rest of a stopped run's window as spent at the error
bound $e_b$:

$$J_{track} = \frac{1}{T - t_0}\Big(\int_{t_0}^{\min(t_{div}, T)} \|e\|^2 dt
    + e_b^2\,\big(T - \max(t_{div}, t_0)\big)^+\Big),\qquad e = y_r - y_m,$$

which is continuous where the run crosses the bound: moving $t_{div}$ by one sample changes
the first part by $\|e(t_{div})\|^2\Delta t$ and the second by $e_b^2\Delta t$, and
$\|e(t_{div})\| \approx e_b$ there. Its derivative by AD (which sees $t_{div}$ as a constant)
therefore agrees with a finite difference that moves $t_{div}$
(`tests/test_tuning.py`). An optional barrier $\int (\|e\|_\infty - \ell)_+^2 dt$ with
$\ell$ below $e_b$ pushes runs away from the bound before they reach it (treated the same
way: $(e_b - \ell)^2$ per second after a stop).

**Terms** (normalised so that weights are comparable across horizons): tracking (above),
effort $\int_{t_0}^T\|u\|^2 dt/(T - t_0)$, control rate (mean square of $\Delta u/\Delta t$
over all $T/\Delta t$ samples, from $t = 0$), overshoot (`Overshoot`, relative to the command,
over the whole run), noise (the mean square of the high-pass part of $u_{ad}$ or $u$ over the
window: `HighPassPower`). Only tracking and the barrier price a stopped run's remaining window;
the others cover the part the run ran, so they too change by one sample's contribution when
$t_{div}$ moves by a sample, but a run that stops early contributes less of them: the tracking
term's price ($e_b^2$ per second) has to dominate their rates, as it does with the default
weights.
The per-run cost is their weighted sum; the batch cost its mean or its $\mathrm{CVaR}_\alpha$
(the mean of the worst $1 - \alpha$ fraction of the runs).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _validate
from ..sim import metrics as sm
from ..sim.status import Status

AGGREGATES = ("mean", "cvar")


def cvar(x, alpha: float):
    r"""$\mathrm{CVaR}_\alpha$ of the entries of `x`: the mean of its largest
    $k = \lceil (1 - \alpha) n \rceil$ values ($\alpha = 0$ is the mean, $\alpha \to 1$ the
    max). The ceiling rounds the tail up to whole runs: with n = 32 and α = 0.9 it is the mean
    of the worst 4 runs (12.5 %), where the fractional weights of Rockafellar and Uryasev would
    take 3.2."""
    alpha = _validate.number("alpha", alpha, "nonnegative", what="the CVaR level")
    if not alpha < 1:
        raise ValueError(f"alpha must be in [0, 1), got {alpha}")
    x = jnp.ravel(jnp.asarray(x))
    if x.shape[0] == 0:
        raise ValueError("cvar of no values: x must hold at least one")
    k = max(1, math.ceil((1.0 - alpha) * x.shape[0] - 1e-9))
    return jnp.mean(jax.lax.top_k(x, k)[0])


class HighPassPower(sm.HighPassRMS):
    r"""The mean square of the high-pass part of a signal (`HighPassRMS` squared, without the
    square root, whose derivative is infinite where a run stopped before any sample counted)."""

    def finalize(self, state, dt):
        _, total, count = state
        return sm.sum_value(total) / jnp.maximum(sm.sum_value(count), 1)


class Cost(eqx.Module):
    r"""A tuning cost over a batch of runs (module docstring for each term and the treatment of
    stopped runs).

    Arguments:
        tracking, effort, rate, overshoot, noise, barrier: the weights of the terms.
        t0: the start of the window (s): leave the initial transient out with e.g. 5.0.
        aggregate: ``"mean"`` or ``"cvar"`` over the runs.
        alpha: the CVaR level (0.9: the mean of the worst 10 %).
        noise_signal: ``"u_ad"`` or ``"u"`` (or any vector signal) for the noise term.
        noise_cutoff_hz: the high-pass cut-off of the noise term (Hz).
        barrier_level: $\ell$ of the barrier, in the tracking error's units (default half the
            system's error bound).
        stop_rate: the cost per second of a stopped run's remaining window (default $e_b^2$,
            the squared error bound; needed when the system has no finite error bound).
    """

    tracking: float = 1.0
    effort: float = 0.0
    rate: float = 0.0
    overshoot: float = 0.0
    noise: float = 0.0
    barrier: float = 0.0
    t0: float = 0.0
    aggregate: str = "mean"
    alpha: float = 0.9
    noise_signal: str = "u_ad"
    noise_cutoff_hz: float = 1.0
    barrier_level: float | None = None
    stop_rate: float | None = None

    def __check_init__(self):
        for name in ("tracking", "effort", "rate", "overshoot", "noise", "barrier"):
            _validate.number(name, getattr(self, name), "nonnegative", what="a cost weight")
        _validate.number("t0", self.t0, "nonnegative", what="the start of the window (s)")
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate must be one of {AGGREGATES}, got {self.aggregate!r}")
        _validate.number("alpha", self.alpha, "nonnegative", what="the CVaR level")
        if not isinstance(self.noise_signal, str):
            raise ValueError(
                f"noise_signal must be a signal's name ('u_ad', 'u', ...), got {self.noise_signal!r}"
            )
        try:
            sm._check_signal(self.noise_signal, allow_weights=True)  # (as HighPassPower checks)
        except ValueError as err:
            raise ValueError(f"Cost noise_{err}") from None
        _validate.number("noise_cutoff_hz", self.noise_cutoff_hz, what="the noise term's cut-off")
        if not 0 <= self.alpha < 1:
            raise ValueError(f"alpha must be in [0, 1), got {self.alpha}")
        if self.barrier_level is not None:
            _validate.number("barrier_level", self.barrier_level, "nonnegative")
        if self.stop_rate is not None:
            _validate.number("stop_rate", self.stop_rate, "nonnegative")
        if not self.terms_used():
            raise ValueError(
                "Cost needs a weight above 0 (tracking, effort, rate, overshoot, noise or "
                "barrier); with all of them 0 the cost is constant and there is nothing to tune"
            )

    def terms_used(self) -> tuple[str, ...]:
        names = ("tracking", "effort", "rate", "overshoot", "noise", "barrier")
        return tuple(n for n in names if getattr(self, n) > 0)

    def metrics(self, system) -> dict:
        """The streaming metrics the terms need (for `simulate`'s ``metrics=``)."""
        out = {"tune_ise": sm.ISE(t0=self.t0)} if self.t0 > 0 else {}
        if self.effort > 0:
            out["tune_effort"] = sm.IntegralSquare("u", t0=self.t0)
        if self.overshoot > 0:
            out["tune_overshoot"] = sm.Overshoot()
        if self.noise > 0:
            out["tune_noise"] = HighPassPower(self.noise_signal, self.noise_cutoff_hz, t0=self.t0)
        if self.barrier > 0:
            out["tune_barrier"] = sm.ExcessSquare(self.level(system), t0=self.t0)
        return out

    def level(self, system) -> float:
        if self.barrier_level is not None:
            return float(self.barrier_level)
        eb = float(np.max(np.asarray(system.error_bound)))
        if not np.isfinite(eb):
            raise ValueError("the system has no finite error_bound: give Cost(barrier_level=...)")
        return 0.5 * eb

    def check(self, system, t_final: float):
        """Errors before anything is traced: a window inside the horizon, a finite stop rate."""
        if not self.t0 < t_final:
            raise ValueError(f"Cost t0={self.t0} must be below the horizon t_final={t_final}")
        nyquist = 0.5 / float(system.dt)
        if self.noise > 0 and not self.noise_cutoff_hz < nyquist:
            raise ValueError(
                f"Cost noise_cutoff_hz={self.noise_cutoff_hz} must be below the Nyquist "
                f"frequency {nyquist:g} Hz of the loop's dt={system.dt}"
            )
        if self.stop_rate is None and not np.all(np.isfinite(np.asarray(system.error_bound))):
            raise ValueError(
                "the system has no finite error_bound, so a stopped run's remaining window has "
                "no natural price: give Cost(stop_rate=...) (cost per second, e.g. the square "
                "of the largest acceptable tracking error)"
            )
        if self.barrier > 0:
            level = self.level(system)
            eb = np.asarray(system.error_bound)
            if not np.all(np.isfinite(eb)):
                raise ValueError("the barrier term needs a finite error_bound (it prices a "
                                 "stopped run's remaining window at (e_b - level)^2)")  # fmt: skip
            if not level < float(np.min(eb)):
                raise ValueError(
                    f"Cost barrier_level={level:g} must be below the system's error_bound "
                    f"{float(np.min(eb)):g}: a run stops there before its error reaches the level, "
                    "so the barrier would never act"
                )

    def terms(self, m, error_bound, t_final: float, dt: float, level: float = 0.0) -> dict:
        r"""Per-run terms from a batch's `Metrics` `m` (each an array over the runs);
        `error_bound` is the runs' $e_b$, `level` the barrier's $\ell$ (`level`)."""
        window = t_final - self.t0
        stopped = m.status != Status.ok
        # where the frozen sums end: t_div for a tracking-error trip, t_div - dt for the state
        # bound and non-finite numbers (flagged at the next sample; `jaxmrac.sim.metrics`)
        covered = jnp.where(m.status == Status.error_bound, m.t_diverged, m.t_diverged - dt)
        t_stop = jnp.where(stopped, jnp.maximum(covered, self.t0), t_final)
        remaining = jnp.clip(t_final - t_stop, 0.0, window)
        eb2 = error_bound**2 if self.stop_rate is None else self.stop_rate
        out = {}
        if self.tracking > 0:
            ise = self.window_ise(m)
            out["tracking"] = (ise + eb2 * remaining) / window
        if self.effort > 0:
            out["effort"] = m["tune_effort"] / window
        if self.rate > 0:
            out["rate"] = m.sum_du2 / round(t_final / dt)
        if self.overshoot > 0:
            out["overshoot"] = m["tune_overshoot"]
        if self.noise > 0:
            out["noise"] = m["tune_noise"]
        if self.barrier > 0:
            gap = jnp.maximum(error_bound - level, 0.0) ** 2
            out["barrier"] = (m["tune_barrier"] + gap * remaining) / window
        return out

    def window_ise(self, m):
        """The ISE over the window $[t_0, T]$ (the bounded part of a stopped run)."""
        return m["tune_ise"] if self.t0 > 0 else m.ise

    def per_run(self, terms: dict):
        return sum(getattr(self, k) * v for k, v in terms.items())

    def reduce(self, per_run):
        if self.aggregate == "cvar":
            return cvar(per_run, self.alpha)
        return jnp.mean(per_run)
