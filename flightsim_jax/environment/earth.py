"""Earth shape and rotation, and the frame kernels: ECI <-> ECEF, geodetic <-> ECEF, local NED.

References: NIMA TR8350.2, *Department of Defense World Geodetic System 1984*, 3rd ed. (2000), Table 3.1;
B. R. Bowring, "Transformation from spatial to geographical coordinates", Survey Review 23 (1976).
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_positive
from .._math.quaternion import quat_about_axis, quat_multiply
from ._base import AbstractEarth, Geodetic

WGS84_A = 6378137.0  # semi-major axis [m]
WGS84_INV_F = 298.257223563  # inverse flattening [-]
WGS84_OMEGA = 7.292115e-5  # rotation rate [rad/s]

_BOWRING_ITERATIONS = 4  # converges to < 1e-12 m from the surface to lunar distance


def _geodetic_ellipsoid(r_ecef, a, f):
    """Bowring's iteration on the parametric latitude; exact to < 1e-9 m for h > -1000 km."""
    x, y, z = r_ecef[0], r_ecef[1], r_ecef[2]
    e2 = f * (2.0 - f)
    b = a * (1.0 - f)
    ep2 = e2 / (1.0 - e2)
    p = jnp.sqrt(x * x + y * y + 1e-30)  # finite gradient on the polar axis
    beta = jnp.arctan2(z, (1.0 - f) * p)
    lat = beta
    for _ in range(_BOWRING_ITERATIONS):
        lat = jnp.arctan2(z + ep2 * b * jnp.sin(beta) ** 3, p - e2 * a * jnp.cos(beta) ** 3)
        beta = jnp.arctan2((1.0 - f) * jnp.sin(lat), jnp.cos(lat))
    s, c = jnp.sin(lat), jnp.cos(lat)
    n = a / jnp.sqrt(1.0 - e2 * s * s)
    h = p * c + (z + e2 * n * s) * s - n  # stable at every latitude
    return Geodetic(lat, jnp.arctan2(y, x), h)


def _ecef_ellipsoid(latitude, longitude, altitude, a, f):
    e2 = f * (2.0 - f)
    s, c = jnp.sin(latitude), jnp.cos(latitude)
    n = a / jnp.sqrt(1.0 - e2 * s * s)
    return jnp.stack(
        [(n + altitude) * c * jnp.cos(longitude), (n + altitude) * c * jnp.sin(longitude), (n * (1 - e2) + altitude) * s]
    )


@final
class EllipsoidalEarth(AbstractEarth):
    """Rotating oblate ellipsoid (WGS-84 by default). ``omega = 0`` gives a non-rotating Earth."""

    a: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(WGS84_A))  # semi-major axis [m]
    f: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(1.0 / WGS84_INV_F))  # flattening [-]
    omega: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(WGS84_OMEGA))  # [rad/s]
    theta0: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # [rad]

    def __check_init__(self):
        check_positive("EllipsoidalEarth.a", self.a)
        check_positive("EllipsoidalEarth.f", self.f, allow_zero=True)

    def geodetic_from_ecef(self, r_ecef):
        return _geodetic_ellipsoid(r_ecef, self.a, self.f)

    def ecef_from_geodetic(self, latitude, longitude, altitude):
        return _ecef_ellipsoid(latitude, longitude, altitude, self.a, self.f)

    def reference_radius(self):
        return self.a


@final
class SphericalEarth(AbstractEarth):
    """Rotating sphere; altitude is height above the sphere and latitude is geocentric."""

    radius: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(6371008.8))  # IUGG mean radius [m]
    omega: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(WGS84_OMEGA))  # [rad/s]
    theta0: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # [rad]

    def __check_init__(self):
        check_positive("SphericalEarth.radius", self.radius)

    def geodetic_from_ecef(self, r_ecef):
        x, y, z = r_ecef[0], r_ecef[1], r_ecef[2]
        p = jnp.sqrt(x * x + y * y + 1e-30)
        return Geodetic(jnp.arctan2(z, p), jnp.arctan2(y, x), jnp.sqrt(p * p + z * z) - self.radius)

    def ecef_from_geodetic(self, latitude, longitude, altitude):
        return _ecef_ellipsoid(latitude, longitude, altitude, self.radius, 0.0)

    def reference_radius(self):
        return self.radius


@final
class NullEarth(AbstractEarth):
    """Unity transfer: a non-rotating point body. "Altitude" is the distance from the centre, for
    pure two-body problems where no surface is wanted."""

    omega: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))
    theta0: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))

    def geodetic_from_ecef(self, r_ecef):
        x, y, z = r_ecef[0], r_ecef[1], r_ecef[2]
        p = jnp.sqrt(x * x + y * y + 1e-30)
        return Geodetic(jnp.arctan2(z, p), jnp.arctan2(y, x), jnp.sqrt(p * p + z * z))

    def ecef_from_geodetic(self, latitude, longitude, altitude):
        return _ecef_ellipsoid(latitude, longitude, altitude, 0.0, 0.0)

    def reference_radius(self):
        return jnp.asarray(0.0)


# --- frame kernels -----------------------------------------------------------------------------


def earth_angle(earth: AbstractEarth, t):
    """Rotation angle [rad] of ECEF relative to ECI at time ``t`` [s]."""
    return earth.theta0 + earth.omega * t


def q_eci_ecef(earth: AbstractEarth, t):
    """Orientation of ECEF relative to ECI (maps ECEF components to ECI)."""
    return quat_about_axis(2, earth_angle(earth, t))


def _rot_z(angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def ecef_from_eci(earth: AbstractEarth, t, r_eci):
    """ECEF components of an ECI position (or any vector)."""
    return _rot_z(earth_angle(earth, t)).T @ r_eci


def eci_from_ecef(earth: AbstractEarth, t, r_ecef):
    """ECI components of an ECEF position (or any vector)."""
    return _rot_z(earth_angle(earth, t)) @ r_ecef


def omega_eci(earth: AbstractEarth):
    """Earth rotation vector [rad/s] in ECI (and ECEF) components."""
    return jnp.stack([jnp.zeros_like(earth.omega), jnp.zeros_like(earth.omega), earth.omega])


def earth_relative_velocity_ecef(earth: AbstractEarth, t, r_eci, v_eci):
    """Velocity relative to the rotating Earth [m/s], in ECEF components."""
    return ecef_from_eci(earth, t, v_eci - jnp.cross(omega_eci(earth), r_eci))


def dcm_ned_from_ecef(latitude, longitude):
    """``C_ned_ecef``: rows are the North, East and Down unit vectors in ECEF at the given geodetic
    latitude and longitude [rad]."""
    sl, cl = jnp.sin(latitude), jnp.cos(latitude)
    so, co = jnp.sin(longitude), jnp.cos(longitude)
    return jnp.stack(
        [
            jnp.stack([-sl * co, -sl * so, cl]),
            jnp.stack([-so, co, jnp.zeros_like(so)]),
            jnp.stack([-cl * co, -cl * so, -sl]),
        ]
    )


def q_ecef_ned(latitude, longitude):
    """Orientation of local NED relative to ECEF: rotate by longitude about z, then by
    -(latitude + 90°) about the new y."""
    return quat_multiply(quat_about_axis(2, longitude), quat_about_axis(1, -(latitude + 0.5 * jnp.pi)))
