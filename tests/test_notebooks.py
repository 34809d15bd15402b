"""Every notebook (jupytext percent-format `notebooks/*.py`) runs top to bottom in a real Jupyter
kernel (nbclient + ipykernel); each asserts something about its own result, so a wrong answer fails
here as well as a broken cell."""

from pathlib import Path

import jupytext  # the test extra installs jupytext, nbclient and ipykernel: missing is a failure
import nbclient
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("[0-9]*.py"))


def test_the_notebooks_are_there():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_a_kernel(path, tmp_path, monkeypatch):
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend, as in Jupyter
    nb = jupytext.read(path)
    assert any(c.cell_type == "code" and "assert" in c.source for c in nb.cells), "a notebook checks its result"
    assert not any(c.cell_type == "code" and "def f(" in c.source for c in nb.cells)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                 if "image/png" in o.get("data", {}))
    assert images >= 1, "the story is told with figures, shown inline"
