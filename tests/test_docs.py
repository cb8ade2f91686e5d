"""The README's example runs as written (docs that do not run are worse than none)."""

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).parent.parent / "README.md"


@pytest.mark.slow
def test_readme_example_runs(capsys):
    code = re.search(r"## Using it\n\n```python\n(.*?)```", README.read_text(), re.S).group(1)
    ns = {}
    exec(compile(code, str(README), "exec"), ns)
    printed = capsys.readouterr().out.split()
    assert len(printed) >= 5  # the metrics, a user metric and a gradient were printed
    # the numbers its comments state: the LQR gain of the double integrator in closed form,
    # K = [sqrt(q1/r), sqrt(q2/r + 2 sqrt(q1/r))] with q = (20, 2), r = 5; mu_bar 87.57
    np.testing.assert_allclose(np.asarray(ns["K"])[0], [2.0, np.sqrt(0.4 + 4.0)], rtol=1e-10)
    assert float(ns["mubar"]) == pytest.approx(87.57, abs=0.005)
    # the gradient it prints against a central difference of its own cost
    h = 1e-2
    fd = (float(ns["cost"](1000.0 + h)) - float(ns["cost"](1000.0 - h))) / (2 * h)
    assert abs(fd) > 1e-9 and float(ns["jax"].grad(ns["cost"])(1000.0)) == pytest.approx(
        fd, rel=1e-5
    )
    assert ns["study"].n == 256 and ns["result"].history["cost"].shape[0] >= 5
