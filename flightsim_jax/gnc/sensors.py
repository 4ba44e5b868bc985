"""Sensor models."""

from typing import final

from ._base import AbstractSensors


@final
class NullSensors(AbstractSensors):
    """Unity transfer: ideal navigation (the flight software sees the true state)."""

    def __call__(self, truth, earth=None):
        return truth
