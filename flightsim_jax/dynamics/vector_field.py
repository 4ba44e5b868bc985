"""The cycling executive: one straight-line vector field wiring every slot (DESIGN 3).

:class:`Models` holds one model per slot. :func:`evaluate` computes, in order: mass properties,
environment (Earth frames, gravity, atmosphere, wind), sensors, guidance, control, propulsion,
aerodynamics, and the kinematics, returning the state derivative and every slot's outputs.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import InputError
from .._math.quaternion import euler321_from_quat, quat_conjugate, quat_multiply, rotate, rotate_inverse, safe_norm
from ..environment._base import AbstractAtmosphere, AbstractEarth, AbstractGravity, AbstractWind, AtmosphereOut
from ..environment.atmosphere import NullAtmosphere
from ..environment.earth import (
    EllipsoidalEarth,
    dcm_ned_from_ecef,
    ecef_from_eci,
    eci_from_ecef,
    omega_eci,
    q_eci_ecef,
    q_ecef_ned,
)
from ..environment.gravity import NullGravity
from ..environment.wind import NullWind
from ..gnc._base import (
    AbstractControl,
    AbstractGuidance,
    AbstractSensors,
    ControlOut,
    GuidanceCommand,
    Navigation,
    NavigationError,
    is_sampled,
    navigation_error,
)
from ..gnc.control import NullControl
from ..gnc.guidance import NullGuidance
from ..gnc.sensors import NullSensors
from ..vehicle._base import (
    AbstractAerodynamics,
    AbstractMass,
    AbstractPropulsion,
    AirData,
    ForcesMoments,
    MassProperties,
    PropulsionOut,
)
from ..vehicle.aerodynamics import NullAerodynamics
from ..vehicle.mass import NullMass
from ..vehicle.propulsion import NullPropulsion
from ..tracking._base import AbstractTracking
from ..tracking.radar import NullTracking
from .kinematics import AbstractRotational, AbstractTranslational, NewtonECI, RigidBody6DOF
from .state import State

SLOTS = (
    "earth",
    "gravity",
    "atmosphere",
    "wind",
    "sensors",
    "guidance",
    "control",
    "propulsion",
    "aerodynamics",
    "mass",
    "tracking",
    "translational",
    "rotational",
)
"""The module slots, in the order the vector field evaluates them (kinematics last)."""


class Models(eqx.Module):
    """The model selected in each slot. Defaults: WGS-84 Earth, every other slot its unity-transfer
    model, Newtonian translation and 6DOF rotation."""

    earth: AbstractEarth = eqx.field(default_factory=EllipsoidalEarth)
    gravity: AbstractGravity = eqx.field(default_factory=NullGravity)
    atmosphere: AbstractAtmosphere = eqx.field(default_factory=NullAtmosphere)
    wind: AbstractWind = eqx.field(default_factory=NullWind)
    sensors: AbstractSensors = eqx.field(default_factory=NullSensors)
    guidance: AbstractGuidance = eqx.field(default_factory=NullGuidance)
    control: AbstractControl = eqx.field(default_factory=NullControl)
    propulsion: AbstractPropulsion = eqx.field(default_factory=NullPropulsion)
    aerodynamics: AbstractAerodynamics = eqx.field(default_factory=NullAerodynamics)
    mass: AbstractMass = eqx.field(default_factory=NullMass)
    tracking: AbstractTracking = eqx.field(default_factory=NullTracking)  # ground stations: observers only
    translational: AbstractTranslational = eqx.field(default_factory=NewtonECI)
    rotational: AbstractRotational = eqx.field(default_factory=RigidBody6DOF)


class Outputs(eqx.Module):
    """Every slot's outputs at one instant (the output segments z_i), plus derived quantities."""

    t: jnp.ndarray  # [s]
    latitude: jnp.ndarray  # geodetic [rad]
    longitude: jnp.ndarray  # [rad]
    altitude: jnp.ndarray  # geodetic height [m]
    radius: jnp.ndarray  # |r| [m]
    r_ecef: jnp.ndarray  # [m]
    v_rel_ned: jnp.ndarray  # Earth-relative velocity, local NED [m/s]
    inertial_speed: jnp.ndarray  # |v_eci| [m/s]
    earth_relative_speed: jnp.ndarray  # [m/s]
    flight_path_angle: jnp.ndarray  # Earth-relative, above the local geodetic horizontal (NED) [rad]
    inertial_flight_path_angle: jnp.ndarray  # inertial, above the plane normal to r (geocentric) [rad]
    angular_rate: jnp.ndarray  # inertial angular rate of the radius vector |r x v| / r^2 [rad/s]
    euler_ned: jnp.ndarray  # (roll, pitch, yaw) of the acting attitude relative to NED [rad]
    q_eci_body: jnp.ndarray  # acting attitude (commanded one in 3DOF)
    gravity: jnp.ndarray  # ECI [m/s^2]
    atmosphere: AtmosphereOut
    wind_ned: jnp.ndarray  # [m/s]
    air: AirData
    mass: MassProperties
    guidance: GuidanceCommand
    control: ControlOut
    propulsion: PropulsionOut
    aerodynamics: ForcesMoments
    acceleration: jnp.ndarray  # non-gravitational specific force, ECI [m/s^2]
    specific_force_body: jnp.ndarray  # the same in body axes of the acting attitude [m/s^2] (what accelerometers sense)
    body_rate: jnp.ndarray  # body rate w.r.t. ECI, body axes [rad/s] (the state's; what gyros sense in 6DOF)
    navigation_error: NavigationError  # the sensors slot's navigated state minus the truth (zero: ideal sensors)
    discrete: dict = eqx.field(default_factory=dict)  # held discrete states of the sampled models: slot -> state
    # (names "discrete.<slot>.<key>", e.g. "discrete.sensors.dtheta"); empty without sampled models
    tracking: dict = eqx.field(default_factory=dict)  # ground stations' view of the vehicle: name -> StationOut
    # (names "tracking.<station>.<quantity>", e.g. "tracking.KWAJ.elevation_margin"); empty without stations


