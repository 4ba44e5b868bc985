"""Aerodynamics models: none, constant drag coefficient, drag tabulated against Mach, body-axis force and moment
coefficients with damping derivatives (6DOF), and the axisymmetric launch vehicle of tabulated normal-force slope,
centre of pressure (against Mach, and the total angle of attack where given) and axial force (6DOF, moments about
the moving centre of mass).

All act on the velocity relative to the air (the rotating atmosphere plus wind), ``AirData``.
Drag ``D = qbar S C_D`` opposes the air-relative velocity. Coefficient conventions follow Stevens, Lewis
& Johnson, *Aircraft Control and Simulation*, 3rd ed., §2.3: body-axis force coefficients
``C_X, C_Y, C_Z`` and moment coefficients ``C_l, C_m, C_n``, rate damping made non-dimensional with
``p b / (2V)``, ``q c / (2V)``, ``r b / (2V)``.
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_positive, check_scalars, check_shape, fail, is_concrete
from .._math.interp import Table1D, Table2D
from .._math.quaternion import safe_norm, safe_unit
from ._base import AbstractAerodynamics, AirData, ForcesMoments


def _zero():
    return eqx.field(default_factory=lambda: jnp.asarray(0.0))


def drag_force(air: AirData, cd, area):
    """Drag [N] in body axes, opposite to the air-relative velocity."""
    return -air.dynamic_pressure * area * cd * safe_unit(air.v_air_body)


@final
class NullAerodynamics(AbstractAerodynamics):
    """Unity transfer: no aerodynamic force or moment."""

    def __call__(self, air, cg=None):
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

    def __call__(self, air, cg=None):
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

    def __call__(self, air, cg=None):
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

    def __call__(self, air, cg=None):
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


def _mach_table(field, table, nonnegative=False, alpha=False):
    """A table against Mach (:class:`Table1D`), or with ``alpha`` also one against Mach and the total angle of
    attack (:class:`Table2D`): Mach breakpoints >= 0 and angle breakpoints within [0, pi] rad (the tables checked
    that they increase), one finite value per breakpoint (per pair of breakpoints in 2-D; >= 0 with
    ``nonnegative``)."""
    if not isinstance(table, (Table1D, Table2D) if alpha else Table1D):
        fail(field, f"must be a Table1D against Mach{' or a Table2D against Mach and α_t' if alpha else ''} "
             f"(got {type(table).__name__})")
    check_shape(f"{field}.values", table.values, (-1,) if isinstance(table, Table1D) else (-1, -1))
    check_finite(f"{field}.values", table.values)
    if not (is_concrete(table.breakpoints) and is_concrete(table.values)):
        return
    bp, values = np.asarray(table.breakpoints), np.asarray(table.values)
    if np.any(bp < 0):
        fail(field, f"Mach breakpoints must be >= 0 (got {bp.tolist()})")
    if isinstance(table, Table2D) and is_concrete(table.breakpoints_2):
        bp2 = np.asarray(table.breakpoints_2)
        if np.any(bp2 < 0) or np.any(bp2 > np.pi):
            fail(field, f"total-angle-of-attack breakpoints (breakpoints_2) must lie within [0, pi] rad "
                 f"(got {bp2.tolist()})")
    if nonnegative and np.any(values < 0):
        fail(field, f"values must be >= 0 (got {values.tolist()})")


def total_angle_of_attack(v_air_body):
    """The total angle of attack ``α_t = atan2(|(v, w)|, u)`` [rad], in [0, pi], of the air-relative body velocity
    ``(u, v, w)`` [m/s] (body x toward the nose): the angle between the vehicle axis and the air-relative velocity.
    Finite, with a finite gradient, at ``α_t = 0`` (``safe_norm``) and at zero airspeed (``α_t = 0`` there)."""
    u, s = v_air_body[0], safe_norm(v_air_body[1:])
    return jnp.arctan2(s, jnp.where((u == 0) & (s == 0), 1.0, u))


def _coefficient(table, mach, alpha_t):
    """A table of :class:`LaunchVehicleAerodynamics` at Mach ``mach``, and ``alpha_t`` [rad] for a 2-D one."""
    return table(mach, alpha_t) if isinstance(table, Table2D) else table(mach)


@final
class LaunchVehicleAerodynamics(AbstractAerodynamics):
    """Axisymmetric launch vehicle (6DOF): axial and normal force from tabulated coefficients, acting at the centre of
    pressure, and pitch/yaw damping, with moments about the current centre of mass.

    Body axes: x along the vehicle axis toward the nose; positions are body-x stations [m] from the body reference
    point (the one engine positions and ``MassProperties.cg`` are measured from; negative aft of it when it is the
    nose). From the air-relative velocity ``(u, v, w)`` [m/s] in body axes (winds included, :class:`AirData`),
    airspeed ``V``, Mach ``M``, dynamic pressure ``qbar`` and the total angle of attack
    ``α_t = atan2(|(v, w)|, u)`` [rad], in [0, pi] (:func:`total_angle_of_attack`):

    - axial force ``X = -qbar S C_A(M)``;
    - normal force in the crossflow plane, against the crossflow ``(v, w)``:
      ``(Y, Z) = -qbar S C_Nα(M, α_t) (v, w) / V``, i.e. ``|N| = qbar S C_Nα sin α_t`` (``|(v, w)| / V = sin α_t``;
      the slender-body form, ``sin α_t ≈ α_t`` in the linear range; smooth through ``α_t = 0``, where the direction
      of a ``C_Nα α_t`` law is undefined), pointing away from the side the air comes from. With an α-dependent
      slope, ``C_Nα(M, α_t)`` is the secant slope ``C_N / sin α_t`` of the tabulated normal force, so that
      ``C_N(M, α_t) = C_Nα(M, α_t) sin α_t``: the nonlinear (vortex-lift) growth of ``C_N`` at larger angles;
    - both act at the centre of pressure ``r_cp = (x_cp(M, α_t), 0, 0)``: moment ``(r_cp - cg) x F`` about the CG;
      for a CG on the axis, ``M_y = -(x_cp - x_cg) Z = N (x_cp - x_cg)`` in the pitch plane: nose-up at positive α
      for a centre of pressure ahead of the CG (the static instability a TVC autopilot holds);
    - pitch and yaw damping ``(M_y, M_z) += qbar S l C_mq (q, r) l / (2V)`` (``C_mq < 0`` damps), ``(q, r)`` the
      body rate relative to the air [rad/s]; no roll moment (axisymmetric).

    ``cn_alpha`` and ``x_cp`` are each a :class:`Table1D` against Mach, or a :class:`Table2D` against Mach
    (``breakpoints``) and the total angle of attack [rad] (``breakpoints_2``, within [0, pi]; in a deck
    ``breakpoints_2_deg`` in degrees); ``ca`` is against Mach only. ``S`` (``area`` [m^2]) and ``l`` (``length``
    [m]) are the reference area and length the coefficients are made non-dimensional with. Tables are linear
    (bilinear) in their variables, held beyond their ends (Mach 0 in vacuum, where ``qbar = 0``).
    References: Zipfel, *Modeling and Simulation of Aerospace Vehicle Dynamics*, 2nd ed., sections 9.2 and 13.3
    (missile aerodynamics in aeroballistic axes, the total angle of attack); Greensite, *Analysis and Design of
    Space Vehicle Flight Control Systems*, 1970, ch. 5 (the rigid launch vehicle's ``N_α``, ``x_cp`` and ``C_mq``).
    """

    cn_alpha: Table1D | Table2D  # Mach [-] (, α_t [rad]) -> normal-force slope C_Nα [1/rad]
    x_cp: Table1D | Table2D  # Mach [-] (, α_t [rad]) -> centre-of-pressure station [m], body x from reference point
    ca: Table1D  # Mach [-] -> axial-force coefficient C_A [-] (positive: aftward force)
    area: jnp.ndarray  # reference area S [m^2]
    length: jnp.ndarray  # reference length l [m]
    cmq: jnp.ndarray = _zero()  # pitch/yaw damping derivative C_mq [1/rad], per unit q l / (2V)

    def __check_init__(self):
        check_scalars(self, "area", "length", "cmq")
        check_positive("LaunchVehicleAerodynamics.area", self.area)
        check_positive("LaunchVehicleAerodynamics.length", self.length)
        check_finite("LaunchVehicleAerodynamics.cmq", self.cmq)
        for name in ("cn_alpha", "x_cp", "ca"):
            _mach_table(f"LaunchVehicleAerodynamics.{name}", getattr(self, name), nonnegative=name != "x_cp",
                        alpha=name != "ca")

    def __call__(self, air, cg=None):
        cg = jnp.zeros(3) if cg is None else cg
        v = jnp.maximum(air.airspeed, 1e-6)
        qs = air.dynamic_pressure * self.area
        cross = air.v_air_body[1:] / v  # (v, w) / V = sin(α_t) (unit crossflow direction)
        alpha_t = total_angle_of_attack(air.v_air_body)  # used only by a Table2D
        cn_alpha, x_cp = (_coefficient(t, air.mach, alpha_t) for t in (self.cn_alpha, self.x_cp))
        force = jnp.concatenate([(-qs * self.ca(air.mach))[None], -qs * cn_alpha * cross])
        arm = jnp.stack([x_cp, 0.0, 0.0]) - cg
        damping = qs * self.length**2 * self.cmq / (2.0 * v) * air.w_air_body[1:]
        moment = jnp.cross(arm, force) + jnp.concatenate([jnp.zeros(1), damping])
        return ForcesMoments(force, moment)
