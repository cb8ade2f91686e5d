"""`Signals`, the one list of what a closed-loop step can record or measure, and `SaveAt`."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
from jaxtyping import Array

from .._validate import positive_int


class Signals(NamedTuple):
    r"""The signals of sample $k$ ($t_k = k\Delta t$), for the histories and for metrics.

    Every signal but `t` is a vector with the event axis first (and trailing batch axes in a
    batch-trailing layout, `jaxmrac.ops`); `W` is a tuple of weight blocks `(n_b, m)`.
    """

    t: Array  # t_k (s)
    y: Array  # the measured output y_k (with sensor noise)
    y_r: Array  # the regulated output y_r,k = C_r x_k (2.1)
    y_m: Array  # the reference model's output y_m,k (2.13)
    u: Array  # the control u_k = u_n,k - u_ad,k (2.14)
    u_ad: Array  # the adaptive control u_ad,k (2.15)
    u_n: Array  # the nominal control u_n,k (2.11)
    r: Array  # the command r_k
    x: Array  # the full plant state s_k (modeled and unmodeled)
    xhat: Array  # the observer's estimate x̂_k (2.12)
    y_tilde: Array  # the error e_k the law sees before any filter (2.17)
    W: tuple  # the weights Ŵ_k, one block per channel
    u_prev: Array  # u_{k-1}, the previous sample's control (0 at k = 0), the delay line's input


#: the signals `save=True` records: all but `u_prev` (which is `u` one sample late)
DEFAULT_SIGNALS = tuple(name for name in Signals._fields if name != "u_prev")


@dataclasses.dataclass(frozen=True)
class SaveAt:
    """What `jaxmrac.simulate` records, as in diffrax's `SaveAt`.

    Arguments:
        every: record every `every`-th sample from $t = 0$ (it must divide the number of steps;
            None: `simulate`'s `save_every`). It is also the block length of the nested scan
            that `checkpoint=True` rematerialises.
        signals: names of `Signals` fields to record (default: all but ``"u_prev"``); the
            others come back as None. A UAV run that needs only ``("y", "u")`` does not store
            its 300 × 3 weights per sample.
    """

    every: int | None = None
    signals: tuple[str, ...] = DEFAULT_SIGNALS

    def __post_init__(self):
        sig = self.signals
        if isinstance(sig, str):
            sig = (sig,)
        elif not np.iterable(sig):
            raise ValueError(
                f"SaveAt signals must be a name or a sequence of names of Signals fields "
                f"(e.g. ('y', 'u')), got {sig!r}"
            )
        sig = tuple(sig)
        object.__setattr__(self, "signals", sig)
        unknown = [s for s in sig if s not in Signals._fields]
        if unknown:
            raise ValueError(
                f"SaveAt signals {unknown} are not signals; known: {list(Signals._fields)}"
            )
        if self.every is not None:
            object.__setattr__(self, "every", positive_int("SaveAt.every", self.every))
