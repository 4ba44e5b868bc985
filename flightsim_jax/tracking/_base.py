"""Abstract interface and typed output of the ``tracking`` slot: ground stations observing the vehicle."""

import abc

import equinox as eqx
import jax.numpy as jnp


class StationOut(eqx.Module):
    """What one ground station sees of the vehicle (true values; topocentric frame of the station, fixed to the
    rotating Earth)."""

    range: jnp.ndarray  # slant range |r_vehicle - r_station| [m]
    azimuth: jnp.ndarray  # from local north, clockwise (toward east), in [0, 2 pi) [rad]
    elevation: jnp.ndarray  # above the local geodetic horizontal (the ellipsoid's tangent plane) [rad]
    range_rate: jnp.ndarray  # d(range)/dt in the Earth-fixed frame [m/s]
    elevation_margin: jnp.ndarray  # elevation - elevation mask [rad]: > 0 while visible; AOS/LOS criteria
    visible: jnp.ndarray  # 1.0 where elevation_margin > 0, else 0.0 [-]


class AbstractTracking(eqx.Module):
    """Observers of the vehicle: they read the state and the Earth model and feed nothing back."""

    @abc.abstractmethod
    def __call__(self, r_ecef, v_ecef, earth) -> dict:
        """``{station name: StationOut}`` of the vehicle at ECEF position ``r_ecef`` [m] with Earth-relative
        velocity ``v_ecef`` [m/s] (ECEF components), for the Earth model ``earth``."""
