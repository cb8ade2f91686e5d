r"""Streaming metrics: computed in the scan's carry, so that a study needs no histories.

A metric is an `AbstractMetric`: a pure `init` / `update` / `finalize` triple over the
`Signals` of each sample, shaped like an optax transformation. The simulation always streams the
default four (`Metrics`: ISE and max of $y_r - y_m$, max $|u|$, the control rate); the ones
given as ``simulate(..., metrics={"name": metric})`` come back in ``res.metrics["name"]``.

Metrics stop with the run: a run flagged as diverged is frozen, its metric states included, so
its values cover the samples before the one that tripped ($[0, t_{div})$ for a tracking-error
trip, $[0, t_{div} - \Delta t)$ otherwise, since the state bound belongs to the next sample).
A diverged run can then have a *smaller* ISE than a bounded one: rank or tune on metrics only
together with `status` (or `diverged`).

Sums over the samples (ISE, the control rate, the high-pass RMS) are compensated (Kahan) in a
float narrower than float64 (`sum_init`, `sum_add`), so that a float32 run's metrics over a
million samples agree with float64's to float32's own accuracy; float64 sums are plain.

**Writing one.** `init(signals, dt)` returns the state for one run from a template of the
signals (zeros of the right shapes; a float state narrower than the run's float is widened to
it); `update(state, signals, k, dt)` the state after sample `k`; `finalize(state, dt)` the
value. A metric that indexes and reduces the leading (event) axes only, with the helpers of
`jaxmrac.ops` (`sum0`, `max0`), may declare ``batch_trailing = True`` (a class attribute) and
then runs in the batch-trailing layout of `simulate_batch`; its methods are checked there once,
on two runs at once against one at a time, so that a full reduction (``jnp.sum``), which would
add up the runs of a chunk, is an error and not a silent sum. Without the declaration a batch
with the metric runs in the ``vmap`` layout.
"""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .. import _validate
from ..ops import max0, sum0
from .signals import Signals


class AbstractMetric(eqx.Module):
    """A streaming metric over the `Signals` of every sample (module docstring)."""

    #: the methods index and reduce leading axes only (`jaxmrac.ops`): declared by a subclass
    batch_trailing: ClassVar[bool] = False

    def init(self, signals: Signals, dt: float):
        raise NotImplementedError

    def update(self, state, signals: Signals, k, dt: float):
        raise NotImplementedError

    def finalize(self, state, dt: float):
        return state


# --- sums over long horizons: compensated below float64


def sum_init(dtype):
    r"""A running sum of `dtype` at 0: a scalar in float64, a compensated (Kahan) pair
    $(s, c)$ in a narrower float, whose naive sum drifts over long horizons (over 1.2 M samples
    a float32 ISE loses about 0.5 %: each term is rounded to the ulp of the growing total)."""
    z = jnp.zeros((), dtype)
    return z if jnp.dtype(dtype) == jnp.float64 else (z, z)


def sum_add(acc, x):
    """`acc` + `x` (Kahan's compensated step for a pair; the plain sum in float64)."""
    if not isinstance(acc, tuple):
        return acc + x
    s, c = acc
    y = x - c
    t = s + y
    return (t, (t - s) - y)


def sum_value(acc):
    """The value of a running sum."""
    return acc[0] if isinstance(acc, tuple) else acc


def _start(t0: float, dt: float) -> int:
    """The first sample at or after `t0` (robust to the rounding of k·dt)."""
    return max(0, math.ceil(t0 / dt - 1e-9))


def _from(k, t0: float, dt: float, value, neutral):
    """`value` from sample `_start(t0)` on, `neutral` before (no select when t0 = 0)."""
    if t0 <= 0:
        return value
    return jnp.where(k >= _start(t0, dt), value, neutral)


def _tracking_error(s: Signals):
    return s.y_r - s.y_m


def _check_t0(t0):
    return _validate.number("t0", t0, "nonnegative", what="the start of the window (s)")


