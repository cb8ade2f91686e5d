r"""Plots of Monte Carlo studies: robustness maps, CDFs, histograms and scatter plots.

Every function draws on a matplotlib `Axes` (a new `matplotlib.figure.Figure` if none is
given; nothing here imports `pyplot` or switches a backend) and returns the axes; `save`
writes PNG, PDF or SVG by the file's suffix.

**Stopped runs are never shown unmarked.** A run stopped by the divergence check has metrics
truncated at its stop (`jaxmrac.sim.Metrics`): a map coloured by a metric draws stopped runs
as crosses coloured by cause, a CDF counts them as $+\infty$ (the curve ends below 1, at the
bounded fraction), a histogram leaves them out and says how many in its legend, a scatter puts
them in a strip above the axes. Runs that have not run yet (status −1, a study read from its
store before it finished) are left out everywhere.

**Axis labels carry units.** A study knows the units of its columns where its system gives
them (`jaxmrac.montecarlo.Study.units`, from `jaxmrac.sim.ClosedLoop.units`: the plant's
units of $y_r$ and $u$, each parameter's `jaxmrac.Parameter.unit`): a metric of
`METRIC_LABELS` is labelled with its definition and that unit (``ISE ∫|y_r − y_m|² dt
(rad² s)`` for the wing rock), a sampled name with its unit (``J[0] (kg m²)``). Where no unit
is known (a make function's own names, a user's metric, a plant that gives none, entries of
mixed units), a name or a user's metric is shown alone and a built-in metric keeps the generic
"y_r unit" / "u unit" of `METRIC_LABELS`. Every function takes ``xlabel=`` / ``ylabel=`` (and the maps ``label=`` for the
colour bar) to say otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import _validate
from ._params import label as _label

#: the default axis label of each built-in metric of `jaxmrac.sim.Metrics`, with its unit
METRIC_LABELS = {
    "ise": "ISE ∫|y_r − y_m|² dt (y_r unit² s)",
    "max_abs_error": "max |y_r − y_m| (y_r unit)",
    "max_abs_u": "max |u| (u unit)",
    "sum_du2": "Σ |Δu/Δt|² (u unit²/s²)",
    "control_rate_rms": "RMS of Δu/Δt (u unit/s)",
    "t_diverged": "stop time (s)",
}


def metric_label(name: str, unit: str = "") -> str:
    """The default axis label of a metric: its definition in `METRIC_LABELS` (else its name)
    with `unit` where given (a study's ``units[name]``), else with `METRIC_LABELS`' generic
    unit."""
    if name not in METRIC_LABELS:
        return _label(name, unit)
    return _label(METRIC_LABELS[name].rsplit(" (", 1)[0], unit) if unit else METRIC_LABELS[name]


def _unit(arms, name) -> str:
    """The unit of column `name` that every arm (a `Study` or ``{name: Study}``) agrees on,
    else ``""``."""
    units = {getattr(s, "units", {}).get(name, "") for s in _studies(arms)}
    return units.pop() if len(units) == 1 else ""


def _studies(arms):
    return list(arms.values()) if isinstance(arms, dict) else [arms]


#: one colour per `Status` code (ok, error_bound, non_finite, state_bound, non_finite_input)
STATUS_COLORS = ("#4c9a2a", "#d1495b", "#7b2cbf", "#edae49", "#555555")


def _axes(ax, figsize=(6.5, 4.5)):
    if ax is not None:
        return ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig.subplots()


def _status_names():
    from .sim.status import Status

    return [s.name for s in Status]


def save(ax_or_fig, path, dpi: int = 150) -> Path:
    """Save the figure of `ax_or_fig` to `path` (format from the suffix: .png, .pdf, .svg)."""
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"path must be a file path (str or os.PathLike), got {path!r}")
    path = Path(path)
    if path.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise ValueError(f"path must end in .png, .pdf or .svg, got {path.name!r}")
    fig = getattr(ax_or_fig, "figure", ax_or_fig)
    if not callable(getattr(fig, "savefig", None)):
        raise ValueError(
            f"ax_or_fig must be a matplotlib Axes or Figure (what the plots return), got "
            f"{type(ax_or_fig).__name__}"
        )
    if dpi != "figure":  # (matplotlib's: the figure's own)
        dpi = _validate.number("dpi", dpi, what="dots per inch")
        if dpi > _validate.MAX_DPI:
            raise ValueError(
                f"dpi must be at most {_validate.MAX_DPI} (dots per inch), got {dpi!r}"
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def robustness_map(x, y, value, *, status=None, ax=None, xlabel="", ylabel="", label="",
                   log_x=False, log_y=False, cmap="viridis", vmin=None, vmax=None):  # fmt: skip
    r"""A map of `value` over two sampled quantities.

    On a grid (`x`, `y` 1-D of lengths `nx`, `ny` and `value` of shape `(nx, ny)`) it is a
    `pcolormesh`; on scattered samples (`x`, `y`, `value` of one length) a scatter. With
    `status` (`Status` codes of the same shape), stopped runs are drawn as crosses coloured by
    cause instead of by their (truncated) value; ``value=None`` colours every run by status.
    Runs of status -1 (not run yet: a partial store) are left out.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.ndim != 1 or y.ndim != 1:
        raise ValueError(f"x and y must be 1-D, got shapes {x.shape} and {y.shape}")
    for arg, a in (("x", x), ("y", y)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{arg} must be finite to be drawn, got {a.tolist()[:8]}: map the "
                             f"runs of a non-finite value (mu = inf) on their own")  # fmt: skip
    for arg, a, log in (("x", x, log_x), ("y", y, log_y)):
        if log and not np.all(a > 0):
            raise ValueError(f"log_{arg}=True needs {arg} > 0 (a logarithmic axis), got "
                             f"min {a.min():g}: give log_{arg}=False")  # fmt: skip
    for arg, v in (("vmin", vmin), ("vmax", vmax)):
        if v is not None:
            _validate.number(arg, v, "real", what="an end of the colour scale")
    if vmin is not None and vmax is not None and not vmin < vmax:
        raise ValueError(f"vmin must be below vmax (the colour scale), got {vmin!r} >= {vmax!r}")
    if value is None and status is None:
        raise ValueError("give value= (what to colour by), status= (Status codes), or both")
    gridded = value is not None and np.ndim(value) == 2
    for arg, a in (("x", x), ("y", y)):
        if gridded and np.unique(a).size != a.size:
            raise ValueError(f"{arg} of a gridded map (value of shape (len(x), len(y))) must "
                             f"hold distinct values, one per cell, got {a.tolist()[:8]}")  # fmt: skip
    want = (x.size, y.size) if gridded else (x.size,)
    if not gridded and y.size != x.size:
        raise ValueError(f"x and y of scattered samples must have one length, got "
                         f"{x.size} and {y.size} (or give value of shape (len(x), len(y)))")  # fmt: skip
    for arg, a in (("value", value), ("status", status)):
        if a is not None and np.shape(a) != want:
            raise ValueError(
                f"{arg} must have shape {want} ({'the grid of x by y' if gridded else 'one per run'}), "
                f"got {np.shape(a)}"
            )
    if status is not None:
        status = np.asarray(status)
        if not np.issubdtype(status.dtype, np.integer):
            raise ValueError(f"status must hold integer Status codes, got dtype {status.dtype}")
    ax = _axes(ax)
    names = _status_names()
    if value is None:
        st = status
        for code in np.unique(st[st >= 0]):
            sel = st == code
            ax.scatter(x[sel], y[sel], s=14, color=STATUS_COLORS[code % len(STATUS_COLORS)],
                       label=names[code] if code < len(names) else str(code))  # fmt: skip
        ax.legend(fontsize=8, title="status")
    elif gridded:
        v = np.array(value, dtype=float)
        if status is not None:
            v[np.asarray(status) != 0] = np.nan
        ix, iy = np.argsort(x, kind="stable"), np.argsort(y, kind="stable")
        im = ax.pcolormesh(_edges(x[ix], log_x), _edges(y[iy], log_y), v[np.ix_(ix, iy)].T,
                           shading="flat", cmap=cmap, vmin=vmin, vmax=vmax)  # fmt: skip
        ax.figure.colorbar(im, ax=ax, label=label)
        if status is not None:
            st = np.asarray(status)
            X, Y = np.meshgrid(x, y, indexing="ij")
            _stopped_crosses(ax, X.ravel(), Y.ravel(), st.ravel(), names)
    else:
        v = np.asarray(value, dtype=float)
        ok = np.ones(v.shape, bool) if status is None else status == 0
        sc = ax.scatter(x[ok], y[ok], c=v[ok], s=14, cmap=cmap, vmin=vmin, vmax=vmax)
        ax.figure.colorbar(sc, ax=ax, label=label)
        if status is not None:
            _stopped_crosses(ax, x, y, np.asarray(status), names)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if log_x:
        ax.set_xscale("log")
    if log_y:
        ax.set_yscale("log")
    return ax


def _edges(a, log: bool):
    """The cell edges of grid values `a` (sorted): halfway between neighbours, in log where
    `log`; the outer cells as wide as their neighbour's half, geometrically where the values
    are positive and a linear extension would cross 0 (a gain's axis stays positive)."""
    a = np.asarray(a, dtype=float)
    if a.size == 1:
        return a[0] * np.array([0.5, 1.5]) if a[0] > 0 else a[0] + np.array([-0.5, 0.5])
    if log:
        g = np.log(a)
        mid = 0.5 * (g[1:] + g[:-1])
        return np.exp(np.concatenate([[2 * g[0] - mid[0]], mid, [2 * g[-1] - mid[-1]]]))
    mid = 0.5 * (a[1:] + a[:-1])
    lo, hi = 2 * a[0] - mid[0], 2 * a[-1] - mid[-1]
    if a[0] > 0 and lo <= 0:
        lo = a[0] ** 2 / mid[0]
    return np.concatenate([[lo], mid, [hi]])


def _stopped_crosses(ax, x, y, st, names):
    stopped = st > 0  # (-1: not run, left out)
    for code in np.unique(st[stopped]):
        sel = st == code
        ax.scatter(x[sel], y[sel], marker="x", s=18, lw=1,
                   color=STATUS_COLORS[code % len(STATUS_COLORS)],
                   label=f"stopped: {names[code] if code < len(names) else code}")  # fmt: skip
    if np.any(stopped):
        ax.legend(fontsize=8, loc="best")


def study_map(study, x: str, y: str, color: str = "status", *, x_index=None, y_index=None,
              ax=None, xlabel=None, ylabel=None, label=None, **kw):  # fmt: skip
    """`robustness_map` of a study over two of its sampled names (`x_index`: the entry of a
    name with entries, e.g. 0 for λ₁), coloured by ``"status"`` or by a metric. A grid study
    (`jaxmrac.montecarlo.grid` over both names) draws a mesh, any other a scatter. The labels
    default to the names (`metric_label` for the colour bar)."""
    xv, yv = _entry(study, x, x_index), _entry(study, y, y_index)
    st = study.metrics["status"]
    xl = _name_label(study, x, x_index) if xlabel is None else xlabel
    yl = _name_label(study, y, y_index) if ylabel is None else ylabel
    if color == "status":
        r = study.ran
        return robustness_map(xv[r], yv[r], None, status=st[r], ax=ax, xlabel=xl, ylabel=yl,
                              **kw)  # fmt: skip
    if color not in study.metrics:
        raise ValueError(
            f"color must be 'status' or a metric of the study: {sorted(study.metrics)}"
        )
    label = metric_label(color, _unit(study, color)) if label is None else label
    ran = study.ran
    xv, yv, st = xv[ran], yv[ran], st[ran]
    v = np.asarray(study.metrics[color], float)[ran]
    ux, uy = np.unique(xv), np.unique(yv)
    pairs = np.unique(np.stack([xv, yv], axis=1), axis=0).shape[0]
    if ux.size * uy.size == xv.size == pairs and xv.size > 1:  # a full factorial: a mesh
        ix, iy = np.searchsorted(ux, xv), np.searchsorted(uy, yv)
        V, S = np.full((ux.size, uy.size), np.nan), np.zeros((ux.size, uy.size), int)
        V[ix, iy], S[ix, iy] = v, st
        return robustness_map(ux, uy, V, status=S, ax=ax, xlabel=xl, ylabel=yl, label=label,
                              **kw)  # fmt: skip
    return robustness_map(xv, yv, v, status=st, ax=ax, xlabel=xl, ylabel=yl, label=label, **kw)


def _name_label(study, name, index):
    """``name`` or ``name[index]``, with the study's unit of it where known."""
    return _label(name if index is None else f"{name}[{index}]", _unit(study, name))


def _entry(study, name, index):
    if not hasattr(study, "samples"):
        raise ValueError(
            f"study must be a jaxmrac.montecarlo.Study (what montecarlo.run returns), got "
            f"{type(study).__name__}"
        )
    if name not in study.samples:
        raise ValueError(f"{name!r} is not a sampled name of the study: {sorted(study.samples)}")
    v = np.asarray(study.samples[name])
    if v.ndim == 1:
        if index is not None:
            raise ValueError(f"{name!r} is a scalar per run: it has no entries to index")
        return v
    flat = v.reshape(v.shape[0], -1)
    if index is None:
        raise ValueError(f"{name!r} has entries {v.shape[1:]}: pass its index")
    k = flat.shape[1]
    if (
        isinstance(index, (bool, np.bool_))
        or not isinstance(index, (int, np.integer))
        or not (-k <= index < k)
    ):
        raise ValueError(f"the index of {name!r} must be an int in [-{k}, {k}), got {index!r}")
    return flat[:, index]


def _arms(arms, metric):
    """``{name: Study}`` of `arms` (one `Study` or a dict of them), each holding `metric`."""
    arms = arms if isinstance(arms, dict) else {"study": arms}
    if not arms:
        raise ValueError("arms must hold at least one study ({name: Study} or one Study)")
    for name, s in arms.items():
        _metric(s, metric, f"arms[{name!r}]")
    return arms


def _metric(study, metric, what="study"):
    """`study.metrics[metric]` as floats, or an error naming what the study has."""
    if not hasattr(study, "metrics") or not hasattr(study, "bounded"):
        raise ValueError(
            f"{what} must be a jaxmrac.montecarlo.Study (what montecarlo.run returns), got "
            f"{type(study).__name__}"
        )
    if metric not in study.metrics:
        raise ValueError(f"{metric!r} is not a metric of {what}: {sorted(study.metrics)}")
    return np.asarray(study.metrics[metric], float)


def cdf(arms, metric: str = "ise", ax=None, log_x: bool = False, *, xlabel=None):
    """Empirical CDFs of `metric`, one per arm (``{name: Study}`` or one `Study`); stopped runs
    count as +inf, so each curve ends at its arm's bounded fraction. `xlabel` defaults to
    `metric_label`."""
    arms = _arms(arms, metric)
    log_x = _validate.flag("log_x", log_x)
    ax = _axes(ax)
    positive = False
    for name, s in arms.items():
        v = np.sort(np.asarray(s.metrics[metric], float)[s.bounded])
        n = int(np.sum(s.ran))
        k = n - v.size
        positive |= bool(np.any(np.isfinite(v) & (v > 0)))
        ax.step(v, np.arange(1, v.size + 1) / n, where="post",
                label=f"{name} ({k} of {n} stopped)")  # fmt: skip
    ax.set_xlabel(metric_label(metric, _unit(arms, metric)) if xlabel is None else xlabel)
    ax.set_ylabel("fraction of runs (–)")
    ax.set_ylim(0, 1.02)
    if log_x and positive:  # (no positive value, e.g. every run stopped: a linear axis)
        ax.set_xscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return ax


def histogram(arms, metric: str = "ise", bins=40, ax=None, *, xlabel=None):
    """Histograms of `metric` over each arm's bounded runs (the stopped ones, and bounded runs
    whose value is not finite, are counted in the legend, not drawn). `xlabel` defaults to
    `metric_label`."""
    arms = _arms(arms, metric)
    ax = _axes(ax)
    for name, s in arms.items():
        v = np.asarray(s.metrics[metric], float)[s.bounded]
        k = int(np.sum(s.ran)) - v.size
        inf = int(np.sum(~np.isfinite(v)))  # (a settling time that never came: inf)
        v = v[np.isfinite(v)]
        more = f", {inf} not finite" if inf else ""
        ax.hist(v, bins=bins, alpha=0.6, label=f"{name} ({k} stopped{more}, not shown)")
    ax.set_xlabel(metric_label(metric, _unit(arms, metric)) if xlabel is None else xlabel)
    ax.set_ylabel("runs (count)")
    ax.legend(fontsize=8)
    return ax


def scatter(study, x: str, metric: str = "ise", *, x_index=None, ax=None, xlabel=None,
            ylabel=None):  # fmt: skip
    """`metric` against a sampled name; stopped runs as crosses in a strip above the bounded
    runs' range, coloured by cause. The labels default to the name and `metric_label`."""
    v = _metric(study, metric)
    xv = _entry(study, x, x_index)
    ax = _axes(ax)
    ok, stopped = study.bounded, study.ran & ~study.bounded
    ax.scatter(xv[ok], v[ok], s=10, label="bounded")
    if np.any(stopped):  # in a strip just above the axes (x in data, y in axes coordinates)
        st = study.metrics["status"]
        names = _status_names()
        for code in np.unique(st[stopped]):
            sel = stopped & (st == code)
            ax.scatter(xv[sel], np.full(int(sel.sum()), 1.03), marker="x", s=18, lw=1,
                       color=STATUS_COLORS[code % len(STATUS_COLORS)],
                       transform=ax.get_xaxis_transform(), clip_on=False,
                       label=f"stopped: {names[code]}")  # fmt: skip
        ax.legend(fontsize=8, loc="best")
    ax.set_xlabel(_name_label(study, x, x_index) if xlabel is None else xlabel)
    ax.set_ylabel(metric_label(metric, _unit(study, metric)) if ylabel is None else ylabel)
    ax.grid(True, alpha=0.3)
    return ax
