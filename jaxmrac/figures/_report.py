"""What a figure reproduction returns: the files it wrote and the numbers behind its claims."""

from __future__ import annotations

import dataclasses
from pathlib import Path


@dataclasses.dataclass(frozen=True)
class Claim:
    """One number-backed statement about a thesis figure.

    Arguments:
        name: what is claimed, in words ("mu_bar at kappa = 8").
        value: what jaxmrac computed.
        thesis: the thesis' printed value or statement (None if the thesis prints none).
        reproduces: whether the computed value supports the thesis' statement.
        note: how it was checked, and the explanation when it does not reproduce.
        surrogate: the number comes from a surrogate model standing in for one the thesis
            does not print completely (the flexible UAV's 44-state model, Figs. 28–35), not
            from the thesis' own model.
    """

    name: str
    value: object
    thesis: object = None
    reproduces: bool = True
    note: str = ""
    surrogate: bool = False


@dataclasses.dataclass(frozen=True)
class FigureReport:
    figure: str
    paths: list[Path]
    claims: list[Claim]

    def lines(self) -> list[str]:
        out = [f"Figure {self.figure}: " + ", ".join(str(p) for p in self.paths)]
        for c in self.claims:
            mark = "ok " if c.reproduces else "NO "
            if c.surrogate:
                mark += "surrogate "
            thesis = "" if c.thesis is None else f" (thesis: {c.thesis})"
            note = f" — {c.note}" if c.note else ""
            out.append(f"  [{mark}] {c.name}: {_fmt(c.value)}{thesis}{note}")
        return out


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)
