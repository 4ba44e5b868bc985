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
from flightsim_jax.studies.lincov import lincov, mission_outputs, output_names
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
    resolution = resolve(spec, PATHS)
    lc = lincov(spec, PATHS, SIGMA, resolution=resolution, program=program)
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
