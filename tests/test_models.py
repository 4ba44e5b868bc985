"""Shared checks over a registry of every model in every slot, plus per-model reference checks.

Every concrete model class of every slot interface (``Abstract*``) appears once in :data:`REGISTRY`, with
realistic non-trivial parameters and an input for its slot. The shared checks are

(a) the outputs are finite;
(b) ``jax.vmap`` over a batch of 3 models with perturbed float parameters (models without float
    parameters: over a batch of 3 perturbed inputs) equals a Python loop, to 1e-13;
(c) the gradient of a scalar of the outputs w.r.t. the model's float parameters, along a random direction,
    equals a central finite difference along that direction, to 1e-6 relative; and the same w.r.t. the
    slot input (for every model, so a parameter-free model such as a Null one is still differentiated).

The scalar of an entry is a fixed random contraction of *every* float output leaf, each divided by its
magnitude at the nominal point, so that no output hides behind a larger one.

:func:`test_registry_covers_every_model` fails when a concrete model is added to the library without a
registry entry. Adding a model means adding one :class:`Entry` here.
"""

import csv
import functools
import inspect
import math
import typing
from importlib import resources
from typing import Any, Callable, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flightsim_jax.dynamics as fdyn
import flightsim_jax.environment as fenv
import flightsim_jax.gnc as fgnc
import flightsim_jax.tracking as ftrk
import flightsim_jax.vehicle as fveh
from flightsim_jax import InputError, Table1D, Table2D
from flightsim_jax._math.quaternion import quat_multiply
from flightsim_jax.dynamics import (
    NewtonECI,
    NullRotational,
    NullTranslational,
    RigidBody6DOF,
    ThreeDOFAttitude,
    initial_state,
)
from flightsim_jax.dynamics.vector_field import air_data
from flightsim_jax.environment import (
    AtmosphereOut,
    ConstantWind,
    EllipsoidalEarth,
    ExponentialAtmosphere,
    J2Gravity,
    LinearShearWind,
    NullAtmosphere,
    NullEarth,
    NullGravity,
    NullWind,
    PointMassGravity,
    SphericalEarth,
    TabulatedWind,
    US1976Atmosphere,
    ZonalGravity,
)
from flightsim_jax.environment.earth import ecef_from_eci, eci_from_ecef, omega_eci, q_ecef_ned, q_eci_ecef
from flightsim_jax.environment.gravity import zonal_potential
from flightsim_jax.gnc import (
    AscentGuidance,
    ConstantAttitude,
    GuidanceCommand,
    LinearTangent,
    Navigation,
    NullControl,
    NullGuidance,
    NullSensors,
    PitchOver,
    PitchProgram,
    TerminalAscentGuidance,
    TerminalVelocityRequired,
    VelocityRequired,
    VerticalRise,
    ZeroLift,
    launch_frame,
)
from flightsim_jax.vehicle import (
    G0,
    BodyCoefficients,
    ConstantDrag,
    GimballedRocketEngine,
    LaunchVehicleAerodynamics,
    MachTableDrag,
    NullAerodynamics,
    NullMass,
    NullPropulsion,
    RigidMass,
    RocketEngine,
    StagedMass,
    TabulatedRocketEngine,
    VariableMass,
)

FT = 0.3048  # [m]


def a(x):
    return jnp.asarray(x, dtype=float)


# --- slot inputs and calls ---------------------------------------------------------------------------


def _earth_call(earth, x):
    return (
        earth.geodetic_from_ecef(x["r_ecef"]),
        earth.ecef_from_geodetic(*x["geodetic"]),
        earth.reference_radius(),
        eci_from_ecef(earth, x["t"], x["r_ecef"]),
        ecef_from_eci(earth, x["t"], x["r_ecef"]),
    )


EARTH_X = {
    "r_ecef": a([-1.23e6, -4.8e6, 4.2e6]),  # ~125 km above the ellipsoid
    "geodetic": (a(0.7), a(-1.9), a(12e3)),
    "t": a(100.0),
}


def _gravity_call(g, r):
    return g(r), g.mu()


GRAVITY_X = a([4.2e6, -3.1e6, 4.6e6])  # [m], |r| ~ 6.95e6


def _atmosphere_call(atm, h):
    return jax.vmap(atm)(h)


ATMOSPHERE_X = a([5e3, 30e3, 120e3])  # [m]: troposphere, stratosphere, thermosphere


def _wind_call(w, x):
    return w(x["t"], x["altitude"])


WIND_X = {"t": a(10.0), "altitude": a(3200.0)}


def _aero_call(aero, x):
    atm = AtmosphereOut(x["rho"], jnp.zeros(()), jnp.zeros(()), x["a"])
    return aero(air_data(x["v_air_body"], x["w_air_body"], atm))


AERO_X = {
    "v_air_body": a([250.0, 8.0, 20.0]),  # Mach ~0.84
    "w_air_body": a([0.1, -0.05, 0.02]),
    "rho": a(0.4),
    "a": a(300.0),
}


def _aero_cg_call(aero, x):
    atm = AtmosphereOut(x["rho"], jnp.zeros(()), jnp.zeros(()), x["a"])
    return aero(air_data(x["v_air_body"], x["w_air_body"], atm), x["cg"])


AERO_CG_X = {**AERO_X, "cg": a([-21.0, 0.03, -0.02])}  # [m], body axes from the nose: the CG moves as fuel burns


def _propulsion_call(p, x):
    return p(x["t"], x["throttle"], x["p_amb"], x["propellant"])


PROPULSION_X = {"t": a(35.0), "throttle": a(0.8), "p_amb": a(4e4), "propellant": a(5e3)}


def _gimballed_call(p, x):
    return p(x["t"], x["throttle"], x["p_amb"], x["propellant"], x["gimbal"], x["cg"])


GIMBALLED_X = {**PROPULSION_X, "gimbal": a([0.04, -0.03]), "cg": a([-3.1, 0.02, -0.01])}


def _mass_call(m, x):
    return m(x)


def _navigation():
    """The true navigation state of a vehicle climbing through 30 km east of Cape Canaveral at t = 12 s."""
    earth, t = EllipsoidalEarth(), 12.0
    y = initial_state(earth, latitude_deg=28.5, longitude_deg=-80.6, altitude_m=30e3, mass_kg=900.0,
                      velocity_ned=(300.0, 900.0, -400.0), euler_deg=(5.0, 40.0, 80.0),
                      body_rates_deg_s=(0.5, -1.0, 2.0), t0=t)
    lat, lon = jnp.deg2rad(28.5), jnp.deg2rad(-80.6)
    gravity = J2Gravity()
    return Navigation(
        t=a(t), r_eci=y.r, v_eci=y.v, v_rel_eci=y.v - jnp.cross(omega_eci(earth), y.r), q_eci_body=y.q, w_body=y.w,
        mass=y.m, latitude=lat, longitude=lon, altitude=a(30e3),
        q_eci_ned=quat_multiply(q_eci_ecef(earth, a(t)), q_ecef_ned(lat, lon)), gravity_eci=gravity(y.r),
        mu=gravity.mu(),
    )


