"""Every notebook executes top to bottom, including the claim checks in its cells."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
#: Smaller runs of the notebooks whose full run takes minutes; the docs build (in CI too)
#: executes them in full, with the claim checks that only hold there.
QUICK = {"11_fair_comparison": {"PMCTL_STUDY_PLANTS": "20", "PMCTL_T_END": "4"}}


def test_notebooks_are_found_and_stored_without_outputs():
    assert len(NOTEBOOKS) >= 8
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert cell.outputs == [], f"{path.name} is stored with outputs"
                assert cell.execution_count is None


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch):
    for name, value in QUICK.get(path.stem, {}).items():
        monkeypatch.setenv(name, value)          # the kernel inherits the environment
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    outputs = [out for cell in nb.cells if cell.cell_type == "code" for out in cell.outputs]
    assert [out for out in outputs if out.output_type == "error"] == []
    # every notebook shows its figure as an image (the docs gallery renders these outputs)
    assert any("image/png" in out.get("data", {}) for out in outputs), f"{path.name}: no figure"
