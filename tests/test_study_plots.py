"""Monte Carlo figures from a dataset (no mission is flown here: a synthetic dataset of the study's columns)."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from flightsim_jax.studies.plots import GROUND_ALTITUDE, targets, write_figures
from flightsim_jax.studies.statistics import ellipse

pytest.importorskip("matplotlib")

MU = 3.986004418e14  # [m^3/s^2]
STATISTICS_FIGURES = ("histograms.png", "scatter_matrix.png", "apsides_ellipse.png", "ground_ellipse.png")
"""The figures of the statistics, drawn from the successful samples only."""


def _dataset(n=400, seed=0):
    rng = np.random.default_rng(seed)
    thrust = 1.0 + 0.007 * rng.standard_normal(n)  # the dispersed input that drives the apoapsis
    apo = 185e3 + 80.0 * (thrust - 1.0) / 0.007 + 10.0 * rng.standard_normal(n)
    df = pd.DataFrame({
        "sample": np.arange(n), "chunk": np.zeros(n, np.int64), "status": np.where(np.arange(n) % 50 == 7, 4, 0),
        "t_final": 3000.0 + rng.standard_normal(n),
        "events.E1.propulsion.thrust_vac": 1.0e7 * thrust,
        "events.E1.atmosphere.density_scale": 1.0 + 0.03 * rng.standard_normal(n),
        "E5.time": 600.0 + 2.0 * rng.standard_normal(n), "E5.steps": np.full(n, 40),
        "E5.plus.apoapsis_altitude": apo, "E5.plus.periapsis_altitude": 185e3 - 0.5 * (apo - 185e3)
        + 40.0 * rng.standard_normal(n),
        "E5.plus.latitude": np.deg2rad(20.0 + 0.01 * rng.standard_normal(n)),
        "E5.plus.longitude": np.deg2rad(-60.0 + 0.02 * rng.standard_normal(n)),
        "final.altitude": 185e3 + 50.0 * rng.standard_normal(n),
        "final.eccentricity": 1e-4 * rng.random(n),
    })
    df.loc[df["status"] != 0, "E5.plus.apoapsis_altitude"] = 1e9  # failed samples: must be left out
    return df


def _with_constant_columns(df, seed=1):
    """``df`` with columns the report keeps and the histograms must not draw: a time an event criterion fixes (12 s
    after the first event, to the root finder's tolerance: spread 1e-13 relative, as E2.time of the bundled deck's
    study), an exact constant, and a cut-off's target apoapsis (to rounding)."""
    rng = np.random.default_rng(seed)
    n = len(df)
    extra = pd.DataFrame({"E1.time": np.zeros(n), "E1.steps": np.zeros(n, np.int64),
                          "E2.time": 12.0 * (1.0 + 1e-13 * rng.standard_normal(n)), "E2.steps": np.full(n, 7),
                          "E2.plus.apoapsis_altitude": 2.0e7 * (1.0 + 4e-14 * rng.standard_normal(n)),
                          "final.inclination": np.full(n, 0.1)})
    return pd.concat([df.iloc[:, :4], extra, df.iloc[:, 4:]], axis=1)


def test_failed_samples_are_left_out_of_the_statistics_and_marked_at_the_insertion(tmp_path):
    """Every figure is written. The statistics' figures of the dataset equal those of its successful rows alone, byte
    for byte (the failed rows sit at an apoapsis of 1e9 m: drawn, they would change every apsis figure); the
    insertion figures mark them (drawn at the edge of the successful samples' range), so those differ."""
    df = _dataset()
    with_failed = {f.name: f for f in write_figures(df, tmp_path / "a")}
    without = {f.name: f for f in write_figures(df[df["status"] == 0], tmp_path / "b")}
    assert sorted(with_failed) == ["apsides_ellipse.png", "correlations.png", "ground_ellipse.png", "histograms.png",
                                   "insertion.png", "scatter_matrix.png", "targets.png"]
    for f in with_failed.values():
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000
    for name in STATISTICS_FIGURES:
        assert with_failed[name].read_bytes() == without[name].read_bytes(), name
    for name in ("targets.png", "insertion.png"):
        assert with_failed[name].read_bytes() != without[name].read_bytes(), name
    e = ellipse(df.loc[df["status"] == 0, "E5.plus.apoapsis_altitude"],
                df.loc[df["status"] == 0, "E5.plus.periapsis_altitude"], sigma=3.0)
    assert 0.97 < e["inside"] <= 1.0  # the drawn 3-sigma ellipse holds ~98.89 % of these Gaussian samples


def test_constant_columns_are_left_out_of_the_histograms(tmp_path):
    """Columns that are one value to rounding or root finding (statistics.is_constant) draw no histogram: the
    histograms and scatter matrix (of the first three columns that vary) of the dataset with them are those without
    them, byte for byte. Before the change
    E2.time (12 s, spread 1e-13 relative) and the cut-off apoapsis were histogrammed (only an exactly zero spread was
    left out)."""
    df = _dataset()
    plain = {f.name: f for f in write_figures(df, tmp_path / "plain", scatter=3)}
    padded = {f.name: f for f in write_figures(_with_constant_columns(df), tmp_path / "padded", scatter=3)}
    for name in ("histograms.png", "scatter_matrix.png"):
        assert padded[name].read_bytes() == plain[name].read_bytes(), name


