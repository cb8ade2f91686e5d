"""The README's reproduction table, generated from a claims report (`claims.json`).

    jaxmrac reproduce --all --out figures/
    python -m jaxmrac.figures._readme figures/claims.json README.md

rewrites the table between ``<!-- claims-table:start -->`` and ``<!-- claims-table:end -->``.
`tests/test_figures_registry.py` checks that the README's table is the one the catalog gives
(`catalog_figures`); a full run's report says per figure whether its computed statuses match
the catalog (``matches_docs``), so the README, the catalog and the numbers agree.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

START, END = "<!-- claims-table:start -->", "<!-- claims-table:end -->"

_LABEL = {
    "reproduces": "reproduces",
    "substitute": "only at a substitute setting",
    "does-not-reproduce": "does not reproduce",
    "surrogate": "surrogate model",
}


def catalog_figures() -> dict:
    """The ``figures`` section a claims report has, from the static catalog alone."""
    from ._catalog import CATALOG

    return {str(n): dict(figure=n, caption=f.caption, statuses=list(f.statuses),
                         docs_verdict=f.verdict) for n, f in sorted(CATALOG.items())}  # fmt: skip


def reproduction_table(figures: dict) -> str:
    """A Markdown table: figure, its statuses, the verdict (one row per figure 6–35)."""
    rows = ["| Fig. | status | what the numbers say |", "|---|---|---|"]
    for key in sorted(figures, key=int):
        f = figures[key]
        statuses = f.get("docs_statuses") or f["statuses"]
        label = ", ".join(_LABEL[s] for s in dict.fromkeys(statuses))
        verdict = f["docs_verdict"].replace("|", "\\|")
        rows.append(f"| {f['figure']} | {label} | {verdict} |")
    return "\n".join(rows)


def check_report(figures: dict) -> None:
    """A `ValueError` unless the report's ``figures`` cover every figure of the catalog and
    each figure's computed statuses are the catalog's (``matches_docs``): the table is then
    the catalog's, and the numbers of the run agree with it. A report of a partial run
    (``--figure 9``) would drop rows; one whose statuses moved needs the catalog updated
    first (`jaxmrac/figures/_catalog.py`, and the docs it quotes)."""
    from ._catalog import CATALOG

    missing = sorted(set(map(str, CATALOG)) - set(figures), key=int)
    if missing:
        raise ValueError(
            f"the report lacks figure(s) {', '.join(missing)} (a partial run?): make it with "
            "jaxmrac reproduce --all"
        )
    moved = [
        f"Fig. {k}: computed {', '.join(f['statuses'])}, catalog "
        f"{', '.join(f.get('docs_statuses', []))}"
        for k, f in sorted(figures.items(), key=lambda kv: int(kv[0]))
        if not f.get("matches_docs", False)
    ]
    if moved:
        raise ValueError(
            "the run's statuses differ from the catalog's (" + "; ".join(moved) + "): update "
            "jaxmrac/figures/_catalog.py and the docs first"
        )


def update_readme(readme: Path, figures: dict) -> bool:
    """Rewrite the table between the markers of `readme`; whether it changed."""
    text = readme.read_text()
    if START not in text or END not in text:
        raise ValueError(f"{readme} has no {START} ... {END} markers")
    pattern = re.compile(re.escape(START) + r".*?" + re.escape(END), re.S)
    new = pattern.sub(lambda _: f"{START}\n{reproduction_table(figures)}\n{END}", text)
    readme.write_text(new)
    return new != text


def readme_table(readme: Path) -> str:
    """The table now between the markers of `readme`."""
    text = readme.read_text()
    return text.split(START, 1)[1].split(END, 1)[0].strip()


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python -m jaxmrac.figures._readme CLAIMS_JSON README_MD")
    figs = json.loads(Path(sys.argv[1]).read_text())["figures"]
    try:
        check_report(figs)
    except ValueError as err:
        sys.exit(f"{sys.argv[1]}: {err}; the README is unchanged")
    changed = update_readme(Path(sys.argv[2]), figs)
    print(f"{sys.argv[2]}: {'table updated' if changed else 'table unchanged'}")
