"""Propulsion models: none, rocket engine, rocket with thrust tabulated against time, gimballed rocket engine.

Delivered thrust ``F = throttle * F_vac - A_e * p_amb`` (nozzle exit area back-pressure correction,
Sutton & Biblarz, *Rocket Propulsion Elements*, 9th ed., eq. 3-21); mass flow ``throttle * F_vac /
(Isp_vac g0)``. Thrust acts along ``direction_body`` through the CG (no moment), except for the gimballed
engine, whose thrust acts at its nozzle along the deflected nozzle axis (:func:`gimbal_direction`) and has the
moment ``(r_nozzle - r_cg) x F`` about the current centre of mass.

Burnout is an event, not a switch inside the model: the engine does not cut itself off when the
propellant reaches zero, so the vector field stays smooth across the burnout criterion (``propellant``
falling to 0) and the executive root-finds the burnout time exactly. A mission must end each burn with
such a criterion (the ``propellant`` quantity), as the bundled deck does.
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_finite, check_positive, check_scalars, check_shape
from .._math.interp import Table1D
from ._base import AbstractPropulsion, PropulsionOut

G0 = 9.80665  # standard gravity [m/s^2], defines Isp in seconds


def _x_axis():
    return eqx.field(default_factory=lambda: jnp.array([1.0, 0.0, 0.0]))


def rocket_thrust(thrust_vac, isp_vac, exit_area, throttle, ambient_pressure, propellant, direction_body):
    """Thrust, mass flow of a rocket engine (see module docstring); ``propellant`` is unused here (see the
    module docstring on burnout) and kept for engines whose thrust depends on it."""
    vac = throttle * thrust_vac
    thrust = jnp.maximum(vac - exit_area * ambient_pressure, 0.0)
    mass_flow = vac / (isp_vac * G0)
    return PropulsionOut(thrust * direction_body, jnp.zeros(3), mass_flow, thrust)


@final
class NullPropulsion(AbstractPropulsion):
    """Unity transfer: no engine."""

    def __call__(self, t, throttle, ambient_pressure, propellant, gimbal=None, cg=None):
        z = jnp.zeros(())
        return PropulsionOut(jnp.zeros(3), jnp.zeros(3), z, z)


@final
class RocketEngine(AbstractPropulsion):
    """Constant vacuum thrust and Isp, scaled by the commanded throttle and this engine's ``throttle``."""

    thrust_vac: jnp.ndarray  # vacuum thrust at full throttle [N]
    isp_vac: jnp.ndarray  # vacuum specific impulse [s]
    exit_area: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # nozzle exit area [m^2]
    throttle: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(1.0))  # engine setting [-]
    direction_body: jnp.ndarray = _x_axis()  # unit thrust direction, body axes, (3,)

    def __check_init__(self):
        check_scalars(self, "thrust_vac", "isp_vac", "exit_area", "throttle")
        check_positive("RocketEngine.thrust_vac", self.thrust_vac, allow_zero=True)
        check_positive("RocketEngine.isp_vac", self.isp_vac)
        check_positive("RocketEngine.exit_area", self.exit_area, allow_zero=True)
        check_positive("RocketEngine.throttle", self.throttle, allow_zero=True)
        check_shape("RocketEngine.direction_body", self.direction_body, (3,))

    def __call__(self, t, throttle, ambient_pressure, propellant, gimbal=None, cg=None):
        return rocket_thrust(
            self.thrust_vac, self.isp_vac, self.exit_area, self.throttle * throttle, ambient_pressure, propellant,
            self.direction_body,
        )