class ISE(AbstractMetric):
    r"""$\int_{t_0}^{T} |y_r - y_m|^2\,dt$, the integral of the squared tracking error against
    the reference model (2.13), by the rectangle rule over the samples $t_k \ge t_0$."""

    batch_trailing: ClassVar[bool] = True

    t0: float = eqx.field(static=True, default=0.0, converter=_validate.as_float)

    def __check_init__(self):
        _check_t0(self.t0)

    def init(self, signals, dt):
        return sum_init(signals.y_r.dtype)

    def update(self, state, signals, k, dt):
        err = _tracking_error(signals)
        return sum_add(state, _from(k, self.t0, dt, dt * sum0(err * err), 0.0))

    def finalize(self, state, dt):
        return sum_value(state)


class MaxAbsError(AbstractMetric):
    r"""$\max_{t_k \ge t_0} \|y_r - y_m\|_\infty$."""

    batch_trailing: ClassVar[bool] = True

    t0: float = eqx.field(static=True, default=0.0, converter=_validate.as_float)

    def __check_init__(self):
        _check_t0(self.t0)

    def init(self, signals, dt):
        return jnp.zeros((), signals.y_r.dtype)

    def update(self, state, signals, k, dt):
        e = max0(jnp.abs(_tracking_error(signals)))
        return jnp.maximum(state, _from(k, self.t0, dt, e, 0.0))


class MaxAbs(AbstractMetric):
    r"""$\max_{t_k \ge t_0} \|v_k\|_\infty$ of a vector signal $v$ (default the control $u$)."""

    batch_trailing: ClassVar[bool] = True

    signal: str = eqx.field(static=True, default="u")
    t0: float = eqx.field(static=True, default=0.0, converter=_validate.as_float)

    def __check_init__(self):
        _check_signal(self.signal)
        _check_t0(self.t0)

    def init(self, signals, dt):
        return jnp.zeros((), signals.u.dtype)

    def update(self, state, signals, k, dt):
        v = max0(jnp.abs(_vector(signals, self.signal)))
        return jnp.maximum(state, _from(k, self.t0, dt, v, 0.0))


class IntegralSquare(AbstractMetric):
    r"""$\int_{t_0}^{T} \|v\|_2^2\,dt$ of a vector signal $v$ (default the control $u$: the
    control effort), by the rectangle rule over the samples $t_k \ge t_0$."""

    batch_trailing: ClassVar[bool] = True

    signal: str = eqx.field(static=True, default="u")
    t0: float = eqx.field(static=True, default=0.0, converter=_validate.as_float)

    def __check_init__(self):
        _check_signal(self.signal)
        _check_t0(self.t0)

    def init(self, signals, dt):
        return sum_init(_vector(signals, self.signal).dtype)

    def update(self, state, signals, k, dt):
        v = _vector(signals, self.signal)
        return sum_add(state, _from(k, self.t0, dt, dt * sum0(v * v), 0.0))

    def finalize(self, state, dt):
        return sum_value(state)


class ExcessSquare(AbstractMetric):
    r"""$\int_{t_0}^{T} \max(0, \|y_r - y_m\|_\infty - \ell)^2\,dt$: how far and how long
    the tracking error stays above the level $\ell$ (a barrier below the error bound, for
    tuning costs; continuously differentiable in the error)."""

    batch_trailing: ClassVar[bool] = True

    level: float = eqx.field(static=True)
    t0: float = eqx.field(static=True, default=0.0, converter=_validate.as_float)

    def __check_init__(self):
        _validate.number("level", self.level, "nonnegative", what="the barrier level")
        _check_t0(self.t0)

    def init(self, signals, dt):
        return sum_init(signals.y_r.dtype)

    def update(self, state, signals, k, dt):
        over = jnp.maximum(max0(jnp.abs(_tracking_error(signals))) - self.level, 0.0)
        return sum_add(state, _from(k, self.t0, dt, dt * over * over, 0.0))

    def finalize(self, state, dt):
        return sum_value(state)


