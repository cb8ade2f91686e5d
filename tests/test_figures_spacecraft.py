"""Thesis Figs. 13–25 (flexible spacecraft): the reproductions run and their verdicts hold.

Each test pins, claim by claim (by name), which claims reproduce and which do not (see
docs/spacecraft.md), so a change in the model, the laws or the core that flips a verdict, or
renames or drops a claim, is noticed.
"""

from __future__ import annotations

import pytest
from helpers import assert_every_format

from jaxmrac import figures
from jaxmrac.figures import spacecraft_figs as F

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _every_format():
    """Each reproduction writes its figures in every format (png, pdf, svg)."""
    with figures.save_options(figures.FORMATS):
        yield


def _check(report, expected: dict[str, bool]):
    got = {c.name: c.reproduces for c in report.claims}
    assert got == expected, "\n".join(report.lines())
    assert_every_format(report.paths)
    return {c.name: c.value for c in report.claims}


def test_fig13_16(tmp_path):
    v = _check(
        F.reproduce_fig13_16(tmp_path),
        {
            "mu_bar for M = I3 (Lemma 2.2.1)": True,
            "Kr giving zero steady-state error": True,
            "Fig. 13 nominal, rigid: max |q - q_m| over t in [100, 200] s": True,
            "Fig. 13 cause: the same nominal on the linearised rigid model, "
            "max |q - q_m| (t > 50 s)": True,
            "Fig. 14 delay-line, rigid: max |q - q_m| over t >= 50 s (transient max)": True,
            "Fig. 15 Kim et al., flexible: max |q - q_m| over t in [100, 200] s": True,
            "Fig. 16 delay-line, flexible: max |q - q_m| over t >= 50 s": True,
        },
    )
    assert v["Fig. 13 nominal, rigid: max |q - q_m| over t in [100, 200] s"] > 1.0
    assert v["Fig. 16 delay-line, flexible: max |q - q_m| over t >= 50 s"] < 0.01


def test_fig17_18(tmp_path):
    v = _check(
        F.reproduce_fig17_18(tmp_path),
        {
            "Fig. 17: high-pass RMS of u_ad, unfiltered law (seed mean)": True,
            "Fig. 18/17: high-pass RMS of u_ad, filtered / unfiltered": True,
            "Fig. 18/17: high-pass RMS of W, filtered / unfiltered": True,
            "Fig. 18/17: high-pass RMS of the control u, filtered / unfiltered": True,
            "Fig. 18: RMS |q - q_m| over t >= 50 s, filtered (unfiltered; noise-free)": True,
        },
    )
    ratios = [x for name, x in v.items() if "filtered / unfiltered" in name]
    assert all(0.05 < r < 0.4 for r in ratios), ratios


def test_fig19_23(tmp_path):
    # M0, mu_bar, c, Fig. 20, Fig. 22 and Fig. 23 do not reproduce (docs/spacecraft.md)
    _check(
        F.reproduce_fig19_23(tmp_path),
        {
            "M0 of (2.29)": False,
            "mu_bar for M = M0": False,
            "c of (4.32), mu = 3, lambda_max = 1.5": False,
            "Fig. 19 linear rigid nominal: max |q - q_m|": True,
            "Fig. 20 nominal, nonlinear flexible: max |q - q_19|": False,
            "Fig. 21 adaptive (gamma_W2 = gamma_d = 0), Lambda = I: max |q - q_19|": True,
            "Fig. 22 adaptive (gamma_W2 = gamma_d = 0), Lambda = diag(1.2, 0.6, 1.2): "
            "max |q - q_19|": False,
            "Fig. 23 (gamma_d = 10, gamma_W2 = 5): max |q - q_19|, relative to Fig. 22": False,
            "Fig. 23 with forward-Euler weights (core rule): diverges at t (s)": True,
            "linearised inversion: max |q - q_19| over [50, 100] s, Figs. 21 / 22 / 23": True,
        },
    )


def test_fig24_25(tmp_path):
    # u_ad and W noise is cut; the noise in u itself is the nominal loop's
    _check(
        F.reproduce_fig24_25(tmp_path),
        {
            "Fig. 25/24: high-pass RMS of u_ad, filtered / unfiltered": True,
            "Fig. 25/24: high-pass RMS of W, filtered / unfiltered": True,
            "Fig. 25/24: high-pass RMS of the control u, filtered / unfiltered": False,
            "Fig. 24: RMS |q - q_19| over t >= 20 s, unfiltered (filtered; nominal alone)": True,
        },
    )
