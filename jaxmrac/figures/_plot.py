"""Shared plotting helpers of the figure reproductions.

Figures are made with matplotlib's object-oriented API (`matplotlib.figure.Figure`), not
`pyplot`: nothing here selects or switches a backend, so importing `jaxmrac.figures` leaves a
notebook's or a user's matplotlib setup as it was.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure


def figure(nrows: int = 1, ncols: int = 1, *, figsize=(7.0, 4.0), **kw):
    """`(fig, axes)` of a new constrained-layout figure (`Figure.subplots` arguments)."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, **kw)


def new_axes(title: str, xlabel: str, ylabel: str, *, figsize=(7.0, 4.0)):
    fig, ax = figure(figsize=figsize)
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def until_divergence(t, x, t_div):
    """`x` with the samples after the divergence time masked (a frozen run would otherwise
    draw a flat line at its last value)."""
    x = np.array(x, dtype=float)
    if np.isfinite(t_div):
        x[np.asarray(t) >= t_div] = np.nan
    return x


def mark_divergence(ax, t_div, label, color):
    if np.isfinite(t_div):
        ax.axvline(t_div, color=color, ls=":", lw=1)
        ax.annotate(
            f"{label} diverges, t = {t_div:.2f} s",
            xy=(t_div, 0.95),
            xycoords=("data", "axes fraction"),
            ha="right",
            va="top",
            fontsize=8,
            color=color,
            rotation=90,
        )


def save(fig, out_dir, name, dpi: int = 120) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    fig.savefig(path, dpi=dpi)
    return path
