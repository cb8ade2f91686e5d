"""What a figure reproduction returns (the files it wrote and the numbers behind its claims), and
the claims report (`claims.json`, `claims.md`) written from a run's reports."""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import re
from pathlib import Path

import numpy as np

from ._plot import siblings

#: the statuses of a claim, in the order the report lists them
STATUSES = ("reproduces", "substitute", "does-not-reproduce", "surrogate")


@dataclasses.dataclass(frozen=True)
class Claim:
    """One number-backed statement about a thesis figure or a printed design number.

    Arguments:
        name: what is claimed, in words ("mu_bar at kappa = 8"). A name that starts with
            "Fig. N" is about figure N ("Fig. 18/17: ..." is about Fig. 18, compared with 17);
            "Figs. a / b" names several; see `figures` for the rest.
        value: what jaxmrac computed.
        thesis: the thesis' printed value or statement (None if the thesis prints none: then
            the claim is a *diagnostic*, a number that explains the others, not a thesis claim,
            and the summary does not count it).
        reproduces: whether the computed value supports the thesis' statement (on the
            surrogate model for a `surrogate` claim: whether it *holds there*).
        note: how it was checked.
        surrogate: the number comes from a surrogate model standing in for one the thesis
            does not print completely (the flexible UAV's 44-state model, Figs. 28–35), not
            from the thesis' own model.
        substitute: the setting, different from the printed one, at which the number was
            computed (e.g. "mu = 85 instead of the printed mu = 70"); None when it was computed
            as printed. A claim that holds only at a substitute setting has the status
            ``"substitute"``.
        reason: why the claim does not reproduce (``note`` is used where it is empty).
        figures: the thesis figures the claim is about; empty: read from the name ("Fig. N"),
            else every figure of its report.
        design: a printed design number (a gain, a bound, a table), listed apart from the
            figures' claims.
    """

    name: str
    value: object
    thesis: object = None
    reproduces: bool = True
    note: str = ""
    surrogate: bool = False
    substitute: str | None = None
    reason: str = ""
    figures: tuple[int, ...] = ()
    design: bool = False

    @property
    def status(self) -> str:
        """One of `STATUSES`: ``"surrogate"`` for a surrogate-model number (whether it holds
        there is `reproduces`), else ``"does-not-reproduce"`` if it fails, ``"substitute"`` if
        it holds only at the `substitute` setting, ``"reproduces"`` if it holds as printed."""
        if self.surrogate:
            return "surrogate"
        if not self.reproduces:
            return "does-not-reproduce"
        return "substitute" if self.substitute else "reproduces"

    @property
    def diagnostic(self) -> bool:
        """No thesis statement behind it: it explains the other numbers."""
        return self.thesis is None

    @property
    def why_not(self) -> str:
        """The reason it does not reproduce (or hold), '' if it does."""
        return "" if self.reproduces else (self.reason or self.note)


@dataclasses.dataclass(frozen=True)
class FigureReport:
    figure: str
    paths: list[Path]
    claims: list[Claim]

    @property
    def numbers(self) -> list[int]:
        """The thesis figures this report reproduces ("13-16" -> [13, 14, 15, 16]); [] for
        reproductions that are not thesis figures."""
        m = re.fullmatch(r"\s*(\d+)\s*(?:[-–]\s*(\d+))?\s*", self.figure)
        if not m:
            return []
        lo = int(m.group(1))
        return list(range(lo, int(m.group(2) or lo) + 1))

    def figures_of(self, claim: Claim) -> list[int]:
        """The thesis figures `claim` is about (see `Claim.name`, `Claim.figures`)."""
        mine = self.numbers
        if claim.figures:
            return [n for n in claim.figures if n in mine]
        m = re.match(r"\s*Fig\.\s*(\d+)", claim.name)
        named = [int(m.group(1))] if m else []
        m = re.search(r"Figs\.\s*([\d\s/,–-]+)", claim.name)
        if m:
            named += [int(x) for x in re.findall(r"\d+", m.group(1))]
        named = [n for n in named if n in mine]
        return named or mine

    def lines(self) -> list[str]:
        out = [f"Figure {self.figure}: " + ", ".join(str(p) for p in self.paths)]
        for c in self.claims:
            mark = {"reproduces": "ok ", "substitute": "sub", "does-not-reproduce": "NO "}.get(
                c.status, "surrogate " + ("ok" if c.reproduces else "NO")
            )
            thesis = "" if c.thesis is None else f" (thesis: {c.thesis})"
            sub = f" [at a substitute setting: {c.substitute}]" if c.substitute else ""
            note = " — ".join(x for x in (c.reason if not c.reproduces else "", c.note) if x)
            note = f" — {note}" if note else ""
            out.append(f"  [{mark}] {c.name}: {_fmt(c.value)}{thesis}{sub}{note}")
        return out


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


