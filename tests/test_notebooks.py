"""Every notebook (jupytext percent-format `notebooks/*.py`) runs top to bottom in a real Jupyter
kernel (nbclient + ipykernel); each asserts something about its own result, so a wrong answer fails
here as well as a broken cell."""

import os
from pathlib import Path

import jupytext  # the test extra installs jupytext, nbclient and ipykernel: missing is a failure
import nbclient
import pytest

EMBEDDED = {"07"}  # needs the ARM toolchain and QEMU, as the other embedded tests do
NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("[0-9]*.py"))


def test_the_notebooks_are_there():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_a_kernel(path, tmp_path, monkeypatch):
    if path.name[:2] in EMBEDDED:
        from quadopt.codegen.firmware import toolchain
        missing = [t for t, found in toolchain().items() if not found]
        if missing and not os.environ.get("QUADOPT_REQUIRE_EMBEDDED"):
            pytest.skip(f"toolchain missing: {missing}")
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
