"""Shared plotting helpers of the figure reproductions.

Figures are made with matplotlib's object-oriented API (`matplotlib.figure.Figure`), not
`pyplot`: nothing here selects or switches a backend, so importing `jaxmrac.figures` leaves a
notebook's or a user's matplotlib setup as it was.

Figures are drawn for a paper: no title naming the figure (the caption is in the claims report,
`jaxmrac.figures.CATALOG`), constrained layout with aligned y labels, and a unit in every axis
label ("(–)" for a dimensionless quantity). `save` writes the format and resolution of the
innermost `save_options` (PNG at 200 dpi by default; several formats at once on request).
"""

from __future__ import annotations

import contextlib
import contextvars
import re
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.transforms import Bbox

from .._validate import MAX_DPI

#: the formats `save` writes
FORMATS = ("png", "pdf", "svg")
DEFAULT_FORMAT = "png"
DEFAULT_DPI = 200

_OPTIONS = contextvars.ContextVar("jaxmrac_figure_save", default=((DEFAULT_FORMAT,), DEFAULT_DPI))


def _check(format, dpi) -> tuple[tuple[str, ...], int]:
    """(formats, dpi) of a `format` (``"png"``, ``"png,pdf"`` or a sequence of them)."""
    if isinstance(format, str):
        items = format.split(",")
    elif isinstance(format, (list, tuple)):
        items = list(format)
    else:
        items = []  # (None, a number, ...): the error below
    fmts = tuple(dict.fromkeys(str(f).strip().lower().lstrip(".") for f in items))
    if not fmts or any(f not in FORMATS for f in fmts):
        raise ValueError(f"format must be one of {FORMATS} (or several, e.g. 'png,pdf'), "
                         f"got {format!r}")  # fmt: skip
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not 0 < dpi <= MAX_DPI:
        raise ValueError(f"dpi must be an integer in [1, {MAX_DPI}], got {dpi!r}")
    return fmts, int(dpi)


@contextlib.contextmanager
def save_options(format=DEFAULT_FORMAT, dpi: int = DEFAULT_DPI):
    """Within the block, the figure reproductions save as `format` (``"png"``, ``"pdf"`` or
    ``"svg"``, or several: ``"png,pdf"`` or ``("png", "pdf")``, each figure once per format) at
    `dpi` (for PNG; PDF and SVG are vector, `dpi` only sets their raster parts):
    ``with save_options("pdf"): figures.get(9)(out_dir)``."""
    token = _OPTIONS.set(_check(format, dpi))
    try:
        yield
    finally:
        _OPTIONS.reset(token)


#: the files each `save` wrote, by the path it returned (its first format)
_WRITTEN: dict[Path, list[Path]] = {}


def siblings(path) -> list[Path]:
    """`path` (as `save` returned it) and the files that `save` wrote beside it in the other
    formats chosen then (for the claims report's file lists)."""
    path = Path(path)
    return list(_WRITTEN.get(path, [path]))


def figure(nrows: int = 1, ncols: int = 1, *, figsize=(7.0, 4.0), **kw):
    """`(fig, axes)` of a new constrained-layout figure (`Figure.subplots` arguments)."""
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.subplots(nrows, ncols, **kw)


def new_axes(xlabel: str, ylabel: str, *, figsize=(7.0, 4.0)):
    """`(fig, ax)`: one gridded axes with its labels (each with its unit)."""
    fig, ax = figure(figsize=figsize)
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


def mark_divergence(ax, t_div, label, color, t=None):
    """A dotted line at the divergence time and a horizontal label beside it at the top of the
    axes (not rotated: it would cross the curves), stacked below the axes' earlier ones, on
    the left of the line when it is in the right part of the time axis `t` (the run's times;
    the data drawn so far if None)."""
    if not np.isfinite(t_div):
        return
    ax.axvline(t_div, color=color, ls=":", lw=1)
    x0, x1 = ax.dataLim.intervalx if t is None else (float(np.min(t)), float(np.max(t)))
    right = x1 > x0 and (t_div - x0) / (x1 - x0) > 0.7
    n = sum(t.get_gid() == "divergence" for t in ax.texts)
    ax.annotate(
        f"{label} diverges, t = {t_div:.2f} s",
        xy=(t_div, 1.0),
        xycoords=("data", "axes fraction"),
        xytext=(-4 if right else 4, -4 - 12 * n),
        textcoords="offset points",
        ha="right" if right else "left",
        va="top",
        fontsize=8,
        color=color,
        gid="divergence",
        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8),
    )


_UNIT = re.compile(r"\s\([^()]*[^\s()][^()]*\)$")  # " (s)", " (N m)", " (–)" at the end
_NAMES_FIGURE = re.compile(r"^\s*fig(ure|\.)?\s*\d", re.IGNORECASE)  # "Fig. 9", "Figure 9"


