"""Linear covariance (DESIGN 7): the Jacobian of the flow map through state-triggered events, checked against a
Monte Carlo of the same deck flown without derivatives.

With common random numbers the comparison is free of input-sampling error: the Monte Carlo's sample covariance
of an output is compared with ``J S_x Jᵀ`` for the sample covariance ``S_x`` of the very inputs flown, so what
remains is the nonlinearity of the flow over the dispersions (and the derivative's correctness, including the
event-time sensitivities and the saltation of the state across the cut-off)."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.cli import main
from flightsim_jax.studies.dispersions import (Choice, LogNormal, MultivariateNormal,
                                               Normal, TruncatedNormal, Uniform, draw, prepare)
from flightsim_jax.studies.lincov import deck_lincov, dispersion_moments, lincov, mission_outputs, output_names
from flightsim_jax.studies.paths import resolve

DECK = Path(__file__).parent / "data" / "burn_to_apoapsis.toml"
PATHS = ("events.IGN.propulsion.thrust_vac", "events.IGN.propulsion.isp_vac", "events.IGN.guidance.pitch_deg",
         "initial.altitude_m")
SIGMA = np.array([0.01 * 71.2e3, 0.005 * 311.0, 0.2, 100.0])  # 1 % thrust, 0.5 % Isp, 0.2 deg, 100 m
CHECKED = ("MECO.time", "APO.time", "MECO.plus.mass", "APO.plus.inertial_speed", "final.periapsis_altitude",
           "MECO.plus.v[1]")
N_SAMPLES = 64


@pytest.fixture(scope="module")
def study():
    spec = load_deck(DECK)
    program = build_mission(spec)
    lc, mean = deck_lincov(spec, program=program)  # the deck's [[dispersions]]: the inputs and sigmas above
    assert lc.paths == PATHS
    np.testing.assert_allclose(np.sqrt(np.diag(lc.input_cov)), SIGMA, rtol=1e-15)
    np.testing.assert_array_equal(mean, lc.input_nominal)
    resolution = resolve(spec, PATHS)
    rng = np.random.default_rng(1)
    x = lc.input_nominal + rng.standard_normal((N_SAMPLES, len(PATHS))) * SIGMA

    def fly(xi):
        p = resolution.apply(program, list(xi))
        return mission_outputs(p, run_mission(p))

    y = np.asarray(jax.jit(jax.vmap(fly))(jnp.asarray(x)))
    return lc, x, y


def test_outputs_are_named_and_the_nominal_mission_completes(study):
    lc, _, y = study
    assert lc.names == output_names(("IGN", "MECO", "APO"))
    assert lc.jacobian.shape == (len(lc.names), len(PATHS))
    assert np.all(np.isfinite(lc.nominal)) and np.all(np.isfinite(y))
    assert lc.nominal[lc.index("APO.time")] > lc.nominal[lc.index("MECO.time")] > 0.0


def test_lincov_sigma_matches_the_monte_carlo_of_the_same_inputs(study):
    lc, x, y = study
    rows = [lc.index(n) for n in CHECKED]
    jac = lc.jacobian[rows]
    predicted = np.sqrt(np.diag(jac @ np.cov(x.T) @ jac.T))
    sampled = np.std(y[:, rows], axis=0, ddof=1)
    # measured: within 1.2e-3 (MECO.time) .. 3.2e-3 (periapsis altitude): the nonlinearity at these dispersions
    np.testing.assert_allclose(sampled, predicted, rtol=1e-2)


def test_lincov_predicts_each_sample_to_first_order(study):
    """Each sample's output against nominal + J (x - x0): the residual is second order, a few % of 1σ."""
    lc, x, y = study
    rows = [lc.index(n) for n in CHECKED]
    residual = y[:, rows] - lc.nominal[rows] - (x - lc.input_nominal) @ lc.jacobian[rows].T
    sigma = np.array([lc.sigma(n) for n in CHECKED])
    assert np.max(np.abs(residual) / sigma) < 0.25  # measured 0.074 (periapsis altitude and speeds)


def test_a_bad_covariance_is_refused(study):
    lc, _, _ = study
    spec = load_deck(DECK)
    with pytest.raises(ValueError, match="input_cov must be"):
        lincov(spec, PATHS, np.ones(3))
    with pytest.raises(ValueError, match="positive semi-definite"):
        lincov(spec, PATHS, -np.eye(4))


