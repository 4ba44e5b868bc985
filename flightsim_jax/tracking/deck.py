"""Input processing of ``[[tracking.stations]]``: deck values -> a checked :class:`GroundRadar`.

Every value is checked here, in Python, before anything is traced, and an error names its deck field
(``tracking.stations[1] (KWAJ).mask_deg: ...``). Units at this edge: degrees for angles, metres, seconds.
"""

import numbers

import numpy as np

from .._checks import deck_error
from .radar import MEASURED, MIN_HEIGHT, GroundRadar

STATION_KEYS = {
    "name": None, "latitude_deg": None, "longitude_deg": None, "height_m": None,  # required
    "mask_deg": 0.0, "period": 1.0,
    "range_bias": 0.0, "range_sigma": 0.0, "azimuth_bias_deg": 0.0, "azimuth_sigma_deg": 0.0,
    "elevation_bias_deg": 0.0, "elevation_sigma_deg": 0.0, "range_rate_bias": 0.0, "range_rate_sigma": 0.0,
}
"""The keys of a station and their defaults (``None``: required): name; geodetic latitude and longitude [deg] and
height above the ellipsoid [m]; elevation mask [deg]; sample period [s]; per measured quantity a bias and a
white-noise standard deviation (range [m], azimuth and elevation [deg], range rate [m/s])."""
STATION_REQUIRED = tuple(k for k, v in STATION_KEYS.items() if v is None)

PERIOD_TOLERANCE = 1e-9
"""Relative tolerance [-] of ``output.dt`` being a whole number of a station's sample periods."""


def _number(path, value):
    if not isinstance(value, numbers.Real) or isinstance(value, bool) or not np.isfinite(value):
        raise deck_error(path, f"expected a finite number, got {value!r}")
    return float(value)


def radar_from_deck(stations, t0: float, output_dt: float):
    """The :class:`GroundRadar` of the deck's stations (``None`` without any); sample 0 at the mission's start
    ``t0`` [s]. ``output_dt`` [s] (0: no output grid) must be a whole number of each station's sample periods,
    so that every grid instant is a sample instant of every station."""
    if not stations:
        return None
    names, cols = [], {k: [] for k in STATION_KEYS if k != "name"}
    for i, st in enumerate(stations):
        name = st.get("name")
        path = f"tracking.stations[{i}]"
        if not isinstance(name, str) or not name or "." in name or name.strip() != name:
            raise deck_error(f"{path}.name", f"expected a station name (non-empty, no '.', no spaces at the ends), "
                             f"got {name!r}")
        if name in names:
            raise deck_error(f"{path}.name", f"duplicate station name {name!r}")
        names.append(name)
        path = f"{path} ({name})"
        v = {k: _number(f"{path}.{k}", st.get(k, d)) for k, d in STATION_KEYS.items() if k != "name"}
        if not -90.0 <= v["latitude_deg"] <= 90.0:
            raise deck_error(f"{path}.latitude_deg",
                             f"expected a latitude within [-90, 90] deg, got {v['latitude_deg']!r}")
        if not -90.0 <= v["mask_deg"] <= 90.0:
            raise deck_error(f"{path}.mask_deg",
                             f"expected an elevation mask within [-90, 90] deg, got {v['mask_deg']!r}")
        if v["height_m"] < MIN_HEIGHT:
            raise deck_error(f"{path}.height_m", f"expected a height >= {MIN_HEIGHT:g} m above the ellipsoid (more "
                             f"than 1 km below it is no station), got {v['height_m']!r}")
        if v["period"] <= 0.0:
            raise deck_error(f"{path}.period", f"expected a sample period > 0 s, got {v['period']!r}")
        for q in MEASURED:
            key = f"{q}_sigma_deg" if q in ("azimuth", "elevation") else f"{q}_sigma"
            if v[key] < 0.0:
                raise deck_error(f"{path}.{key}", f"expected a standard deviation >= 0, got {v[key]!r}")
        if output_dt > 0:
            ratio = output_dt / v["period"]
            if abs(ratio - round(ratio)) > PERIOD_TOLERANCE * max(ratio, 1.0) or round(ratio) < 1:
                raise deck_error(f"{path}.period", f"output.dt = {output_dt:g} s is not a whole number of sample "
                                 f"periods ({v['period']:g} s): the tracking table is written at the output grid's "
                                 "instants, each of which must be a sample instant")
        for k, x in v.items():
            cols[k].append(x)
    deg = np.deg2rad
    radar = GroundRadar(
        names=tuple(names), latitude=deg(cols["latitude_deg"]), longitude=deg(cols["longitude_deg"]),
        height=np.asarray(cols["height_m"]), mask=deg(cols["mask_deg"]), period=np.asarray(cols["period"]),
        range_bias=np.asarray(cols["range_bias"]), range_sigma=np.asarray(cols["range_sigma"]),
        azimuth_bias=deg(cols["azimuth_bias_deg"]), azimuth_sigma=deg(cols["azimuth_sigma_deg"]),
        elevation_bias=deg(cols["elevation_bias_deg"]), elevation_sigma=deg(cols["elevation_sigma_deg"]),
        range_rate_bias=np.asarray(cols["range_rate_bias"]), range_rate_sigma=np.asarray(cols["range_rate_sigma"]),
        t_ref=t0,
    )
    return radar


TABLE_QUANTITIES = ("visible", "range", "azimuth", "elevation", "range_rate")
"""The true quantities of each station's tracking table (saved on the output grid when a deck has stations)."""


def table_output_names(radar) -> tuple:
    """The output names ``tracking.<station>.<q>`` of the tracking tables (none without stations)."""
    if radar is None:
        return ()
    return tuple(f"tracking.{n}.{q}" for n in radar.names for q in TABLE_QUANTITIES)
