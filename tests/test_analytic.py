"""Analytic checks of the equations of motion: two-body orbit, Tsiolkovsky rocket, torque-free top."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flightsim_jax as fs
from flightsim_jax._math.quaternion import rotate
from flightsim_jax.dynamics import ThreeDOFAttitude
from flightsim_jax.environment import NullAtmosphere, NullEarth, NullGravity, PointMassGravity
from flightsim_jax.vehicle import G0, RigidMass, RocketEngine

IDENTITY_Q = jnp.array([1.0, 0.0, 0.0, 0.0])

# --- (a) two-body orbit ----------------------------------------------------------------------------

MU = 3.986004418e14  # [m^3/s^2]
A = 7.0e6  # semi-major axis [m]
ECC = 0.1
INC = np.deg2rad(30.0)
PERIOD = 2.0 * np.pi * np.sqrt(A**3 / MU)  # [s]
R_P = A * (1.0 - ECC)
V_P = np.sqrt(MU * (1.0 + ECC) / R_P)  # vis-viva at periapsis
ORBIT_TOL = 1e-14  # Dopri8 rtol = atol
# Tolerances below: about 3x what each check achieves (measured values in the comments).
T_RESTART = 9.75 * PERIOD  # after the 10th apoapsis: the next periapsis is the one at 10 T


@pytest.fixture(scope="module")
def orbit():
    """Periapsis on the ascending node (ECI x), inclined 30 deg; 10 revolutions in two legs: a grid leg to
    9.75 T, then a leg stopped when the inertial flight-path angle rises through 0 (periapsis)."""
    r0 = jnp.array([R_P, 0.0, 0.0])
    v0 = jnp.array([0.0, V_P * np.cos(INC), V_P * np.sin(INC)])
    y0 = fs.State(r0, v0, IDENTITY_Q, jnp.zeros(3), jnp.asarray(1.0))
    models = fs.Models(earth=NullEarth(), gravity=PointMassGravity(jnp.asarray(MU)), atmosphere=NullAtmosphere(),
                       rotational=ThreeDOFAttitude())
    kw = dict(solver=diffrax.Dopri8(), rtol=ORBIT_TOL, atol=ORBIT_TOL, max_steps=20_000)
    grid = jnp.linspace(0.0, T_RESTART, 391)
    leg1 = fs.simulate(models, y0, T_RESTART, ts=grid,
                       outputs=("orbital_energy", "radius", "inertial_speed", "inertial_flight_path_angle"), **kw)
    stop = fs.criterion("inertial_flight_path_angle", 0.0, "rising", scale=0.1)
    leg2 = fs.simulate(models, leg1.y_final, 10.5 * PERIOD, t0=T_RESTART, stop=stop,
                       outputs=("argument_of_latitude",), **kw)
    return y0, jax.device_get(leg1), jax.device_get(leg2)


def test_orbit_runs_complete(orbit):
    _, leg1, leg2 = orbit
    assert int(leg1.status) == 0
    assert int(leg2.status) == 1  # the periapsis event fired (root-found), before t1 = 10.5 T


def test_orbit_energy_conserved(orbit):
    _, leg1, _ = orbit
    e0 = 0.5 * V_P**2 - MU / R_P  # = -mu / (2 a)
    assert abs(e0 / (-MU / (2 * A)) - 1.0) < 2e-15  # measured 5.6e-16 (rounding)
    energy = np.asarray(leg1.outputs["orbital_energy"])
    drift = np.max(np.abs(energy / e0 - 1.0))
    # independent of the library's orbital-element code: from |r| and |v|
    own = 0.5 * np.asarray(leg1.outputs["inertial_speed"]) ** 2 - MU / np.asarray(leg1.outputs["radius"])
    assert drift <= 5e-11  # measured 1.68e-11 over 9.75 revolutions (Dopri8, rtol = atol = 1e-14)
    assert np.max(np.abs(own / e0 - 1.0)) <= 5e-11  # measured 1.68e-11


def test_orbit_angular_momentum_conserved(orbit):
    _, leg1, _ = orbit
    o = leg1.outputs
    h = np.asarray(o["radius"]) * np.asarray(o["inertial_speed"]) * np.cos(np.asarray(o["inertial_flight_path_angle"]))
    assert np.max(np.abs(h / (R_P * V_P) - 1.0)) <= 2.5e-11  # measured 7.6e-12
    # the orbit really is eccentric over the grid (so these are not trivially constant)
    assert np.ptp(np.asarray(o["radius"])) > 1.9 * ECC * A * 0.99


def test_orbit_period_closes_at_ten_periods(orbit):
    _, _, leg2 = orbit
    assert abs(float(leg2.t_final) - 10.0 * PERIOD) <= 6e-9  # [s]; measured 1.96e-9 s of 9.8e4 s


def test_orbit_state_returns_to_start(orbit):
    y0, _, leg2 = orbit
    yf = leg2.y_final
    assert np.linalg.norm(np.asarray(yf.r) - np.asarray(y0.r)) / R_P <= 7e-12  # measured 2.25e-12
    assert np.linalg.norm(np.asarray(yf.v) - np.asarray(y0.v)) / V_P <= 7e-12  # measured 2.23e-12


# --- (b) rocket in vacuum, no gravity ----------------------------------------------------------------

M0, M1 = 1000.0, 400.0  # lift-off and burnout mass [kg]
THRUST, ISP = 20_000.0, 300.0  # [N], [s]
MDOT = THRUST / (ISP * G0)
T_BURN = (M0 - M1) / MDOT
Q_ROCKET = jnp.array([np.cos(0.3), 0.0, 0.6 * np.sin(0.3), 0.8 * np.sin(0.3)])  # thrust not along ECI x


@pytest.fixture(scope="module")
def rocket():
    y0 = fs.State(jnp.array([7.0e6, 0.0, 0.0]), jnp.array([100.0, -50.0, 20.0]), Q_ROCKET, jnp.zeros(3),
                  jnp.asarray(M0))
    models = fs.Models(earth=NullEarth(), gravity=NullGravity(), atmosphere=NullAtmosphere(),
                       propulsion=RocketEngine(jnp.asarray(THRUST), jnp.asarray(ISP)),
                       mass=RigidMass(1000.0 * jnp.eye(3), jnp.asarray(M1)))
    stop = fs.criterion("propellant", 0.0, "falling", scale=100.0)
    sol = fs.simulate(models, y0, 2.0 * T_BURN, stop=stop, outputs=("mass",), rtol=1e-13, atol=1e-13)
    return y0, jax.device_get(sol)


def test_rocket_burnout_time(rocket):
    _, sol = rocket
    assert int(sol.status) == 1
    assert abs(float(sol.t_final) - T_BURN) <= 1e-10  # [s]; measured 3.4e-11 s
    assert abs(float(sol.y_final.m) - M1) <= 2e-12 * M1  # measured 5.7e-13 relative


def test_rocket_delta_v_is_tsiolkovsky(rocket):
    y0, sol = rocket
    dv = np.asarray(sol.y_final.v) - np.asarray(y0.v)
    expected = ISP * G0 * np.log(M0 / M1)
    assert abs(np.linalg.norm(dv) / expected - 1.0) <= 1.6e-12  # measured 5.2e-13 (rtol = atol = 1e-13)
    # along the body x axis, which the attitude maps away from ECI x
    axis = np.asarray(rotate(Q_ROCKET, jnp.array([1.0, 0.0, 0.0])))
    assert np.linalg.norm(dv / np.linalg.norm(dv) - axis) <= 1e-15  # measured 2.0e-16
    assert np.linalg.norm(axis - np.array([1.0, 0.0, 0.0])) > 0.1


# --- (c) torque-free symmetric top ---------------------------------------------------------------

I_T, I_Z = 2.0, 5.0  # transverse and axial inertia [kg m^2]
W0 = np.array([0.3, 0.4, 1.5])  # [rad/s]
PRECESSION = (I_Z - I_T) / I_T * W0[2]  # body-frame precession rate of w about z [rad/s]
TOP_TS = np.linspace(0.0, 60.0, 13)  # ~21 precession cycles


@pytest.fixture(scope="module")
def top():
    inertia = jnp.diag(jnp.array([I_T, I_T, I_Z]))
    q0 = jnp.array([np.cos(0.4), 0.48 * np.sin(0.4), 0.6 * np.sin(0.4), 0.64 * np.sin(0.4)])
    y0 = fs.State(jnp.array([7.0e6, 0.0, 0.0]), jnp.zeros(3), q0, jnp.asarray(W0), jnp.asarray(10.0))
    models = fs.Models(earth=NullEarth(), gravity=NullGravity(), atmosphere=NullAtmosphere(), mass=RigidMass(inertia))
    sol = fs.simulate(models, y0, 60.0, ts=jnp.asarray(TOP_TS), outputs=("body_rates", "q_eci_body"),
                      rtol=1e-12, atol=1e-12)
    return inertia, jax.device_get(sol)


def test_top_body_rates_precess_at_analytic_rate(top):
    _, sol = top
    assert int(sol.status) == 0
    w = np.asarray(sol.outputs["body_rates"])
    phase0 = np.arctan2(W0[1], W0[0])
    w_perp = np.hypot(W0[0], W0[1])
    expected = np.stack([w_perp * np.cos(phase0 + PRECESSION * TOP_TS), w_perp * np.sin(phase0 + PRECESSION * TOP_TS),
                         np.full_like(TOP_TS, W0[2])], -1)
    err = np.linalg.norm(w - expected, axis=1) / np.linalg.norm(W0)
    assert np.max(err) <= 8e-11  # measured 2.6e-11 (rtol = atol = 1e-12)


def test_top_quaternion_stays_unit(top):
    _, sol = top
    q = np.asarray(sol.outputs["q_eci_body"])
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) <= 2.2e-13  # measured 7.3e-14
    assert np.max(np.abs(q - q[0])) > 0.1  # the body does rotate


def test_top_inertial_angular_momentum_constant(top):
    inertia, sol = top
    w = np.asarray(sol.outputs["body_rates"])
    q = np.asarray(sol.outputs["q_eci_body"])
    h = np.stack([np.asarray(rotate(jnp.asarray(qi), inertia @ jnp.asarray(wi))) for qi, wi in zip(q, w)])
    assert np.max(np.linalg.norm(h - h[0], axis=1)) / np.linalg.norm(h[0]) <= 4e-12  # measured 1.3e-12
