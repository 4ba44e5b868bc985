"""Strapdown inertial navigation: the flight software's navigated state from an IMU's increments (DESIGN 8).

:class:`StrapdownIMU` is one sampled-data model of the sensors slot: at each sample ``t_k`` it measures the
delta-angles and delta-velocities exactly as :class:`~flightsim_jax.gnc.imu.IMU` does (same error model, same
fields, same noise keys) and integrates them into the navigated attitude, velocity and position, which it holds
until the next sample as the slot's output (the :class:`~flightsim_jax.gnc._base.Navigation` that guidance and
control read instead of the truth).

Why one sensors-slot model, not a navigation stage after the sensors: the navigator runs at the IMU's rate, on
the IMU's increments of the same sample, so the two are one sampled model with one clock and one discrete state;
the executive (the sampled-phase loop, the state layout, the flight-software wiring) needs no new slot, and a
plain IMU (increments only, the truth passed through) stays the model that measures without navigating.

The navigation frame is ECI (the executive's integration frame). With ``dt = t_k - t_{k-1}`` [s] (the time since
the last sample: ``T``, except after an event that restarts the IMU's clock), measured body-axes increments
``Δθ`` [rad] and ``Δv`` [m/s], and the flight software's own gravity model ``g`` (point mass + J2, its own
constants ``nav_gm``, ``nav_j2``, ``nav_radius``):

* attitude: ``q_k = q_{k-1} ⊗ exp(Δθ)``, the quaternion of the rotation vector ``Δθ`` (exact for a rate of fixed
  direction over the interval; no coning correction: the IMU gives one increment per interval), renormalised;
* velocity: ``v_k = v_{k-1} + C(q_{k-1}) (Δv + ½ Δθ × Δv) + ½ (g(r_{k-1}) + g(r_k)) dt`` (the first-order
  rotation compensation of the specific-force increment; no sculling term), gravity by the trapezoid, ``g(r_k)``
  at a predicted ``r_k`` (the trapezoid below with ``g(r_{k-1})`` alone);
* position: ``r_k = r_{k-1} + ½ (v_{k-1} + v_k) dt`` (trapezoid).

Truncation: the attitude is exact for a constant body rate; velocity and position carry the trapezoid's
``O(dt²)`` global error (the specific force's change over an interval, e.g. a rocket's growing acceleration as
mass burns, and the body's rotation). References: Savage, *Strapdown Analytics*, 2nd ed., ch. 7 (attitude), 7.2.2
(velocity, rotation compensation); Titterton & Weston, *Strapdown Inertial Navigation Technology*, 2nd ed.,
sections 11.2-11.3.

Alignment: at its first sample (the first event, where a sampled model is selected) the navigator takes the true
state plus the deck's initial errors ``align_position_error`` (ECI [m]), ``align_velocity_error`` (ECI [m/s]) and
``align_attitude_error`` (a rotation vector in body axes [rad]: ``q_nav = q_true ⊗ exp(align_attitude_error)``).
Before that sample (at the first event's t⁺) its output is the truth (with the flight software's gravity). Later
events that set its parameters change the IMU's errors and restart its clock; the navigation carries on from its
held state.

The navigated Navigation between samples: the state of the last sample ``t_k`` propagated to ``t`` with the last
interval's mean measured body rate ``w_k = Δθ / dt`` [rad/s] and specific force ``f_k = Δv / dt`` [m/s^2] (held,
as the flight software's extrapolation to the time it is read: ``q = q_k ⊗ exp(w_k h)``, ``a = C(q_k) f_k +
g(r_k)``, ``v = v_k + a h``, ``r = r_k + v_k h + ½ a h²``, ``h = t - t_k``; at a sample instant ``h = 0``: the
navigator's own state), so that a quantity read between samples is not stale by ``v h``; the body rate is
``w_k`` (the truth's at alignment, with ``f_k = 0`` until the first interval is measured); geodetic position, the
NED frame and the Earth-relative velocity from the navigated position and velocity on the Earth model (its shape
and rotation are the flight software's too); gravity and ``mu`` the flight software's; time, mass and the
integrals the truth's.
Navigation errors (navigated minus true) are the outputs ``navigation_error.*``
(:class:`~flightsim_jax.gnc._base.NavigationError`).
"""