class RateSums(AbstractMetric):
    r"""$(\sum_{k\ge1} |(u_k - u_{k-1})/\Delta t|^2,\ \text{number of terms})$, the sums behind
    the RMS control rate (`Metrics.control_rate_rms`)."""

    batch_trailing: ClassVar[bool] = True

    def init(self, signals, dt):
        return (sum_init(signals.u.dtype), sum_init(signals.u.dtype))

    def update(self, state, signals, k, dt):
        first = k == 0
        du = (signals.u - signals.u_prev) / dt
        return (
            sum_add(state[0], jnp.where(first, 0.0, sum0(du * du))),
            sum_add(state[1], jnp.where(first, 0.0, 1.0)),
        )

    def finalize(self, state, dt):
        return (sum_value(state[0]), sum_value(state[1]))


class ControlRateRMS(RateSums):
    r"""The RMS control rate $\sqrt{\frac1n\sum_{k} |(u_k - u_{k-1})/\Delta t|^2}$ over
    $k \ge 1$ (the same number as `Metrics.control_rate_rms`)."""

    def finalize(self, state, dt):
        total, n = super().finalize(state, dt)
        return jnp.sqrt(total / jnp.maximum(n, 1))


class Overshoot(AbstractMetric):
    r"""The largest overshoot of $y_r$ beyond a constant command $r$, relative to $|r|$:
    $\max_k \max_i (y_{r,i} - r_i)\,\mathrm{sign}(r_i)/|r_i|$ over the channels with
    $r_i \ne 0$, and 0 if $y_r$ never passes $r$ (0.1 = 10 %)."""

    batch_trailing: ClassVar[bool] = True

    def init(self, signals, dt):
        return jnp.zeros((), signals.y_r.dtype)

    def update(self, state, signals, k, dt):
        r = signals.r
        rel = jnp.where(
            r != 0, (signals.y_r - r) * jnp.sign(r) / jnp.where(r != 0, jnp.abs(r), 1.0), 0.0
        )
        return jnp.maximum(state, max0(rel))


class SettlingTime(AbstractMetric):
    r"""The time after which $\|y_r - r\|_\infty \le$ `band` $\cdot\|r\|_\infty$ for good: the
    sample after the last one outside the band (0 if never outside, inf if still outside at
    the last sample)."""

    batch_trailing: ClassVar[bool] = True

    band: float = eqx.field(static=True, default=0.02)

    def __check_init__(self):
        _validate.number("band", self.band, what="the settling band, a fraction of |r|")

    def init(self, signals, dt):
        z = jnp.zeros((), signals.y_r.dtype)
        return (z, jnp.zeros((), bool))

    def update(self, state, signals, k, dt):
        outside = max0(jnp.abs(signals.y_r - signals.r)) > self.band * max0(jnp.abs(signals.r))
        t_next = signals.t + dt
        return (jnp.where(outside, t_next, state[0]), outside)

    def finalize(self, state, dt):
        return jnp.where(state[1], jnp.inf, state[0])


