r"""The adaptive element: basis channels, error signal and weight-update laws.

The adaptive control is $u_{ad} = \sum_b \hat W_b^T \zeta_b$ ((2.15); (4.10) with several
blocks) and $u = u_n - u_{ad}$ (2.14). Each *channel* $b$ has a basis $\zeta_b$ fed by one
source of regressors and its own gains, and follows the σ–μ law

$$\dot{\hat W}_b = \gamma_b \Big[\zeta_b\, e^T - \sigma_b \hat W_b
                  - \frac{\zeta_b \zeta_b^T}{c_\mu\,\mu} \hat W_b\Big],$$

which is (2.23) with $c_\mu = 2$ and $e = \tilde y$; (3.1) with $e = \tilde y_f$;
(4.18)–(4.19) with $c_\mu = 1$ (the thesis divides by $\mu$ there, by $2\mu$ in (2.23),
(4.59)–(4.60)); and (4.20) for a *diagonal* channel with the linear basis $\zeta = u_r$, whose
weights $\hat D = \mathrm{diag}(\hat d_i)$ obey
$\dot{\hat d}_i = \gamma_d[u_{r_i}\tilde y_i - \sigma_d \hat d_i - u_{r_i}^2 \hat d_i/(c_\mu\mu)]$.

Discrete rules for the weights (`weight_rule`), with $\zeta$ and $e$ held over the sample:
``"euler"`` (default) is forward Euler, $\hat W_{k+1} = \hat W_k + \Delta t\,\dot{\hat W}_k$;
``"zoh"`` is the exact solution of the held linear law: with $a = \gamma\sigma$,
$b = \gamma/(c_\mu\mu)$, $s = |\zeta|^2$ and $\varphi(z) = (1 - e^{-z})/z$,

$$\hat W_{k+1} = e^{-a\Delta t}\big[\hat W_k - b\Delta t\,\varphi(bs\Delta t)\,
  \zeta\zeta^T\hat W_k\big] + \gamma\Delta t\,\varphi((a + bs)\Delta t)\,\zeta e^T,$$

and per entry $\hat d_{k+1} = e^{-\lambda\Delta t}\hat d_k + \gamma\Delta t\,
\varphi(\lambda\Delta t)\,\zeta_i e_i$, $\lambda = a + b\zeta_i^2$, for a diagonal channel.
Forward Euler is unstable once $\Delta t\,(a + bs) > 2$: the $\hat d_i$ law (4.20) at the
thesis' spacecraft numbers has $\Delta t\,\gamma_d u_{r_i}^2/\mu = 10$; "zoh" is stable for
every $\Delta t$ and equals Euler to first order.

The error signal $e$ comes from `jaxmrac.control.error`: the output error
$\tilde y = M(y - C\hat x)$ (2.17), optionally filtered (3.2), or, for the classical
state-feedback MRAC used as a comparison, $e = B^T P_m (x - x_m)$.

The element is an `init`/`step` pair: `step(d, state, inputs, dt)` takes the weights and the
error filter's state in, and returns them advanced to the next sample together with
$u_{ad}$ and a status (whether every new weight is finite). Each weight block has a name
(`Channel.name`: ``"W1"``, ``"W2"``, ``"D"``), which also names its gains as parameters
(``gamma_W1``, ``sigma_W2``; a one-letter name is lower-cased, ``gamma_d`` for $\hat D$ as
the thesis writes $\gamma_d$).

Regressor sources of a channel:
  ``"delay_line"``      — $\xi$ of (2.9) (the thesis' method);
  ``"observer_state"``  — $\hat x$ (Kim, Yucelen & Calise, "Ref [?]" in §2.4);
  ``"u_x"``             — $u_x = K_x\hat x$ (the $\hat W_2$ block of (4.8));
  ``"u_r"``             — $u_r = K_r r$ (the $\hat D^T u_r$ term of (4.10));
  ``"state"``           — the plant's modeled state $x$ (classical state-feedback MRAC).
"""

from __future__ import annotations

from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import _validate
from .._params import Parameter, within
from ..ops import abs_sum0, all_finite, diagonal, dot0, eye_like, materialize, vecmat
from .basis import Activation
from .delay_line import DelayLine
from .error import FilteredError, OutputError

