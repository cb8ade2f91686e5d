"""Reproductions of the thesis figures.

Each entry of `FIGURES` maps a figure number to a function `reproduce(out_dir) -> FigureReport`
that writes the figure(s) into `out_dir` and returns the numbers behind the thesis' claims.
Several thesis figures may share one reproduction (e.g. Figs. 7–12 come from one set of runs).
"""

from __future__ import annotations

import importlib

from ._report import Claim as Claim
from ._report import FigureReport as FigureReport

# figure number -> "module:function"; modules import lazily so `--figure 6` does not pay for
# compiling the closed loop.
FIGURES: dict[int, str] = {
    6: "jaxmrac.figures.fig06:reproduce",
}


def get(figure: int):
    """The reproduction function for thesis figure `figure`."""
    if figure not in FIGURES:
        raise ValueError(f"figure={figure} has no reproduction; available: {sorted(FIGURES)}")
    mod, fn = FIGURES[figure].split(":")
    return getattr(importlib.import_module(mod), fn)