class HighPassRMS(AbstractMetric):
    r"""The RMS of the part of a signal above `cutoff_hz`, streamed: the noise in $u_{ad}$,
    $\hat W$ or $u$ (Chapters 3 and 4).

    The signal runs through an `order`-th order Butterworth high-pass filter twice, in cascade,
    inside the carry, and the metric is $\sqrt{\overline{v_f^2}}$ over the samples
    $t_k \ge t_0$ and all components (for ``"W"`` every weight of every block). SciPy's
    zero-phase `filtfilt` applies the filter forward and backward, so its output has the
    magnitude response $|H|^2$; a causal filter cannot have zero phase, but an RMS depends on
    the magnitude only, and the cascade has the same $|H|^2$. The two differ by the edges
    (the causal cascade starts at rest; `filtfilt` pads) and by the phase of transients: on
    the 100 s noise runs of Figs. 17–18 and 24–25 (1 Hz, two seeds each) the two agree within
    0.25 % for $u_{ad}$ and $\hat W$ and within 1.7 % for $u$ (`tests/test_sim_metrics.py`
    checks 2 % on a shorter run).

    Arguments:
        signal: a `Signals` field: a vector (``"u_ad"``, ``"u"``, ``"y"``, …) or ``"W"``.
        cutoff_hz: the cut-off frequency (Hz), below the Nyquist frequency $1/(2\Delta t)$.
        order: the Butterworth order of each pass (4 as in the thesis figures' analysis).
        t0: start of the averaging window (s); the filter runs from $t = 0$.
    """

    batch_trailing: ClassVar[bool] = True

    signal: str = eqx.field(static=True)
    cutoff_hz: float = eqx.field(static=True)
    order: int = eqx.field(static=True, default=4, converter=_validate.as_int)
    t0: float = eqx.field(static=True, default=0.0, converter=_validate.as_float)

    def __check_init__(self):
        _check_signal(self.signal, allow_weights=True)
        _validate.number("cutoff_hz", self.cutoff_hz, what="the high-pass cut-off (Hz)")
        _validate.positive_int("order", self.order)
        _check_t0(self.t0)

    def sections(self, dt: float) -> np.ndarray:
        """The second-order sections `(n, 6)` of the cascade (the filter, twice)."""
        import scipy.signal

        if not self.cutoff_hz < 0.5 / dt:
            raise ValueError(
                f"cutoff_hz={self.cutoff_hz} must be below the Nyquist frequency "
                f"1/(2 dt) = {0.5 / dt:g} Hz"
            )
        sos = scipy.signal.butter(self.order, self.cutoff_hz, "high", fs=1.0 / dt, output="sos")
        return np.concatenate([sos, sos])

    def init(self, signals, dt):
        if self.signal == "W" and not signals.W:
            raise ValueError("HighPassRMS('W'): the system has no adaptive element (no weights)")
        v = _vector(signals, self.signal)
        n_sec = self.sections(dt).shape[0]
        z = jnp.zeros((n_sec, 2) + v.shape, v.dtype)
        return (z, sum_init(v.dtype), sum_init(v.dtype))

    def update(self, state, signals, k, dt):
        z, total, count = state
        x = _vector(signals, self.signal)
        zs = []
        # (Python floats, which take the signal's dtype: float32 runs stay float32)
        for i, (b0, b1, b2, _, a1, a2) in enumerate(self.sections(dt).tolist()):
            y = b0 * x + z[i, 0]
            zs.append(jnp.stack([b1 * x - a1 * y + z[i, 1], b2 * x - a2 * y]))
            x = y
        inside = _from(k, self.t0, dt, 1.0, 0.0)
        return (
            jnp.stack(zs),
            sum_add(total, inside * sum0(x * x)),
            sum_add(count, inside * x.shape[0]),
        )

    def finalize(self, state, dt):
        _, total, count = state
        return jnp.sqrt(sum_value(total) / jnp.maximum(sum_value(count), 1))


def _vector(signals: Signals, name: str):
    """A signal as one vector over its event axes: ``"W"`` flattens every block."""
    v = getattr(signals, name)
    if name == "W":
        blocks = [w.reshape((-1,) + w.shape[2:]) for w in v]
        return jnp.concatenate(blocks) if len(blocks) > 1 else blocks[0]
    return v


def _check_signal(name, allow_weights=False):
    vectors = [f for f in Signals._fields if f not in ("t", "W")]
    ok = vectors + (["W"] if allow_weights else [])
    if name not in ok:
        raise ValueError(f"signal must be one of {ok}, got {name!r}")


#: the metrics every run streams, by their field of `Metrics`
DEFAULTS = {
    "ise": ISE(),
    "max_abs_error": MaxAbsError(),
    "max_abs_u": MaxAbs("u"),
    "sum_du2": RateSums(),  # (and n_rate)
}


