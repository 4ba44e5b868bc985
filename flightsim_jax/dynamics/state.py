"""The state pytree and the initial-state builder.

Frames (DESIGN 3): ECI position and velocity; attitude ``q`` is ``q_eci_body`` (orientation of the body
axes in ECI, Hamilton, scalar first; maps body components to ECI); ``w`` is the body rate with respect
to ECI in body axes. ECI and ECEF coincide at ``t = 0`` unless the Earth model's ``theta0`` says
otherwise.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, check_finite, check_positive, check_shape, check_unit_quaternion, is_concrete
from .._math.quaternion import quat_from_euler321, quat_multiply, rotate_inverse
from ..environment._base import AbstractEarth
from ..environment.earth import dcm_ned_from_ecef, eci_from_ecef, omega_eci, q_eci_ecef, q_ecef_ned


class State(eqx.Module):
    """Integrated state of one vehicle."""

    r: jnp.ndarray  # ECI position [m], (3,)
    v: jnp.ndarray  # ECI velocity [m/s], (3,)
    q: jnp.ndarray  # attitude q_eci_body, unit quaternion, (4,)
    w: jnp.ndarray  # body rate w.r.t. ECI [rad/s], body axes, (3,)
    m: jnp.ndarray  # mass [kg]
    extras: dict = eqx.field(default_factory=dict)  # integrals of named outputs: name -> value (the vector
    # field integrates flatten_outputs()[name] for each name here, see dynamics.vector_field.evaluate)
    discrete: dict = eqx.field(default_factory=dict)  # sampled-data models' states (DESIGN 8): slot name ->
    # {"k": index of the next sample [-], "t_ref": the t_ref that index counts from [s], "state": the model's
    # discrete state}; constant between sample instants (the executive updates it there, see
    # flightsim_jax.executive.sampled; the phase solve does not integrate it). Empty without sampled models.


def check_state(y: State, field: str = "initial state") -> None:
    """Raise :class:`InputError` naming the field unless ``y`` is a well-formed, finite state with a
    unit quaternion and positive mass."""
    check_shape(f"{field}.r", y.r, (3,))
    check_shape(f"{field}.v", y.v, (3,))
    check_unit_quaternion(f"{field}.q", y.q)
    check_shape(f"{field}.w", y.w, (3,))
    check_shape(f"{field}.m", y.m, ())
    for name in ("r", "v", "w"):
        check_finite(f"{field}.{name}", getattr(y, name))
    check_positive(f"{field}.m (mass)", y.m)
    for name, value in y.extras.items():
        check_finite(f"{field}.extras[{name!r}]", value)
    for slot, value in y.discrete.items():
        for leaf in jax.tree.leaves(value):
            check_finite(f"{field}.discrete[{slot!r}]", leaf)


def _deg(x):
    return jnp.deg2rad(jnp.asarray(x, dtype=float))


def initial_state(
    earth: AbstractEarth,
    *,
    latitude_deg,
    longitude_deg,
    altitude_m,
    mass_kg,
    velocity_ned=None,
    speed=None,
    flight_path_angle_deg=None,
    heading_deg=None,
    euler_deg=(0.0, 0.0, 0.0),
    body_rates_deg_s=(0.0, 0.0, 0.0),
    body_rates_relative_to="earth",
    t0=0.0,
    extras=None,
) -> State:
    """State from what engineers write down.

    Args:
        earth: the Earth model (shape, rotation) that defines geodetic coordinates and ECI.
        latitude_deg, longitude_deg: geodetic [deg]; altitude_m: height above the ellipsoid [m].
        mass_kg: mass [kg].
        velocity_ned: Earth-relative velocity [m/s] in local NED; or give ``speed`` [m/s],
            ``flight_path_angle_deg`` (above the local horizontal) and ``heading_deg`` (from north, east
            positive) instead.
        euler_deg: 3-2-1 Euler angles ``(roll, pitch, yaw)`` [deg] of the body relative to local NED.
        body_rates_deg_s: body rates ``(p, q, r)`` [deg/s] in body axes, relative to the Earth
            (``body_rates_relative_to="earth"``) or to ECI (``"eci"``).
        t0: epoch of the state [s] (sets the ECEF-ECI angle).
        extras: initial values of integrated extras, name -> value.
    """
    if is_concrete(latitude_deg) and not (-90.0 <= float(np.asarray(latitude_deg)) <= 90.0):
        raise InputError(f"initial.latitude_deg must be within [-90, 90] deg (got {float(latitude_deg)})")
    check_positive("initial.mass_kg", mass_kg)
    check_finite("initial.altitude_m", altitude_m)
    check_finite("initial.longitude_deg", longitude_deg)
    if body_rates_relative_to not in ("earth", "eci"):
        raise InputError(f"initial.body_rates_relative_to must be 'earth' or 'eci' (got {body_rates_relative_to!r})")
    if velocity_ned is None:
        if speed is None or flight_path_angle_deg is None or heading_deg is None:
            raise InputError(
                "initial velocity: give velocity_ned, or all of speed, flight_path_angle_deg and heading_deg"
            )
        check_positive("initial.speed", speed, allow_zero=True)
        gam, psi = _deg(flight_path_angle_deg), _deg(heading_deg)
        speed = jnp.asarray(speed, dtype=float)
        velocity_ned = speed * jnp.stack([jnp.cos(gam) * jnp.cos(psi), jnp.cos(gam) * jnp.sin(psi), -jnp.sin(gam)])
    check_shape("initial.velocity_ned", velocity_ned, (3,))
    check_finite("initial.velocity_ned", velocity_ned)
    check_shape("initial.euler_deg", euler_deg, (3,))
    check_shape("initial.body_rates_deg_s", body_rates_deg_s, (3,))

    lat, lon = _deg(latitude_deg), _deg(longitude_deg)
    alt = jnp.asarray(altitude_m, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    r_ecef = earth.ecef_from_geodetic(lat, lon, alt)
    r_eci = eci_from_ecef(earth, t0, r_ecef)
    v_rel_ecef = dcm_ned_from_ecef(lat, lon).T @ jnp.asarray(velocity_ned, dtype=float)
    v_eci = eci_from_ecef(earth, t0, v_rel_ecef) + jnp.cross(omega_eci(earth), r_eci)

    roll, pitch, yaw = (_deg(a) for a in euler_deg)
    q_eci_ned = quat_multiply(q_eci_ecef(earth, t0), q_ecef_ned(lat, lon))
    q = quat_multiply(q_eci_ned, quat_from_euler321(roll, pitch, yaw))
    w = _deg(body_rates_deg_s)
    if body_rates_relative_to == "earth":
        w = w + rotate_inverse(q, omega_eci(earth))
    y = State(r_eci, v_eci, q, w, jnp.asarray(mass_kg, dtype=float),
              {k: jnp.asarray(v, dtype=float) for k, v in (extras or {}).items()})
    if is_concrete(y.r):
        check_state(y, "initial")
    return y
