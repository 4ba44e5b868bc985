"""Abstract interfaces and typed outputs of the vehicle slots: mass (structure), propulsion, aerodynamics."""

import abc

import equinox as eqx
import jax.numpy as jnp


class MassProperties(eqx.Module):
    """Mass properties of the current configuration."""

    mass: jnp.ndarray  # [kg]
    inertia: jnp.ndarray  # inertia tensor about the CG, body axes [kg m^2], (3, 3)
    propellant: jnp.ndarray  # propellant remaining in the burning stage [kg]
    cg: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(3))  # centre of mass [m], body axes from the
    # body reference point (the point engine positions are measured from), (3,)


class PropulsionOut(eqx.Module):
    """Engine outputs."""

    force_body: jnp.ndarray  # thrust [N], body axes, (3,)
    moment_body: jnp.ndarray  # thrust moment about the CG [N m], body axes, (3,)
    mass_flow: jnp.ndarray  # propellant consumption rate [kg/s], >= 0
    thrust: jnp.ndarray  # delivered thrust magnitude [N]


class AirData(eqx.Module):
    """The vehicle's motion relative to the air."""

    v_air_body: jnp.ndarray  # air-relative velocity [m/s], body axes, (3,)
    w_air_body: jnp.ndarray  # body rate relative to the Earth-fixed (air) frame [rad/s], body axes, (3,)
    airspeed: jnp.ndarray  # [m/s]
    mach: jnp.ndarray  # [-]; 0 in vacuum
    dynamic_pressure: jnp.ndarray  # [Pa]
    alpha: jnp.ndarray  # angle of attack atan2(w, u) [rad]
    beta: jnp.ndarray  # sideslip asin(v / V) [rad]


class ForcesMoments(eqx.Module):
    """Aerodynamic force and moment about the CG."""

    force_body: jnp.ndarray  # [N], body axes, (3,)
    moment_body: jnp.ndarray  # [N m], body axes, (3,)


class AbstractMass(eqx.Module):
    """Structure: mass properties from the integrated mass, and the stage jettison of an event.

    ``has_stages``: whether :meth:`jettison` can drop anything (input processing refuses ``jettison = true``
    at an event whose mass model has no stages)."""

    has_stages: eqx.AbstractClassVar[bool]

    @abc.abstractmethod
    def __call__(self, m) -> MassProperties:
        """Mass properties when the vehicle mass is ``m`` [kg]."""

    @abc.abstractmethod
    def jettison(self, m):
        """Mass [kg] after dropping the burning stage (its dry mass and any propellant left in it) from a
        vehicle of mass ``m`` [kg]; the t⁰ jump of an event with ``jettison = true`` (DESIGN 4.3)."""


class AbstractPropulsion(eqx.Module):
    """Engines: thrust force, moment and mass flow."""

    @abc.abstractmethod
    def __call__(self, t, throttle, ambient_pressure, propellant, gimbal=None, cg=None) -> PropulsionOut:
        """At time ``t`` [s], commanded ``throttle`` [-], ambient pressure [Pa] and propellant
        remaining [kg] (no thrust once it is spent); ``gimbal``: nozzle deflections ``(pitch, yaw)`` [rad]
        (``ControlOut.gimbal``), ``cg``: the centre of mass [m], body axes (``MassProperties.cg``), for engines
        whose force or moment depends on them (``None``: zero)."""


class AbstractAerodynamics(eqx.Module):
    """Aerodynamic forces and moments."""

    @abc.abstractmethod
    def __call__(self, air: AirData, cg=None) -> ForcesMoments:
        """Force and moment about the CG for the given air data; ``cg``: the centre of mass [m], body axes from the
        body reference point (``MassProperties.cg``), for models whose moment reference is a fixed point on the body
        (``None``: the reference point)."""