class Metrics(eqx.Module):
    """Streaming metrics of one run (scalars; a leading batch axis for a batch).

    The sums and maxima stop at the divergence time: for a diverged run they cover only the
    samples before the one that tripped (module docstring), so a run that diverges early can
    have a *smaller* ISE than a bounded one.
    Rank or tune on them only together with `status` (e.g. mask diverged runs, or add a
    penalty such as ``jnp.where(m.diverged, big, m.ise)``).

    Attributes:
        ise: $\\int |y_r - y_m|^2 dt$.
        max_abs_error: $\\max_k \\|y_r - y_m\\|_\\infty$.
        max_abs_u: $\\max_k \\|u_k\\|_\\infty$.
        sum_du2, n_rate: $\\sum_{k\\ge1} |(u_k - u_{k-1})/\\Delta t|^2$ and its number of terms.
        status: the `Status` code (int32): why the run was stopped, or `Status.ok`.
        diverged: whether it was stopped (``status != Status.ok``).
        t_diverged: the time it was flagged (inf if never).
        extra: the user's metrics (``simulate(..., metrics=...)``) by name; also
            ``metrics["name"]``.
    """

    ise: Array
    max_abs_error: Array
    max_abs_u: Array
    sum_du2: Array
    n_rate: Array
    status: Array
    diverged: Array
    t_diverged: Array
    extra: dict

    @property
    def control_rate_rms(self):
        return rate_rms(self.sum_du2, self.n_rate, jnp)

    def __getitem__(self, name: str):
        if name in self.extra:
            return self.extra[name]
        if name in _DEFAULT_NAMES:
            return getattr(self, name)
        raise KeyError(f"no metric {name!r}; user metrics: {sorted(self.extra)}")


def rate_rms(sum_du2, n_rate, xp=jnp):
    """The control-rate RMS $\\sqrt{\\sum_k |\\dot u_k|^2 / \\max(n, 1)}$ of `Metrics`' two fields,
    with `xp` = `jax.numpy` or NumPy (on the host: no compilation; in the dtype of `sum_du2`,
    the values of XLA:CPU, where both round each operation correctly; a GPU's float32 division
    is not correctly rounded)."""
    if xp is jnp:
        return jnp.sqrt(sum_du2 / jnp.maximum(n_rate, 1))
    sum_du2 = np.asarray(sum_du2)
    return np.sqrt(sum_du2 / np.maximum(np.asarray(n_rate), 1).astype(sum_du2.dtype))


#: the names `Metrics` has of its own (its fields but `extra`, and `control_rate_rms`)
_DEFAULT_NAMES = tuple(f for f in Metrics.__dataclass_fields__ if f != "extra") + (
    "control_rate_rms",
)


def check_windows(metrics: dict, t_final: float, dt: float) -> None:
    """A metric whose window holds no sample would read 0 (a perfect run): an error instead.
    The samples are at $t_k = k\\,\\Delta t$, $k < T/\\Delta t$: a window from `t0` is empty
    when `t0` is after the last one ($T - \\Delta t$), not only at or after $T$."""
    for name, m in metrics.items():
        t0 = getattr(m, "t0", None)
        if not isinstance(t0, (int, float)):
            continue
        if t0 >= t_final or _start(t0, dt) >= round(t_final / dt):
            raise ValueError(
                f"metrics[{name!r}] starts its window at t0={t0:g} s, after the last sample of "
                f"the horizon t_final={t_final:g} s (the last sample is at {t_final - dt:g} s): "
                "its window is empty; give an earlier t0"
            )


def check_user_metrics(metrics) -> dict:
    """`metrics` (None or a dict of name -> `AbstractMetric`) as a dict, checked."""
    if metrics is None:
        return {}
    if not isinstance(metrics, dict):
        raise ValueError(
            f"metrics must be a dict of name -> metric, e.g. {{'ise_20': ISE(t0=20.0)}}, got "
            f"{type(metrics).__name__}"
        )
    for name, m in metrics.items():
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"metric names must be non-empty str, got {name!r}")
        if not isinstance(m, AbstractMetric):
            raise ValueError(
                f"metrics[{name!r}] must be a jaxmrac.sim.metrics.AbstractMetric (init / "
                f"update / finalize), got {type(m).__name__}"
            )
        if name in _DEFAULT_NAMES or name == "extra":
            raise ValueError(f"metric name {name!r} is taken by a default metric; choose another")
    return dict(metrics)
