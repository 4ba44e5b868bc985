"""The tracking slot: ground stations observing the vehicle (radar range, azimuth, elevation, range rate)."""

from ._base import AbstractTracking as AbstractTracking, StationOut as StationOut
from .radar import (
    GroundRadar as GroundRadar,
    NullTracking as NullTracking,
    measure as measure,
    topocentric as topocentric,
)