SOURCES = ("delay_line", "observer_state", "u_x", "u_r", "state")
WEIGHT_RULES = ("euler", "zoh")


class AdaptiveInputs(NamedTuple):
    """Everything the adaptive element may read at sample k (a channel's `source` names the
    field its basis reads; the error signal reads `y`, `y_hat`, `state`, `x_m`)."""

    delay_line: Array  # ξ of (2.9), or an empty array
    observer_state: Array  # x̂
    u_x: Array  # K_x x̂
    u_r: Array  # K_r r
    state: Array  # the plant's modeled state x
    y: Array  # the measurement the observer sees
    y_hat: Array  # C x̂
    x_m: Array  # the reference model's state


class AdaptiveState(NamedTuple):
    r"""The weights (one block per channel, in channel order), the error filter's state, and
    per block a bound $B_{b,j} \ge \sum_i |\hat W_{b,ij}|$ on each column's absolute sum
    (None for a diagonal block), carried so that the finiteness check of
    `AdaptiveElement.advance` needs no pass over the weights; ``()`` (a state built without
    it) takes that pass instead, with the same status. A state with weights of its own
    needs the bound of those weights (``abs(W).sum(0)`` per block) or ``()``: `init`'s zero
    bound holds for its zero weights only."""

    W: tuple
    error: NamedTuple
    bound: tuple = ()


class AdaptiveOutput(NamedTuple):
    r"""$u_{ad,k}$, the error $e_k$ as measured (before any filter) and the status: whether
    every weight of $\hat W_{k+1}$ is finite (`AdaptiveElement.advance`)."""

    u_ad: Array
    e: Array
    ok: Array


class Channel(eqx.Module):
    r"""One block $\hat W_b^T \zeta_b$ of the adaptive element with its own gains.

    Arguments:
        basis: the `Activation` applied to the regressors of `source`.
        gamma: adaptation gain $\gamma_b \ge 0$ (0 switches the block's adaptation off).
        sigma: σ-modification gain $\sigma_b \ge 0$.
        source: where the regressors come from (see the module docstring).
        diagonal: keep $\hat W_b$ diagonal (the $\hat d_i$ of (4.20)); needs a square block.
        mu_divisor: this channel's $c_\mu$ (None: the element's `mu_divisor`), for laws that mix
            divisors such as (4.59)–(4.61) (2, 2, 1).
        name: the block's name (default ``"W1"``, ``"W2"``, … by position).
    """

    basis: Activation
    gamma: Float[Array, ""]
    sigma: Float[Array, ""]
    mu_divisor: Float[Array, ""] | None
    source: str = eqx.field(static=True, default="delay_line")
    diagonal: bool = eqx.field(static=True, default=False)
    name: str | None = eqx.field(static=True, default=None)

    def __init__(
        self,
        basis,
        gamma,
        sigma,
        source="delay_line",
        diagonal=False,
        mu_divisor=None,
        name=None,
    ):
        if source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
        for arg, v in (("gamma", gamma), ("sigma", sigma)):
            _validate.check(arg, v, "nonnegative")
        self.basis = basis
        self.gamma = _validate.float_array(gamma)
        self.sigma = _validate.float_array(sigma)
        self.source = source
        self.diagonal = diagonal
        if mu_divisor is not None:
            _validate.check("mu_divisor", mu_divisor)
            mu_divisor = _validate.float_array(mu_divisor)
        self.mu_divisor = mu_divisor
        if name is not None and not (isinstance(name, str) and name.isidentifier()):
            raise ValueError(f"name must be an identifier such as 'W1', got {name!r}")
        self.name = name

    def regressor(self, inputs: AdaptiveInputs) -> Array:
        return getattr(inputs, self.source)

    @property
    def gain_suffix(self) -> str:
        """The suffix of this block's gain names: its name, lower-cased if one letter."""
        return self.name.lower() if len(self.name) == 1 else self.name


