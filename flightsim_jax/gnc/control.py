"""Control models: none, a digital PI body-rate loop, a digital attitude autopilot with thrust-vector control."""

from typing import final

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._checks import check_finite, check_positive, check_scalars, check_shape, fail, is_concrete
from .._math.interp import Table1D
from .._math.quaternion import quat_conjugate, quat_multiply
from ._base import AbstractControl, AbstractSampled, ControlOut
from .actuators import LAG, POSITION_LIMIT, RATE_LIMIT, rate_limited_lag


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


def attitude_error(q_eci_body, q_eci_cmd):
    """Small-angle attitude error [rad], body axes (3,): the rotation from the body to the commanded attitude,
    ``2 sign(s) v`` of ``conj(q_eci_body) ⊗ q_eci_cmd = (s, v)`` (the shorter way round). Positive about +y_body
    when the command is nose-up of the body. Equals the rotation vector to second order (``2 sin(a/2)`` for an
    error angle ``a``; Wie, *Space Vehicle Dynamics and Control*, 2nd ed., section 7.3)."""
    q_err = quat_multiply(quat_conjugate(q_eci_body), q_eci_cmd)
    return 2.0 * jnp.where(q_err[0] < 0.0, -1.0, 1.0) * q_err[1:]


def _gain_table(values):
    return eqx.field(default_factory=lambda: Table1D([0.0, 1.0], [values, values], "gains"))


@final
class AttitudeAutopilot(AbstractSampled, AbstractControl):
    """Digital attitude autopilot with thrust-vector control, sampled every ``period`` (zero-order hold).

    At sample ``k`` (``t_k = t_ref + k T``), from the commanded attitude (guidance) and the navigated attitude and
    body rate (the sensors' output: gyros when a sensor model is selected, the truth otherwise):

    - attitude error ``e_k`` [rad], body axes (:func:`attitude_error`);
    - per channel (roll, pitch, yaw) ``u_k = kp e_k + ki x_k - kd w_k``, ``x_{k+1} = x_k + T e_k`` (the integral of
      the error, forward rectangle rule), with the gains interpolated in their tables at the flight time ``t_k``
      (a gain schedule against time; ``w``: the body rate w.r.t. ECI [rad/s] -- rate feedback, not the derivative
      of the error, so the step response of the loop has no zero);
    - pitch and yaw: ``u_k[1:]`` is the gimbal command ``(pitch, yaw)`` [rad] (gains in rad/rad and rad/(rad/s)),
      clipped to ``position_limits``, to the TVC actuators (:func:`~flightsim_jax.gnc.actuators.rate_limited_lag`:
      lag, rate limit; their position between samples is their exact response to the held command);
    - anti-windup (conditional integration): a pitch or yaw channel whose command is clipped does not integrate an
      error that would drive it further into the limit (``ki e`` of the sign of ``u - clip(u)``), so the integrator
      does not wind up while the nozzle sits on its stop, and the loop leaves the limit as soon as the error
      reverses (Åström & Hägglund, *Advanced PID Control*, 2006, section 3.5);
    - roll: ``u_k[0]`` is a roll control moment [N m] (a separate channel, e.g. roll thrusters; gains in N m/rad and
      N m/(rad/s)), held.

    The commanded attitude and throttle pass through to the rotational model (3DOF follows them; 6DOF does not).
    Discrete state: ``x`` (3,) [rad s], ``error`` ``e_k`` (3,) [rad], ``u`` ``u_k`` (3,), ``delta`` the actuator
    positions at ``t_k`` (2,) [rad], ``delta_cmd`` (2,) [rad], ``t_k`` [s]. Design: for the pitch plane of a rigid
    vehicle ``theta'' = (T l / I) delta`` (:func:`pd_gains_for`). Reference: Greensite, *Analysis and Design of
    Space Vehicle Flight Control Systems*, 1970, ch. 5-6; Franklin, Powell & Workman, *Digital Control of Dynamic
    Systems*, 3rd ed., section 6.2.
    """

    kp: Table1D = _gain_table([0.0, 0.0, 0.0])  # flight time [s] -> (roll, pitch, yaw) proportional gains, (n, 3)
    kd: Table1D = _gain_table([0.0, 0.0, 0.0])  # flight time [s] -> rate gains, (n, 3)
    ki: Table1D = _gain_table([0.0, 0.0, 0.0])  # flight time [s] -> integral gains [per s], (n, 3)
    period: jnp.ndarray = _param(0.02)  # sample period T [s] (50 Hz)
    t_ref: jnp.ndarray = _param(0.0)  # time of sample 0 [s] (the selecting event's, set by the executive)
    lag: jnp.ndarray = _param(LAG)  # actuator bandwidth [1/s]
    rate_limit: jnp.ndarray = _param(RATE_LIMIT)  # actuator rate limit [rad/s]
    position_limits: jnp.ndarray = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float),
                                             default_factory=lambda: jnp.array([-POSITION_LIMIT, POSITION_LIMIT]))
    # gimbal deflection limits (lower, upper) [rad], both axes, (2,)

    def __check_init__(self):
        check_scalars(self, "period", "t_ref", "lag", "rate_limit")
        check_positive("AttitudeAutopilot.period", self.period)
        check_positive("AttitudeAutopilot.lag", self.lag)
        check_positive("AttitudeAutopilot.rate_limit", self.rate_limit)
        check_finite("AttitudeAutopilot.t_ref", self.t_ref)
        check_shape("AttitudeAutopilot.position_limits", self.position_limits, (2,))
        check_finite("AttitudeAutopilot.position_limits", self.position_limits)
        if is_concrete(self.position_limits):
            lo, hi = (float(v) for v in np.asarray(self.position_limits))
            if not lo < 0.0 < hi:
                fail("AttitudeAutopilot.position_limits", f"must be (lower, upper) with lower < 0 < upper [rad] "
                     f"(got ({lo}, {hi}))")
        for name in ("kp", "kd", "ki"):
            table = getattr(self, name)
            check_shape(f"AttitudeAutopilot.{name}.values", table.values, (-1, 3))
            check_finite(f"AttitudeAutopilot.{name}.values", table.values)

    def init_discrete(self):
        z3, z2 = jnp.zeros(3), jnp.zeros(2)
        return {"x": z3, "error": z3, "u": z3, "delta": z2, "delta_cmd": z2, "t_k": jnp.asarray(self.t_ref, float)}

    def _actuator(self, discrete, t):
        return rate_limited_lag(discrete["delta"], discrete["delta_cmd"], t - discrete["t_k"], self.lag,
                                self.rate_limit)

    def update(self, discrete, k, t, cmd, nav, *, key):
        e = attitude_error(nav.q_eci_body, cmd.q_eci_body)
        ki = self.ki(t)
        u = self.kp(t) * e + ki * discrete["x"] - self.kd(t) * nav.w_body
        delta_cmd = jnp.clip(u[1:], self.position_limits[0], self.position_limits[1])
        winding = jnp.concatenate([jnp.zeros(1, bool), (u[1:] - delta_cmd) * ki[1:] * e[1:] > 0.0])
        x = jnp.where(winding, discrete["x"], discrete["x"] + self.period * e)
        return {"x": x, "error": e, "u": u, "delta": self._actuator(discrete, t),
                "delta_cmd": delta_cmd, "t_k": jnp.asarray(t, dtype=float)}

    def output(self, discrete, cmd, nav):
        """Held commands; the gimbal angles are the actuators' positions at the navigation time ``nav.t`` [s]."""
        moment = jnp.stack([discrete["u"][0], 0.0, 0.0])
        return ControlOut(cmd.q_eci_body, cmd.throttle, moment, self._actuator(discrete, nav.t))