# ------------------------------------------------------------------------------------------
# the claims report
# ------------------------------------------------------------------------------------------


def _json_value(v):
    """`v` as strict JSON: finite numbers as numbers, ±inf and NaN as strings, bools as bools,
    anything else as its text."""
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, numbers.Integral):
        return int(v)
    if isinstance(v, numbers.Real):
        v = float(v)
        return v if math.isfinite(v) else str(v)
    return str(v)


def claim_record(claim: Claim, figures: list[int]) -> dict:
    """One claim of `claims.json`."""
    return {
        "claim": claim.name,
        "value": _json_value(claim.value),
        "value_text": _fmt(claim.value),
        "thesis": _json_value(claim.thesis),
        "status": claim.status,
        "holds": bool(claim.reproduces),
        "substitute": claim.substitute,
        "reason": claim.why_not or None,
        "note": claim.note,
        "surrogate": bool(claim.surrogate),
        "diagnostic": claim.diagnostic,
        "design_number": bool(claim.design),
        "figures": figures,
    }


def counts(reports) -> dict:
    """Counts of a run's thesis claims (figures and design numbers; diagnostics apart) by
    status, and how many of the surrogate claims hold."""
    claims = [c for r in reports for c in r.claims]
    thesis = [c for c in claims if not c.diagnostic]
    out = {s: sum(c.status == s for c in thesis) for s in STATUSES}
    out["surrogate_holding"] = sum(bool(c.reproduces) for c in thesis if c.surrogate)
    out["thesis_claims"] = len(thesis)
    out["diagnostics"] = len(claims) - len(thesis)
    return out


def summary_line(reports) -> str:
    """The one-line summary the command line prints."""
    return _line(counts(reports))


def _line(n: dict) -> str:
    own = n["reproduces"] + n["substitute"] + n["does-not-reproduce"]
    parts = []
    if own:
        parts.append(
            f"{n['reproduces']} of {own} thesis claims reproduce as printed, {n['substitute']} "
            f"only at a substitute setting, {n['does-not-reproduce']} do not"
        )
    if n["surrogate"]:  # a surrogate model's numbers are not a reproduction of the thesis' model
        parts.append(
            f"on the surrogate UAV model (not the thesis' own), {n['surrogate_holding']} of "
            f"{n['surrogate']} claims hold"
        )
    if n["diagnostics"]:
        k = n["diagnostics"]
        parts.append(f"{k} diagnostic number{'s' * (k != 1)} (no thesis statement) not counted")
    return "; ".join(parts) or "no claims"


def _relative(path, out_dir) -> str:
    """`path` relative to the report's folder where it lies in it (the folder can move)."""
    if out_dir is not None:
        try:
            return str(Path(path).resolve().relative_to(Path(out_dir).resolve()))
        except ValueError:
            pass
    return str(path)