import dataclasses
from typing import ClassVar, final

import jax.numpy as jnp

from .._checks import check_finite, check_positive, check_scalars, check_shape
from .._math.quaternion import quat_multiply, rotate, safe_norm
from ..environment.earth import ecef_from_eci, omega_eci, q_eci_ecef, q_ecef_ned
from ..environment.gravity import GRAVITY_CONSTANTS, J2Gravity
from ._base import AbstractSampled, AbstractSensors, Navigation
from .imu import IMU, AbstractInertialSensors, _scalar, _vec

WGS84 = GRAVITY_CONSTANTS["wgs84"]


def rotation_quaternion(phi):
    """The unit quaternion of the rotation vector ``phi`` (3,) [rad]: ``[cos(|phi|/2), sin(|phi|/2) phi/|phi|]``
    (smooth through ``phi = 0``)."""
    n = safe_norm(phi)
    return jnp.concatenate([jnp.cos(0.5 * n)[None], 0.5 * jnp.sinc(n / (2.0 * jnp.pi)) * phi])


def strapdown_step(q, v, r, dtheta, dv, dt, gravity):
    """One strapdown update (see the module docstring): ``(q_k, v_k, r_k)`` from ``(q_{k-1}, v_{k-1}, r_{k-1})``
    (q_eci_body, ECI [m/s], ECI [m]), the body-axes increments ``dtheta`` [rad] and ``dv`` [m/s] over ``dt`` [s],
    and ``gravity(r_eci) -> [m/s^2]`` (ECI)."""
    dv_sf = rotate(q, dv + 0.5 * jnp.cross(dtheta, dv))
    g0 = gravity(r)
    r_pred = r + dt * v + 0.5 * dt * (dv_sf + g0 * dt)
    v1 = v + dv_sf + 0.5 * (g0 + gravity(r_pred)) * dt
    r1 = r + 0.5 * dt * (v + v1)
    q1 = quat_multiply(q, rotation_quaternion(dtheta))
    return q1 / jnp.linalg.norm(q1), v1, r1


_IMU_STATE = ("dtheta", "dv", "theta_prev", "v_prev", "gyro_gm", "accel_gm", "gyro_rem", "accel_rem")