NAV = _navigation()
Q_LAUNCH = launch_frame(EllipsoidalEarth(), jnp.deg2rad(28.5), jnp.deg2rad(-80.6), 0.0)  # launch-site NED at t = 0
CMD = GuidanceCommand(q_eci_body=a([0.5, 0.5, 0.5, 0.5]), throttle=a(0.7), v_go=a([10.0, -20.0, 5.0]),
                      v_go_magnitude=a(math.sqrt(525.0)))


def _sensors_call(s, nav):
    return s(nav)


def _guidance_call(g, nav):
    return g(nav)


def _control_call(c, x):
    return c(*x)


NAV_IMU = Navigation(*[getattr(NAV, f) for f in ("t", "r_eci", "v_eci", "v_rel_eci", "q_eci_body", "w_body", "mass",
                                                  "latitude", "longitude", "altitude", "q_eci_ned", "gravity_eci",
                                                  "mu")],
                     {"body_rate": a([1e-3, -2e-3, 5e-4]), "specific_force_body": a([0.3, -0.1, 0.2])})


def _sampled_call(model, x):
    """Sample 3 of a sampled-data model from its (perturbed) initial discrete state, and the output it holds."""
    d0 = jax.tree.map(lambda v: v + 0.01, model.init_discrete())
    d = model.update(d0, a(3.0), a(0.06), *x, key=jax.random.PRNGKey(3))
    return d, model.output(d, *x)


def _sampled_call_at(t_sample):
    """As :func:`_sampled_call`, the sample at ``t_sample`` [s] (for models whose update depends on its time)."""

    def call(model, x):
        d0 = jax.tree.map(lambda v: v + 0.01, model.init_discrete())
        d = model.update(d0, a(3.0), a(t_sample), *x, key=jax.random.PRNGKey(3))
        return d, model.output(d, *x)

    return call


def _nav_at(nav, t):
    """``nav`` at the time ``t`` [s] (the rest unchanged)."""
    return eqx.tree_at(lambda n: n.t, nav, a(t))


def _translational_call(tr, x):
    return tr(*x)


TRANSLATIONAL_X = (a([6.4e6, 1e5, 2e5]), a([20.0, 480.0, 15.0]), a([-9.7, -0.15, -0.3]), a([3.0, 0.2, -0.1]))


def _rotational_call(rot, x):
    q, w, moment, inertia, q_cmd = x
    return rot.attitude(q, q_cmd), rot(q, w, moment, inertia)


ROTATIONAL_X = (
    jnp.array([0.8, 0.1, -0.3, 0.5]) / jnp.linalg.norm(jnp.array([0.8, 0.1, -0.3, 0.5])) * 1.001,  # |q| != 1
    a([0.3, -0.2, 0.5]),
    a([12.0, -4.0, 7.0]),
    a([[120.0, -3.0, 5.0], [-3.0, 340.0, 2.0], [5.0, 2.0, 380.0]]),
    a([0.5, 0.5, 0.5, 0.5]),
)


def _tracking_call(model, x):
    # the input is passed through beside the stations' outputs, so that the station-less Null model has a float
    # output too (as the sensors' Null passes the truth)
    return model(x["r_ecef"], x["v_ecef"], EllipsoidalEarth()), x["r_ecef"]


TRACKING_X = {"r_ecef": a([-5.9e6, 1.9e6, 1.2e6]), "v_ecef": a([1.2e3, 5.1e3, 5.0e3])}  # ~300 km up, near 11 N 162 E


# --- the registry ------------------------------------------------------------------------------------


class Entry(NamedTuple):
    id: str
    model: eqx.Module
    call: Callable[[Any, Any], Any]  # (model, x) -> output pytree
    x: Any  # nominal slot input (a pytree of float arrays)


