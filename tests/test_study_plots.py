"""Monte Carlo figures from a dataset (no mission is flown here: a synthetic dataset of the study's columns)."""

import numpy as np
import pandas as pd
import pytest

from flightsim_jax.studies.plots import write_figures
from flightsim_jax.studies.statistics import ellipse

pytest.importorskip("matplotlib")


def _dataset(n=400, seed=0):
    rng = np.random.default_rng(seed)
    apo = 185e3 + 80.0 * rng.standard_normal(n)
    df = pd.DataFrame({
        "sample": np.arange(n), "status": np.where(np.arange(n) % 50 == 7, 4, 0),
        "E5.time": 600.0 + 2.0 * rng.standard_normal(n),
        "E5.plus.apoapsis_altitude": apo, "E5.plus.periapsis_altitude": 185e3 - 0.5 * (apo - 185e3)
        + 40.0 * rng.standard_normal(n),
        "E5.plus.latitude": np.deg2rad(20.0 + 0.01 * rng.standard_normal(n)),
        "E5.plus.longitude": np.deg2rad(-60.0 + 0.02 * rng.standard_normal(n)),
        "final.eccentricity": 1e-4 * rng.random(n),
    })
    df.loc[df["status"] != 0, "E5.plus.apoapsis_altitude"] = 1e9  # failed samples: must be left out
    return df


def test_figures_are_written_from_the_successful_samples(tmp_path):
    df = _dataset()
    files = write_figures(df, tmp_path / "figures")
    names = sorted(f.name for f in files)
    assert names == ["apsides_ellipse.png", "ground_ellipse.png", "histograms.png", "scatter_matrix.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000


def test_failed_samples_are_left_out(tmp_path):
    """The figures of the dataset equal those of its successful rows alone, byte for byte (the failed rows sit
    at an apoapsis of 1e9 m: drawn, they would change every apsis figure)."""
    df = _dataset()
    with_failed = write_figures(df, tmp_path / "a")
    without = write_figures(df[df["status"] == 0], tmp_path / "b")
    for f, g in zip(with_failed, without):
        assert f.read_bytes() == g.read_bytes(), f.name
    e = ellipse(df.loc[df["status"] == 0, "E5.plus.apoapsis_altitude"],
                df.loc[df["status"] == 0, "E5.plus.periapsis_altitude"], sigma=3.0)
    assert 0.97 < e["inside"] <= 1.0  # the drawn 3-sigma ellipse holds ~98.89 % of these Gaussian samples
