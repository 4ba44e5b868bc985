"""Reverse-mode derivatives through ``simulate`` (default RecursiveCheckpointAdjoint) against central finite
differences of the same compiled function, Richardson-extrapolated (as in ``tests/test_guidance.py``):
``(4 D(h/2) - D(h)) / 3`` cancels the O(h^2) truncation error of the central difference ``D``, leaving
O(h^4) and the solver's noise (rtol = atol = 1e-12) divided by h."""

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

import flightsim_jax as fs
from flightsim_jax.environment import EllipsoidalEarth, J2Gravity, US1976Atmosphere
from flightsim_jax.environment.earth import ecef_from_eci
from flightsim_jax.vehicle import ConstantDrag, RigidMass
from flightsim_jax.verification import nesc

TOL = 1e-12  # solver rtol = atol


def richardson(value, x, h):
    """Richardson extrapolation of central differences of ``value`` at ``x`` with steps ``h`` and ``h / 2``."""
    central = lambda step: (value(x + step) - value(x - step)) / (2 * step)
    return (4 * central(0.5 * h) - central(h)) / 3


# --- (a) NESC case 6: final altitude against the drag coefficient -----------------------------------

CD0 = 0.1
CD_STEP = 5e-3  # plain central differences: 1.9e-5 relative (truncation); Richardson: 6e-10 (solver noise)


@pytest.fixture(scope="module")
def case6():
    models0, y0 = nesc.CASES[6][1]()

    @eqx.filter_jit
    def final_altitude(cd):
        models = eqx.tree_at(lambda m: m.aerodynamics.cd, models0, cd)
        sol = fs.simulate(models, y0, 30.0, outputs=("altitude",), rtol=TOL, atol=TOL)
        return sol.outputs["altitude"][-1], sol.status

    grad = eqx.filter_jit(jax.grad(final_altitude, has_aux=True))
    g, status = grad(jnp.asarray(CD0))
    value = lambda cd: float(final_altitude(jnp.asarray(cd))[0])
    fd = richardson(value, CD0, CD_STEP)
    return float(g), fd, int(status), value(CD0)


def test_case6_altitude_gradient_matches_fd(case6):
    g, fd, status, h = case6
    assert status == 0
    assert 4000.0 < h < 6000.0  # the NESC case: ~16 300 ft at 30 s
    assert g > 0.0  # more drag, slower fall, higher at 30 s
    assert abs(g / fd - 1.0) <= 2e-9  # measured 6.3e-10


# --- (b) cannonball on a rotating WGS-84 Earth: range against the launch flight-path angle ---------

EARTH = EllipsoidalEarth()
GAMMA0 = 40.0  # launch flight-path angle [deg]
GAMMA_STEP = 0.1  # [deg]; plain central differences: 9.8e-7 relative (truncation); Richardson: 7e-10


def _cannonball_models():
    return fs.Models(earth=EARTH, gravity=J2Gravity(), atmosphere=US1976Atmosphere(),
                     aerodynamics=ConstantDrag(jnp.asarray(0.1), jnp.asarray(nesc.SPHERE_AREA)),
                     mass=RigidMass(nesc.SPHERE_INERTIA))


@eqx.filter_jit
def cannonball_range(gamma_deg):
    """Ground range [m] (great-circle arc of the geocentric launch and impact directions times a) and status."""
    y0 = fs.initial_state(EARTH, latitude_deg=30.0, longitude_deg=-100.0, altitude_m=0.0, mass_kg=nesc.SPHERE_MASS,
                          speed=400.0, flight_path_angle_deg=gamma_deg, heading_deg=60.0)
    stop = fs.criterion("altitude", 0.0, "falling", scale=1000.0)
    sol = fs.simulate(_cannonball_models(), y0, 300.0, stop=stop, outputs=(), rtol=TOL, atol=TOL)
    r0 = ecef_from_eci(EARTH, 0.0, y0.r)
    r1 = ecef_from_eci(EARTH, sol.t_final, sol.y_final.r)
    u0, u1 = r0 / jnp.linalg.norm(r0), r1 / jnp.linalg.norm(r1)
    arc = jnp.arctan2(jnp.linalg.norm(jnp.cross(u0, u1)), jnp.dot(u0, u1))
    return arc * EARTH.a, (sol.status, sol.t_final)


@pytest.fixture(scope="module")
def cannonball():
    grad = eqx.filter_jit(jax.grad(cannonball_range, has_aux=True))
    g, (status, t_impact) = grad(jnp.asarray(GAMMA0))
    value = lambda gam: float(cannonball_range(jnp.asarray(gam))[0])
    fd = richardson(value, GAMMA0, GAMMA_STEP)
    return float(g), fd, int(status), float(t_impact), value(GAMMA0)


def test_cannonball_stops_at_ground_impact(cannonball):
    _, _, status, t_impact, rng = cannonball
    assert status == 1  # the root-found impact event, not t1
    assert 10.0 < t_impact < 300.0
    assert rng > 1000.0


def test_cannonball_range_gradient_matches_fd(cannonball):
    g, fd, *_ = cannonball
    assert g > 0.0  # below the optimum angle, steeper goes further
    assert abs(g / fd - 1.0) <= 2.2e-9  # measured 7.2e-10