REGISTRY = [
    # earth
    Entry("earth-ellipsoidal", EllipsoidalEarth(theta0=a(0.3)), _earth_call, EARTH_X),
    Entry("earth-spherical", SphericalEarth(radius=a(6371008.8), omega=a(7.2921159e-5), theta0=a(-0.2)),
          _earth_call, EARTH_X),
    Entry("earth-null", NullEarth(), _earth_call, EARTH_X),
    # gravity
    Entry("gravity-null", NullGravity(), _gravity_call, GRAVITY_X),
    Entry("gravity-pointmass", PointMassGravity(), _gravity_call, GRAVITY_X),
    Entry("gravity-j2", J2Gravity(), _gravity_call, GRAVITY_X),
    Entry("gravity-zonal", ZonalGravity.from_constants("egm96"), _gravity_call, GRAVITY_X),
    # atmosphere
    Entry("atmosphere-null", NullAtmosphere(), _atmosphere_call, ATMOSPHERE_X),
    Entry("atmosphere-exponential", ExponentialAtmosphere(rho0=a(1.225), scale_height=a(7250.0), temperature=a(240.0)),
          _atmosphere_call, ATMOSPHERE_X),
    Entry("atmosphere-us1976", US1976Atmosphere(), _atmosphere_call, ATMOSPHERE_X),
    # wind
    Entry("wind-null", NullWind(), _wind_call, WIND_X),
    Entry("wind-constant", ConstantWind(a([5.0, -3.0, 0.5])), _wind_call, WIND_X),
    Entry("wind-linearshear", LinearShearWind(a([2.0, 1.0, 0.0]), a([1e-3, -2e-3, 1e-4]), a(1000.0)), _wind_call,
          WIND_X),
    Entry("wind-tabulated",
          TabulatedWind(Table1D([0.0, 1e3, 5e3, 12e3], [[0, 0, 0], [4, 1, 0], [12, -3, 0.5], [30, -8, 0]], "wind")),
          _wind_call, WIND_X),
    # aerodynamics
    Entry("aero-null", NullAerodynamics(), _aero_call, AERO_X),
    Entry("aero-constantdrag", ConstantDrag(a(0.47), a(0.0182)), _aero_call, AERO_X),
    Entry("aero-machtable", MachTableDrag(Table1D([0.0, 0.8, 1.2, 3.0], [0.3, 0.35, 0.6, 0.4], "cd"), a(0.8)),
          _aero_call, AERO_X),
    Entry("aero-bodycoefficients",
          BodyCoefficients(
              area=a(27.87), span=a(9.14), chord=a(3.45), cx0=a(-0.03), cxa=a(0.2), cyb=a(-0.9), cz0=a(-0.1),
              cza=a(-4.5), clb=a(-0.09), clp=a(-0.4), clr=a(0.1), cm0=a(0.02), cma=a(-0.7), cmq=a(-8.0),
              cnb=a(0.11), cnp=a(-0.03), cnr=a(-0.2)),
          _aero_call, AERO_X),
    Entry("aero-launchvehicle",  # Mach 0.84: between breakpoints of every table
          LaunchVehicleAerodynamics(
              cn_alpha=Table1D([0.0, 0.8, 1.2, 3.0], [2.8, 3.0, 3.6, 3.1], "cn_alpha"),
              x_cp=Table1D([0.0, 0.8, 1.5, 3.0], [-12.0, -11.0, -13.0, -14.0], "x_cp"),
              ca=Table1D([0.0, 0.7, 1.1, 3.0], [0.3, 0.35, 0.6, 0.4], "ca"), area=a(21.0), length=a(42.0),
              cmq=a(-25.0)),
          _aero_cg_call, AERO_CG_X),
    Entry("aero-launchvehicle-alpha",  # Mach 0.84, α_t 4.9 deg: inside a cell of both 2-D tables
          LaunchVehicleAerodynamics(
              cn_alpha=Table2D([0.0, 0.8, 1.2, 3.0], [0.0, 0.05, 0.15, 0.4],
                               [[2.8, 2.9, 3.3, 4.4], [3.0, 3.1, 3.6, 4.8], [3.6, 3.7, 4.1, 5.0], [3.1, 3.2, 3.5, 4.2]],
                               "cn_alpha"),
              x_cp=Table2D([0.0, 0.8, 1.5, 3.0], [0.0, 0.06, 0.2, 0.5],
                           [[-12.0, -11.8, -11.0, -10.0], [-11.0, -10.9, -10.2, -9.4], [-13.0, -12.7, -12.0, -11.0],
                            [-14.0, -13.8, -13.1, -12.2]], "x_cp"),
              ca=Table1D([0.0, 0.7, 1.1, 3.0], [0.3, 0.35, 0.6, 0.4], "ca"), area=a(21.0), length=a(42.0),
              cmq=a(-25.0)),
          _aero_cg_call, AERO_CG_X),
    # propulsion
    Entry("propulsion-null", NullPropulsion(), _propulsion_call, PROPULSION_X),
    Entry("propulsion-rocket",
          RocketEngine(a(1.2e6), a(311.0), a(0.9), a(0.9),
                       a([0.999, 0.01, -0.02]) / np.linalg.norm([0.999, 0.01, -0.02])),
          _propulsion_call, PROPULSION_X),
    Entry("propulsion-tabulated",
          TabulatedRocketEngine(Table1D([0.0, 10.0, 60.0, 120.0], [8e5, 1.1e6, 1.0e6, 6e5], "thrust"), a(290.0),
                                a(0.5), a(2.0)),
          _propulsion_call, PROPULSION_X),
    Entry("propulsion-gimballed",
          GimballedRocketEngine(a(1.2e6), a(311.0), a([-8.0, 0.05, -0.03]), a(0.9), a(0.95)),
          _gimballed_call, GIMBALLED_X),
    # mass
    Entry("mass-null", NullMass(), _mass_call, a(900.0)),
    Entry("mass-rigid", RigidMass(a([[120.0, -3.0, 5.0], [-3.0, 340.0, 2.0], [5.0, 2.0, 380.0]]), a(800.0),
                                  a([-2.0, 0.01, 0.02])), _mass_call, a(900.0)),
    Entry("mass-variable",
          VariableMass(a(5000.0), a(1200.0), a(np.diag([900.0, 5200.0, 5200.0])), a(np.diag([300.0, 1600.0, 1700.0])),
                       a([-3.0, 0.01, 0.0]), a([-4.2, 0.0, 0.02])),
          _mass_call, a(3000.0)),
    Entry("mass-staged",
          StagedMass(a([4e3, 1.2e3, 300.0]), a([3e4, 8e3, 1.5e3]), a(150.0), jnp.asarray(1),
                     a(np.diag([0.5, 4.0, 4.1]))),
          _mass_call, a(9000.0)),
    # sensors, guidance, control
    Entry("sensors-null", NullSensors(), _sensors_call, NAV),
    Entry("guidance-null", NullGuidance(), _guidance_call, NAV),
    Entry("guidance-constantattitude",
          ConstantAttitude(q_eci_ref=Q_LAUNCH, roll=a(0.1), pitch=a(1.2), yaw=a(1.5), throttle=a(0.9)),
          _guidance_call, NAV),
    Entry("guidance-verticalrise", VerticalRise(azimuth=a(1.5), roll=a(0.05), throttle=a(1.0)), _guidance_call, NAV),
    Entry("guidance-pitchover",
          PitchOver(azimuth=a(1.5), pitch_rate=a(0.02), kick_angle=a(0.3), t_ref=a(5.0), blend_time=a(1.0),
                    throttle=a(1.0)),  # at t = 12 s: on the straight part of the kick
          _guidance_call, NAV),
    Entry("guidance-zerolift", ZeroLift(throttle=a(0.95)), _guidance_call, NAV),
    Entry("guidance-lineartangent",
          LinearTangent(q_eci_ref=Q_LAUNCH, a=a(2.0), b=a(-0.02), yaw=a(1.5), t_ref=a(3.0), throttle=a(1.0)),
          _guidance_call, NAV),
    Entry("guidance-pitchprogram",
          PitchProgram(q_eci_ref=Q_LAUNCH, pitch=Table1D([0.0, 10.0, 60.0, 150.0], [1.5, 1.4, 0.9, 0.3], "pitch"),
                       yaw=a(1.5), t_ref=a(0.0), throttle=a(1.0)),
          _guidance_call, NAV),
    Entry("guidance-velocityrequired",
          VelocityRequired(target_radius=a(6.56e6), thrust=a(2.5e4), isp=a(310.0), min_time_to_go=a(1.0),
                           throttle=a(1.0)),
          _guidance_call, NAV),
    Entry("guidance-terminalvelocityrequired",
          TerminalVelocityRequired(q_eci_ref=Q_LAUNCH, target_radius=a(6.56e6), thrust=a(2.5e4), isp=a(310.0),
                                   throttle=a(1.0)),
          _guidance_call, NAV),
    Entry("guidance-ascent",
          AscentGuidance(target_radius=a(6.5631e6), target_speed=a(7793.0), thrust=a([3.0e4, 8.0e3]),
                         isp=a([290.0, 320.0]), ignition_mass=a([1000.0, 400.0]), burnout_mass=a([500.0, 150.0]),
                         target_flight_path_angle=a(0.01), stage=jnp.asarray(0)),
          _guidance_call, NAV),
    Entry("guidance-ascentterminal",
          TerminalAscentGuidance(q_eci_ref=Q_LAUNCH, target_radius=a(6.5631e6), target_speed=a(7850.0),
                                 thrust=a(8.0e3), isp=a(320.0), target_flight_path_angle=a(0.005), steer_plane=a(0.7),
                                 target_inclination=a(0.6), target_raan=a(0.3), throttle=a(1.0)),
          _guidance_call, NAV),
    Entry("control-null", NullControl(), _control_call, (CMD, NAV)),
    # sampled-data models (DESIGN 8): one sample's update from a non-trivial discrete state, and the held output
    Entry("control-pi-rate-discrete",
          fgnc.DiscretePIRate(period=a(0.02), kp=a(2.0), ki=a(4.0), rate_cmd=a([0.1, -0.2, 0.3]), x0=a([0.01, 0.0, -0.02])),
          _sampled_call, (CMD, NAV)),
    Entry("control-tvc-autopilot",  # sampled at 12 s (gains between breakpoints), output 0.06 s later: the pitch
          # actuator in its lag, the yaw one 13 ms past its rate-limited ramp, toward a command clipped at -0.15 rad
          fgnc.AttitudeAutopilot(
              kp=Table1D([0.0, 10.0, 20.0], [[2e4, 0.3, 0.25], [3e4, 0.5, 0.4], [2e4, 0.2, 0.3]], "kp"),
              kd=Table1D([0.0, 20.0], [[1e4, 0.1, 0.12], [2e4, 0.2, 0.15]], "kd"),
              ki=Table1D([0.0, 20.0], [[1e3, 0.05, 0.04], [2e3, 0.02, 0.03]], "ki"),
              period=a(0.02), lag=a(30.0), rate_limit=a(2.0), position_limits=a([-0.15, 0.2])),
          _sampled_call_at(12.0), (CMD, _nav_at(NAV, 12.06))),
    Entry("sensors-imu",
          fgnc.IMU(period=a(0.01), gyro_bias=a([1e-4, -2e-4, 5e-5]), gyro_scale=a([1e-3, -5e-4, 2e-4]),
                   gyro_misalignment=a([[0.0, 1e-3, -2e-3], [5e-4, 0.0, 1e-3], [-1e-3, 2e-3, 0.0]]),
                   gyro_arw=a([1e-4, 2e-4, 3e-4]), gyro_bias_instability=a([1e-5, 2e-5, 3e-5]),
                   gyro_bias_tau=a([50.0, 100.0, 200.0]), accel_bias=a([1e-2, -2e-2, 3e-2]),
                   accel_scale=a([2e-4, 1e-4, -3e-4]), accel_vrw=a([1e-3, 2e-3, 1e-3]),
                   accel_bias_instability=a([1e-4, 1e-4, 2e-4]), gyro_quantum=a([7e-3, 7e-3, 7e-3]),
                   accel_quantum=a([0.07, 0.07, 0.07])),  # quanta coarse enough that the finite differences stay
          # between rounding steps (a zero quantum, perturbed, would switch quantisation on)
          _sampled_call, (NAV_IMU,)),
    # tracking
    Entry("tracking-null", ftrk.NullTracking(), _tracking_call, TRACKING_X),
    Entry("tracking-ground-radar",
          ftrk.GroundRadar(names=("KWAJ", "GUAM"), latitude=a([0.14, 0.087]), longitude=a([2.94, 2.65]),
                           height=a([40.0, 120.0]), mask=a([0.087, 0.035]), period=a([0.5, 1.0]),
                           range_bias=a([15.0, 0.0]), range_sigma=a([4.0, 10.0]),
                           azimuth_sigma=a([2e-4, 1e-3])),
          _tracking_call, TRACKING_X),
    Entry("sensors-imu-strapdown",
          fgnc.StrapdownIMU(period=a(0.01), gyro_bias=a([1e-4, -2e-4, 5e-5]), gyro_scale=a([1e-3, -5e-4, 2e-4]),
                            gyro_arw=a([1e-4, 2e-4, 3e-4]), accel_bias=a([1e-2, -2e-2, 3e-2]),
                            accel_vrw=a([1e-3, 2e-3, 1e-3]), gyro_quantum=a([7e-3, 7e-3, 7e-3]),
                            accel_quantum=a([0.07, 0.07, 0.07]), nav_j2=a(1.08e-3),  # quanta as the IMU's
                            align_position_error=a([10.0, -5.0, 3.0]), align_velocity_error=a([0.1, 0.2, -0.1]),
                            align_attitude_error=a([1e-3, -2e-3, 5e-4])),
          # from an aligned discrete state (the perturbed initial one: "aligned" 0.01 > 0), the Earth as input
          _sampled_call, (NAV_IMU, EllipsoidalEarth())),
    # kinematics
    Entry("translational-null", NullTranslational(), _translational_call, TRANSLATIONAL_X),
    Entry("translational-newton", NewtonECI(), _translational_call, TRANSLATIONAL_X),
    Entry("rotational-null", NullRotational(), _rotational_call, ROTATIONAL_X),
    Entry("rotational-3dof", ThreeDOFAttitude(), _rotational_call, ROTATIONAL_X),
    Entry("rotational-6dof", RigidBody6DOF(), _rotational_call, ROTATIONAL_X),
]


