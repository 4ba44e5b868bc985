"""Aerodynamics models: none, constant drag coefficient, drag tabulated against Mach, and body-axis
force and moment coefficients with damping derivatives (6DOF).

All act on the velocity relative to the air (the rotating atmosphere plus wind), ``AirData``.
Drag ``D = qbar S C_D`` opposes the air-relative velocity. Coefficient conventions follow Stevens, Lewis
& Johnson, *Aircraft Control and Simulation*, 3rd ed., §2.3: body-axis force coefficients
``C_X, C_Y, C_Z`` and moment coefficients ``C_l, C_m, C_n``, rate damping made non-dimensional with
``p b / (2V)``, ``q c / (2V)``, ``r b / (2V)``.
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_positive, check_scalars
from .._math.interp import Table1D
from .._math.quaternion import safe_unit
from ._base import AbstractAerodynamics, AirData, ForcesMoments


def _zero():
    return eqx.field(default_factory=lambda: jnp.asarray(0.0))


def drag_force(air: AirData, cd, area):
    """Drag [N] in body axes, opposite to the air-relative velocity."""
    return -air.dynamic_pressure * area * cd * safe_unit(air.v_air_body)


@final
class NullAerodynamics(AbstractAerodynamics):
    """Unity transfer: no aerodynamic force or moment."""

    def __call__(self, air):
        return ForcesMoments(jnp.zeros(3), jnp.zeros(3))


@final
class ConstantDrag(AbstractAerodynamics):
    """Drag with a constant coefficient; no lift, side force or moment."""

    cd: jnp.ndarray  # drag coefficient [-]
    area: jnp.ndarray  # reference area [m^2]

    def __check_init__(self):
        check_scalars(self, "cd", "area")
        check_positive("ConstantDrag.cd", self.cd, allow_zero=True)
        check_positive("ConstantDrag.area", self.area)

    def __call__(self, air):
        return ForcesMoments(drag_force(air, self.cd, self.area), jnp.zeros(3))


@final
class MachTableDrag(AbstractAerodynamics):
    """Drag coefficient interpolated linearly against Mach number."""

    cd: Table1D  # Mach [-] -> C_D [-]
    area: jnp.ndarray  # reference area [m^2]

    def __check_init__(self):
        check_scalars(self, "area")
        check_positive("MachTableDrag.area", self.area)
        check_positive("MachTableDrag.cd.values", self.cd.values, allow_zero=True)

    def __call__(self, air):
        return ForcesMoments(drag_force(air, self.cd(air.mach), self.area), jnp.zeros(3))


@final
class BodyCoefficients(AbstractAerodynamics):
    """Linear body-axis coefficient model for 6DOF, moments about the CG (moment reference = CG).

    ``C_X = CX0 + CXa α``, ``C_Y = CYb β``, ``C_Z = CZ0 + CZa α``,
    ``C_l = Clb β + Clp p̂ + Clr r̂``, ``C_m = Cm0 + Cma α + Cmq q̂``, ``C_n = Cnb β + Cnp p̂ + Cnr r̂``,
    with ``p̂ = p b / (2V)``, ``q̂ = q c / (2V)``, ``r̂ = r b / (2V)`` from the body rate relative to the air.
    """

    area: jnp.ndarray  # reference area S [m^2]
    span: jnp.ndarray  # reference span b [m]
    chord: jnp.ndarray  # reference chord c [m]
    cx0: jnp.ndarray = _zero()
    cxa: jnp.ndarray = _zero()  # [1/rad]
    cyb: jnp.ndarray = _zero()  # [1/rad]
    cz0: jnp.ndarray = _zero()
    cza: jnp.ndarray = _zero()  # [1/rad]
    clb: jnp.ndarray = _zero()  # [1/rad]
    clp: jnp.ndarray = _zero()
    clr: jnp.ndarray = _zero()
    cm0: jnp.ndarray = _zero()
    cma: jnp.ndarray = _zero()  # [1/rad]
    cmq: jnp.ndarray = _zero()
    cnb: jnp.ndarray = _zero()  # [1/rad]
    cnp: jnp.ndarray = _zero()
    cnr: jnp.ndarray = _zero()

    def __check_init__(self):
        check_scalars(self, *(f for f in self.__dataclass_fields__))
        check_positive("BodyCoefficients.area", self.area)
        check_positive("BodyCoefficients.span", self.span)
        check_positive("BodyCoefficients.chord", self.chord)

    def __call__(self, air):
        v = jnp.maximum(air.airspeed, 1e-6)
        p, q, r = air.w_air_body[0], air.w_air_body[1], air.w_air_body[2]
        ph, qh, rh = p * self.span / (2 * v), q * self.chord / (2 * v), r * self.span / (2 * v)
        a, b = air.alpha, air.beta
        cx = self.cx0 + self.cxa * a
        cy = self.cyb * b
        cz = self.cz0 + self.cza * a
        cl = self.clb * b + self.clp * ph + self.clr * rh
        cm = self.cm0 + self.cma * a + self.cmq * qh
        cn = self.cnb * b + self.cnp * ph + self.cnr * rh
        qs = air.dynamic_pressure * self.area
        force = qs * jnp.stack([cx, cy, cz])
        moment = qs * jnp.stack([self.span * cl, self.chord * cm, self.span * cn])
        return ForcesMoments(force, moment)