def test_the_command_line_prints_the_same_sigmas(study, tmp_path, capsys):
    """``flightsim lincov`` on the same deck (the compiled Jacobian is shared with the fixture's)."""
    lc, _, _ = study
    assert main(["lincov", str(DECK), "--of", "MECO.time", "--of", "final.periapsis_altitude",
                 "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    for name in ("MECO.time", "final.periapsis_altitude"):
        line = next(ln for ln in text.splitlines() if ln.startswith(name))
        assert float(line.split()[2]) == pytest.approx(lc.sigma(name), rel=1e-5)  # printed to 6 digits
    rows = (tmp_path / "lincov.csv").read_text().splitlines()
    assert len(rows) == 1 + len(lc.names)


def test_dispersion_moments_match_their_sampled_moments():
    """The exact input moments LinCov uses, per distribution and mode, against 1e5 draws of the sampler the
    Monte Carlo uses (sampling error of a variance ~ sqrt(2 / n) = 0.45 %; bound 2 %, means at 5 standard
    errors)."""
    spec = load_deck(DECK)
    dispersions = (
        Normal("events.IGN.propulsion.thrust_vac", sigma=0.01, mean=0.002),
        Uniform("events.IGN.propulsion.isp_vac", mode="offset", low=-2.0, high=1.0),
        TruncatedNormal("events.IGN.guidance.pitch_deg", mode="offset", sigma=0.3, lower_sigma=-1.0, upper_sigma=2.0),
        LogNormal("events.MECO.criteria[0].target", sigma=0.05, mu=0.01),
        Choice("events.IGN.guidance.yaw_deg", mode="value", choices=(89.0, 90.0, 92.0), weights=(1.0, 2.0, 1.0)),
        MultivariateNormal(("events.IGN.mass.dry_masses", "events.IGN.mass.payload_mass"), sigmas=(0.01, 0.02),
                           correlation=((1.0, 0.6), (0.6, 1.0))),
        Normal("events.IGN.mass.propellant_masses", sigma=0.003, shared=True),
        Normal("initial.altitude_m", mode="offset", sigma=50.0),
    )
    dset = prepare(spec, dispersions)
    mean, cov = dispersion_moments(dset)
    n = 100_000
    samples = np.concatenate([np.reshape(np.asarray(v), (n, -1)) for v in draw(dset, 3, np.arange(n))], axis=1)
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(samples.mean(0) - mean) <= 5 * sd / np.sqrt(n) + 1e-12 * np.abs(mean))
    np.testing.assert_allclose(np.std(samples, axis=0, ddof=1), sd, rtol=2e-2)
    i, j = dset.paths.index("events.IGN.mass.dry_masses"), dset.paths.index("events.IGN.mass.payload_mass")
    corr = np.corrcoef(samples[:, [i, j]].T)[0, 1]
    assert corr == pytest.approx(cov[i, j] / (sd[i] * sd[j]), abs=0.01)


def test_dispersion_study_notebook_executes(study):
    """``notebooks/dispersion_study.ipynb`` runs top to bottom (in this process, :mod:`notebook_kernel`: its LinCov
    of this file's deck reuses the fixture's compiled Jacobian); its summary line holds what it must show. Its study
    uses the tests' persistent compilation cache, or none when the tests run without one (``$FLIGHTSIM_JAX_CACHE``,
    conftest.py)."""
    import json

    from notebook_kernel import NOTEBOOKS, execute, texts_and_images

    outputs, images = texts_and_images(execute(NOTEBOOKS / "dispersion_study.ipynb"))
    line = next(ln for ln in outputs.splitlines() if ln.startswith("STUDY_SUMMARY "))
    summary = json.loads(line[len("STUDY_SUMMARY "):])
    assert summary["samples"] == 32 and summary["completed"] == 32
    # no ellipse figures: the cut-off's apoapsis is its target and the equatorial flight's latitude 0, to rounding
    assert summary["figures"] == ["histograms.png", "scatter_matrix.png", "targets.png", "insertion.png",
                                  "correlations.png"]
    assert images == 5
    for name, c in summary["comparison"].items():
        # common random numbers: LinCov's J S_x J^T against the sample sigma of the same draws (nonlinearity only;
        # measured 3.4e-3 at most, MECO.time); the plain LinCov sigma within 3 standard errors of the Monte Carlo's
        # (sigma / sqrt(2 (N - 1)); measured at most 0.24, MECO.plus.inertial_speed)
        assert abs(c["mc_sigma"] / c["crn_sigma"] - 1.0) < 1e-2, name
        assert abs(c["lincov_sigma"] / c["mc_sigma"] - 1.0) < 3.0 / np.sqrt(2 * (summary["completed"] - 1)), name
