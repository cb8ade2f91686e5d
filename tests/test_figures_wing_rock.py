"""Number-backed claims of thesis Figs. 7–12 (wing rock) and the (κ, μ) stability map."""

import math

import numpy as np
import pytest

import jaxmrac as jm


def _run(T=30.0, **kw):
    """As the figures run it: without the scenario's error bound, so a divergence is the state
    bound's (the default error bound stops the printed loop earlier, at 60° off: 8.8 s)."""
    kw = {"error_bound": math.inf, **kw}
    return jm.simulate(jm.scenarios.wing_rock(**kw), T, save=False, save_every=100)


def test_fig9_nominal_with_uncertainty_diverges():
    res = _run(adaptive=False)
    assert bool(res.diverged) and float(res.t_diverged) < 10.0


def test_fig9_delay_line_bounded_with_mu_85():
    late = jm.sim.metrics.MaxAbsError(t0=45.0)
    res = jm.simulate(jm.scenarios.wing_rock(mu=85.0, error_bound=math.inf), 60.0, save=False,
                      metrics={"late": late})  # fmt: skip
    assert not bool(res.diverged)
    # a regression value, not a thesis number: the largest roll-angle error over the run is
    # the transient's 42.0° (docs/wing_rock.md); 45° leaves 7 %
    transient = float(res.metrics.max_abs_error)
    assert transient < math.radians(45.0)
    # ultimately bounded, not merely finite (Theorem 2.3.1): over [45, 60] s the error has
    # settled to a tenth of the transient's (2.8° of 42°, measured)
    assert float(res.metrics["late"]) < 0.1 * transient


def test_fig9_printed_configuration_drifts_to_divergence():
    # Does not reproduce the thesis' "stabilises": an independent reimplementation (issue 3)
    # saw the printed κ = 8, μ = 70 drift to divergence within about 10–20 s, and so do we.
    res = _run()
    assert bool(res.diverged) and 10.0 < float(res.t_diverged) < 20.0


def test_fig11_observer_state_baseline_diverges_with_printed_sigma():
    assert bool(_run(basis="observer-states", sigma=0.005, mu=85.0).diverged)


def test_fig11_difference_is_sigma_not_basis():
    # Does not reproduce Fig. 11's reading: with equal σ both bases behave alike here.
    assert not bool(_run(basis="observer-states", sigma=5e-5, mu=85.0).diverged)
    assert bool(_run(basis="delay-line", sigma=0.005, mu=85.0).diverged)


def test_classical_state_mrac_with_full_state_tracks():
    # the state-feedback σ-MRAC sees the true state x: a sanity baseline that must be bounded
    res = _run(basis="state-mrac")
    assert not bool(res.diverged) and float(res.metrics.max_abs_error) < math.radians(5.0)


@pytest.mark.slow
def test_stability_map_edge_at_kappa_8():
    from jaxmrac.figures.wing_rock_figs import stability_map

    t_div, mub = stability_map(np.array([6.0, 8.0]), np.array([40.0, 70.0, 85.0]), T=60.0)
    # κ = 8: μ = 40, 70 diverge; μ = 85 (< μ̄ = 87.57) stays bounded
    assert np.isfinite(t_div[1, 0]) and np.isfinite(t_div[1, 1]) and np.isinf(t_div[1, 2])
    np.testing.assert_allclose(mub[1], 87.59, rtol=5e-3)  # thesis number


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, numbers",
    [
        ("reproduce_fig07_08", (7, 8)),
        ("reproduce_fig09_10", (9, 10)),
        ("reproduce_fig11_12", (11, 12)),
        ("reproduce_stability_map", ()),
    ],
)
def test_reproductions_write_every_format_with_the_catalogued_statuses(tmp_path, name, numbers):
    """Each wing-rock reproduction writes its figures as PNG, PDF and SVG (the claims report
    lists all three), and its claims have the statuses the catalog (the docs) gives."""
    from pathlib import Path

    from helpers import assert_every_format

    from jaxmrac import figures
    from jaxmrac.figures import wing_rock_figs

    with figures.save_options(figures.FORMATS):
        report = getattr(wing_rock_figs, name)(tmp_path)
    doc = figures._report.claims_document([report], figures.CATALOG, tmp_path)  # lists all three
    assert_every_format(report.paths)
    for n in numbers:
        fig = doc["figures"][str(n)]
        assert fig["matches_docs"], (n, fig["statuses"], figures.CATALOG[n].statuses)
        assert sorted({Path(f).suffix for f in fig["files"]}) == [".pdf", ".png", ".svg"]
    if not numbers:
        (other,) = doc["other_reproductions"]
        assert len(other["files"]) == 3 * len(report.paths)
