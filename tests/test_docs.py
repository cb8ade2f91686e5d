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


def test_docstrings_have_no_control_characters():
    # a "\t" or "\b" in a docstring that is not raw (r"""...""") turns LaTeX's \text or \bar
    # into a tab or a backspace: help() shows "$[<TAB>ext{low}, ...]$"
    import importlib
    import inspect
    import pkgutil

    import jaxmrac

    bad = []
    for m in pkgutil.walk_packages(jaxmrac.__path__, "jaxmrac."):
        if m.name.endswith("__main__"):
            continue
        mod = importlib.import_module(m.name)
        objs = [mod, *vars(mod).values()]
        objs += [v for o in list(objs) if inspect.isclass(o) for v in vars(o).values()]
        for o in objs:
            doc = o.__doc__ if isinstance(getattr(o, "__doc__", None), str) else ""
            if any(c in doc for c in "\t\a\b\f\v"):
                bad.append(f"{m.name}: {getattr(o, '__qualname__', o)}")
    assert not bad, sorted(set(bad))
