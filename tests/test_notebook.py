"""The notebooks walk through the library from Python; each must run top to bottom.

``targeting.ipynb`` targets and optimises the two small Hohmann decks beside it, the decks ``test_targeting.py``
and ``test_optimization.py`` solve; ``dispersion_study.ipynb`` runs a Monte Carlo study of
``tests/data/burn_to_apoapsis.toml`` (statistics, figures, LinCov beside it), whose LinCov Jacobian
``test_lincov.py`` compiles too. The kernels inherit the persistent compilation cache (``conftest.py`` exports it),
so whichever runs second reuses the other's compiled programs."""

import json
import os
from pathlib import Path

import nbformat
import numpy as np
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


def test_dispersion_study_notebook_executes(monkeypatch):
    """The dispersion-study notebook runs top to bottom; its summary line holds what it must show. The kernel's
    study uses the tests' persistent compilation cache, or none when the tests run without one."""
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR") if os.environ.get("FLIGHTSIM_TEST_JAX_CACHE") else None
    monkeypatch.setenv("FLIGHTSIM_JAX_CACHE", cache or "off")  # run_study's cache: the tests' one, or none
    outputs, images = _execute("dispersion_study.ipynb")
    line = next(ln for ln in outputs.splitlines() if ln.startswith("STUDY_SUMMARY "))
    summary = json.loads(line[len("STUDY_SUMMARY "):])
    assert summary["samples"] == 32 and summary["completed"] == 32
    assert summary["figures"] == ["histograms.png", "scatter_matrix.png", "apsides_ellipse.png", "ground_ellipse.png"]
    assert images == 4
    for name, c in summary["comparison"].items():
        # common random numbers: LinCov's J S_x J^T against the sample sigma of the same draws (nonlinearity only;
        # measured 3.4e-3 at most, MECO.time); the plain LinCov sigma within 3 standard errors of the Monte Carlo's
        # (sigma / sqrt(2 (N - 1)); measured at most 0.24, MECO.plus.inertial_speed)
        assert abs(c["mc_sigma"] / c["crn_sigma"] - 1.0) < 1e-2, name
        assert abs(c["lincov_sigma"] / c["mc_sigma"] - 1.0) < 3.0 / np.sqrt(2 * (summary["completed"] - 1)), name