def pd_gains_for(natural_frequency, damping, control_effectiveness, lag=None):
    """Proportional and rate gains ``(kp, kd)`` of one TVC channel for the closed-loop natural frequency ``w_n``
    [rad/s] and damping ratio ``zeta`` of a rigid vehicle ``theta'' = b delta`` (``b = T l / I`` [1/s^2], the
    control effectiveness: thrust [N] times the nozzle's distance aft of the CG [m] over the pitch inertia
    [kg m^2]), ``delta = kp (theta_c - theta) - kd theta'``.

    Without ``lag``: ``s^2 + b kd s + b kp``, so ``kp = w_n^2 / b``, ``kd = 2 zeta w_n / b``. With an actuator lag
    ``a`` [1/s] (``delta = a / (s + a) delta_c``) the loop is third order, ``s^3 + a s^2 + a b kd s + a b kp``; the
    gains put a pair of its roots at ``(w_n, zeta)`` and the third at ``s = -(a - 2 zeta w_n)`` (matching
    ``(s^2 + 2 zeta w_n s + w_n^2)(s + p)``): ``kd = (w_n^2 + 2 zeta w_n p) / (a b)``, ``kp = w_n^2 p / (a b)``.
    Sampling is not in the design: keep ``w_n T`` small (the zero-order hold adds a delay of about ``T / 2``)."""
    wn, zeta, b = natural_frequency, damping, control_effectiveness
    if lag is None:
        return wn**2 / b, 2.0 * zeta * wn / b
    p = lag - 2.0 * zeta * wn
    return wn**2 * p / (lag * b), (wn**2 + 2.0 * zeta * wn * p) / (lag * b)