def _has_unit(label: str) -> bool:
    """Whether an axis label ends in a unit in parentheses after a space: "t (s)", "q (–)",
    "$u$ (N m)"; not "e(t)" or "h ()"."""
    return bool(_UNIT.search(label.strip()))


def conventions(fig) -> list[str]:
    """What in `fig` breaks the conventions of this module (an empty list when nothing):

    - a suptitle, or an axes title naming the figure ("Fig. 9: ...", in any of its three
      places): the caption belongs to the report (a panel title such as the loop's name is
      allowed);
    - a shown axis with tick labels (major or minor) whose label has no unit in parentheses
      ("(–)" for a dimensionless quantity; colour bars included, their unit on the long axis),
      and a `supxlabel`/`supylabel` without one;
    - tick labels of one axis that overlap each other, or axis labels that overlap each other
      (measured on the laid-out figure).

    An axes turned off (``ax.axis("off")``) and a hidden axis (the shared one of a `twinx`) are
    not checked."""
    problems = []
    for what, text in (("suptitle", fig._suptitle), ("supxlabel", fig._supxlabel),
                       ("supylabel", fig._supylabel)):  # fmt: skip
        t = text.get_text() if text is not None else ""
        if what == "suptitle" and t:  # a figure's title is its caption: the report's
            problems.append(f"suptitle {t!r}")
        if what != "suptitle" and t and not _has_unit(t):
            problems.append(f"{what} {t!r} has no unit")
    fig.draw_without_rendering()  # the constrained layout is final: extents are measured
    renderer = fig._get_renderer()
    boxes = []
    for i, ax in enumerate(fig.axes):
        if not ax.get_visible() or not ax.axison:
            continue
        for loc in ("left", "center", "right"):
            title = ax.get_title(loc)
            if _NAMES_FIGURE.search(title):
                problems.append(f"axes {i}: title {title!r} names the figure")
        for which, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            if not axis.get_visible():
                continue
            label = axis.get_label()
            if label.get_text():
                boxes.append((f"axes {i} {which} label", label.get_window_extent(renderer)))
            lo, hi = sorted(axis.get_view_interval())
            ticks = [t for locs, labels in ((axis.get_majorticklocs(), axis.get_majorticklabels()),
                                            (axis.get_minorticklocs(), axis.get_minorticklabels()))
                     for loc, t in zip(locs, labels)
                     if lo <= loc <= hi and t.get_visible() and t.get_text()]  # fmt: skip
            along = (lambda b: b.x0) if which == "x" else (lambda b: b.y0)
            ext = sorted((t.get_window_extent(renderer) for t in ticks), key=along)
            if any(_overlap(a, b) for a, b in zip(ext, ext[1:])):
                problems.append(f"axes {i}: {which} tick labels overlap")
            if ticks and not _has_unit(label.get_text()):
                problems.append(f"axes {i}: {which} label {label.get_text()!r} has no unit")
    for a in range(len(boxes)):
        for b in range(a + 1, len(boxes)):
            (na, ba), (nb, bb) = boxes[a], boxes[b]
            if _overlap(ba, bb):
                problems.append(f"{na} overlaps {nb}")
    return problems


def _overlap(a, b) -> bool:
    common = Bbox.intersection(a, b)
    return common is not None and common.width * common.height > 4.0  # px², not a touch


#: None, or (while the tests run: `tests/conftest.py` sets it to a dict) what `conventions`
#: found in each figure `save` wrote, by the path it returned; each test asserts it is empty
PROBLEMS: dict[Path, list[str]] | None = None


def save(fig, out_dir, name: str, *, format=None, dpi: int | None = None) -> Path:
    """Write `fig` to `out_dir`/`name` with the suffix of its format; returns the path (of the
    first format, when several are chosen: `siblings` gives them all).

    `name` without a suffix (a ``.png``, ``.pdf`` or ``.svg`` one is replaced). `format` and
    `dpi` default to the innermost `save_options` (PNG, 200 dpi). The y labels of stacked axes
    are aligned; PDFs embed TrueType fonts (not Type 3) and carry no creation date, so the same
    figure gives the same file.
    """
    fmts0, dpi0 = _OPTIONS.get()
    fmts, dpi = _check(fmts0 if format is None else format, dpi0 if dpi is None else dpi)
    stem = name
    for suffix in FORMATS:
        if stem.lower().endswith("." + suffix):
            stem = stem[: -len(suffix) - 1]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig.align_ylabels()
    paths = []
    for fmt in fmts:
        paths.append(out / f"{stem}.{fmt}")
        metadata = {"pdf": {"CreationDate": None}, "svg": {"Date": None}}.get(fmt)
        with matplotlib.rc_context({"pdf.fonttype": 42, "svg.hashsalt": "jaxmrac"}):
            fig.savefig(paths[-1], format=fmt, dpi=dpi, metadata=metadata)
    _WRITTEN[paths[0]] = paths
    if PROBLEMS is not None:
        PROBLEMS[paths[0]] = conventions(fig)
    return paths[0]
