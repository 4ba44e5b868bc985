"""Ground radar tracking: stations at geodetic positions measuring range, azimuth, elevation and range rate.

**Geometry** (:func:`topocentric`). A station at geodetic latitude ``phi``, longitude ``lambda`` and height ``h``
above the Earth model's ellipsoid sits at ``r_s = earth.ecef_from_geodetic(phi, lambda, h)`` (ECEF, fixed to the
rotating Earth). The line of sight ``rho = r_ecef - r_s`` in the station's local NED frame (rows of
``C_ned_ecef(phi, lambda)``; up = -down, along the ellipsoid normal) gives

``range = |rho|``, ``azimuth = atan2(east, north)`` in ``[0, 2 pi)`` (clockwise from north),
``elevation = atan2(up, sqrt(north^2 + east^2))``, ``range_rate = rho . v_ecef / |rho|``

with ``v_ecef`` the vehicle's velocity relative to the rotating Earth (the station is at rest in ECEF, so this is
the rate of change of the slant range). The vehicle is visible while ``elevation > mask`` (``elevation_margin =
elevation - mask > 0``): acquisition of signal (AOS) is ``elevation_margin`` rising through zero, loss of signal
(LOS) falling through it; both are event criteria like any output (``tracking.<station>.elevation_margin``).
Reference: Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed. (2013), sec. 4.4 (SEZ/topocentric
horizon frame: range, azimuth, elevation and their rates) and algorithm 51 (site position on the ellipsoid).

**Measurements** (:func:`measure`). Each station samples at ``t_k = t_ref + k period`` [s] and reports, while the
vehicle is visible, ``measured = true(t_k) + bias + sigma n_k`` per quantity (range [m], azimuth [rad] wrapped to
``[0, 2 pi)``, elevation [rad], range rate [m/s]), with ``n_k`` four unit normal draws from
``fold_in(fold_in(fold_in(key, TRACKING_STREAM), station index), k)`` of the trajectory's key: a Monte Carlo sample
has its own realisation, a fixed key makes the measurements deterministic and differentiable. The radar observes
and feeds nothing back, so its samples are taken from the flown trajectory at the output grid's instants (each one
a sample instant: input processing refuses an ``output.dt`` that is not a whole number of sample periods) rather
than by the sampled-data executive, which would cut every phase into sample intervals for no change in the
flight. Not visible: ``nan`` (no track).
"""

from typing import final

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_positive, check_shape, fail
from .._math.quaternion import safe_norm
from ..environment.earth import dcm_ned_from_ecef
from ._base import AbstractTracking, StationOut

TRACKING_STREAM = 1000
"""The first ``fold_in`` of the trajectory key for radar noise (the sampled flight-software slots use 0, 1, 2)."""

MEASURED = ("range", "azimuth", "elevation", "range_rate")
"""The measured quantities, in the order of a station's noise draws and of its bias/sigma fields."""

MIN_HEIGHT = -1000.0
"""Lowest station height above the ellipsoid [m] (the Dead Sea shore is at about -430 m)."""


def topocentric(r_ecef, v_ecef, r_station, latitude, longitude):
    """``(range [m], azimuth [rad], elevation [rad], range_rate [m/s])`` of a vehicle at ``r_ecef`` [m] with
    Earth-relative velocity ``v_ecef`` [m/s] (ECEF) seen from a station at ``r_station`` [m] (ECEF) whose local
    vertical is given by its geodetic ``latitude`` and ``longitude`` [rad]. Gradients stay finite at the zenith
    (azimuth undefined: 0 there) and at zero range."""
    rho = r_ecef - r_station
    n, e, d = dcm_ned_from_ecef(latitude, longitude) @ rho
    rng = safe_norm(rho)
    horizontal = safe_norm(jnp.stack([n, e]))
    zenith = (n == 0.0) & (e == 0.0)
    azimuth = jnp.mod(jnp.arctan2(e, jnp.where(zenith, 1.0, n)), 2.0 * jnp.pi)
    elevation = jnp.arctan2(-d, horizontal)
    range_rate = jnp.dot(rho, v_ecef) / jnp.where(rng > 0, rng, 1.0)
    return rng, azimuth, elevation, range_rate


def _per_station(default):
    return eqx.field(converter=lambda x: jnp.asarray(x, dtype=float) + 0.0,
                     default_factory=lambda: jnp.asarray(default))


@final
class NullTracking(AbstractTracking):
    """Unity transfer: no stations, no outputs (costs nothing)."""

    def __call__(self, r_ecef, v_ecef, earth):
        return {}