def _orbit_columns(rng, n, prefix):
    """The summary columns at ``prefix`` (and the final ``semi_major_axis`` and ``energy``) of random states about a
    185 km circular orbit, as the event log computes them, and the truth from the state vectors: ``(columns,
    {achieve quantity: values})`` by targeting's own definitions (``STATE_QUANTITIES``)."""
    import jax

    from flightsim_jax._math.orbits import orbital_elements
    from flightsim_jax.executive.quantities import STATE_QUANTITIES

    r = np.array([6563137.0, 0.0, 0.0]) + 50.0 * rng.standard_normal((n, 3))
    v = np.array([0.0, 7793.15, 0.0]) + np.array([5.0, 0.5, 0.5]) * rng.standard_normal((n, 3))
    el = jax.vmap(lambda ri, vi: orbital_elements(ri, vi, MU))(r, v)
    speed = np.linalg.norm(v, axis=1)
    cols = {f"{prefix}inertial_speed": speed,
            f"{prefix}inertial_flight_path_angle": np.arcsin(np.sum(r * v, 1) / (np.linalg.norm(r, axis=1) * speed)),
            f"{prefix}semi_major_axis": np.asarray(el["semi_major_axis"]),
            f"{prefix}apoapsis_altitude": np.asarray(el["apoapsis_radius"]) - 6378137.0,
            f"{prefix}periapsis_altitude": np.asarray(el["periapsis_radius"]) - 6378137.0,
            "final.semi_major_axis": np.asarray(el["semi_major_axis"]), "final.energy": np.asarray(el["energy"])}
    return cols, {q: np.asarray(jax.vmap(f)(r, v)) for q, f in STATE_QUANTITIES.items()}


def test_targets_are_the_decks_achieves(tmp_path):
    """With a [targeting] section the insertion quantities are its achieves against their desired values: the
    summary quantities as logged, targeting's state quantities from the logged summary (radius by vis-viva with mu =
    -2 a E of the final elements, radial and horizontal velocity from the inertial speed and flight-path angle:
    measured on the bundled deck's study against |r_ecef| of the geodetic position, 4e-16 relative), an achieve the
    dataset cannot give as a note; the figures are written with them."""
    rng = np.random.default_rng(4)
    n = 60
    cols, truth = _orbit_columns(rng, n, "E5.plus.")
    df = pd.DataFrame({"sample": np.arange(n), "status": np.zeros(n, np.int64), "E5.time": 470.0 + rng.random(n),
                       "E5.steps": np.full(n, 9), "events.E4.propulsion.thrust_vac": 4.45e5 + truth["radius"],
                       **cols, "E5.minus.mass": np.full(n, 2.0e4), "E5.plus.mass": np.full(n, 1.5e4)})
    achieve = [dict(quantity=q, event="E5", desired=d, tolerance=t) for q, d, t in (
        ("radius", 6563137.0, 0.1), ("radial_velocity", 0.0, 1e-5), ("horizontal_velocity", 7793.15, 1e-5),
        ("periapsis_altitude", 185e3, 10.0), ("mass_drop", 5e3, 1.0), ("delta_v", 0.0, 1.0))]
    spec = SimpleNamespace(events=[SimpleNamespace(name="E5")], targeting=dict(
        vary=[dict(path="events.E4.guidance.target_radius")], achieve=achieve))
    found, notes = targets(df, spec)
    got = {t.label: t for t in found}
    assert list(got) == ["radius@E5+", "radial_velocity@E5+", "horizontal_velocity@E5+", "periapsis_altitude@E5+",
                         "mass_drop@E5+"]
    for q, want in truth.items():  # measured: radius 1.2e-16 relative, the velocities 1.5e-12 m/s
        np.testing.assert_allclose(got[f"{q}@E5+"].values, want, rtol=1e-14, atol=1e-11, err_msg=q)
    assert np.all(got["mass_drop@E5+"].values == 5e3) and got["radius@E5+"].desired == 6563137.0
    assert len(notes) == 1 and notes[0].startswith("delta_v@E5+: delta_v: not in the dataset")
    names = sorted(f.name for f in write_figures(df, tmp_path, scatter=0, spec=spec))
    assert {"targets.png", "insertion.png", "correlations.png"} <= set(names)


def test_impact_points_where_flights_ended_on_the_ground(tmp_path):
    """``impacts.png`` only where some sample's end of flight is on the ground (a ground event: final altitude
    within GROUND_ALTITUDE of zero)."""
    df = _dataset()
    assert "impacts.png" not in {f.name for f in write_figures(df, tmp_path / "orbit", scatter=0)}
    down = df["sample"] % 3 == 0
    df.loc[down, "final.altitude"] = 1e-6 * GROUND_ALTITUDE
    df["final.latitude"] = np.deg2rad(20.0 + 0.1 * np.random.default_rng(5).standard_normal(len(df)))
    df["final.longitude"] = np.deg2rad(-60.0 + 0.1 * np.random.default_rng(6).standard_normal(len(df)))
    files = {f.name: f for f in write_figures(df, tmp_path / "ground", scatter=0)}
    assert files["impacts.png"].stat().st_size > 10_000