def air_data(v_air_body, w_air_body, atm: AtmosphereOut) -> AirData:
    """Airspeed, Mach, dynamic pressure and aerodynamic angles of an air-relative velocity."""
    speed = safe_norm(v_air_body)
    a = atm.speed_of_sound
    mach = jnp.where(a > 0, speed / jnp.where(a > 0, a, 1.0), 0.0)
    qbar = 0.5 * atm.density * speed**2
    u, v, w = v_air_body[0], v_air_body[1], v_air_body[2]
    alpha = jnp.arctan2(w, jnp.where((u == 0) & (w == 0), 1.0, u))
    beta = jnp.arcsin(jnp.clip(v / jnp.where(speed > 0, speed, 1.0), -1.0, 1.0))
    return AirData(v_air_body, w_air_body, speed, mach, qbar, alpha, beta)


def _flight_path_angle(r, v):
    return jnp.arcsin(jnp.clip(jnp.dot(r, v) / (safe_norm(r) * jnp.maximum(safe_norm(v), 1e-12)), -1.0, 1.0))


class _Environment(eqx.Module):
    """Steps 1-2 of the vector field at one instant, and the true state the flight software starts from."""

    mass_props: MassProperties
    r_ecef: jnp.ndarray
    geo: object
    w_earth: jnp.ndarray
    v_rel_eci: jnp.ndarray
    c_ned_ecef: jnp.ndarray
    v_rel_ned: jnp.ndarray
    gravity: jnp.ndarray
    atm: AtmosphereOut
    wind_ned: jnp.ndarray
    q_eci_ned: jnp.ndarray
    truth: Navigation


def _environment(t, y: State, models: Models) -> _Environment:
    earth = models.earth
    # 1. structure
    mass_props = models.mass(y.m)
    # 2. environment
    r_ecef = ecef_from_eci(earth, t, y.r)
    geo = earth.geodetic_from_ecef(r_ecef)
    w_earth = omega_eci(earth)
    v_rel_eci = y.v - jnp.cross(w_earth, y.r)
    c_ned_ecef = dcm_ned_from_ecef(geo.latitude, geo.longitude)
    v_rel_ned = c_ned_ecef @ ecef_from_eci(earth, t, v_rel_eci)
    gravity = models.gravity(y.r)
    atm = models.atmosphere(geo.altitude)
    wind_ned = models.wind(t, geo.altitude)
    q_eci_ned = quat_multiply(q_eci_ecef(earth, t), q_ecef_ned(geo.latitude, geo.longitude))
    truth = Navigation(
        t, y.r, y.v, v_rel_eci, y.q, y.w, y.m, geo.latitude, geo.longitude, geo.altitude, q_eci_ned, gravity,
        models.gravity.mu(), dict(y.extras),
    )
    return _Environment(mass_props, r_ecef, geo, w_earth, v_rel_eci, c_ned_ecef, v_rel_ned, gravity, atm, wind_ned,
                        q_eci_ned, truth)


FLIGHT_SOFTWARE = ("sensors", "guidance", "control")
"""The slots whose models may be sampled-data models (DESIGN 8), in the order they run."""


def _flight_software(t, y: State, models: Models, truth: Navigation, due=None, keys=None):
    """Steps 3-5: sensors, guidance, control. A sampled model's output is its held discrete state's
    (``y.discrete[slot]``). With ``due`` (slot -> bool) the sampled models due are first updated, in slot order,
    each from its inputs at ``t`` (the upstream outputs after their own updates) and ``keys[slot]``; returns the
    outputs and the new discrete states."""
    discrete = dict(y.discrete)

    def run(slot, *inputs):
        model = getattr(models, slot)
        if not is_sampled(model):
            return model(*inputs)
        d = discrete[slot]
        if due is not None and slot in due:
            new = model.update(d["state"], d["k"], t, *inputs, key=keys[slot])
            new = jax.tree.map(lambda a, b: jnp.where(due[slot], a, b), new, d["state"])
            d = discrete[slot] = {**d, "state": new}
        return model.output(d["state"], *inputs)

    nav = run("sensors", truth, models.earth)
    cmd = run("guidance", nav)
    ctl = run("control", cmd, nav)
    return nav, cmd, ctl, discrete