def _strong(tree):
    """Float leaves as strongly typed float64 (``jnp.asarray(0.0)`` defaults are weakly typed), so that a
    perturbed copy of a model hits the same compiled function."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=x.dtype) if eqx.is_inexact_array(x) else x, tree)


REGISTRY = [e._replace(model=_strong(e.model), x=_strong(e.x)) for e in REGISTRY]
IDS = [e.id for e in REGISTRY]
_BY_ID = {e.id: e for e in REGISTRY}


# --- helpers ------------------------------------------------------------------------------------------


def _floats(tree):
    return [leaf for leaf in jax.tree.leaves(tree) if eqx.is_inexact_array(leaf)]


def _scale(leaf):
    """Magnitude of a leaf (1 where it is zero): sets perturbation, FD step and output normalisation."""
    s = float(np.max(np.abs(np.asarray(leaf)), initial=0.0))
    return s if s > 0 else 1.0


def _direction(tree, seed):
    """A random direction (NumPy leaves) with the structure of the float leaves of ``tree``, each leaf
    scaled to the size of that leaf."""
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda x: rng.standard_normal(x.shape) * _scale(x), eqx.filter(tree, eqx.is_inexact_array))


def _step(tree, direction, h):
    """``tree + h direction`` on the float leaves (in NumPy: no eager JAX ops to compile)."""
    leaves, treedef = jax.tree.flatten(tree)
    dirs = iter(jax.tree.leaves(direction))
    return jax.tree.unflatten(
        treedef, [jnp.asarray(np.asarray(x) + h * next(dirs)) if eqx.is_inexact_array(x) else x for x in leaves]
    )


def _dot(g, d):
    return sum(float(np.sum(np.asarray(gi) * di)) for gi, di in zip(jax.tree.leaves(g), jax.tree.leaves(d)))


@functools.cache
def _compiled(entry_id):
    """``(model, x) -> (scalar, outputs, (d scalar/d model, d scalar/d x))`` for one entry, jitted once and
    shared by the tests. The scalar is a fixed random contraction of every float output, each divided by
    its size at the nominal point."""
    entry = _BY_ID[entry_id]

    def scalar(model_x, weights):
        out = entry.call(*model_x)
        return sum(jnp.sum(w * leaf) for w, leaf in zip(weights, _floats(out))), out

    value_and_grad = eqx.filter_jit(eqx.filter_value_and_grad(scalar, has_aux=True))
    shapes = [
        leaf.shape
        for leaf in jax.tree.leaves(jax.eval_shape(entry.call, entry.model, entry.x))
        if jnp.issubdtype(leaf.dtype, jnp.inexact)
    ]
    (_, out), _ = value_and_grad((entry.model, entry.x), [jnp.asarray(np.ones(s)) for s in shapes])
    rng = np.random.default_rng(1234)
    weights = [jnp.asarray(rng.standard_normal(np.shape(leaf)) / _scale(leaf)) for leaf in _floats(out)]

    def run(model, x):
        (value, out), grad = value_and_grad((model, x), weights)
        return value, out, grad

    return run


def _perturbed(tree, k, seed=7):
    """``tree`` with every float leaf scaled by ``1 + 0.01 k s`` (one random ``s`` in [-1, 1] per leaf):
    a scaling keeps table breakpoints increasing and signs unchanged."""
    rng = np.random.default_rng(seed)
    factors = iter(rng.uniform(-1.0, 1.0, size=len(_floats(tree))))
    return jax.tree.map(
        lambda x: jnp.asarray(np.asarray(x) * (1.0 + 0.01 * k * next(factors))) if eqx.is_inexact_array(x) else x, tree
    )


def _assert_trees_close(got, want, rtol):
    gl, wl = jax.tree.leaves(got), jax.tree.leaves(want)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    for g, w in zip(gl, wl):
        g, w = np.asarray(g), np.asarray(w)
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=rtol, atol=rtol * max(float(np.max(np.abs(w), initial=0.0)), 1e-300))


def _check_fd(entry, direction, what):
    """Central finite difference of the entry's scalar along ``direction`` (a pair: model, input; step
    1e-6 of each leaf's scale) against its gradient at the nominal point contracted with the direction."""
    run = _compiled(entry.id)
    x0 = (entry.model, entry.x)
    _, _, grad = run(*x0)
    ad = _dot(eqx.filter(grad, eqx.is_inexact_array), direction)
    assert math.isfinite(ad), f"{what}: gradient not finite"
    h = 1e-6
    fp = float(run(*_step(x0, direction, h))[0])
    fm = float(run(*_step(x0, direction, -h))[0])
    fd = (fp - fm) / (2 * h)
    assert abs(ad - fd) <= 1e-6 * max(abs(ad), abs(fd)) + 1e-9, f"{what}: grad.d = {ad!r}, FD = {fd!r}"


