"""`Status`: why a run was stopped (flagged and frozen), one code per run."""

from __future__ import annotations

import enum

import numpy as np


class Status(enum.IntEnum):
    """Why a run stopped, carried per run as an int32 code (`res.metrics.status`).

    Compare codes with the members, ``res.metrics.status == Status.error_bound``; they are plain
    integers, so a study stores them as such. When several checks trip at the same sample:
    a tracking error above the bound is reported first (it belongs to sample $t_k$); then a
    new plant state $s_{k+1}$ outside the bound with it and the control finite is
    `state_bound`; anything else (a NaN or an infinity in the state, the estimate, the control
    or the weights) is `non_finite`. A run whose inputs are not finite never runs:
    `non_finite_input`, with $t_{div} = 0$.
    """

    #: ran to the end without tripping anything
    ok = 0
    #: the tracking error $\\|y_r - y_m\\|_\\infty$ exceeded `error_bound` (at $t_k$)
    error_bound = 1
    #: a NaN or an infinity in the plant state, the estimate, the control, or the weights
    #: (weights within $2^{16}$ of the largest float count: `AdaptiveElement.advance`)
    non_finite = 2
    #: the plant state left $\\|s\\|_\\infty <$ `divergence_bound` (at $t_{k+1}$)
    state_bound = 3
    #: an input of the run (a gain, a plant coefficient, $x_0$, ...) was NaN, or infinite where
    #: that means nothing (`ClosedLoop.infinite_leaves`): stopped at $t = 0$, before it ran
    non_finite_input = 4

    @property
    def message(self) -> str:
        return _MESSAGES[self]

    @classmethod
    def names(cls, codes) -> np.ndarray:
        """The member names of an array of codes (e.g. for a table of runs)."""
        codes = np.asarray(codes)
        return np.vectorize(lambda c: cls(int(c)).name, otypes=[object])(codes)


_MESSAGES = {
    Status.ok: "ran to the end",
    Status.error_bound: "the tracking error |y_r - y_m| exceeded error_bound",
    Status.non_finite: "a state, estimate, control or weight became non-finite",
    Status.state_bound: "the plant state left divergence_bound",
    Status.non_finite_input: "an input of the run was not finite; it never ran",
}