def claims_document(reports, catalog=None, out_dir=None) -> dict:
    """The content of `claims.json`: per thesis figure run, its caption, the statuses of its
    claims and the claims; the printed design numbers; the other reproductions; the counts.

    `catalog`: figure number -> an object with ``caption``, ``statuses`` and ``verdict`` (the
    static table `jaxmrac.figures.CATALOG`, what the docs say); its entries are compared with
    the statuses computed here (``matches_docs``). `out_dir`: file paths are given relative
    to it."""
    figures: dict[str, dict] = {}
    design, other = [], []
    for r in reports:
        if not r.numbers:
            files = [_relative(q, out_dir) for p in r.paths for q in siblings(p)]
            other.append({"reproduction": r.figure, "files": files, "claims": []})
        for n in r.numbers:
            files = [_relative(q, out_dir) for p in r.paths for q in siblings(p)]
            own = [f for f in files if re.match(rf"fig0*{n}(?!\d)", Path(f).name)]
            figures[str(n)] = {"figure": n, "report": r.figure, "files": own or files,
                               "report_files": files, "claims": []}  # fmt: skip
        for c in r.claims:
            figs = r.figures_of(c)
            rec = claim_record(c, figs)
            if not r.numbers:
                other[-1]["claims"].append(rec)
            elif c.design:
                design.append({"report": r.figure, **rec})
            else:
                for n in figs:
                    figures[str(n)]["claims"].append(rec)
    for key, entry in figures.items():
        statuses = sorted(
            {c["status"] for c in entry["claims"] if not c["diagnostic"]}, key=STATUSES.index
        )
        entry["statuses"] = statuses
        info = (catalog or {}).get(int(key))
        if info is not None:
            entry["caption"] = info.caption
            entry["docs_statuses"] = list(info.statuses)
            entry["docs_verdict"] = info.verdict
            entry["matches_docs"] = set(statuses) == set(info.statuses)
    ordered = {k: figures[k] for k in sorted(figures, key=int)}
    return {
        "statuses": {
            "reproduces": "reproduces as printed",
            "substitute": "holds only at a documented substitute setting (see 'substitute')",
            "does-not-reproduce": "does not reproduce (see 'reason')",
            "surrogate": "runs on the labelled 45-state surrogate UAV model (Figs. 28-35), not "
            "the thesis' own; 'holds' says whether it holds there",
        },
        "summary": {**counts(reports), "line": summary_line(reports)},
        "figures": ordered,
        "design_numbers": design,
        "other_reproductions": other,
    }


def _md_cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_statuses(f: dict) -> str:
    parts = []
    for s in f["statuses"]:
        if s == "surrogate":
            sur = [c for c in f["claims"] if c["surrogate"] and not c["diagnostic"]]
            s += f" ({sum(c['holds'] for c in sur)} of {len(sur)} hold there)"
        parts.append(s)
    return ", ".join(parts) or "no thesis claim"


def _md_claim_row(c: dict) -> str:
    status = c["status"]
    if c["diagnostic"]:
        status = f"diagnostic ({status})" if status == "surrogate" else "diagnostic"
    elif status == "surrogate":
        status += ", holds" if c["holds"] else ", does not hold"
    detail = []
    if c["substitute"]:
        detail.append(f"substitute: {c['substitute']}")
    if c["reason"]:
        detail.append(f"reason: {c['reason']}")
    if c["note"] and c["note"] != c["reason"]:
        detail.append(c["note"])
    thesis = "" if c["thesis"] is None else c["thesis"]
    cells = (c["claim"], c["value_text"], thesis, status, "; ".join(detail))
    return "| " + " | ".join(_md_cell(x) for x in cells) + " |"


def claims_markdown(doc: dict) -> str:
    """`claims.md` from the `claims_document` `doc`."""
    head = (
        "| claim | jaxmrac | thesis | status | substitute / reason / note |\n|---|---|---|---|---|"
    )
    out = ["# Claims report", "", doc["summary"]["line"] + ".", ""]
    out += [f"- **{k}**: {v}" for k, v in doc["statuses"].items()]
    out += ["- **diagnostic**: a number with no thesis statement behind it (not counted)", ""]
    if doc["figures"]:
        out += ["## Thesis figures", "", "| Fig. | caption | status |", "|---|---|---|"]
        for key, f in doc["figures"].items():
            out.append(f"| {key} | {_md_cell(f.get('caption', ''))} | {_md_statuses(f)} |")
        out.append("")
    for key, f in doc["figures"].items():
        out += [f"### Fig. {key}: {f.get('caption', '')}", ""]
        out.append(f"Status: **{_md_statuses(f)}**. Files: "
                   + ", ".join(f"`{p}`" for p in f["files"]) + ".")  # fmt: skip
        if f.get("carried_over"):
            out[-1] += " (Carried over from this folder's earlier report: not rerun this time.)"
        shared = [p for p in f["report_files"] if not re.match(r"fig\d", Path(p).name)]
        if shared:  # files of the report that belong to no one figure
            out[-1] += " With them: " + ", ".join(f"`{p}`" for p in shared) + "."
        if "docs_verdict" in f:
            flag = "" if f["matches_docs"] else (
                f" **The statuses differ from the docs' ({', '.join(f['docs_statuses'])}).**")  # fmt: skip
            out.append(f"Docs: {f['docs_verdict']}{flag}")
        out += ["", head, *(_md_claim_row(c) for c in f["claims"]), ""]
    if doc["design_numbers"]:
        out += ["## Printed design numbers", "", head]
        out += [_md_claim_row(c) for c in doc["design_numbers"]]
        out.append("")
    if doc["other_reproductions"]:
        out += ["## Other reproductions (not thesis figures)", ""]
        for o in doc["other_reproductions"]:
            out += [f"### {o['reproduction']}", ""]
            out += ["Files: " + ", ".join(f"`{p}`" for p in o["files"]) + ".", ""]
            out += [head, *(_md_claim_row(c) for c in o["claims"]), ""]
    return "\n".join(out)


