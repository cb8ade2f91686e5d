"""Thesis Figs. 26–35 (flexible UAV): the reproductions run and their verdicts hold.

As for the other chapters, each test pins claim by claim which claims reproduce and which do
not (docs/flexible_uav.md), and which numbers come from the surrogate model, so a change that
flips a verdict or relabels a surrogate number as the thesis' is noticed.
"""

from __future__ import annotations

import pytest
from helpers import assert_every_format

from jaxmrac import figures
from jaxmrac.figures import uav_figs as F

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def _every_format():
    """Each reproduction writes its figures in every format (png, pdf, svg)."""
    with figures.save_options(figures.FORMATS):
        yield


def _check(report, expected: dict[str, tuple[bool, bool]]):
    got = {c.name: (c.reproduces, c.surrogate) for c in report.claims}
    assert got == expected, "\n".join(report.lines())
    assert_every_format(report.paths)
    return {c.name: c.value for c in report.claims}


def test_fig26_27(tmp_path):
    names = [
        "Table 1: max |eig(A.1) - printed|",
        "Table 2: max |eig(A.7, A.8) - printed| with A.8's short period 0.704",
        "U0 from A(1,4) = -g/U0 (g = 32.174 ft/s^2)",
        "U0 from the LQR fit of K (5.10), RMS-best",
        "U0 from the Kalman gain L (5.14), (h,h) Riccati entry",
        "K (5.10) by LQR, U0 = 58: max |K - K_printed|",
        "L (5.14) by Kalman, W = B*B*^T, 2nd measurement alpha: max |L - L_printed|",
        "Fig. 26 nominal, 4-state: max Re eig of the loop",
        "Fig. 26 nominal, 4-state: h(300 s) / h_c",
        "Fig. 27 nominal, 9-state: max Re eig of the loop",
        "Fig. 27 nominal, 9-state: h(300 s) / h_c",
        "(5.18): gain of h/de (9-state)",
        "(5.19): lateral poles cancelled by zeros, max distance",
    ]
    v = _check(F.reproduce_fig26_27(tmp_path), {n: (True, False) for n in names})
    assert abs(v["Fig. 26 nominal, 4-state: h(300 s) / h_c"] - 1.0) < 1e-3


def test_fig28_29(tmp_path):
    v = _check(
        F.reproduce_fig28_29(tmp_path),
        {
            "surrogate: its unmodeled eigenvalues vs Table 3's 36 non-rigid ones": (True, True),
            "M (5.20) vs M0/||M0||_F of (2.29), Q0 = I, alpha measurement": (True, False),
            "mu_bar (Lemma 2.2.1), printed M, Q0 = I": (False, False),
            "c of (4.32), Lambda_bar = 1.5, mu = 35, Q0 = I": (False, False),
            "surrogate: nominal loop's stability boundary in k (eigenvalues)": (True, True),
            "Fig. 28 nominal, k = 1: status": (True, True),
            "Fig. 29 adaptive (2.23), k = 1: status": (False, True),
            "surrogate: couplings k of the grid where nominal diverges and adaptive (2.23) "
            "does not": (False, True),
            "adaptive (2.23) with the modes off (k = 0, the 9-state model): max |h - h_m|": (
                True,
                True,
            ),
            MIXED: (True, True),
            GAMMA: (True, True),
        },
    )
    assert 0.8 < v["surrogate: nominal loop's stability boundary in k (eigenvalues)"] < 1.0
    # the diagnostics behind docs/flexible_uav.md's explanation
    assert v[MIXED] == "error_bound (ok)"
    assert v[GAMMA] == "error_bound / error_bound / ok"


MIXED = (
    "41-surrogate, k = 1: status with the printed L, M and a q-measuring plant "
    "(alpha-measuring: consistent)"
)
GAMMA = "41-surrogate, k = 1.5: adaptive (2.23) status for gamma = 1000 / 10 / 0.1"


def test_fig30_31(tmp_path):
    v = _check(
        F.reproduce_fig30_31(tmp_path),
        {
            "Fig. 30: high-pass RMS of u_ad, unfiltered (seed mean)": (True, True),
            "Fig. 31/30: high-pass RMS of u_ad, filtered / unfiltered": (True, True),
            "Fig. 31/30: high-pass RMS of W, filtered / unfiltered": (True, True),
            "Fig. 31/30: high-pass RMS of the control u, filtered / unfiltered": (True, True),
            "Fig. 31: RMS |h - h_m| over t >= 10 s, filtered / noise-free": (False, True),
        },
    )
    assert 0.05 < v["Fig. 31/30: high-pass RMS of u_ad, filtered / unfiltered"] < 0.3


def test_fig32_35(tmp_path):
    _check(
        F.reproduce_fig32_35(tmp_path),
        {
            "Fig. 32 (gamma_W2 = 0), Lambda = diag(1.5, 0.8, 1.3): status": (False, True),
            "Fig. 33 (gamma_W2 = 10): RMS |h - h_m| over t >= 10 s, relative to the nominal "
            "loop with the same Lambda": (True, True),
            "Fig. 34: high-pass RMS of u_ad, unfiltered (seed mean)": (True, True),
            "Fig. 35/34: high-pass RMS of u_ad, filtered / unfiltered": (True, True),
            "Fig. 35/34: high-pass RMS of W, filtered / unfiltered": (True, True),
            "Fig. 35/34: high-pass RMS of the control u, filtered / unfiltered": (True, True),
            "Fig. 35: RMS |h - h_m| over t >= 10 s, filtered / noise-free": (False, True),
        },
    )
