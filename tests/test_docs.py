"""The README's example runs as written (docs that do not run are worse than none)."""

import re
from pathlib import Path

import pytest

README = Path(__file__).parent.parent / "README.md"


@pytest.mark.slow
def test_readme_example_runs(capsys):
    code = re.search(r"## Using it\n\n```python\n(.*?)```", README.read_text(), re.S).group(1)
    exec(compile(code, str(README), "exec"), {})
    printed = capsys.readouterr().out.split()
    assert len(printed) >= 5  # the metrics, a user metric and a gradient were printed