@final
class GroundRadar(AbstractTracking):
    """Ground radar stations; every field but ``names`` and ``t_ref`` has one entry per station, shape (S,) (or a
    scalar, the same for every station).

    Angles in radians (``[[tracking.stations]]`` gives them in degrees, see
    :data:`~flightsim_jax.tracking.deck.STATION_KEYS`). Outputs, per station ``NAME``: ``tracking.NAME.range`` [m],
    ``.azimuth`` [rad], ``.elevation`` [rad], ``.range_rate`` [m/s], ``.elevation_margin`` [rad], ``.visible`` [-]
    (true values; see the module docstring).
    """

    names: tuple = eqx.field(static=True)  # station names (no '.'), unique
    latitude: jnp.ndarray = _per_station(0.0)  # geodetic [rad], within [-pi/2, pi/2]
    longitude: jnp.ndarray = _per_station(0.0)  # [rad]
    height: jnp.ndarray = _per_station(0.0)  # above the ellipsoid [m], >= MIN_HEIGHT
    mask: jnp.ndarray = _per_station(0.0)  # elevation mask [rad], within [-pi/2, pi/2]
    period: jnp.ndarray = _per_station(1.0)  # sample period [s], > 0
    range_bias: jnp.ndarray = _per_station(0.0)  # [m]
    range_sigma: jnp.ndarray = _per_station(0.0)  # white-noise standard deviation [m], >= 0
    azimuth_bias: jnp.ndarray = _per_station(0.0)  # [rad]
    azimuth_sigma: jnp.ndarray = _per_station(0.0)  # [rad]
    elevation_bias: jnp.ndarray = _per_station(0.0)  # [rad]
    elevation_sigma: jnp.ndarray = _per_station(0.0)  # [rad]
    range_rate_bias: jnp.ndarray = _per_station(0.0)  # [m/s]
    range_rate_sigma: jnp.ndarray = _per_station(0.0)  # [m/s]
    t_ref: jnp.ndarray = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float),
                                   default_factory=lambda: jnp.asarray(0.0))  # time of sample 0 [s]

    def __check_init__(self):
        s = len(self.names)
        if s == 0 or any(not isinstance(n, str) or not n or "." in n for n in self.names):
            fail("GroundRadar.names", f"must be one or more non-empty names without '.' (got {self.names!r})")
        if len(set(self.names)) != s:
            fail("GroundRadar.names", f"must be unique (got {self.names!r})")
        check_shape("GroundRadar.t_ref", self.t_ref, ())
        check_finite("GroundRadar.t_ref", self.t_ref)
        for name in self._per_station_fields():
            if np.shape(getattr(self, name)) != ():
                check_shape(f"GroundRadar.{name}", getattr(self, name), (s,))
            check_finite(f"GroundRadar.{name}", getattr(self, name))
        for name in ("latitude", "mask"):
            v = _concrete(getattr(self, name))
            if v is not None and np.any(np.abs(v) > np.pi / 2):
                fail(f"GroundRadar.{name}", f"must lie within [-90, 90] deg (got {np.rad2deg(v).tolist()} deg)")
        h = _concrete(self.height)
        if h is not None and np.any(h < MIN_HEIGHT):
            fail("GroundRadar.height", f"must be >= {MIN_HEIGHT:g} m above the ellipsoid (got {h.tolist()})")
        check_positive("GroundRadar.period", self.period)
        for q in MEASURED:
            check_positive(f"GroundRadar.{q}_sigma", getattr(self, f"{q}_sigma"), allow_zero=True)

    @classmethod
    def _per_station_fields(cls):
        return tuple(f for f in cls.__dataclass_fields__ if f not in ("names", "t_ref"))

    def per_station(self, name):
        """Field ``name`` with one entry per station, (S,)."""
        return jnp.broadcast_to(getattr(self, name), (len(self.names),))

    def station_ecef(self, earth):
        """ECEF positions [m] of the stations, (S, 3)."""
        return jax.vmap(earth.ecef_from_geodetic)(*(self.per_station(n) for n in ("latitude", "longitude", "height")))

    def __call__(self, r_ecef, v_ecef, earth):
        rng, az, el, rr = jax.vmap(topocentric, in_axes=(None, None, 0, 0, 0))(
            r_ecef, v_ecef, self.station_ecef(earth), self.per_station("latitude"), self.per_station("longitude"))
        margin = el - self.per_station("mask")
        visible = (margin > 0).astype(float)
        return {n: StationOut(rng[i], az[i], el[i], rr[i], margin[i], visible[i]) for i, n in enumerate(self.names)}


def _concrete(x):
    try:
        return np.asarray(x)
    except Exception:  # a tracer: checked where it is concrete
        return None


def measure(radar: GroundRadar, key, t, true: dict) -> dict:
    """The stations' measurements at the sample instants ``t`` [s] (shape (n,); each ``t_ref + k period`` of every
    station), from the true values ``true[name][q]`` (arrays (n,) for q in :data:`MEASURED` and ``"visible"``) and
    the trajectory's PRNG ``key``: ``{name: {q: measured (n,)}}``, ``nan`` where not visible (module docstring)."""
    out = {}
    stream = jax.random.fold_in(key, TRACKING_STREAM)
    for i, name in enumerate(radar.names):
        k = jnp.round((t - radar.t_ref) / radar.per_station("period")[i])
        skey = jax.random.fold_in(stream, i)
        noise = jax.vmap(lambda kk: jax.random.normal(jax.random.fold_in(skey, kk.astype(jnp.uint32)), (4,)))(k)
        seen = true[name]["visible"] > 0.5
        station = {}
        for j, q in enumerate(MEASURED):
            m = true[name][q] + radar.per_station(f"{q}_bias")[i] + radar.per_station(f"{q}_sigma")[i] * noise[:, j]
            if q == "azimuth":
                m = jnp.mod(m, 2.0 * jnp.pi)
            station[q] = jnp.where(seen, m, jnp.nan)
        out[name] = station
    return out
