"""Gravity models: none, point mass, J2, and zonal harmonics J2-J4.

Constants: WGS-84 from NIMA TR8350.2 (3rd ed., 2000), Table 3.1 and §5 (C̄20 = -0.484166774985e-3,
GM = 3.986004418e14 m^3/s^2); EGM96 from Lemoine et al., NASA/TP-1998-206861 (GM = 3.986004415e14,
a = 6378136.3 m, C̄20 = -0.484165371736e-3, C̄30 = 0.957254173792e-6, C̄40 = 0.539873863789e-6).
Unnormalised zonal coefficients are J_n = -sqrt(2n + 1) C̄_n0.
"""

from typing import final

import math

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_positive
from ._base import AbstractGravity


def _zonal_constants(gm, a, c20, c30, c40):
    return {
        "mu": gm,
        "radius": a,
        "j2": -math.sqrt(5.0) * c20,
        "j3": -math.sqrt(7.0) * c30,
        "j4": -3.0 * c40,
    }


GRAVITY_CONSTANTS = {
    "wgs84": _zonal_constants(3.986004418e14, 6378137.0, -0.484166774985e-3, 0.957254173792e-6, 0.539873863789e-6),
    "egm96": _zonal_constants(3.986004415e14, 6378136.3, -0.484165371736e-3, 0.957254173792e-6, 0.539873863789e-6),
}
"""Named constant sets; WGS-84 takes its J3, J4 from EGM96, as TR8350.2 does."""


def _arr(x):
    return eqx.field(default_factory=lambda: jnp.asarray(x, dtype=float))


@final
class NullGravity(AbstractGravity):
    """Unity transfer: no gravity."""

    def __call__(self, r_eci):
        return jnp.zeros_like(r_eci)

    def mu(self):
        return jnp.asarray(0.0)


@final
class PointMassGravity(AbstractGravity):
    """Central inverse-square field ``-mu r / |r|^3``."""

    gm: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["mu"])  # [m^3/s^2]

    def __check_init__(self):
        check_positive("PointMassGravity.gm", self.gm)

    def __call__(self, r_eci):
        r = jnp.linalg.norm(r_eci)
        return -self.gm * r_eci / r**3

    def mu(self):
        return self.gm


@final
class J2Gravity(AbstractGravity):
    """Point mass plus the J2 zonal term, in closed form (Vallado, *Fundamentals of Astrodynamics and
    Applications*, 4th ed., eq. 8-30)."""

    gm: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["mu"])  # [m^3/s^2]
    j2: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["j2"])  # [-]
    radius: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["radius"])  # reference radius [m]

    def __check_init__(self):
        check_positive("J2Gravity.gm", self.gm)
        check_positive("J2Gravity.radius", self.radius)

    def __call__(self, r_eci):
        x, y, z = r_eci[0], r_eci[1], r_eci[2]
        r2 = x * x + y * y + z * z
        r = jnp.sqrt(r2)
        k = 1.5 * self.j2 * (self.radius**2 / r2)
        zz = 5.0 * z * z / r2
        scale = -self.gm / (r2 * r)
        return scale * jnp.stack([x * (1 + k * (1 - zz)), y * (1 + k * (1 - zz)), z * (1 + k * (3 - zz))])

    def mu(self):
        return self.gm


def zonal_potential(r_eci, gm, radius, jn):
    """Gravitational potential [m^2/s^2] ``mu/r (1 - sum_n J_n (R/r)^n P_n(z/r))`` for ``jn = (J2, J3, J4)``."""
    r = jnp.linalg.norm(r_eci)
    s = r_eci[2] / r
    legendre = (
        0.5 * (3 * s**2 - 1),
        0.5 * (5 * s**3 - 3 * s),
        0.125 * (35 * s**4 - 30 * s**2 + 3),
    )
    u = 1.0
    for n, (j, p) in enumerate(zip(jn, legendre), start=2):
        u = u - j * (radius / r) ** n * p
    return gm / r * u


@final
class ZonalGravity(AbstractGravity):
    """Zonal harmonics J2, J3, J4: the acceleration is the gradient of :func:`zonal_potential`."""

    gm: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["mu"])  # [m^3/s^2]
    radius: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["radius"])  # [m]
    j2: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["j2"])
    j3: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["j3"])
    j4: jnp.ndarray = _arr(GRAVITY_CONSTANTS["wgs84"]["j4"])

    def __check_init__(self):
        check_positive("ZonalGravity.gm", self.gm)
        check_positive("ZonalGravity.radius", self.radius)

    @classmethod
    def from_constants(cls, name: str = "wgs84") -> "ZonalGravity":
        """Zonal field from a named constant set in :data:`GRAVITY_CONSTANTS`."""
        c = GRAVITY_CONSTANTS[name]
        return cls(*(jnp.asarray(c[k]) for k in ("mu", "radius", "j2", "j3", "j4")))

    def __call__(self, r_eci):
        return jax.grad(zonal_potential)(r_eci, self.gm, self.radius, (self.j2, self.j3, self.j4))

    def mu(self):
        return self.gm