@final
class StrapdownIMU(AbstractInertialSensors, AbstractSampled, AbstractSensors):
    """An IMU and the strapdown navigator that integrates its increments, sampled every ``period`` [s].

    The IMU fields and their checks are :class:`~flightsim_jax.gnc.imu.IMU`'s, one definition for both
    (:class:`~flightsim_jax.gnc.imu.AbstractInertialSensors`; an ideal IMU by default); the navigator's are its gravity
    model (``nav_gm`` [m^3/s^2], ``nav_j2`` [-], ``nav_radius`` [m]; WGS-84 by
    default, ``nav_j2 = 0`` a point mass) and its alignment errors. Needs the 6DOF rotational model (in 3DOF the
    acting attitude is the command and the gyros sense no rotation): input processing refuses it otherwise.
    """

    integrated_outputs: ClassVar[tuple] = IMU.integrated_outputs
    requires_rotational: ClassVar[tuple] = ("6dof",)  # rotational models it can navigate (checked by build)

    nav_gm: jnp.ndarray = _scalar(WGS84["mu"])  # the flight software's gravitational parameter [m^3/s^2]
    nav_j2: jnp.ndarray = _scalar(WGS84["j2"])  # its J2 [-]
    nav_radius: jnp.ndarray = _scalar(WGS84["radius"])  # its reference radius [m]
    align_position_error: jnp.ndarray = _vec()  # navigated minus true position at alignment [m], ECI
    align_velocity_error: jnp.ndarray = _vec()  # navigated minus true velocity at alignment [m/s], ECI
    align_attitude_error: jnp.ndarray = _vec()  # rotation from true to navigated body axes at alignment [rad]

    def __check_init__(self):
        check_scalars(self, "nav_gm", "nav_j2", "nav_radius")
        check_positive("StrapdownIMU.nav_gm", self.nav_gm)
        check_positive("StrapdownIMU.nav_radius", self.nav_radius)
        check_finite("StrapdownIMU.nav_j2", self.nav_j2)
        for name in ("align_position_error", "align_velocity_error", "align_attitude_error"):
            check_shape(f"StrapdownIMU.{name}", getattr(self, name), (3,))
            check_finite(f"StrapdownIMU.{name}", getattr(self, name))

    def imu(self) -> IMU:
        """The IMU this model measures with (its IMU fields)."""
        return IMU(**{f.name: getattr(self, f.name) for f in dataclasses.fields(AbstractInertialSensors)})

    def gravity(self, r_eci):
        """The flight software's gravitational acceleration [m/s^2], ECI, at ``r_eci`` [m]."""
        return J2Gravity(gm=self.nav_gm, j2=self.nav_j2, radius=self.nav_radius)(r_eci)

    def init_discrete(self):
        z = jnp.zeros(3)
        return {**self.imu().init_discrete(), "q": jnp.array([1.0, 0.0, 0.0, 0.0]), "v": z, "r": z, "w": z, "f": z,
                "t_prev": jnp.zeros(()), "aligned": jnp.zeros(())}

    def update(self, d, k, t, truth, earth=None, *, key):
        m = self.imu().update({n: d[n] for n in _IMU_STATE}, k, t, truth, key=key)
        aligned = d["aligned"] > 0
        pick = lambda a, b: jnp.where(aligned, a, b)  # noqa: E731
        # the state at alignment, and the state the step starts from: the held one once aligned (before that the
        # step's result is discarded, but it starts from the truth so that it stays finite for reverse mode)
        q0 = quat_multiply(truth.q_eci_body, rotation_quaternion(self.align_attitude_error))
        v0, r0 = truth.v_eci + self.align_velocity_error, truth.r_eci + self.align_position_error
        q, v, r = pick(d["q"], q0), pick(d["v"], v0), pick(d["r"], r0)
        dt = t - d["t_prev"]
        q1, v1, r1 = strapdown_step(q, v, r, m["dtheta"], m["dv"], dt, self.gravity)
        safe_dt = jnp.where(dt > 0, dt, 1.0)
        w1, f1 = m["dtheta"] / safe_dt, m["dv"] / safe_dt
        return {**m, "q": pick(q1, q0), "v": pick(v1, v0), "r": pick(r1, r0), "w": pick(w1, truth.w_body),
                "f": pick(f1, jnp.zeros(3)), "t_prev": jnp.asarray(t, dtype=float), "aligned": jnp.ones(())}

    def output(self, d, truth, earth=None):
        if earth is None:
            raise TypeError("StrapdownIMU.output needs the Earth model (the sensors slot's second input)")
        aligned = d["aligned"] > 0
        pick = lambda a, b: jnp.where(aligned, a, b)  # noqa: E731  (before alignment: the truth)
        r, v, q, w = (pick(d["r"], truth.r_eci), pick(d["v"], truth.v_eci), pick(d["q"], truth.q_eci_body),
                      pick(d["w"], truth.w_body))
        t = truth.t
        # propagated from the last sample with its measured rate and specific force (none before alignment)
        h = jnp.where(aligned, t - d["t_prev"], 0.0)
        a = rotate(q, d["f"]) + self.gravity(r)
        r, v = r + h * v + 0.5 * h**2 * a, v + h * a
        q = quat_multiply(q, rotation_quaternion(h * w))
        geo = earth.geodetic_from_ecef(ecef_from_eci(earth, t, r))
        q_ned = quat_multiply(q_eci_ecef(earth, t), q_ecef_ned(geo.latitude, geo.longitude))
        return Navigation(t, r, v, v - jnp.cross(omega_eci(earth), r), q, w, truth.mass, geo.latitude, geo.longitude,
                          geo.altitude, q_ned, self.gravity(r), self.nav_gm, truth.integrals)
