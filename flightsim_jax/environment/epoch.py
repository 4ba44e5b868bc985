"""The mission epoch (a UTC date) and the Earth rotation angle it fixes.

A deck's ``[initial] epoch = "YYYY-MM-DDThh:mm:ssZ"`` dates the initial time ``t0``: the Earth model's ECI is then
the frame whose x axis points at the Celestial Intermediate Origin and whose z axis is the Earth's rotation axis,
with ECEF turned from it by the Earth rotation angle (IERS Conventions 2010, eq. 5.15; SOFA's ``era00``):

    ERA(T_u) = 2 pi (0.7790572732640 + 1.00273781191135448 T_u),   T_u = JD(UT1) - 2451545.0.

What this frame neglects: precession and nutation (the ECI axes are those of the date, not of J2000: a RAAN is
measured from the date's CIO), polar motion (ECEF's z is the rotation axis, < 0.5" off the ITRF pole), and
UT1 - UTC (the epoch is taken as UT1: |UT1 - UTC| < 0.9 s, up to 6.6e-5 rad, 0.004 deg, of Earth angle). The Earth
model then turns at its own ``omega`` (WGS-84: 7.292115e-5 rad/s; the ERA rate is 7.2921151467e-5 rad/s, 1.3e-7
rad a day apart). Without an epoch, ECI = ECEF at t = 0 as before.
"""

import datetime
import math
import re

from .._checks import deck_error

J2000 = 2451545.0
"""Julian date of 2000-01-01 12:00:00 (the ERA formula's origin)."""
ERA_J2000 = 0.7790572732640
"""Earth rotation angle at J2000.0 UT1 [revolutions]."""
ERA_RATE_EXCESS = 0.00273781191135448
"""Earth rotation angle per UT1 day, less one revolution [revolutions] (the rate is 1.00273781191135448; the
excess is kept apart, as SOFA does, because ``1.00273781191135448 - 1`` in float64 is 1e-16 off: 6e-12 rad after
26 years)."""

_EPOCH = re.compile(r"^(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2}):(\d{2}(?:\.\d+)?)Z$")


def parse_epoch(path: str, text) -> tuple[float, float]:
    """``(JD at 0h UTC of the date, fraction of the day)`` of ``text`` (ISO 8601 in UTC, ``YYYY-MM-DDThh:mm:ssZ``,
    seconds may have a fraction). Anything else, another time zone or a leap second is refused under ``path``."""
    m = _EPOCH.match(text) if isinstance(text, str) else None
    if m is None:
        raise deck_error(path, f"expected a UTC date 'YYYY-MM-DDThh:mm:ssZ' (e.g. '2027-03-01T14:30:00Z'), got "
                         f"{text!r}" + ("; give the time in UTC, with the suffix Z" if isinstance(text, str) and
                                        re.search(r"[+-]\d{2}:?\d{2}$|T.*[^Z\d.]$", text) else ""))
    year, month, day, hour, minute = (int(g) for g in m.groups()[:5])
    second = float(m.group(6))
    if second >= 60.0:
        raise deck_error(path, f"second {second:g}: a leap second (or later) is not supported; got {text!r}")
    try:
        date = datetime.date(year, month, day)
    except ValueError as err:
        raise deck_error(path, f"not a calendar date ({err}): {text!r}") from None
    if hour > 23 or minute > 59:
        raise deck_error(path, f"not a time of day: {text!r}")
    jd0 = date.toordinal() + 1721424.5  # 0001-01-01 (ordinal 1) is JD 1721425.5 at 0h
    return jd0, (hour * 3600.0 + minute * 60.0 + second) / 86400.0


def earth_rotation_angle(jd_whole: float, jd_fraction: float) -> float:
    """The Earth rotation angle [rad, in [0, 2 pi)] at the two-part Julian date ``jd_whole + jd_fraction`` (UT1),
    summed as SOFA's ``era00`` sums it (the day fractions apart from the days, for precision)."""
    t = jd_fraction + (jd_whole - J2000)
    f = math.fmod(jd_whole, 1.0) + math.fmod(jd_fraction, 1.0)
    return (2.0 * math.pi * (f + ERA_J2000 + ERA_RATE_EXCESS * t)) % (2.0 * math.pi)  # fmod, then into [0, 2 pi)


def earth_angle_at_epoch(path: str, text) -> float:
    """:func:`earth_rotation_angle` of the deck's epoch ``text`` (:func:`parse_epoch`)."""
    return earth_rotation_angle(*parse_epoch(path, text))