class AdaptiveElement(eqx.Module):
    r"""The adaptive augmentation: channels, error signal and the μ-term shared by all laws.

    Arguments:
        channels: tuple of `Channel`; unnamed ones are named ``"W1"``, ``"W2"``, … by position.
        error: the error signal (`jaxmrac.control.error`): `OutputError(M)`, `StateError(E)`,
            a `FilteredError`, or a Module of one's own with the same `init` / `discretise` /
            `step` and `m`; an array is read as the output map $M$ of `OutputError`.
        mu: the μ of (2.23)/(2.24), $0 < \mu < \bar\mu$; ``jnp.inf`` removes the μ-term.
        mu_divisor: $c_\mu$ in $\zeta\zeta^T/(c_\mu\mu)$: 2 for (2.23), (3.1), (4.59)–(4.60);
            1 for (4.18)–(4.20) as printed.
        delay_line: the `DelayLine` feeding ``"delay_line"`` channels (None if none uses it).
        adapt: False freezes all weights at zero (the nominal controller alone).
        weight_rule: ``"euler"`` or ``"zoh"`` (module docstring).
    """

    channels: tuple[Channel, ...]
    error: eqx.Module  # OutputError, StateError, FilteredError or one's own
    mu: Float[Array, ""]
    mu_divisor: Float[Array, ""]
    delay_line: DelayLine | None = eqx.field(default=None)
    adapt: bool = eqx.field(static=True, default=True)
    weight_rule: str = eqx.field(static=True, default="euler")

    def __init__(
        self,
        channels,
        error,
        mu,
        *,
        mu_divisor=2.0,
        delay_line=None,
        adapt=True,
        weight_rule="euler",
    ):
        channels = tuple(channels)
        if not channels:
            raise ValueError("channels must hold at least one Channel")
        self.channels = _named(channels)
        if not isinstance(error, eqx.Module):  # an array-like: the output map M of (2.17)
            error = OutputError(error)
        self.error = error
        _validate.check("mu", mu, finite=False, what="0 < mu < mu_bar of Lemma 2.2.1")
        _validate.check("mu_divisor", mu_divisor)
        self.mu = _validate.float_array(mu)
        self.mu_divisor = _validate.float_array(mu_divisor)
        _check_delay_line(self.channels, delay_line)
        self.delay_line = delay_line
        self.adapt = adapt
        if weight_rule not in WEIGHT_RULES:
            raise ValueError(f"weight_rule must be one of {WEIGHT_RULES}, got {weight_rule!r}")
        self.weight_rule = weight_rule

    @property
    def m(self) -> int:
        return self.error.m

    @property
    def names(self) -> tuple[str, ...]:
        """The weight blocks' names, in channel order."""
        return tuple(c.name for c in self.channels)

    def parameters(self) -> dict[str, Parameter]:
        """μ, each block's γ and σ (``gamma_W1``, …; ``gamma``/``sigma`` name the first block),
        the output map ``M`` and the filter's ``tau`` where there is one."""
        out = {"mu": Parameter(lambda a: a.mu, "positive", "μ of (2.23)-(2.24)", finite=False)}
        for j, c in enumerate(self.channels):
            ch = lambda a, j=j: a.channels[j]
            s = c.gain_suffix
            out[f"gamma_{s}"] = Parameter(lambda a, ch=ch: ch(a).gamma, "nonnegative",
                                          f"adaptation gain of block {c.name}")  # fmt: skip
            out[f"sigma_{s}"] = Parameter(lambda a, ch=ch: ch(a).sigma, "nonnegative",
                                          f"σ-modification gain of block {c.name}")  # fmt: skip
        s0 = self.channels[0].gain_suffix
        out["gamma"] = out[f"gamma_{s0}"]._replace(doc=f"γ (block {self.channels[0].name})")
        out["sigma"] = out[f"sigma_{s0}"]._replace(doc=f"σ (block {self.channels[0].name})")
        err, get = self.error, (lambda a: a.error)
        if isinstance(err, FilteredError):
            out["tau"] = Parameter(
                lambda a: a.error.tau, "positive", "filter time constant (3.2)", unit="s"
            )
            err, get = err.error, (lambda a: a.error.error)
        if isinstance(err, OutputError):
            out.update(within({"M": Parameter(lambda e: e.M, "real", "output map M (2.17)")}, get))
        return out

    @property
    def cached_channel(self) -> int | None:
        r"""The delay-line channel whose activations the delay line stores, or None.

        A delay-line basis with one potential (and scale, centre, width) per *signal*
        ($n_y + n_u$ inputs) gives every tap of a signal the same activation function, so
        $\phi(a\,y_{k-jD}/s)$ is the value computed when $y_{k-jD}$ arrived: the delay line
        stores the activated record $\phi(a \odot (y_k, u_{k-1}) / s)$ and a step evaluates
        $n_y + n_u$ activations instead of $n_\xi$ (6 instead of 48 for the spacecraft's
        11 + 5 taps). The numbers are the same as with the per-regressor form holding
        the same potentials: the same operations on the same values. With one potential per
        *regressor* the raw records are stored and every tap is activated when read; so they
        are whenever $n_y + n_u$ equals the number of regressors (e.g. taps (2, 0) for
        $n_y = n_u = 1$), where the two readings cannot be told apart by their sizes.
        """
        dl = self.delay_line
        if dl is None:
            return None
        n_sig = dl.n_y + dl.n_u
        if n_sig == dl.n_regressors:  # one input per signal *is* one per regressor: no cache
            return None
        for i, c in enumerate(self.channels):
            if c.source == "delay_line" and c.basis.n_inputs == n_sig:
                return i
        return None

    def record(self, y, u_prev):
        r"""What the delay line stores for sample k: $(y_k, u_{k-1})$, activated if a channel
        gives one potential per signal (`cached_channel`)."""
        rec = self.delay_line.record(y, u_prev)
        i = self.cached_channel
        return rec if i is None else self.channels[i].basis.activate(rec)

    def init_weights(self, dtype=float) -> tuple[Array, ...]:
        return tuple(jnp.zeros((self.n_basis(j), self.m), dtype) for j in range(len(self.channels)))

    def init(self, dtype=float) -> AdaptiveState:
        """Zero weights (and so zero bounds), and the error filter at rest."""
        W = self.init_weights(dtype)
        bound = tuple(None if c.diagonal else jnp.zeros((self.m,), dtype) for c in self.channels)
        return AdaptiveState(W, self.error.init(dtype), bound)

    def discretise(self, dt: float):
        """What the step needs of the sample period: the error filter's pole, if any."""
        return self.error.discretise(dt)

    def n_basis(self, j: int) -> int:
        r"""The number of basis functions of channel `j` (rows of $\hat W_j$)."""
        c = self.channels[j]
        if j == self.cached_channel:
            return self.delay_line.n_regressors + int(c.basis.bias)
        return c.basis.n_basis

    def bases(self, inputs: AdaptiveInputs) -> tuple[Array, ...]:
        r"""$\zeta_b$ of every channel; ``inputs.delay_line`` holds activated taps for the
        `cached_channel` (read from a delay line of `record`s)."""
        i = self.cached_channel
        return tuple(
            c.basis.with_bias(inputs.delay_line) if j == i else c.basis(c.regressor(inputs))
            for j, c in enumerate(self.channels)
        )

    def output(self, W, zetas) -> Array:
        r"""$u_{ad} = \sum_b \hat W_b^T\zeta_b$ (2.15), (4.10)."""
        # ζᵀW written out as multiply-adds (`jaxmrac.ops`); `advance` computes the same
        # products, and XLA computes them once
        return sum(vecmat(z, Wb) for Wb, z in zip(W, zetas))

    def step(self, d, state: AdaptiveState, inputs: AdaptiveInputs, dt: float, update=True):
        r"""`(state, AdaptiveOutput)` of sample k: $u_{ad,k}$ from $\hat W_k$, the error (and
        its filter) advanced, and $\hat W_{k+1}$ by the `weight_rule`.

        Arguments:
            d: `discretise(dt)`, computed once.
            state: the `AdaptiveState` of sample k.
            inputs: the `AdaptiveInputs` of sample k.
            dt: the sample period (static).
            update: False leaves the weights as they are (ok stays True): $u_{ad,k}$ only.
        """
        # the bases and the law's error are computed once per step in a batch-trailing layout
        zetas = tuple(materialize(z, 1) for z in self.bases(inputs))
        u_ad = self.output(state.W, zetas)
        err, e, e_law = self.error.step(d, state.error, inputs)
        e_law = materialize(e_law, 1)
        if not self.adapt:
            return state._replace(error=err), AdaptiveOutput(jnp.zeros_like(u_ad), e, True)
        if not update:
            return state._replace(error=err), AdaptiveOutput(u_ad, e, True)
        W, ok, bound = self._advance(state.W, zetas, e_law, dt, state.bound or None)
        return AdaptiveState(W, err, bound if state.bound else ()), AdaptiveOutput(u_ad, e, ok)

    def _inv_mu(self, c: Channel):
        r"""$1/(c_\mu\mu)$ for channel `c`."""
        div = self.mu_divisor if c.mu_divisor is None else c.mu_divisor
        return 1.0 / (div * self.mu)

    def _derivative(self, c: Channel, Wb, z, e, v):
        r"""$\dot{\hat W}_b = \gamma[\zeta(e - v/(c_\mu\mu))^T - \sigma\hat W_b]$ with
        $v = \hat W_b^T\zeta$ given (so ζζᵀW = ζ vᵀ), masked to the diagonal if need be."""
        dW = c.gamma * (z[:, None] * (e - self._inv_mu(c) * v)[None, :] - c.sigma * Wb)
        return dW * eye_like(dW) if c.diagonal else dW

    def advance(self, W, zetas, e, dt):
        r"""$(\hat W_{k+1}, \text{ok})$: the new weights and whether all of them are finite.

        Every rule is a scaling plus a rank-one update. zoh computes exactly
        $\hat W_{k+1} = \alpha\hat W_k + \zeta c^T$ ($\alpha = e^{-a\Delta t}$,
        $c = g e - h v$, $v = \hat W_k^T\zeta$), so column $j$ obeys $\sum_i |\hat W_{k+1,ij}|
        \le |\alpha|\sum_i |\hat W_{k,ij}| + \sum_i|\zeta_i|\,|c_j|$; euler computes
        $\hat W_k + \Delta t\gamma(\zeta q^T - \sigma\hat W_k)$, $q = e - v/(c_\mu\mu)$, and the
        same bound with $\alpha = 1 + \sigma(1 + \gamma + \Delta t\gamma)$,
        $c = (1 + \gamma + \Delta t\gamma)q$ covers each of its intermediates. `ok` is the
        bound below `finfo.max / 2**16` (False for a NaN anywhere): it needs the old weights,
        which were finite, and small vectors, not a second pass over the new weights (which
        would cost a pass and a select over every weight per step). So weights within 2¹⁶ of
        the largest float count as diverged. Diagonal channels are checked entry by entry.

        Here $\sum_i |\hat W_{k,ij}|$ is computed from the weights (a pass over them); `step`
        carries a bound $B_k$ on it instead (`AdaptiveState.bound`, $B_0 = 0$), that of the
        new weights themselves: $B_{k+1} = |\alpha| B_k + \sum_i|\zeta_i||c_j|$ for zoh,
        $|1 - \Delta t\gamma\sigma| B_k + \Delta t\gamma\sum_i|\zeta_i||q_j|$ for euler. It
        never falls below the sum (up to rounding, which the 2¹⁶ covers), so the check flags
        every run the pass would; it could flag more only where $B_k$ outgrew the weights to
        within 2¹⁶ of the largest float (it contracts as the weights do for σ > 0, and grows
        by at most $|\zeta||c|$ per step for σ = 0).
        """
        W, ok, _ = self._advance(W, zetas, e, dt, None)
        return W, ok

    def _advance(self, W, zetas, e, dt, bounds):
        """`advance`, with each block's column bound from `bounds` (None: from `W`), and the
        new bounds."""
        out, ok, new_bounds = [], True, []
        for j, (c, Wb, z) in enumerate(zip(self.channels, W, zetas)):
            a = c.gamma * c.sigma
            b = c.gamma * self._inv_mu(c)
            if c.diagonal:
                if self.weight_rule == "euler":
                    new = Wb + dt * self._derivative(c, Wb, z, e, vecmat(z, Wb))
                else:
                    lam = a + b * z**2
                    d = jnp.exp(-lam * dt) * diagonal(Wb) + c.gamma * dt * _phi1(lam * dt) * z * e
                    new = eye_like(Wb) * d[None, :]
                out.append(new)
                new_bounds.append(None)
                ok = ok & all_finite(new, 2)
                continue
            v = vecmat(z, Wb)  # ζᵀW, so ζζᵀW = ζ vᵀ
            if self.weight_rule == "euler":
                out.append(Wb + dt * self._derivative(c, Wb, z, e, v))
                q = e - self._inv_mu(c) * v
                # every intermediate of W + dt γ(ζqᵀ − σW) (σW, ζqᵀ, their γ- and dt-multiples)
                # is bounded entrywise by (1 + σ + γσ + dtγσ)|W| + (1 + γ + dtγ)|ζ||q|
                g = jnp.abs(c.gamma)
                alpha = 1.0 + jnp.abs(c.sigma) * (1.0 + g + dt * g)
                col = (1.0 + g + dt * g) * q
                # the result itself is (1 - dtγσ)W + dtγ ζqᵀ: the bound carried on
                keep, add = 1.0 - dt * c.gamma * c.sigma, dt * c.gamma * q
            else:
                s = dot0(z, z)
                decay = jnp.exp(-a * dt)
                shrink = decay * b * dt * _phi1(b * s * dt)
                gain = c.gamma * dt * _phi1((a + b * s) * dt)
                col = materialize(gain * e - shrink * v, 1)
                alpha = materialize(decay, 0)
                out.append(alpha * Wb + z[:, None] * col[None, :])
                keep, add = alpha, col
            old = abs_sum0(Wb) if bounds is None else bounds[j]
            z1 = abs_sum0(z)
            bound = jnp.abs(alpha) * old + z1 * jnp.abs(col)
            new_bounds.append(jnp.abs(keep) * old + z1 * jnp.abs(add))
            # (row by row, not max0: a reduce over the rows would become the loop that the
            # chains above run in, unvectorised)
            below = bound < jnp.finfo(Wb.dtype).max / 2**16
            for i in range(below.shape[0]):
                ok = ok & below[i]
        return tuple(out), ok, tuple(new_bounds)


