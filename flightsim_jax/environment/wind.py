"""Wind models: none, constant, linear shear and tabulated profiles against altitude.

Wind is the velocity of the air relative to the rotating Earth, in local NED components [m/s].
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_shape
from .._math.interp import Table1D
from ._base import AbstractWind


@final
class NullWind(AbstractWind):
    """Unity transfer: still air (co-rotating with the Earth)."""

    def __call__(self, t, altitude):
        return jnp.zeros(3)


@final
class ConstantWind(AbstractWind):
    """Wind constant in NED."""

    wind_ned: jnp.ndarray  # [m/s], (3,)

    def __check_init__(self):
        check_shape("ConstantWind.wind_ned", self.wind_ned, (3,))

    def __call__(self, t, altitude):
        return self.wind_ned * jnp.ones_like(altitude)


@final
class LinearShearWind(AbstractWind):
    """Linear shear ``w(h) = wind_ned_ref + shear_ned (h - h_ref)``."""

    wind_ned_ref: jnp.ndarray  # wind at the reference altitude [m/s], (3,)
    shear_ned: jnp.ndarray  # gradient [(m/s)/m], (3,)
    h_ref: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # [m]

    def __check_init__(self):
        check_shape("LinearShearWind.wind_ned_ref", self.wind_ned_ref, (3,))
        check_shape("LinearShearWind.shear_ned", self.shear_ned, (3,))

    def __call__(self, t, altitude):
        return self.wind_ned_ref + self.shear_ned * (altitude - self.h_ref)


@final
class TabulatedWind(AbstractWind):
    """Wind profile interpolated linearly in altitude; end values held outside the table."""

    profile: Table1D  # altitude [m] -> wind NED [m/s], values of shape (n, 3)

    def __check_init__(self):
        check_shape("TabulatedWind.profile.values", self.profile.values, (-1, 3))

    def __call__(self, t, altitude):
        return self.profile(altitude)