def write_claims(reports, out_dir, catalog=None, merge=False) -> tuple[Path, Path]:
    """Write `claims.json` and `claims.md` for `reports` into `out_dir`; returns their paths.

    `merge`: keep what a `claims.json` already in `out_dir` says of the reproductions not in
    `reports` (so that ``reproduce --figure 9`` into the folder of a ``--all`` run updates
    Figs. 9–10 and keeps the rest); the counts are then those of the merged report."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = claims_document(reports, catalog, out)
    pj, pm = out / "claims.json", out / "claims.md"
    if merge and pj.is_file():
        try:
            old = json.loads(pj.read_text())
        except (OSError, ValueError):
            old = None  # (unreadable: replaced)
        if isinstance(old, dict) and isinstance(old.get("figures"), dict):
            try:
                doc = merged_claims(doc, old, catalog)
            except (KeyError, TypeError, ValueError, AttributeError) as err:
                import warnings

                warnings.warn(
                    f"{pj} is not a claims report this jaxmrac can read ({err!r}): replaced by "
                    "this run's, without the figures it held",
                    RuntimeWarning,
                    stacklevel=2,
                )
    pj.write_text(
        json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False, default=_json_value) + "\n"
    )
    pm.write_text(claims_markdown(doc) + "\n")
    return pj, pm


def merged_claims(doc: dict, old: dict, catalog=None) -> dict:
    """`doc` (a `claims_document`) with the reproductions of `old` (an earlier `claims.json`)
    that `doc` does not hold, each marked ``"carried_over": true`` (and its figures' statuses
    compared with `catalog` anew), and the counts of the two together."""
    ran = {f["report"] for f in doc["figures"].values()}
    ran |= {d["report"] for d in doc["design_numbers"]}
    ran |= {o["reproduction"] for o in doc["other_reproductions"]}
    figs = {str(int(k)): {**f, "carried_over": True} for k, f in old["figures"].items()
            if f["report"] not in ran and str(int(k)) not in doc["figures"]}  # fmt: skip
    design = [{**d, "carried_over": True} for d in old.get("design_numbers") or []
              if d["report"] not in ran]  # fmt: skip
    other = [{**o, "carried_over": True} for o in old.get("other_reproductions") or []
             if o["reproduction"] not in ran]  # fmt: skip
    for k, f in figs.items():
        info = (catalog or {}).get(int(k))
        if info is not None:
            f.update(caption=info.caption, docs_statuses=list(info.statuses),
                     docs_verdict=info.verdict, matches_docs=set(f["statuses"]) == set(info.statuses))  # fmt: skip
    # the kept claims once each (a claim about two figures is listed under both)
    kept = {(f["report"], c["claim"]): c for f in figs.values() for c in f["claims"]}
    kept.update({(d["report"], d["claim"]): d for d in design})
    kept.update({(o["reproduction"], c["claim"]): c for o in other for c in o["claims"]})
    n = {k: v for k, v in doc["summary"].items() if k != "line"}
    for c in kept.values():
        if c["diagnostic"]:
            n["diagnostics"] += 1
            continue
        if c["status"] not in STATUSES:
            raise ValueError(f"unknown status {c['status']!r}")
        n[c["status"]] += 1
        n["thesis_claims"] += 1
        n["surrogate_holding"] += bool(c["surrogate"] and c["holds"])
    all_figs = {**doc["figures"], **figs}
    return {
        **doc,
        "summary": {**n, "line": _line(n)},
        "figures": {k: all_figs[k] for k in sorted(all_figs, key=int)},
        "design_numbers": doc["design_numbers"] + design,
        "other_reproductions": doc["other_reproductions"] + other,
    }