def _named(channels):
    """`channels` with the unnamed ones named ``"W1"``, ``"W2"``, … by position; names unique."""
    import dataclasses

    out = tuple(
        c if c.name is not None else dataclasses.replace(c, name=f"W{j + 1}")
        for j, c in enumerate(channels)
    )
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise ValueError(f"channel names must be unique, got {names}")
    suffixes = [c.gain_suffix for c in out]
    if len(set(suffixes)) != len(suffixes):
        raise ValueError(f"channel names must differ in more than case, got {names}")
    return out


def _check_delay_line(channels, delay_line):
    uses_dl = any(c.source == "delay_line" for c in channels)
    if uses_dl and delay_line is None:
        raise ValueError("a 'delay_line' channel needs delay_line=DelayLine(...)")
    if delay_line is None or not uses_dl:
        return
    n_sig = delay_line.n_y + delay_line.n_u
    dl_channels = [c for c in channels if c.source == "delay_line"]
    for c in dl_channels:
        if c.basis.n_inputs not in (delay_line.n_regressors, n_sig):
            raise ValueError(
                f"delay-line basis has {c.basis.n_inputs} inputs but the delay line "
                f"gives {delay_line.n_regressors} regressors "
                f"(n_y*n_y_taps + n_u*n_u_taps) from {n_sig} signals (n_y + n_u); "
                f"give one potential per regressor, or one per signal"
            )
    per_signal = n_sig != delay_line.n_regressors
    if len(dl_channels) > 1 and per_signal and any(c.basis.n_inputs == n_sig for c in dl_channels):
        raise ValueError(
            "only a single delay-line channel may give one potential per signal (its "
            "activations are what the delay line stores); give the others one per regressor"
        )


def _phi1(z):
    r"""$\varphi(z) = (1 - e^{-z})/z$, $\varphi(0) = 1$, NaN-safe in value and gradient."""
    small = jnp.abs(z) < 1e-6
    zs = jnp.where(small, 1.0, z)
    return jnp.where(small, 1.0 - 0.5 * z + z**2 / 6.0, -jnp.expm1(-zs) / zs)