# --- shared checks ------------------------------------------------------------------------------------


@pytest.mark.parametrize("entry", REGISTRY, ids=IDS)
def test_outputs_finite(entry):
    out = _compiled(entry.id)(entry.model, entry.x)[1]
    leaves = _floats(out)
    assert leaves, "no float outputs"
    for leaf in leaves:
        assert np.all(np.isfinite(np.asarray(leaf))), f"{entry.id}: non-finite output {leaf}"


@pytest.mark.parametrize("entry", REGISTRY, ids=IDS)
def test_vmap_matches_loop(entry):
    if _floats(entry.model):
        # a batch of 3 models with perturbed float parameters, one input
        models = [_perturbed(entry.model, k) for k in (-1, 0.5, 1)]
        params = [eqx.filter(m, eqx.is_inexact_array) for m in models]
        static = eqx.filter(entry.model, eqx.is_inexact_array, inverse=True)
        batch = jax.tree.map(lambda *xs: jnp.asarray(np.stack(xs)), *params)
        got = eqx.filter_jit(jax.vmap(lambda p: entry.call(eqx.combine(p, static), entry.x)))(batch)
        want = [_compiled(entry.id)(m, entry.x)[1] for m in models]
    else:
        # no parameters: a batch of 3 perturbed inputs, one model
        xs = [_perturbed(entry.x, k) for k in (-1, 0.5, 1)]
        batch = jax.tree.map(lambda *v: jnp.asarray(np.stack(v)), *xs)
        got = eqx.filter_jit(jax.vmap(lambda x: entry.call(entry.model, x)))(batch)
        want = [_compiled(entry.id)(entry.model, x)[1] for x in xs]
    for i, w in enumerate(want):
        _assert_trees_close(jax.tree.map(lambda v: np.asarray(v)[i], got), w, rtol=1e-13)


_WITH_PARAMETERS = [e for e in REGISTRY if _floats(e.model)]


@pytest.mark.parametrize("entry", _WITH_PARAMETERS, ids=[e.id for e in _WITH_PARAMETERS])
def test_grad_parameters_matches_fd(entry):
    direction = (_direction(entry.model, 11), jax.tree.map(np.zeros_like, _direction(entry.x, 0)))
    _check_fd(entry, direction, f"{entry.id} parameters")


@pytest.mark.parametrize("entry", REGISTRY, ids=IDS)
def test_grad_input_matches_fd(entry):
    direction = (jax.tree.map(np.zeros_like, _direction(entry.model, 0)), _direction(entry.x, 13))
    _check_fd(entry, direction, f"{entry.id} input")


# --- the registry is complete -------------------------------------------------------------------------

_PACKAGES = (fenv, fveh, fgnc, fdyn)


def _slot_interfaces():
    """The interface of each slot: the declared type of each field of :class:`Models`."""
    hints = typing.get_type_hints(fdyn.Models)
    return {hints[slot] for slot in fdyn.SLOTS}


def _all_subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _all_subclasses(sub)


