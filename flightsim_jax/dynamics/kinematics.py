"""Translational and rotational kinematics (equations of motion).

Translational: Newton's second law in ECI. Rotational: Euler's equations for a rigid body with the full
inertia tensor, ``I dw/dt = M - w x (I w)`` (constant-inertia form: the ``dI/dt w`` term is neglected),
and quaternion kinematics with a constraint-stabilising term ``k (1 - |q|^2) q`` that keeps ``q`` on the
unit sphere (Stevens, Lewis & Johnson, 3rd ed., eq. 1.8-19). The 3DOF model integrates no attitude: the
attitude used for forces is the commanded one.
"""

from typing import final

import abc

import equinox as eqx
import jax.numpy as jnp

from .._math.quaternion import quat_derivative

QUATERNION_STABILISATION = 1.0  # gain k of the norm-keeping term [1/s]


class AbstractTranslational(eqx.Module):
    @abc.abstractmethod
    def __call__(self, r_eci, v_eci, gravity_eci, specific_force_eci):
        """``(dr/dt, dv/dt)`` in ECI from gravity and the non-gravitational specific force [m/s^2]."""


class AbstractRotational(eqx.Module):
    @abc.abstractmethod
    def attitude(self, q_state, q_command):
        """Attitude ``q_eci_body`` that acts on the forces this instant."""

    @abc.abstractmethod
    def __call__(self, q, w, moment_body, inertia):
        """``(dq/dt, dw/dt)``."""


@final
class NullTranslational(AbstractTranslational):
    """Unity transfer: position and velocity held."""

    def __call__(self, r_eci, v_eci, gravity_eci, specific_force_eci):
        return jnp.zeros(3), jnp.zeros(3)


@final
class NewtonECI(AbstractTranslational):
    """``dr/dt = v``, ``dv/dt = g + f`` in the inertial frame."""

    def __call__(self, r_eci, v_eci, gravity_eci, specific_force_eci):
        return v_eci, gravity_eci + specific_force_eci


@final
class NullRotational(AbstractRotational):
    """Unity transfer: attitude and rates held; commands ignored."""

    def attitude(self, q_state, q_command):
        return q_state

    def __call__(self, q, w, moment_body, inertia):
        return jnp.zeros(4), jnp.zeros(3)


@final
class ThreeDOFAttitude(AbstractRotational):
    """3DOF: the vehicle takes the commanded attitude at once; nothing rotational is integrated."""

    def attitude(self, q_state, q_command):
        return q_command

    def __call__(self, q, w, moment_body, inertia):
        return jnp.zeros(4), jnp.zeros(3)


@final
class RigidBody6DOF(AbstractRotational):
    """6DOF rigid body: Euler's equations with the full inertia tensor and quaternion kinematics."""

    def attitude(self, q_state, q_command):
        return q_state

    def __call__(self, q, w, moment_body, inertia):
        dw = jnp.linalg.solve(inertia, moment_body - jnp.cross(w, inertia @ w))
        dq = quat_derivative(q, w) + QUATERNION_STABILISATION * (1.0 - jnp.dot(q, q)) * q
        return dq, dw
