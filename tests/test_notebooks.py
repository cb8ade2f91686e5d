"""Every notebook's code cells run top to bottom in a fresh Python process (as a kernel would:
`jm.configure_cpu()` must come before JAX starts), with the Agg backend and no Jupyter, at the
reduced size of their `JAXMRAC_NOTEBOOK_SIZE` knob."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    nb = json.loads(path.read_text())
    code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    script = tmp_path / (path.stem + ".py")
    script.write_text(code)
    env = dict(os.environ, JAXMRAC_NOTEBOOK_SIZE="small", MPLBACKEND="Agg", JAXMRAC_NO_CACHE="1")
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert out.returncode == 0, f"{path.name} failed:\n{out.stderr[-4000:]}"