@final
class TabulatedRocketEngine(AbstractPropulsion):
    """Vacuum thrust tabulated against time since ``t_ref`` (the ignition time [s]), constant Isp."""

    thrust_vac: Table1D  # time since t_ref [s] -> vacuum thrust [N]
    isp_vac: jnp.ndarray  # [s]
    exit_area: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # [m^2]
    t_ref: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # ignition time [s]
    direction_body: jnp.ndarray = _x_axis()  # (3,)

    def __check_init__(self):
        check_positive("TabulatedRocketEngine.thrust_vac.values", self.thrust_vac.values, allow_zero=True)
        check_scalars(self, "isp_vac", "exit_area", "t_ref")
        check_positive("TabulatedRocketEngine.isp_vac", self.isp_vac)
        check_positive("TabulatedRocketEngine.exit_area", self.exit_area, allow_zero=True)
        check_shape("TabulatedRocketEngine.direction_body", self.direction_body, (3,))

    def __call__(self, t, throttle, ambient_pressure, propellant, gimbal=None, cg=None):
        return rocket_thrust(
            self.thrust_vac(t - self.t_ref), self.isp_vac, self.exit_area, throttle, ambient_pressure, propellant,
            self.direction_body,
        )


def gimbal_direction(gimbal):
    """Unit thrust direction, body axes (3,), of a nozzle deflected by ``gimbal = (pitch, yaw)`` [rad] from the body
    x axis: ``(cos dp cos dy, -sin dy, sin dp cos dy)``. A positive pitch deflection tilts the thrust toward +z_body,
    so that a nozzle aft of the CG gives a nose-up (+y) moment; a positive yaw deflection tilts it toward -y_body
    (a nose-right, +z moment from an aft nozzle): with the nozzle a distance ``l`` aft of the CG, the moments are
    ``M_y = T l sin dp cos dy`` and ``M_z = T l sin dy``. Pitch and yaw are the angles of a two-axis gimbal
    (Sutton & Biblarz, 9th ed., section 18.3; Greensite, *Analysis and Design of Space Vehicle Flight Control
    Systems*, 1970, ch. 5, for the linearised moments ``T l d``)."""
    dp, dy = gimbal[0], gimbal[1]
    return jnp.stack([jnp.cos(dp) * jnp.cos(dy), -jnp.sin(dy), jnp.sin(dp) * jnp.cos(dy)])


@final
class GimballedRocketEngine(AbstractPropulsion):
    """A rocket engine (constant vacuum thrust and Isp, :func:`rocket_thrust`) on a two-axis gimbal.

    The thrust ``F = T d`` acts at ``nozzle_position`` along :func:`gimbal_direction` of the gimbal angles
    ``(pitch, yaw)`` [rad] from the control slot (``ControlOut.gimbal``: the actuator positions), and has the moment
    ``M = (nozzle_position - cg) x F`` [N m] about the current centre of mass ``cg`` (``MassProperties.cg``, which
    moves as propellant burns). Positions in body axes [m], from the body reference point.
    """

    thrust_vac: jnp.ndarray  # vacuum thrust at full throttle [N]
    isp_vac: jnp.ndarray  # vacuum specific impulse [s]
    nozzle_position: jnp.ndarray  # gimbal pivot (thrust point) [m], body axes from the reference point, (3,)
    exit_area: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0.0))  # nozzle exit area [m^2]
    throttle: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(1.0))  # engine setting [-]

    def __check_init__(self):
        check_scalars(self, "thrust_vac", "isp_vac", "exit_area", "throttle")
        check_positive("GimballedRocketEngine.thrust_vac", self.thrust_vac, allow_zero=True)
        check_positive("GimballedRocketEngine.isp_vac", self.isp_vac)
        check_positive("GimballedRocketEngine.exit_area", self.exit_area, allow_zero=True)
        check_positive("GimballedRocketEngine.throttle", self.throttle, allow_zero=True)
        check_shape("GimballedRocketEngine.nozzle_position", self.nozzle_position, (3,))
        check_finite("GimballedRocketEngine.nozzle_position", self.nozzle_position)

    def __call__(self, t, throttle, ambient_pressure, propellant, gimbal=None, cg=None):
        gimbal = jnp.zeros(2) if gimbal is None else gimbal
        cg = jnp.zeros(3) if cg is None else cg
        out = rocket_thrust(self.thrust_vac, self.isp_vac, self.exit_area, self.throttle * throttle,
                            ambient_pressure, propellant, gimbal_direction(gimbal))
        moment = jnp.cross(self.nozzle_position - cg, out.force_body)
        return PropulsionOut(out.force_body, moment, out.mass_flow, out.thrust)
