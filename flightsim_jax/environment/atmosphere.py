"""Atmosphere models: vacuum, exponential, U.S. Standard Atmosphere 1976.

The 1976 standard's kernel is :func:`flightsim_jax.environment._us1976.us1976_properties`; the
altitude given to it is the geodetic altitude treated as geometric height (as the NASA check cases do).
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_positive
from .._math.interp import Table1D
from ._base import AbstractAtmosphere, AtmosphereOut
from ._us1976 import us1976_properties

R_AIR = 287.05287  # specific gas constant of dry air, R*/M0 of the 1976 standard [J/(kg K)]
GAMMA_AIR = 1.4  # ratio of specific heats [-]


@final
class NullAtmosphere(AbstractAtmosphere):
    """Unity transfer: vacuum (zero density, pressure, temperature; speed of sound reported as 0)."""

    def __call__(self, altitude):
        z = jnp.zeros_like(altitude)
        return AtmosphereOut(z, z, z, z)


@final
class ExponentialAtmosphere(AbstractAtmosphere):
    """Isothermal exponential atmosphere ``rho = rho0 exp(-h / H)``; pressure from the ideal gas law.

    Defaults: sea-level density of the 1976 standard and a 7.2 km scale height at 250 K (a mean over
    0-100 km; Vallado, 4th ed., §8.6.2 uses 7.249 km at 0-25 km).
    """

    rho0: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(1.225))  # [kg/m^3]
    scale_height: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(7200.0))  # [m]
    temperature: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(250.0))  # [K]

    def __check_init__(self):
        check_positive("ExponentialAtmosphere.rho0", self.rho0, allow_zero=True)
        check_positive("ExponentialAtmosphere.scale_height", self.scale_height)
        check_positive("ExponentialAtmosphere.temperature", self.temperature)

    def __call__(self, altitude):
        rho = self.rho0 * jnp.exp(-altitude / self.scale_height)
        t = self.temperature * jnp.ones_like(altitude)
        return AtmosphereOut(rho, rho * R_AIR * t, t, jnp.sqrt(GAMMA_AIR * R_AIR * t))


@final
class US1976Atmosphere(AbstractAtmosphere):
    """U.S. Standard Atmosphere 1976 (NOAA-S/T 76-1562), 0-1000 km.

    ``density_scale`` [-] multiplies the standard's density (pressure, temperature and speed of sound are
    the standard's): a density dispersion of a Monte Carlo study (1 = the standard). ``density_factor`` [-], a
    table over geodetic altitude [m] (default 1 everywhere), multiplies it too: a dispersed density profile
    (e.g. an altitude-correlated perturbation, :class:`flightsim_jax.studies.dispersions.GaussMarkovProfile`).
    """

    density_scale: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(1.0))  # [-]
    density_factor: Table1D = eqx.field(
        default_factory=lambda: Table1D([0.0, 1.0e6], [1.0, 1.0], name="density_factor"))  # [-] over altitude [m]

    def __check_init__(self):
        check_positive("US1976Atmosphere.density_scale", self.density_scale)

    def __call__(self, altitude):
        t, p, rho, a = us1976_properties(altitude)
        return AtmosphereOut(self.density_scale * self.density_factor(altitude) * rho, p, t, a)
