"""Reproductions of the thesis figures.

Each entry of `FIGURES` maps a figure number to a function `reproduce(out_dir) -> FigureReport`
that writes the figure(s) into `out_dir` and returns the numbers behind the thesis' claims.
Several thesis figures may share one reproduction (e.g. Figs. 7–12 come from one set of runs).

`CATALOG` gives each thesis figure its caption and the statuses of its claims (what the docs
say, no simulation needed); `write_claims` writes a run's claims report (`claims.json`,
`claims.md`), and `save_options` sets the format and resolution the figures are saved in:

    with figures.save_options("png,pdf", dpi=300):   # each figure in both formats
        reports = [figures.get(9)(out_dir)]
    figures.write_claims(reports, out_dir, figures.CATALOG)   # lists both
"""

from __future__ import annotations

import importlib

from ._catalog import CATALOG as CATALOG
from ._catalog import EXTRA_CAPTIONS as EXTRA_CAPTIONS
from ._catalog import FigureInfo as FigureInfo
from ._plot import FORMATS as FORMATS
from ._plot import save_options as save_options
from ._report import STATUSES as STATUSES
from ._report import Claim as Claim
from ._report import FigureReport as FigureReport
from ._report import summary_line as summary_line
from ._report import write_claims as write_claims

# figure number -> "module:function"; modules import lazily so `--figure 6` does not pay for
# compiling the closed loop.
FIGURES: dict[int, str] = {
    6: "jaxmrac.figures.fig06:reproduce",
    7: "jaxmrac.figures.wing_rock_figs:reproduce_fig07_08",
    8: "jaxmrac.figures.wing_rock_figs:reproduce_fig07_08",
    9: "jaxmrac.figures.wing_rock_figs:reproduce_fig09_10",
    10: "jaxmrac.figures.wing_rock_figs:reproduce_fig09_10",
    11: "jaxmrac.figures.wing_rock_figs:reproduce_fig11_12",
    12: "jaxmrac.figures.wing_rock_figs:reproduce_fig11_12",
    13: "jaxmrac.figures.spacecraft_figs:reproduce_fig13_16",
    14: "jaxmrac.figures.spacecraft_figs:reproduce_fig13_16",
    15: "jaxmrac.figures.spacecraft_figs:reproduce_fig13_16",
    16: "jaxmrac.figures.spacecraft_figs:reproduce_fig13_16",
    17: "jaxmrac.figures.spacecraft_figs:reproduce_fig17_18",
    18: "jaxmrac.figures.spacecraft_figs:reproduce_fig17_18",
    19: "jaxmrac.figures.spacecraft_figs:reproduce_fig19_23",
    20: "jaxmrac.figures.spacecraft_figs:reproduce_fig19_23",
    21: "jaxmrac.figures.spacecraft_figs:reproduce_fig19_23",
    22: "jaxmrac.figures.spacecraft_figs:reproduce_fig19_23",
    23: "jaxmrac.figures.spacecraft_figs:reproduce_fig19_23",
    24: "jaxmrac.figures.spacecraft_figs:reproduce_fig24_25",
    25: "jaxmrac.figures.spacecraft_figs:reproduce_fig24_25",
    26: "jaxmrac.figures.uav_figs:reproduce_fig26_27",
    27: "jaxmrac.figures.uav_figs:reproduce_fig26_27",
    28: "jaxmrac.figures.uav_figs:reproduce_fig28_29",
    29: "jaxmrac.figures.uav_figs:reproduce_fig28_29",
    30: "jaxmrac.figures.uav_figs:reproduce_fig30_31",
    31: "jaxmrac.figures.uav_figs:reproduce_fig30_31",
    32: "jaxmrac.figures.uav_figs:reproduce_fig32_35",
    33: "jaxmrac.figures.uav_figs:reproduce_fig32_35",
    34: "jaxmrac.figures.uav_figs:reproduce_fig32_35",
    35: "jaxmrac.figures.uav_figs:reproduce_fig32_35",
}

#: extra reproductions that are not thesis figures (name -> "module:function")
EXTRAS: dict[str, str] = {
    "wing-rock-stability-map": "jaxmrac.figures.wing_rock_figs:reproduce_stability_map",
    "montecarlo-maps": "jaxmrac.figures.montecarlo_maps:reproduce_maps",
}


def get(figure: int):
    """The reproduction function for thesis figure `figure`."""
    if figure not in FIGURES:
        raise ValueError(f"figure={figure} has no reproduction; available: {sorted(FIGURES)}")
    return load(FIGURES[figure])


def load(target: str):
    """The function named by a ``"module:function"`` registry entry."""
    mod, fn = target.split(":")
    return getattr(importlib.import_module(mod), fn)
