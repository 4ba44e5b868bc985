"""Propulsion models: none, rocket engine, rocket with thrust tabulated against time.

Delivered thrust ``F = throttle * F_vac - A_e * p_amb`` (nozzle exit area back-pressure correction,
Sutton & Biblarz, *Rocket Propulsion Elements*, 9th ed., eq. 3-21); mass flow ``throttle * F_vac /
(Isp_vac g0)``. Thrust acts along ``direction_body`` through the CG (no moment).

Burnout is an event, not a switch inside the model: the engine does not cut itself off when the
propellant reaches zero, so the vector field stays smooth across the burnout criterion (``propellant``
falling to 0) and the executive root-finds the burnout time exactly. A mission must end each burn with
such a criterion (the ``propellant`` quantity), as the bundled deck does.
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_positive, check_scalars, check_shape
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

    def __call__(self, t, throttle, ambient_pressure, propellant):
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

    def __call__(self, t, throttle, ambient_pressure, propellant):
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

    def __call__(self, t, throttle, ambient_pressure, propellant):
        return rocket_thrust(
            self.thrust_vac(t - self.t_ref), self.isp_vac, self.exit_area, throttle, ambient_pressure, propellant,
            self.direction_body,
        )
