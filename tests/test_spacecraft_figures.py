"""Thesis Figs. 13–25 (flexible spacecraft): the reproductions run and their verdicts hold.

Each test pins which claims reproduce and which do not (see docs/spacecraft.md), so a change
in the model, the laws or the core that flips a verdict is noticed.
"""

from __future__ import annotations

import pytest

from jaxmrac.figures import spacecraft_figs as F

pytestmark = pytest.mark.slow


def _verdicts(report):
    return {c.name.split(":")[0]: c.reproduces for c in report.claims}


def _check(report, expected):
    got = [c.reproduces for c in report.claims]
    assert got == expected, "\n".join(report.lines())
    for p in report.paths:
        assert p.exists() and p.stat().st_size > 10_000


def test_fig13_16(tmp_path):
    rep = F.reproduce_fig13_16(tmp_path)
    _check(rep, [True] * 7)
    c = {x.name: x.value for x in rep.claims}
    assert c["Fig. 13 nominal, rigid: max |q - q_m| over t in [100, 200] s"] > 1.0
    assert c["Fig. 16 delay-line, flexible: max |q - q_m| over t >= 50 s"] < 0.01


def test_fig17_18(tmp_path):
    rep = F.reproduce_fig17_18(tmp_path)
    _check(rep, [True] * 5)
    ratios = [c.value for c in rep.claims if "filtered / unfiltered" in c.name]
    assert all(0.05 < r < 0.4 for r in ratios), ratios


def test_fig19_23(tmp_path):
    rep = F.reproduce_fig19_23(tmp_path)
    # M0, mu_bar, c, Fig. 20, Fig. 22 and Fig. 23 do not reproduce (docs/spacecraft.md)
    _check(rep, [False, False, False, True, False, True, False, False, True, True])


def test_fig24_25(tmp_path):
    rep = F.reproduce_fig24_25(tmp_path)
    # u_ad and W noise is cut; the noise in u itself is the nominal loop's
    _check(rep, [True, True, False, True])


def test_figure_mapping():
    assert sorted(F.FIGURE_FUNCTIONS) == list(range(13, 26))
    for name in F.FIGURE_FUNCTIONS.values():
        assert callable(getattr(F, name))