def test_registry_covers_every_model():
    interfaces = _slot_interfaces()
    assert len(interfaces) == len(fdyn.SLOTS) and all(c.__name__.startswith("Abstract") for c in interfaces)
    # every exported Abstract* module class of a slot package is one of them
    for pkg in _PACKAGES:
        for name, obj in vars(pkg).items():
            if name.startswith("Abstract") and inspect.isclass(obj) and issubclass(obj, eqx.Module):
                assert obj in interfaces or issubclass(obj, tuple(interfaces)), name
    exported = {
        obj
        for pkg in _PACKAGES
        for obj in vars(pkg).values()
        if inspect.isclass(obj) and issubclass(obj, tuple(interfaces)) and not inspect.isabstract(obj)
    }
    defined = {
        sub
        for base in interfaces
        for sub in _all_subclasses(base)
        if sub.__module__.startswith("flightsim_jax.") and not inspect.isabstract(sub)
    }
    registered = {type(e.model) for e in REGISTRY}
    missing = (exported | defined) - registered
    assert not missing, f"models without a REGISTRY entry: {sorted(c.__name__ for c in missing)}"
    assert len(set(IDS)) == len(IDS)
    # each slot has its unity-transfer (Null) model registered
    for base in interfaces:
        assert any(issubclass(c, base) and c.__name__.startswith("Null") for c in registered), base.__name__


# --- per-model reference checks -----------------------------------------------------------------------

_POSITIONS = a([
    [4.2e6, -3.1e6, 4.6e6],
    [7.0e6, 0.0, 0.0],
    [1.0e5, 2.0e5, -6.6e6],
    [2.6e7, 1.5e7, 8.0e6],
    [-3.0e6, 5.5e6, -1.8e6],
])


_vmapped_field = eqx.filter_jit(lambda g, r: jax.vmap(g)(r))


def _field(gravity):
    """Acceleration [m/s^2] at every row of :data:`_POSITIONS` (one compile per model class)."""
    return np.asarray(_vmapped_field(gravity, _POSITIONS))


