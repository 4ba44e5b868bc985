"""The notebooks walk through the library from Python; each must run top to bottom.

``targeting.ipynb`` targets and optimises the two small Hohmann decks beside it, the decks ``test_targeting.py``
and ``test_optimization.py`` solve: its kernel inherits the persistent compilation cache (``conftest.py`` exports
it), so whichever runs second reuses the other's compiled Jacobians."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def _execute(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    texts = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    return texts, images


def test_notebook_executes():
    outputs, _ = _execute("four_stage_mission.ipynb")
    assert "parking orbit:" in outputs and "final orbit:" in outputs


def test_targeting_notebook_executes():
    """It runs, both studies report convergence, and it draws its figure (the precision of the results is the business
    of test_targeting.py and test_optimization.py, which solve the same decks)."""
    outputs, images = _execute("targeting.ipynb")
    assert "converged after" in outputs and "converged (feasible optimum)" in outputs, outputs
    assert images == 1
