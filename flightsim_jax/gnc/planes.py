"""Orbit planes through a launch site, launch azimuths, and the launch times of a plane's passes over the site.

Spherical trigonometry on the site's geocentric latitude ``phi`` and longitude ``lam`` (the direction of its
position vector, which the plane must contain), in ECI as the Earth model defines it (with a deck epoch, the
date's: :mod:`flightsim_jax.environment.epoch`). A plane of inclination ``i`` passes over the site only if ``|cos
i| <= cos phi``; the site then lies at argument of latitude ``u`` with ``sin u = sin phi / sin i``, on the
**ascending** pass (moving north, ``|u| <= 90 deg``) or the **descending** one (``u`` -> ``180 deg - u``). There:

- the inertial azimuth of the orbit's velocity (from north, towards east) has ``sin beta = cos i / cos phi``
  (``cos beta`` positive on the ascending pass, negative on the descending one);
- the site's right ascension exceeds the node's by ``atan2(cos i sin u, cos u)``, so the plane through the site
  at Earth angle ``theta`` has ``RAAN = theta + lam - atan2(cos i sin u, cos u)``.

The launch azimuth, Earth-relative, is the heading of the velocity to be gained, ``V (sin beta, cos beta)`` in
(east, north) less the site's rotation speed ``omega rho`` eastward (``rho`` its distance from the axis):
Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed., sec. 6.4 (the launch-site geometry and its
window); the usual first-order estimate, which takes the insertion on the site's latitude (a long ascent inserts
downrange, where the plane's azimuth differs). Every function but :func:`pass_times` is traceable (``vmap``,
``grad``) in its numeric arguments.
"""

import math

import jax.numpy as jnp
import numpy as np

from .._checks import deck_error


def site_direction(earth, latitude, longitude, altitude):
    """``(geocentric latitude [rad], longitude [rad], distance from the rotation axis [m])`` of the site at geodetic
    ``latitude``, ``longitude`` [rad] and ``altitude`` [m] on ``earth``."""
    r = earth.ecef_from_geodetic(latitude, longitude, altitude)
    rho = jnp.hypot(r[0], r[1])
    return jnp.arctan2(r[2], rho), jnp.arctan2(r[1], r[0]), rho


def check_direct_ascent(path: str, latitude, inclination):
    """Refuse, under ``path``, a plane of ``inclination`` [rad] that never passes over a site at geocentric
    ``latitude`` [rad] (``|cos i| > cos phi``: an inclination below the latitude, or above 180 deg less it)."""
    if abs(math.cos(float(inclination))) > math.cos(float(latitude)):
        raise deck_error(path, f"inclination {math.degrees(float(inclination)):.4g} deg: a plane that never passes "
                         f"over the launch site (geocentric latitude {math.degrees(float(latitude)):.4g} deg; "
                         "a direct ascent needs the latitude <= inclination <= 180 deg - latitude)")


def _argument_of_latitude(latitude, inclination, descending):
    u = jnp.arcsin(jnp.clip(jnp.sin(latitude) / jnp.sin(inclination), -1.0, 1.0))
    return jnp.where(descending, jnp.pi - u, u)


def inertial_azimuth(latitude, inclination, descending=False):
    """Azimuth [rad, from north towards east] of the inertial velocity of the orbit of ``inclination`` at the site
    (geocentric ``latitude``), on its ascending or ``descending`` pass."""
    s = jnp.clip(jnp.cos(inclination) / jnp.cos(latitude), -1.0, 1.0)
    beta = jnp.arcsin(s)
    return jnp.where(descending, jnp.pi - beta, beta)


def launch_azimuth(latitude, inclination, orbit_speed, rotation_speed, descending=False):
    """Earth-relative launch azimuth [rad, from north towards east] into the plane of ``inclination``: the heading
    of the inertial velocity ``orbit_speed`` [m/s] along :func:`inertial_azimuth` less the site's eastward
    ``rotation_speed`` [m/s] (``omega rho``, :func:`site_direction`)."""
    beta = inertial_azimuth(latitude, inclination, descending)
    return jnp.arctan2(orbit_speed * jnp.sin(beta) - rotation_speed, orbit_speed * jnp.cos(beta))


def plane_raan(latitude, longitude, inclination, earth_angle, descending=False):
    """RAAN [rad, in [0, 2 pi)] of the plane of ``inclination`` through the site (geocentric ``latitude``,
    ``longitude`` [rad]) when the Earth angle is ``earth_angle`` [rad] (ECEF from ECI: ``theta0 + omega t``), on
    its ascending or ``descending`` pass."""
    u = _argument_of_latitude(latitude, inclination, descending)
    offset = jnp.arctan2(jnp.cos(inclination) * jnp.sin(u), jnp.cos(u))
    return jnp.mod(earth_angle + longitude - offset, 2.0 * jnp.pi)


def pass_times(latitude, longitude, inclination, raan, theta0, omega, start, duration):
    """The times [s] in ``[start, start + duration)`` at which the plane of ``inclination`` and ``raan`` [rad] passes
    over the site (geocentric ``latitude``, ``longitude``), the Earth angle being ``theta0 + omega t``: a launch
    window's in-plane instants, as ``[(t, "ascending" | "descending"), ...]`` in time order."""
    out = []
    for descending in (False, True):
        at_zero = float(plane_raan(latitude, longitude, inclination, theta0, descending))
        first = ((float(raan) - at_zero) % (2.0 * math.pi)) / float(omega)  # the plane's RAAN grows at omega
        period = 2.0 * math.pi / float(omega)
        t = first + math.ceil((start - first) / period) * period
        while t < start + duration:
            out.append((t, "descending" if descending else "ascending"))
            t += period
    return sorted(out)


def pass_times_of_deck_site(earth, latitude_deg, longitude_deg, altitude_m, inclination_deg, raan_deg, start=0.0,
                            duration=86400.0):
    """:func:`pass_times` for a site given as a deck gives it (geodetic degrees, metres) on ``earth`` (its
    ``theta0`` and ``omega``: with a deck epoch, the date's), the plane in degrees."""
    lat, lon, _ = site_direction(earth, np.deg2rad(latitude_deg), np.deg2rad(longitude_deg), altitude_m)
    return pass_times(lat, lon, np.deg2rad(inclination_deg), np.deg2rad(raan_deg), float(earth.theta0),
                      float(earth.omega), start, duration)