def test_j2_equals_zonal_without_j3_j4():
    j2 = J2Gravity()
    want = _field(j2)
    got = _field(ZonalGravity(j2.gm, j2.radius, j2.j2, a(0.0), a(0.0)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.max(np.abs(want)))
    # and J3, J4 do change the field (the comparison above is not vacuous)
    full = _field(ZonalGravity(j2.gm, j2.radius, j2.j2, a(2.5e-6), a(1.6e-6)))
    assert np.linalg.norm(full[0] - got[0]) > 1e-5  # [m/s^2] at 570 km


def _nesc_case1_gravity_ft_s2():
    path = resources.files("flightsim_jax.verification") / "data" / "Atmos_01_sim_04.csv"
    with path.open() as f:
        row = next(csv.DictReader(f))
    assert float(row["time"]) == 0.0
    return float(row["localGravity_ft_s2"])


@pytest.mark.parametrize(
    "gravity",
    [J2Gravity(), J2Gravity(a(3.986004418e14), a(1.08262982e-3), a(6378137.0))],
    ids=["default", "nesc-constants"],
)
def test_j2_matches_nesc_case1_local_gravity(gravity):
    g_ref = _nesc_case1_gravity_ft_s2()
    assert 32.1 < g_ref < 32.2
    r = EllipsoidalEarth().ecef_from_geodetic(a(0.0), a(0.0), a(30000 * FT))
    g = float(jnp.linalg.norm(gravity(r))) / FT
    assert abs(g / g_ref - 1) < 1e-9, (g, g_ref)


def test_zonal_acceleration_is_gradient_of_potential():
    zonal = ZonalGravity.from_constants("wgs84")
    acc = _field(zonal)
    h = 1.0  # [m]
    steps = np.concatenate([np.eye(3), -np.eye(3)]) * h  # +-h along each axis
    pts = _POSITIONS[:, None, :] + steps[None]  # (5, 6, 3)
    potential = jax.jit(jax.vmap(jax.vmap(lambda r: zonal_potential(r, zonal.gm, zonal.radius,
                                                                    (zonal.j2, zonal.j3, zonal.j4)))))
    u = np.asarray(potential(pts))
    fd = (u[:, :3] - u[:, 3:]) / (2 * h)
    np.testing.assert_allclose(acc, fd, rtol=0, atol=1e-7 * np.max(np.linalg.norm(acc, axis=1)))
    # the acceleration points (roughly) at the centre: the potential's sign convention
    assert np.all(np.sum(acc * np.asarray(_POSITIONS), axis=1) < 0)


def test_zonal_potential_against_legendre():
    from scipy.special import eval_legendre

    gm, radius, jn = 3.986004418e14, 6378137.0, (1.0826e-3, -2.5e-6, -1.6e-6)
    r = np.asarray(_POSITIONS)
    rn = np.linalg.norm(r, axis=1)
    s = r[:, 2] / rn
    want = gm / rn * (1 - sum(j * (radius / rn) ** n * eval_legendre(n, s) for n, j in zip((2, 3, 4), jn)))
    got = jax.jit(jax.vmap(lambda p: zonal_potential(p, gm, radius, tuple(a(j) for j in jn))))(_POSITIONS)
    np.testing.assert_allclose(got, want, rtol=1e-14)


def test_point_mass_inverse_square():
    gm = 4.9048695e12  # the Moon
    g = PointMassGravity(a(gm))
    acc, r = _field(g), np.asarray(_POSITIONS)
    rn = np.linalg.norm(r, axis=1)
    np.testing.assert_allclose(np.linalg.norm(acc, axis=1), gm / rn**2, rtol=1e-14)
    np.testing.assert_allclose(acc / np.linalg.norm(acc, axis=1)[:, None], -r / rn[:, None], atol=1e-15)
    assert float(g.mu()) == gm


def test_exponential_atmosphere_at_one_scale_height():
    atm = ExponentialAtmosphere(rho0=a(1.2), scale_height=a(8000.0), temperature=a(260.0))
    out = atm(a(8000.0))
    np.testing.assert_allclose(out.density, 1.2 / math.e, rtol=1e-15)
    np.testing.assert_allclose(atm(a(0.0)).density, 1.2, rtol=1e-15)
    np.testing.assert_allclose(out.pressure, 1.2 / math.e * 287.05287 * 260.0, rtol=1e-14)
    np.testing.assert_allclose(out.temperature, 260.0, rtol=1e-15)
    np.testing.assert_allclose(out.speed_of_sound, math.sqrt(1.4 * 287.05287 * 260.0), rtol=1e-14)


def test_rocket_engine_thrust_and_flow():
    f_vac, isp, area, p = 1.2e6, 311.0, 0.9, 4.0e4
    direction = jnp.array([0.0, 0.6, 0.8])
    eng = RocketEngine(a(f_vac), a(isp), a(area), a(1.0), direction)
    out = eng(a(0.0), a(1.0), a(p), a(100.0))
    np.testing.assert_allclose(out.thrust, f_vac - area * p, rtol=1e-15)
    np.testing.assert_allclose(out.force_body, (f_vac - area * p) * np.asarray(direction), rtol=1e-15)
    np.testing.assert_allclose(out.mass_flow, f_vac / (isp * 9.80665), rtol=1e-15)
    assert G0 == 9.80665
    np.testing.assert_array_equal(out.moment_body, np.zeros(3))
    # throttle scales vacuum thrust and flow; the engine's own setting multiplies the command
    half = RocketEngine(a(f_vac), a(isp), a(area), a(0.5), direction)(a(0.0), a(0.8), a(p), a(100.0))
    np.testing.assert_allclose(half.thrust, 0.4 * f_vac - area * p, rtol=1e-15)
    np.testing.assert_allclose(half.mass_flow, 0.4 * f_vac / (isp * 9.80665), rtol=1e-15)
    # burnout is an event, not a switch in the model: the output does not depend on the propellant left
    # (so the vector field stays smooth across the burnout criterion)
    dry = eng(a(0.0), a(1.0), a(p), a(0.0))
    wet = eng(a(0.0), a(1.0), a(p), a(100.0))
    assert float(dry.thrust) == float(wet.thrust) > 0.0 and float(dry.mass_flow) == float(wet.mass_flow)
    # tabulated: thrust interpolated against time since ignition
    tab = TabulatedRocketEngine(Table1D([0.0, 10.0, 60.0], [8e5, 1.1e6, 1.0e6]), a(isp), a(area), a(2.0))
    out = tab(a(7.0), a(1.0), a(p), a(100.0))  # 5 s after ignition: midway 8e5 -> 1.1e6
    np.testing.assert_allclose(out.thrust, 9.5e5 - area * p, rtol=1e-15)
    np.testing.assert_allclose(out.mass_flow, 9.5e5 / (isp * 9.80665), rtol=1e-15)
    assert float(tab(a(7.0), a(1.0), a(p), a(0.0)).mass_flow) == float(out.mass_flow)


def _air(v_body, w_body, rho, sound=340.0):
    return air_data(a(v_body), a(w_body), AtmosphereOut(a(rho), a(0.0), a(0.0), a(sound)))


def test_constant_drag_opposes_velocity():
    v = np.array([230.0, -15.0, 40.0])
    air = _air(v, [0.0, 0.0, 0.0], 0.6)
    qbar = 0.5 * 0.6 * np.dot(v, v)
    np.testing.assert_allclose(air.dynamic_pressure, qbar, rtol=1e-15)
    out = ConstantDrag(a(0.47), a(0.0182))(air)
    np.testing.assert_allclose(out.force_body, -qbar * 0.0182 * 0.47 * v / np.linalg.norm(v), rtol=1e-14)
    np.testing.assert_array_equal(out.moment_body, np.zeros(3))
    # Mach table: C_D at Mach 0.7 on a 0.6 -> 0.8 segment from 0.3 -> 0.5 is 0.4
    v = np.array([0.7 * 340.0, 0.0, 0.0])
    out = MachTableDrag(Table1D([0.0, 0.6, 0.8, 2.0], [0.3, 0.3, 0.5, 0.4]), a(2.0))(_air(v, [0, 0, 0], 0.6))
    np.testing.assert_allclose(out.force_body, [-0.5 * 0.6 * (0.7 * 340.0) ** 2 * 2.0 * 0.4, 0.0, 0.0], rtol=1e-14)


def test_body_coefficients_roll_damping_and_pitch_stiffness():
    S, b, c, V, rho = 27.87, 9.14, 3.45, 200.0, 0.9
    qbar = 0.5 * rho * V**2
    # roll damping alone: L = qbar S b Clp p b / (2V)
    p = 0.4
    aero = BodyCoefficients(area=a(S), span=a(b), chord=a(c), clp=a(-0.45))
    out = aero(_air([V, 0.0, 0.0], [p, 0.0, 0.0], rho))
    np.testing.assert_allclose(out.moment_body, [qbar * S * b * (-0.45) * p * b / (2 * V), 0.0, 0.0], rtol=1e-14,
                               atol=1e-12)
    np.testing.assert_allclose(out.force_body, np.zeros(3), atol=1e-12)
    # pitch stiffness alone, at alpha = 5 deg: M = qbar S c Cma alpha
    alpha = math.radians(5.0)
    v = [V * math.cos(alpha), 0.0, V * math.sin(alpha)]
    aero = BodyCoefficients(area=a(S), span=a(b), chord=a(c), cma=a(-0.7), cza=a(-4.5))
    out = aero(_air(v, [0.0, 0.0, 0.0], rho))
    np.testing.assert_allclose(out.moment_body[1], qbar * S * c * (-0.7) * alpha, rtol=1e-13)
    np.testing.assert_allclose(out.force_body, [0.0, 0.0, qbar * S * (-4.5) * alpha], rtol=1e-13, atol=1e-9)
    np.testing.assert_allclose(np.asarray(out.moment_body)[[0, 2]], [0.0, 0.0], atol=1e-12)


def test_launch_vehicle_aerodynamics_against_a_hand_computation():
    """:class:`LaunchVehicleAerodynamics` against the hand computation (tables interpolated with ``np.interp``):
    pitch plane at alpha = 4 deg, Mach 1.0: axial ``-qbar S C_A``, normal ``N = qbar S C_Na sin(alpha)`` toward -z,
    moment ``N (x_cp - x_cg)`` about each of two CGs (the full and the burnt-out vehicle's: the moment follows the
    CG), nose-up with the centre of pressure ahead of the CG; the total angle of attack of a combined alpha/beta
    crossflow; pitch and yaw damping ``qbar S l^2 C_mq (q, r) / (2V)`` against the rates. Measured: 2.2e-16 relative at
    most (most values exact); asserted: 1e-15."""
    mach_bp, S, l, cmq = [0.0, 0.8, 1.2, 3.0], 21.0, 42.0, -25.0
    cna, xcp, ca = [2.8, 3.0, 3.6, 3.1], [-12.0, -11.0, -13.0, -14.0], [0.3, 0.35, 0.6, 0.4]
    aero = LaunchVehicleAerodynamics(Table1D(mach_bp, cna), Table1D(mach_bp, xcp), Table1D(mach_bp, ca), a(S), a(l),
                                     a(cmq))
    call = jax.jit(lambda v, w, cg: aero(_air(v, w, 0.3, 300.0), cg))
    V, alpha = 300.0, math.radians(4.0)
    qbar = 0.5 * 0.3 * V**2
    c_na, x_cp, c_a = (np.interp(1.0, mach_bp, t) for t in (cna, xcp, ca))
    N = qbar * S * c_na * math.sin(alpha)
    for x_cg in (-21.0, -24.5):
        out = call(a([V * math.cos(alpha), 0.0, V * math.sin(alpha)]), a(np.zeros(3)), a([x_cg, 0.0, 0.0]))
        np.testing.assert_allclose(out.force_body, [-qbar * S * c_a, 0.0, -N], rtol=1e-15, atol=1e-9)
        np.testing.assert_allclose(out.moment_body, [0.0, N * (x_cp - x_cg), 0.0], rtol=1e-15, atol=1e-9)
        assert float(out.moment_body[1]) > 0  # centre of pressure ahead of the CG: statically unstable
    # total angle of attack: crossflow (v, w), |N| = qbar S C_Na sin(alpha_t), against the crossflow
    vel = np.array([280.0, -60.0, 90.0])
    out = call(a(vel), a(np.zeros(3)), a([-21.0, 0.0, 0.0]))
    Vt = np.linalg.norm(vel)
    q_t, c_na_t, x_cp_t = 0.5 * 0.3 * Vt**2, np.interp(Vt / 300.0, mach_bp, cna), np.interp(Vt / 300.0, mach_bp, xcp)
    sin_at = math.sin(math.acos(vel[0] / Vt))
    normal = -q_t * S * c_na_t * sin_at * vel[1:] / np.linalg.norm(vel[1:])
    np.testing.assert_allclose(out.force_body[1:], normal, rtol=1e-15)
    np.testing.assert_allclose(out.moment_body, np.cross([x_cp_t + 21.0, 0.0, 0.0], out.force_body), rtol=1e-15)
    # damping alone (alpha = 0): opposes the pitch and yaw rates
    w = np.array([0.3, 0.05, -0.02])
    out = call(a([V, 0.0, 0.0]), a(w), a([-21.0, 0.0, 0.0]))
    np.testing.assert_allclose(out.moment_body, [0.0, qbar * S * l**2 * cmq * w[1] / (2 * V),
                                                 qbar * S * l**2 * cmq * w[2] / (2 * V)], rtol=1e-15)
    assert float(out.moment_body[1]) < 0 < float(out.moment_body[2])


def test_staged_mass_three_stage_arithmetic():
    dry, prop, payload = [4000.0, 1200.0, 300.0], [30000.0, 8000.0, 1500.0], 150.0
    stack = [StagedMass(a(dry), a(prop), a(payload), jnp.asarray(k)) for k in range(3)]
    assert float(stack[0].liftoff_mass()) == 45150.0
    # burnout: payload + dry of the stages present + propellant of the stages above
    assert float(stack[0].burnout_mass()) == 150 + 5500 + 9500  # 15150
    assert float(stack[1].burnout_mass()) == 150 + 1500 + 1500  # 3150
    assert float(stack[2].burnout_mass()) == 150 + 300  # 450
    # jettison drops the burning stage's dry mass and any propellant left in it; the next stage starts fully loaded
    assert float(stack[0].jettison(a(15150.0))) == 15150 - 4000
    assert float(stack[0].jettison(a(16000.0))) == 150 + 1200 + 300 + 8000 + 1500  # 850 kg left: dropped too
    assert float(stack[1].jettison(a(3150.0))) == 150 + 300 + 1500
    assert float(stack[2].jettison(a(450.0))) == 150
    props = stack[1](a(7000.0))
    assert float(props.propellant) == 7000.0 - 3150.0
    np.testing.assert_allclose(props.inertia, 7000.0 * np.eye(3), rtol=1e-15)


def test_variable_mass_inertia_midway():
    i_full = np.diag([900.0, 5200.0, 5200.0])
    i_dry = np.array([[300.0, 10.0, 0.0], [10.0, 1600.0, 0.0], [0.0, 0.0, 1700.0]])
    vm = VariableMass(a(5000.0), a(1200.0), a(i_full), a(i_dry))
    mid = vm(a(3100.0))
    np.testing.assert_allclose(mid.inertia, 0.5 * (i_full + i_dry), rtol=1e-15)
    assert float(mid.propellant) == 1900.0
    np.testing.assert_allclose(vm(a(5000.0)).inertia, i_full, rtol=1e-15)
    np.testing.assert_allclose(vm(a(1000.0)).inertia, i_dry, rtol=1e-15)  # held below burnout


def test_winds_ned():
    np.testing.assert_array_equal(NullWind()(a(3.0), a(500.0)), np.zeros(3))
    np.testing.assert_array_equal(ConstantWind(a([5.0, -3.0, 0.5]))(a(3.0), a(9000.0)), [5.0, -3.0, 0.5])
    shear = LinearShearWind(a([2.0, 1.0, 0.0]), a([1e-3, -2e-3, 1e-4]), a(1000.0))
    np.testing.assert_allclose(shear(a(0.0), a(3000.0)), [4.0, -3.0, 0.2], rtol=1e-15)
    np.testing.assert_allclose(shear(a(0.0), a(1000.0)), [2.0, 1.0, 0.0], rtol=1e-15)
    tab = TabulatedWind(Table1D([0.0, 1e3, 5e3], [[0, 0, 0], [4, 2, 0], [12, -6, 1]], "wind"))
    np.testing.assert_allclose(tab(a(0.0), a(3000.0)), [8.0, -2.0, 0.5], rtol=1e-15)
    np.testing.assert_allclose(tab(a(0.0), a(9e3)), [12.0, -6.0, 1.0], rtol=1e-15)  # held above the table
    np.testing.assert_allclose(tab(a(0.0), a(-50.0)), [0.0, 0.0, 0.0], atol=0)  # held below


def test_table1d_rejects_non_monotonic_breakpoints():
    with pytest.raises(InputError, match=r"thrust_curve\.breakpoints.*strictly increasing"):
        Table1D([0.0, 2.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0], name="thrust_curve")
    with pytest.raises(InputError, match=r"cd_mach\.breakpoints"):
        Table1D([0.0, 2.0, 1.0], [1.0, 2.0, 3.0], name="cd_mach")
    with pytest.raises(InputError, match=r"cd_mach\.values"):
        Table1D([0.0, 1.0, 2.0], [1.0, 2.0], name="cd_mach")
    t = Table1D([0.0, 1.0, 2.0], [1.0, 3.0, 2.0], name="ok")
    assert float(t(a(0.5))) == 2.0