def sample_update(t, y: State, models: Models, due: dict, keys: dict) -> dict:
    """The discrete states after the sample instant ``t`` [s] of the sampled slots that are ``due`` there
    (slot -> bool; ``keys``: slot -> PRNG key of this sample). The sample counters are the executive's."""
    env = _environment(t, y, models)
    return _flight_software(t, y, models, env.truth, due, keys)[3]


def evaluate(t, y: State, models: Models):
    """State derivative ``dy/dt`` and all outputs at time ``t`` [s] and state ``y``. The derivative of
    ``y.discrete`` (sampled-data states, constant between samples) is empty: the phase solve of a mission with
    sampled models integrates the state without it (:mod:`flightsim_jax.executive.sampled`)."""
    env = _environment(t, y, models)
    earth = models.earth
    mass_props, r_ecef, geo, w_earth, v_rel_eci = env.mass_props, env.r_ecef, env.geo, env.w_earth, env.v_rel_eci
    c_ned_ecef, v_rel_ned, gravity, atm, wind_ned = env.c_ned_ecef, env.v_rel_ned, env.gravity, env.atm, env.wind_ned
    q_eci_ned = env.q_eci_ned
    # 3-5. sensors, guidance and control
    nav, cmd, ctl, _ = _flight_software(t, y, models, env.truth)
    q_att = models.rotational.attitude(y.q, ctl.q_eci_body)
    # 6. propulsion
    prop = models.propulsion(t, ctl.throttle, atm.pressure, mass_props.propellant, ctl.gimbal, mass_props.cg)
    # 7. aerodynamics, on the velocity relative to the (rotating, windy) air
    v_air_eci = v_rel_eci - eci_from_ecef(earth, t, c_ned_ecef.T @ wind_ned)
    w_air_body = y.w - rotate_inverse(q_att, w_earth)
    air = air_data(rotate_inverse(q_att, v_air_eci), w_air_body, atm)
    aero = models.aerodynamics(air, mass_props.cg)
    # 7b. tracking: ground stations observe the vehicle (Earth-fixed position and Earth-relative velocity)
    tracking = models.tracking(r_ecef, ecef_from_eci(earth, t, v_rel_eci), earth)
    # 8. kinematics
    force_body = prop.force_body + aero.force_body
    moment_body = prop.moment_body + aero.moment_body + ctl.moment_body
    specific_force = rotate(q_att, force_body) / y.m
    dr, dv = models.translational(y.r, y.v, gravity, specific_force)
    dq, dw = models.rotational(y.q, y.w, moment_body, mass_props.inertia)

    roll, pitch, yaw = euler321_from_quat(quat_multiply(quat_conjugate(q_eci_ned), q_att))
    out = Outputs(
        t=jnp.asarray(t, dtype=float),
        latitude=geo.latitude,
        longitude=geo.longitude,
        altitude=geo.altitude,
        radius=safe_norm(y.r),
        r_ecef=r_ecef,
        v_rel_ned=v_rel_ned,
        inertial_speed=safe_norm(y.v),
        earth_relative_speed=safe_norm(v_rel_eci),
        flight_path_angle=_flight_path_angle(jnp.array([0.0, 0.0, -1.0]), v_rel_ned),  # up = -down in NED
        inertial_flight_path_angle=_flight_path_angle(y.r, y.v),
        angular_rate=safe_norm(jnp.cross(y.r, y.v)) / jnp.dot(y.r, y.r),
        euler_ned=jnp.stack([roll, pitch, yaw]),
        q_eci_body=q_att,
        gravity=gravity,
        atmosphere=atm,
        wind_ned=wind_ned,
        air=air,
        mass=mass_props,
        guidance=cmd,
        control=ctl,
        propulsion=prop,
        aerodynamics=aero,
        acceleration=specific_force,
        specific_force_body=force_body / y.m,
        body_rate=y.w,
        navigation_error=navigation_error(nav, y.r, y.v, q_att),
        discrete={slot: d["state"] for slot, d in y.discrete.items()},
        tracking=tracking,
    )
    flat = flatten_outputs(out)
    unknown = sorted(set(y.extras) - set(flat))
    if unknown:
        raise InputError(f"state.extras: {unknown} are not outputs to integrate (outputs: {sorted(flat)})")
    extras = {name: flat[name] for name in y.extras}
    return State(dr, dv, dq, dw, -prop.mass_flow, extras), out


def flatten_outputs(out: Outputs) -> dict:
    """Outputs as a flat ``{dotted name: array}`` dict, e.g. ``"altitude"``, ``"air.mach"``,
    ``"guidance.v_go_magnitude"``: the names criteria and output requests use."""
    flat = {}

    def walk(prefix, obj):
        items = obj.items() if isinstance(obj, dict) else ((n, getattr(obj, n)) for n in obj.__dataclass_fields__)
        for name, val in items:
            key = f"{prefix}{name}"
            if isinstance(val, (eqx.Module, dict)):
                walk(key + ".", val)
            else:
                flat[key] = val

    walk("", out)
    return flat
