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
