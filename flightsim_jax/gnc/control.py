"""Control models."""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_finite, check_positive, check_scalars, check_shape
from ._base import AbstractControl, AbstractSampled, ControlOut


def _param(default):
    """A float array field with a default (a differentiable, vmappable leaf)."""
    return eqx.field(converter=lambda x: jnp.asarray(x, dtype=float), default_factory=lambda: jnp.asarray(default))


@final
class NullControl(AbstractControl):
    """Unity transfer: the commanded attitude and throttle are achieved exactly, no control moment."""

    def __call__(self, cmd, nav):
        return ControlOut(cmd.q_eci_body, cmd.throttle, jnp.zeros(3))


@final
class DiscretePIRate(AbstractSampled, AbstractControl):
    """Digital proportional-integral body-rate controller, sampled every ``period`` with a zero-order hold.

    At sample ``k`` (``t_k = t_ref + k T``), with the navigated body rate ``w_k`` (rad/s, body axes w.r.t. ECI):
    ``e_k = rate_cmd - w_k``, ``u_k = kp e_k + ki x_k``, ``x_{k+1} = x_k + T e_k`` (the integral of the error by
    the forward rectangle rule), and the control moment ``u_k`` [N m], body axes, is held until ``t_{k+1}``.
    The commanded attitude and throttle pass through from guidance (as :class:`NullControl`).
    Discrete state: ``{"x": x_{k+1} [rad], "u": u_k [N m]}``. Reference: Franklin, Powell & Workman,
    *Digital Control of Dynamic Systems*, 3rd ed., sections 4.3 (ZOH equivalent) and 6.2 (PID).
    """

    period: jnp.ndarray = _param(0.02)  # sample period T [s]
    t_ref: jnp.ndarray = _param(0.0)  # time of sample 0 [s] (the selecting event's, set by the executive)
    kp: jnp.ndarray = _param(0.0)  # proportional gain [N m / (rad/s)]
    ki: jnp.ndarray = _param(0.0)  # integral gain [N m / rad]
    rate_cmd: jnp.ndarray = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float),
                                      default_factory=lambda: jnp.zeros(3))  # commanded body rate [rad/s], (3,)
    x0: jnp.ndarray = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float),
                                default_factory=lambda: jnp.zeros(3))  # integrator before sample 0 [rad], (3,)

    def __check_init__(self):
        check_scalars(self, "period", "t_ref", "kp", "ki")
        check_positive("DiscretePIRate.period", self.period)
        check_shape("DiscretePIRate.rate_cmd", self.rate_cmd, (3,))
        check_shape("DiscretePIRate.x0", self.x0, (3,))
        for name in ("kp", "ki", "rate_cmd", "x0", "t_ref"):
            check_finite(f"DiscretePIRate.{name}", getattr(self, name))

    def init_discrete(self):
        return {"x": self.x0, "u": jnp.zeros(3)}

    def update(self, discrete, k, t, cmd, nav, *, key):
        e = self.rate_cmd - nav.w_body
        return {"x": discrete["x"] + self.period * e, "u": self.kp * e + self.ki * discrete["x"]}

    def output(self, discrete, cmd, nav):
        return ControlOut(cmd.q_eci_body, cmd.throttle, discrete["u"])
