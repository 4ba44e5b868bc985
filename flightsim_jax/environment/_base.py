"""Abstract interfaces and typed outputs of the environment slots: earth, gravity, atmosphere, wind."""

import abc

import equinox as eqx
import jax.numpy as jnp


class AtmosphereOut(eqx.Module):
    """Ambient air properties."""

    density: jnp.ndarray  # [kg/m^3]
    pressure: jnp.ndarray  # [Pa]
    temperature: jnp.ndarray  # [K]
    speed_of_sound: jnp.ndarray  # [m/s]; 0 where undefined (vacuum)


class Geodetic(eqx.Module):
    """Geodetic coordinates of a point."""

    latitude: jnp.ndarray  # geodetic latitude [rad]
    longitude: jnp.ndarray  # [rad], in (-pi, pi]
    altitude: jnp.ndarray  # height above the ellipsoid [m]


class AbstractEarth(eqx.Module):
    """Shape and rotation of the central body.

    ECI and ECEF share the z axis; ECEF is rotated from ECI by ``theta0 + omega t`` about z.
    """

    omega: eqx.AbstractVar[jnp.ndarray]  # rotation rate about ECI z [rad/s]
    theta0: eqx.AbstractVar[jnp.ndarray]  # ECEF-from-ECI rotation angle at t = 0 [rad]

    @abc.abstractmethod
    def geodetic_from_ecef(self, r_ecef) -> Geodetic:
        """Geodetic latitude, longitude, altitude of an ECEF position [m]."""

    @abc.abstractmethod
    def ecef_from_geodetic(self, latitude, longitude, altitude):
        """ECEF position [m] of geodetic latitude, longitude [rad] and altitude [m]."""

    @abc.abstractmethod
    def reference_radius(self):
        """The radius [m] that apsis altitudes are measured from (``apoapsis_altitude = r_a -
        reference_radius()``): the equatorial radius of an ellipsoid, the radius of a sphere, 0 for a
        point Earth. Not the geodetic altitude at the apsis, which depends on its latitude."""


class AbstractGravity(eqx.Module):
    """Gravitational acceleration (no centrifugal term)."""

    @abc.abstractmethod
    def __call__(self, r_eci) -> jnp.ndarray:
        """Acceleration [m/s^2] in ECI at ECI position ``r_eci`` [m] (zonal fields are symmetric about
        the shared z axis, so ECI and ECEF give the same field)."""

    @abc.abstractmethod
    def mu(self) -> jnp.ndarray:
        """Gravitational parameter [m^3/s^2] used for orbital elements (0 for no gravity)."""


class AbstractAtmosphere(eqx.Module):
    """Ambient air as a function of altitude."""

    @abc.abstractmethod
    def __call__(self, altitude) -> AtmosphereOut:
        """Air properties at geodetic altitude ``altitude`` [m]."""


class AbstractWind(eqx.Module):
    """Wind: velocity of the air relative to the rotating Earth."""

    @abc.abstractmethod
    def __call__(self, t, altitude) -> jnp.ndarray:
        """Wind velocity [m/s] in local NED at time ``t`` [s] and geodetic altitude [m]."""
