"""The figure registry (`jaxmrac.figures.FIGURES`) and what importing the figures does not do."""

import subprocess
import sys
import textwrap

import pytest

from jaxmrac import figures


def test_every_thesis_figure_6_to_35_has_one_reproduction():
    assert sorted(figures.FIGURES) == list(range(6, 36))
    for n in figures.FIGURES:
        assert callable(figures.get(n))
    for target in figures.EXTRAS.values():
        assert callable(figures.load(target))
    with pytest.raises(ValueError, match="figure=99 has no reproduction"):
        figures.get(99)


def test_importing_the_figures_leaves_the_matplotlib_backend_alone():
    code = textwrap.dedent(
        """
        import matplotlib
        matplotlib.use("svg")
        import jaxmrac.figures, jaxmrac.figures.fig06
        import jaxmrac.figures.wing_rock_figs, jaxmrac.figures.spacecraft_figs
        import jaxmrac.figures.uav_figs, jaxmrac.figures.montecarlo_maps, jaxmrac.plotting
        print(matplotlib.get_backend())
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "svg"


# ------------------------------------------------------------------ captions and claim statuses


def test_every_thesis_figure_has_a_caption_and_a_claim_status_without_running_it():
    """The static catalog (no simulation): each figure 6–35 has a one-line caption and at
    least one status of `figures.STATUSES`; the surrogate UAV figures are the only ones
    labelled 'surrogate', and a figure with a 'substitute' claim says which setting."""
    assert figures.STATUSES == ("reproduces", "substitute", "does-not-reproduce", "surrogate")
    assert sorted(figures.CATALOG) == sorted(figures.FIGURES) == list(range(6, 36))
    for n, info in figures.CATALOG.items():
        assert info.caption and "\n" not in info.caption and not info.caption.startswith("Fig")
        assert info.statuses and set(info.statuses) <= set(figures.STATUSES), n
        assert info.verdict, n
        assert ("surrogate" in info.statuses) == (n >= 28), n
        if "substitute" in info.statuses:
            assert "instead of" in info.verdict, n
    assert figures.CATALOG[9].statuses == ("reproduces", "does-not-reproduce", "substitute")
    assert "mu = 85" in figures.CATALOG[9].verdict
    assert set(figures.EXTRA_CAPTIONS) == set(figures.EXTRAS)


def test_claim_status_is_derived_from_the_verdict_the_substitute_and_the_surrogate():
    C = figures.Claim
    assert C("a", 1.0, "x").status == "reproduces"
    assert C("a", 1.0, "x", substitute="mu = 85 instead of 70").status == "substitute"
    failed = C("a", 1.0, "x", reproduces=False, note="how", reason="why")
    assert failed.status == "does-not-reproduce" and failed.why_not == "why"
    assert C("a", 1.0, "x", reproduces=False, note="how").why_not == "how"
    assert C("a", 1.0, "x", reproduces=False, substitute="s").status == "does-not-reproduce"
    assert C("a", 1.0, "x", reproduces=False, surrogate=True).status == "surrogate"
    assert C("a", 1.0, None).diagnostic and not C("a", 1.0, "x").diagnostic


def _reports(tmp_path):
    import numpy as np

    C, R = figures.Claim, figures.FigureReport
    png = tmp_path / "fig09.png"
    png.write_bytes(b"")
    return [
        R("9-10", [png], [
            C("nominal diverges (t_div, s)", 6.0, "goes unstable"),
            C("printed mu = 70 bounded", np.bool_(False), "stabilises", reproduces=False,
              reason="diverges at t = 14.6 s"),
            C("mu = 85 bounded", True, "stabilises", substitute="mu = 85 instead of 70"),
            C("printed mu = 70: divergence time", float("inf"), None, note="a diagnostic"),
        ]),
        R("28-29", [], [
            C("Fig. 28 nominal: status", "error_bound", "goes unstable", np.bool_(True),
              surrogate=True),
            C("Fig. 29 adaptive: status", "error_bound", "tracks", reproduces=False,
              surrogate=True, reason="diverges faster"),
            C("mu_bar", np.float64(601.1), 98.3, reproduces=False, reason="Q0", design=True),
        ]),
        R("stability map", [], [C("smallest bounded mu", float("nan"), None)]),
    ]  # fmt: skip


def test_claims_report_is_complete_strict_json_and_markdown(tmp_path):
    import json

    reports = _reports(tmp_path)
    pj, pm = figures.write_claims(reports, tmp_path, figures.CATALOG)
    assert (pj.name, pm.name) == ("claims.json", "claims.md")

    def no_constants(name):  # NaN / Infinity are not JSON
        raise AssertionError(f"{name} in claims.json")

    doc = json.loads(pj.read_text(), parse_constant=no_constants)
    assert sorted(doc["figures"], key=int) == ["9", "10", "28", "29"]
    keys = {"claim", "value", "thesis", "status", "holds", "substitute", "reason", "note",
            "surrogate", "diagnostic", "design_number", "figures"}  # fmt: skip
    f9 = doc["figures"]["9"]
    assert f9["caption"] == figures.CATALOG[9].caption and f9["files"] == ["fig09.png"]
    assert [c["status"] for c in f9["claims"]] == [
        "reproduces", "does-not-reproduce", "substitute", "reproduces"]  # fmt: skip
    assert all(keys <= set(c) for c in f9["claims"])
    assert (
        f9["claims"][1]["reason"] == "diverges at t = 14.6 s" and f9["claims"][1]["value"] is False
    )
    assert f9["claims"][2]["substitute"] == "mu = 85 instead of 70"
    assert f9["claims"][3]["value"] == "inf" and f9["claims"][3]["diagnostic"]
    assert f9["statuses"] == ["reproduces", "substitute", "does-not-reproduce"]
    assert f9["matches_docs"] and doc["figures"]["10"]["matches_docs"]
    assert [c["claim"] for c in doc["figures"]["28"]["claims"]] == ["Fig. 28 nominal: status"]
    f29 = doc["figures"]["29"]["claims"]
    assert [(c["status"], c["holds"]) for c in f29] == [("surrogate", False)]
    assert [c["claim"] for c in doc["design_numbers"]] == ["mu_bar"]
    assert doc["design_numbers"][0]["value"] == 601.1
    assert doc["other_reproductions"][0]["claims"][0]["value"] == "nan"
    s = doc["summary"]
    assert (s["reproduces"], s["substitute"], s["does-not-reproduce"]) == (1, 1, 2)
    assert (s["surrogate"], s["surrogate_holding"], s["diagnostics"]) == (2, 1, 2)
    assert "1 only at a substitute setting" in s["line"] and "1 of 2 claims hold" in s["line"]
    md = pm.read_text()
    assert "### Fig. 9: " + figures.CATALOG[9].caption in md
    assert "substitute: mu = 85 instead of 70" in md and "reason: diverges faster" in md
    assert "surrogate (1 of 2 hold there)" not in md  # per figure: 28 holds, 29 does not
    assert "surrogate (1 of 1 hold there)" in md and "surrogate (0 of 1 hold there)" in md


def test_fig06_claims_have_the_catalogued_statuses(tmp_path):
    from helpers import assert_every_format

    from jaxmrac.figures import fig06

    with figures.save_options(figures.FORMATS, dpi=100):  # each format, listed in the report
        report = fig06.reproduce(tmp_path)
    doc = figures._report.claims_document([report], figures.CATALOG, tmp_path)
    assert_every_format(report.paths, min_bytes=5_000)
    assert doc["figures"]["6"]["files"] == [f"fig06_mu_bar_vs_kappa.{f}" for f in figures.FORMATS]
    assert doc["figures"]["6"]["matches_docs"], doc["figures"]["6"]
    assert [c["status"] for c in doc["design_numbers"]] == ["does-not-reproduce"]


# ------------------------------------------------------------------------------ saving figures


def test_save_writes_each_format_at_the_chosen_resolution(tmp_path):
    import struct

    from jaxmrac.figures import _plot

    magic = {"png": b"\x89PNG", "pdf": b"%PDF", "svg": b"<?xml"}
    for fmt in _plot.FORMATS:
        fig, ax = _plot.figure(figsize=(2.0, 1.0))
        ax.plot([0, 1], [0, 1])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("y (m)")
        with figures.save_options(fmt, dpi=50):
            path = _plot.save(fig, tmp_path / fmt, "tiny.png")  # the suffix follows the format
        assert path == tmp_path / fmt / f"tiny.{fmt}"
        assert path.read_bytes().startswith(magic[fmt]), fmt
        if fmt == "pdf":
            assert b"CreationDate" not in path.read_bytes()
    width, height = struct.unpack(">II", (tmp_path / "png" / "tiny.png").read_bytes()[16:24])
    assert (width, height) == (100, 50)
    p = _plot.save(fig, tmp_path, "explicit", format="svg")  # outside any save_options
    assert p.suffix == ".svg" and _plot.save(fig, tmp_path, "default").suffix == ".png"
    with figures.save_options("svg,png"):  # several formats: the first is returned
        p = _plot.save(fig, tmp_path / "two", "tiny")
        assert p.suffix == ".svg" and _plot.siblings(p) == [p, p.with_suffix(".png")]
    assert p.with_suffix(".png").read_bytes().startswith(magic["png"])
    assert not p.with_suffix(".pdf").exists()
    with pytest.raises(ValueError, match="format must be one of"):
        figures.save_options("jpg").__enter__()
    with pytest.raises(ValueError, match="format must be one of"):
        figures.save_options("png,jpg").__enter__()
    with pytest.raises(ValueError, match="format must be one of"):
        figures.save_options(None).__enter__()
    for dpi in (0, 100_000):  # (the latter: out of memory after the figure's work, before)
        with pytest.raises(ValueError, match=r"dpi must be an integer in \[1, 2400\]"):
            _plot.save(fig, tmp_path, "x", dpi=dpi)


def test_readme_reproduction_table_is_the_generated_one(tmp_path):
    """The README's table is `reproduction_table` of the catalog (regenerate it with
    ``python -m jaxmrac.figures._readme figures/claims.json README.md``), one row per figure."""
    from pathlib import Path

    from jaxmrac.figures import _readme

    readme = Path(__file__).parent.parent / "README.md"
    table = _readme.reproduction_table(_readme.catalog_figures())
    assert _readme.readme_table(readme) == table
    assert [r.split("|")[1].strip() for r in table.splitlines()[2:]] == [
        str(n) for n in range(6, 36)
    ]
    # the updater rewrites only what is between the markers
    copy = tmp_path / "README.md"
    copy.write_text(f"before\n{_readme.START}\nstale row\n{_readme.END}\nafter\n")
    assert _readme.update_readme(copy, _readme.catalog_figures())
    text = copy.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "stale" not in text
    # a report of a partial run, or one whose statuses moved, is refused (rows would go, or
    # the table would show the catalog's statuses over the run's)
    full = {k: dict(f, docs_statuses=f["statuses"], matches_docs=True)
            for k, f in _readme.catalog_figures().items()}  # fmt: skip
    _readme.check_report(full)
    with pytest.raises(ValueError, match=r"lacks figure\(s\) 6, 7, 8, 11"):
        _readme.check_report(
            {k: full[k] for k in ("9", "10")} | {str(n): full[str(n)] for n in range(12, 36)}
        )
    moved = dict(full, **{"9": dict(full["9"], statuses=["reproduces"], matches_docs=False)})
    with pytest.raises(ValueError, match=r"Fig\. 9: computed reproduces, catalog"):
        _readme.check_report(moved)


def test_the_conventions_check_finds_titles_missing_units_and_overlaps():
    """`_plot.conventions` (run on every figure `save` writes; `tests/conftest.py` asserts it
    finds nothing) finds each thing it looks for, and nothing in a figure that follows them."""
    from jaxmrac.figures import _plot

    def fig_with(**kw):
        fig, (a, b) = _plot.figure(2, 1, figsize=(4.0, 4.0))
        for ax in (a, b):
            ax.plot([0, 1], [0, 1e5])
            ax.set_xlabel("t (s)")
            ax.set_ylabel(kw.get("ylabel", "h (ft)"))
        if "title" in kw:
            a.set_title(kw["title"])
        if "suptitle" in kw:
            fig.suptitle(kw["suptitle"])
        if "ticks" in kw:  # many long horizontal tick labels on a narrow axis
            b.set_xticks(np.linspace(0, 1, 20), [f"label {i}" for i in range(20)])
        if "cbar" in kw:
            fig.colorbar(a.scatter([0, 1], [0, 1], c=[0, 1]), ax=a, label=kw["cbar"])
        return fig

    import numpy as np

    assert _plot.conventions(fig_with()) == []
    assert _plot.conventions(fig_with(title="nominal loop")) == []  # a panel's name is fine
    assert _plot.conventions(fig_with(cbar="ISE (rad² s)")) == []
    assert _plot.conventions(fig_with(title="Fig. 9: wing rock")) == [
        "axes 0: title 'Fig. 9: wing rock' names the figure"
    ]
    assert _plot.conventions(fig_with(suptitle="Fig. 9")) == ["suptitle 'Fig. 9'"]
    missing = _plot.conventions(fig_with(ylabel="altitude"))
    assert missing == [f"axes {i}: y label 'altitude' has no unit" for i in (0, 1)]
    assert _plot.conventions(fig_with(ylabel="h ()")) != []  # empty parentheses are no unit
    assert _plot.conventions(fig_with(cbar="ISE")) == ["axes 2: y label 'ISE' has no unit"]
    assert _plot.conventions(fig_with(ticks=True)) == ["axes 1: x tick labels overlap"]
    assert _plot.conventions(fig_with(ylabel="e(t)")) != []  # a function's argument, no unit
    assert _plot.conventions(fig_with(title="Figure 3")) != []
    assert _plot.conventions(fig_with(title="fighter, nominal")) == []

    fig, ax = _plot.figure(figsize=(4.0, 3.0))  # a twin: its hidden shared axis is not checked
    ax.plot([0, 1], [0, 1])
    ax.set(xlabel="t (s)", ylabel="h (ft)")
    ax.twinx().set_ylabel("u (deg)")
    ax.set_title("Fig. 3", loc="left")  # a figure title on the left is one too
    fig.supylabel("altitude")
    assert _plot.conventions(fig) == ["supylabel 'altitude' has no unit",
                                      "axes 0: title 'Fig. 3' names the figure"]  # fmt: skip
    fig, ax = _plot.figure(figsize=(4.0, 3.0))  # an image panel, axes off
    ax.imshow(np.eye(3))
    ax.axis("off")
    assert _plot.conventions(fig) == []
    fig, ax = _plot.figure(figsize=(1.5, 3.0))  # minor labels of a short log axis collide
    ax.semilogx([1.0, 9.0], [0.0, 1.0])
    ax.set(xlabel="f (Hz)", ylabel="g (–)")
    ax.set_xlim(1.0, 9.0)
    ax.set_xticks(np.arange(2.0, 10.0), [f"{i}×10⁰" for i in range(2, 10)], minor=True)
    assert "axes 0: x tick labels overlap" in _plot.conventions(fig)
