"""Every notebook executes headless without error (so none can rot), from a working directory
that is not the notebooks folder (so none depends on where it is opened from)."""

from __future__ import annotations

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))

#: Tag of the code cells holding a tutorial problem's user code (notebooks/make_notebooks.py).
PROBLEM_TAG = "tutorial-problem"


def test_notebooks_exist():
    assert len(NOTEBOOKS) >= 1
    assert "00_your_own_problem.ipynb" in {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path: Path, tmp_path: Path):
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), \
        "notebooks are stored without outputs"
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    for cell in nb.cells:  # a tutorial problem ends with its figure, drawn once
        if PROBLEM_TAG in cell.get("metadata", {}).get("tags", []):
            images = [o for o in cell.outputs if "image/png" in o.get("data", {})]
            assert len(images) == 1, cell.source
