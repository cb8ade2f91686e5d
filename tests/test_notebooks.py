"""Every notebook runs top to bottom in a fresh Jupyter kernel (nbclient, the engine behind
`jupyter nbconvert --execute`), at the reduced size of its `JAXMRAC_NOTEBOOK_SIZE` knob, with the
compilation cache off so that each run compiles what it uses. A cell that raises fails the test
with the cell's source and the kernel's traceback."""

import json
import sys
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_notebooks_are_committed_without_outputs():
    # README.md: outputs would go stale with every change of the library, so none are committed.
    for path in NOTEBOOKS:
        raw = json.loads(path.read_text())
        no_id = [i for i, c in enumerate(raw["cells"]) if "id" not in c]
        assert not no_id, f"{path.name}: cells {no_id} have no id (nbformat 4.5 requires one)"
        nb = nbformat.read(path, as_version=4)
        nbformat.validate(nb)
        stale = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and c.outputs]
        assert not stale, f"{path.name}: cells {stale} carry outputs; strip them before committing"


def _this_python_kernel(folder: Path) -> str:
    """A kernelspec in `folder` that starts this interpreter's ipykernel (found first through
    JUPYTER_PATH, so that a user's own "python3" kernelspec cannot run another Python)."""
    spec = folder / "kernels" / "jaxmrac-tests"
    spec.mkdir(parents=True)
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    spec.joinpath("kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": "jaxmrac tests", "language": "python"})
    )
    return spec.name


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    # The kernel is a child process and inherits this environment.
    monkeypatch.setenv("JAXMRAC_NOTEBOOK_SIZE", "small")
    monkeypatch.setenv("JAXMRAC_NO_CACHE", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend, as in Jupyter
    monkeypatch.setenv("JUPYTER_PATH", str(tmp_path / "jupyter"))
    kernel = _this_python_kernel(tmp_path / "jupyter")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name=kernel,  # (seconds per cell)
                            resources={"metadata": {"path": str(tmp_path)}})  # fmt: skip
    try:
        client.execute()
    except CellExecutionError as err:
        pytest.fail(f"{path.name} failed:\n{str(err)[-4000:]}")
    ran = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in ran), f"{path.name}: a code cell did not run"
    if path.name == "tuning.ipynb":  # the tuning curves (a Figure, the cell's value) are shown
        cell = next(c for c in ran if "result.plot()" in c.source)
        assert any("image/png" in o.get("data", {}) for o in cell.outputs), cell.outputs
