"""The notebooks run top to bottom: the bundled mission from Python, and a dispersion study (Monte Carlo, statistics,
figures, LinCov)."""

import os
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "four_stage_mission.ipynb"


def test_notebook_executes():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3").execute()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "parking orbit:" in outputs and "final orbit:" in outputs


DISPERSION_NOTEBOOK = NOTEBOOK.parent / "dispersion_study.ipynb"


def test_dispersion_study_notebook_executes(monkeypatch):
    """The dispersion-study notebook (Monte Carlo of ``tests/data/burn_to_apoapsis.toml``, its statistics and
    figures, LinCov beside it) runs top to bottom; its summary line holds what it must show. The kernel's study
    uses the tests' persistent compilation cache (``tests/conftest.py``), where ``test_lincov.py`` compiles the
    same Jacobian (``deck_lincov`` of the same deck)."""
    import json

    import numpy as np

    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR") if os.environ.get("FLIGHTSIM_TEST_JAX_CACHE") else None
    monkeypatch.setenv("FLIGHTSIM_JAX_CACHE", cache or "off")  # run_study's cache: the tests' one, or none
    nb = nbformat.read(DISPERSION_NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(DISPERSION_NOTEBOOK.parent)}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    line = next(ln for ln in text.splitlines() if ln.startswith("STUDY_SUMMARY "))
    summary = json.loads(line[len("STUDY_SUMMARY "):])
    assert summary["samples"] == 32 and summary["completed"] == 32
    assert summary["figures"] == ["histograms.png", "scatter_matrix.png", "apsides_ellipse.png", "ground_ellipse.png"]
    pngs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if "image/png" in o.get("data", {})]
    assert len(pngs) == 4
    for name, c in summary["comparison"].items():
        # common random numbers: LinCov's J S_x J^T against the sample sigma of the same draws (nonlinearity only;
        # measured 3.4e-3 at most, MECO.time); the plain LinCov sigma within 3 standard errors of the Monte Carlo's
        # (sigma / sqrt(2 (N - 1)); measured at most 0.24, MECO.plus.inertial_speed)
        assert abs(c["mc_sigma"] / c["crn_sigma"] - 1.0) < 1e-2, name
        assert abs(c["lincov_sigma"] / c["mc_sigma"] - 1.0) < 3.0 / np.sqrt(2 * (summary["completed"] - 1)), name
