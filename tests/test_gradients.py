"""Reverse-mode derivatives through ``simulate`` (default RecursiveCheckpointAdjoint) against central finite
differences of the same compiled function, Richardson-extrapolated (as in ``tests/test_guidance.py``):
``(4 D(h/2) - D(h)) / 3`` cancels the O(h^2) truncation error of the central difference ``D``.

**Error model.** What is left is the O(h^4) truncation and the solver's noise. The step-size controller picks
another step sequence when the input moves, so the flown value carries a noise ``delta`` (rtol = atol = 1e-12 per
step, accumulated over the steps) that is not a smooth function of the input. If every value the difference uses is
within ``delta`` of a smooth curve, the Richardson combination is within ``3 delta / h`` of that curve's
derivative: ``4 (2 delta) / (2 h/2) / 3 + (2 delta) / (2 h) / 3``. The test measures ``delta`` on the machine it runs on
(:func:`error_models.value_noise`: residuals of a quartic least-squares fit to 17 values over ``[x - h, x + h]``, the
difference's own four among them) and bounds the relative gap by :data:`NOISE_MARGIN` times ``3 delta / (h |g|)``.
The truncation is negligible beside it: the O(h^2) term of ``D`` is 1e-6 .. 2e-5 relative at these steps, and the
O(h^4) term left is smaller by ``(h / L)^2 / 80`` with ``L`` the input's scale (40 deg, 0.1 in C_D): below 1e-11.
The adjoint's derivative is exact for its own step sequence; that sequence's discretisation error varies over the
input's scale ``L``, not over ``h``, so its slope adds ``delta / L`` (another factor h / L smaller).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

import flightsim_jax as fs
from flightsim_jax.environment import EllipsoidalEarth, J2Gravity, US1976Atmosphere
from flightsim_jax.environment.earth import ecef_from_eci
from flightsim_jax.vehicle import ConstantDrag, RigidMass
from flightsim_jax.verification import nesc

from error_models import richardson, value_noise

TOL = 1e-12  # solver rtol = atol
NOISE_POINTS = 17  # equispaced over [x - h, x + h]: x +- h and x +- h/2 among them
NOISE_MARGIN = 3.0
"""The measured ``delta`` is the largest of 17 residuals of a five-parameter fit, which sees part of the noise as
curve: a factor 3 covers a noise the fit underestimates by that much."""



def fd_bound(value, x, h, g):
    """The bound on ``|g / richardson(value, x, h) - 1|`` from the error model (module docstring)."""
    return NOISE_MARGIN * 3.0 * value_noise(value, x, h, NOISE_POINTS) / (h * abs(g))


# --- (a) NESC case 6: final altitude against the drag coefficient -----------------------------------

CD0 = 0.1
CD_STEP = 5e-3  # plain central differences: 1.9e-5 relative (truncation)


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
    return float(g), fd, int(status), value(CD0), fd_bound(value, CD0, CD_STEP, float(g))


def test_case6_altitude_gradient_matches_fd(case6):
    g, fd, status, h, bound = case6
    assert status == 0
    assert 4000.0 < h < 6000.0  # the NESC case: ~16 300 ft at 30 s
    assert g > 0.0  # more drag, slower fall, higher at 30 s
    print(f"case 6: |g / fd - 1| = {abs(g / fd - 1.0):.3g}, error-model bound {bound:.3g}")
    assert abs(g / fd - 1.0) <= bound


# --- (b) cannonball on a rotating WGS-84 Earth: range against the launch flight-path angle ---------

EARTH = EllipsoidalEarth()
GAMMA0 = 40.0  # launch flight-path angle [deg]
GAMMA_STEP = 0.1  # [deg]; plain central differences: 9.8e-7 relative (truncation)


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
    return float(g), fd, int(status), float(t_impact), value(GAMMA0), fd_bound(value, GAMMA0, GAMMA_STEP, float(g))


def test_cannonball_stops_at_ground_impact(cannonball):
    _, _, status, t_impact, rng, _ = cannonball
    assert status == 1  # the root-found impact event, not t1
    assert 10.0 < t_impact < 300.0
    assert rng > 1000.0


def test_cannonball_range_gradient_matches_fd(cannonball):
    g, fd, *_, bound = cannonball
    assert g > 0.0  # below the optimum angle, steeper goes further
    print(f"cannonball: |g / fd - 1| = {abs(g / fd - 1.0):.3g}, error-model bound {bound:.3g}")
    assert abs(g / fd - 1.0) <= bound
