"""Guidance models (steering and engine commands).

Every model returns a :class:`GuidanceCommand`: the commanded attitude ``q_eci_body`` (orientation of
the body axes in ECI, Hamilton, scalar first; the thrust acts along body x, so "body x" below is the
thrust direction), the throttle [-] (each model's ``throttle`` field), and the velocity to be gained
``v_go`` [m/s] (ECI; zero for the open-loop programs) with its magnitude.

Attitudes are 3-2-1 Euler angles ``(roll, pitch, yaw)`` [rad] of the body relative to a reference frame
with NED-like axes (x north/downrange, y east, z down): pitch is the elevation of body x above the
reference x-y plane, yaw its azimuth from reference x towards y. The reference is either the *local*
geodetic NED frame of the current position (``nav.q_eci_ned``: :class:`VerticalRise`,
:class:`PitchOver`, :class:`ZeroLift`, :class:`VelocityRequired`), or a frame *fixed in ECI*
(``q_eci_ref``, e.g. the launch-site NED frame at liftoff, see :func:`launch_frame`:
:class:`ConstantAttitude`, :class:`LinearTangent`, :class:`PitchProgram`).

Models that start at an event (``PitchOver``, ``LinearTangent``, ``PitchProgram``) measure time from
``t_ref`` [s], the time of the event that selected them; the executive sets it.

Reference: M. D. Griffin & J. R. French, *Space Vehicle Design*, 2nd ed. (AIAA, 2004), ch. 5 (ascent
flight mechanics: vertical rise, pitch-over, gravity turn, linear-tangent steering); R. H. Battin, *An
Introduction to the Mathematics and Methods of Astrodynamics*, rev. ed. (AIAA, 1999), the
velocity-to-be-gained chapter (explicit velocity-required steering).
"""

from typing import final

import equinox as eqx
import jax.numpy as jnp

from .._checks import check_positive, check_scalars, check_unit_quaternion
from .._math.interp import Table1D
from .._math.quaternion import quat_from_euler321, quat_multiply, rotate, rotate_inverse, safe_norm, safe_unit
from ..environment.earth import q_ecef_ned, q_eci_ecef
from ..vehicle.propulsion import G0
from ._base import AbstractGuidance, GuidanceCommand


def _as_float(x):
    return jnp.asarray(x, dtype=float)


def _param(default=None):
    """A float array field (a differentiable, vmappable leaf), optionally with a default."""
    if default is None:
        return eqx.field(converter=_as_float)
    return eqx.field(converter=_as_float, default_factory=lambda: jnp.asarray(default, dtype=float))


# --- kernels -----------------------------------------------------------------------------------


def hold_command(nav, throttle=1.0):
    """Command the current attitude at the given throttle; no velocity to be gained."""
    return GuidanceCommand(nav.q_eci_body, jnp.asarray(throttle, dtype=float), jnp.zeros(3), jnp.zeros(()))


def attitude_command(q_eci_body, throttle, v_go=None):
    """A :class:`GuidanceCommand` for an attitude, a throttle and (optionally) ``v_go`` [m/s], ECI."""
    v_go = jnp.zeros(3) if v_go is None else v_go
    return GuidanceCommand(q_eci_body, jnp.asarray(throttle, dtype=float), v_go, safe_norm(v_go))


def launch_frame(earth, latitude_rad, longitude_rad, t0=0.0):
    """``q_eci_ned`` of the local geodetic NED frame at the given site [rad] at time ``t0`` [s], frozen
    in ECI: the inertial reference frame ``q_eci_ref`` of :class:`ConstantAttitude`,
    :class:`LinearTangent` and :class:`PitchProgram` (e.g. the launch site at liftoff)."""
    t0 = jnp.asarray(t0, dtype=float)
    return quat_multiply(q_eci_ecef(earth, t0), q_ecef_ned(latitude_rad, longitude_rad))


def attitude_from_euler(q_eci_ref, roll, pitch, yaw):
    """``q_eci_body = q_eci_ref ⊗ q(roll, pitch, yaw)``: 3-2-1 Euler angles [rad] relative to the frame
    ``q_eci_ref``."""
    return quat_multiply(q_eci_ref, quat_from_euler321(roll, pitch, yaw))


def steering_angles(q_eci_ned, direction_eci):
    """``(pitch, yaw)`` [rad] of ``direction_eci`` (any length) relative to the local NED frame ``q_eci_ned``:
    pitch the elevation above the local horizontal, yaw the heading from north towards east.

    Finite, with finite gradients, everywhere: a vertical direction gets yaw 0, a zero vector pitch 90°.
    """
    u = rotate_inverse(q_eci_ned, direction_eci)
    n, e, d = u[0], u[1], u[2]
    horizontal = safe_norm(jnp.stack([n, e]))
    length = safe_norm(u)
    any_dir = length > 0.0
    pitch = jnp.where(any_dir, jnp.arctan2(-jnp.where(any_dir, d, -1.0), horizontal), 0.5 * jnp.pi)
    has_heading = horizontal > 0.0
    yaw = jnp.where(has_heading, jnp.arctan2(e, jnp.where(has_heading, n, 1.0)), 0.0)
    return pitch, yaw


def attitude_along(q_eci_ned, direction_eci):
    """Attitude with body x along ``direction_eci`` (any length) and zero roll about it, relative to
    the local NED frame ``q_eci_ned``: ``q_eci_ned ⊗ q(0, pitch, yaw)`` with ``(pitch, yaw)`` from
    :func:`steering_angles` (finite, with finite gradients, everywhere; a zero vector gives body x up).
    """
    pitch, yaw = steering_angles(q_eci_ned, direction_eci)
    return attitude_from_euler(q_eci_ned, jnp.zeros_like(pitch), pitch, yaw)


def _ramp(x, d):
    """0 for ``x <= 0``, ``x - d`` for ``x >= 2 d``, joined by the parabola ``x^2 / (4 d)`` (C1)."""
    ok = d > 0.0
    d_safe = jnp.where(ok, d, 1.0)
    return jnp.where(x <= 0.0, 0.0, jnp.where(ok & (x < 2.0 * d), x * x / (4.0 * d_safe), x - d))


def smooth_kick(x, kick, d):
    """``clip(x, 0, kick)`` with both corners rounded by a parabola over ``2 d`` (same units, >= 0):
    continuous with a continuous slope, monotone, exactly 0 for ``x <= 0`` and exactly ``kick`` for
    ``x >= kick + 2 d``; ``x - d`` on the straight part between the corners (the ramp delayed by ``d``)."""
    return _ramp(x, d) - _ramp(x - kick, d)


# --- open-loop programs ------------------------------------------------------------------------


@final
class ConstantAttitude(AbstractGuidance):
    """Attitude fixed in inertial space: 3-2-1 Euler angles relative to a reference frame fixed in ECI.

    ``q_eci_body = q_eci_ref ⊗ q(roll, pitch, yaw)``. With ``q_eci_ref = launch_frame(...)`` (the launch
    site NED frame at liftoff) pitch = 90° points body x along the launch-site up, frozen in ECI.
    Reference: Griffin & French, *Space Vehicle Design*, 2nd ed., ch. 5 (inertial attitude hold).
    """

    q_eci_ref: jnp.ndarray = _param()  # reference frame fixed in ECI (maps ref to ECI), (4,)
    roll: jnp.ndarray = _param(0.0)  # [rad]
    pitch: jnp.ndarray = _param(0.0)  # above the reference x-y plane [rad]
    yaw: jnp.ndarray = _param(0.0)  # from reference x towards y [rad]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_unit_quaternion("ConstantAttitude.q_eci_ref", self.q_eci_ref)
        check_positive("ConstantAttitude.throttle", self.throttle, allow_zero=True)

    def __call__(self, nav):
        return attitude_command(attitude_from_euler(self.q_eci_ref, self.roll, self.pitch, self.yaw), self.throttle)


@final
class VerticalRise(AbstractGuidance):
    """Body x along the local geodetic up: ``q_eci_body = q_eci_ned ⊗ q(roll, 90°, azimuth)``.

    Pitch 90° relative to the local NED frame; ``azimuth`` [rad, from north towards east] sets the
    direction body z (the belly) faces, i.e. the plane a following :class:`PitchOver` tips into, and
    ``roll`` [rad] turns the vehicle about body x from there (at pitch 90° roll and yaw act about the same
    axis). Reference: Griffin & French, *Space Vehicle Design*, 2nd ed., ch. 5 (vertical rise).
    """

    azimuth: jnp.ndarray = _param(0.0)  # launch azimuth, from north towards east [rad]
    roll: jnp.ndarray = _param(0.0)  # [rad]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_positive("VerticalRise.throttle", self.throttle, allow_zero=True)

    def __call__(self, nav):
        q = attitude_from_euler(nav.q_eci_ned, self.roll, jnp.asarray(0.5 * jnp.pi), self.azimuth)
        return attitude_command(q, self.throttle)


@final
class PitchOver(AbstractGuidance):
    """Pitch-over (kick) manoeuvre relative to the local NED frame, yaw = ``azimuth``, roll 0.

    Pitch = 90° − kick, with ``kick = clip(pitch_rate (t - t_ref), 0, kick_angle)`` [rad] with both
    corners rounded (:func:`smooth_kick`): the commanded pitch rate goes from 0 to ``pitch_rate``
    [rad/s] and back to 0 at a constant pitch acceleration ``pitch_rate / blend_time``: continuous
    attitude and rate, which the adaptive integrator steps through cleanly. The rounding delays the
    ramp by ``blend_time / 2``: the pitch reaches exactly ``90° - kick_angle`` at
    ``t_ref + kick_angle / pitch_rate + blend_time`` and holds it. ``blend_time = 0`` gives the sharp
    ``min`` form. Reference: Griffin & French, *Space Vehicle Design*, 2nd ed., ch. 5 (pitch-over).
    """

    azimuth: jnp.ndarray = _param(0.0)  # heading of the pitch plane, from north towards east [rad]
    pitch_rate: jnp.ndarray = _param(0.0)  # pitch-over rate [rad/s], >= 0
    kick_angle: jnp.ndarray = _param(0.0)  # total pitch-over from the vertical [rad], >= 0
    t_ref: jnp.ndarray = _param(0.0)  # start of the manoeuvre (time of the selecting event) [s]
    blend_time: jnp.ndarray = _param(1.0)  # duration of each rounded corner [s], >= 0
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        for name in ("pitch_rate", "kick_angle", "blend_time", "throttle"):
            check_positive(f"PitchOver.{name}", getattr(self, name), allow_zero=True)

    def kick(self, t):
        """Pitch-over angle from the vertical [rad] at time ``t`` [s]."""
        x = self.pitch_rate * (t - self.t_ref)
        return smooth_kick(x, self.kick_angle, 0.5 * self.pitch_rate * self.blend_time)

    def __call__(self, nav):
        pitch = 0.5 * jnp.pi - self.kick(nav.t)
        return attitude_command(attitude_from_euler(nav.q_eci_ned, 0.0, pitch, self.azimuth), self.throttle)


@final
class ZeroLift(AbstractGuidance):
    """Gravity turn: body x along the Earth-relative velocity (zero angle of attack in still air).

    Pitch = the Earth-relative flight-path angle γ above the local geodetic horizontal, yaw = the heading
    ψ of ``nav.v_rel_eci`` in local NED, roll 0: ``q_eci_body = q_eci_ned ⊗ q(0, γ, ψ)``. At zero relative
    velocity (on the pad) body x falls back to the local up; finite with finite gradients everywhere
    (:func:`attitude_along`). Reference: Griffin & French, *Space Vehicle Design*, 2nd ed., ch. 5
    (gravity-turn trajectories).
    """

    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_positive("ZeroLift.throttle", self.throttle, allow_zero=True)

    def __call__(self, nav):
        return attitude_command(attitude_along(nav.q_eci_ned, nav.v_rel_eci), self.throttle)


@final
class LinearTangent(AbstractGuidance):
    """Linear-tangent steering: ``tan(pitch) = a + b (t - t_ref)``, relative to a frame fixed in ECI.

    ``q_eci_body = q_eci_ref ⊗ q(0, arctan(a + b (t - t_ref)), yaw)``; pitch above the reference x-y
    plane, ``yaw`` [rad] fixed. The optimal steering law for a flat Earth in uniform gravity (take
    ``q_eci_ref`` with z along the local down and x downrange). Reference: A. E. Bryson & Y.-C. Ho,
    *Applied Optimal Control* (1975), ch. 2 (the linear tangent law); Griffin & French, ch. 5.
    """

    q_eci_ref: jnp.ndarray = _param()  # reference frame fixed in ECI, (4,)
    a: jnp.ndarray = _param(0.0)  # tan(pitch) at t_ref [-]
    b: jnp.ndarray = _param(0.0)  # rate of tan(pitch) [1/s]
    yaw: jnp.ndarray = _param(0.0)  # [rad]
    t_ref: jnp.ndarray = _param(0.0)  # [s]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_unit_quaternion("LinearTangent.q_eci_ref", self.q_eci_ref)
        check_positive("LinearTangent.throttle", self.throttle, allow_zero=True)

    def __call__(self, nav):
        pitch = jnp.arctan(self.a + self.b * (nav.t - self.t_ref))
        return attitude_command(attitude_from_euler(self.q_eci_ref, 0.0, pitch, self.yaw), self.throttle)


@final
class PitchProgram(AbstractGuidance):
    """Tabulated pitch against time since ``t_ref``, relative to a frame fixed in ECI, yaw fixed, roll 0.

    ``q_eci_body = q_eci_ref ⊗ q(0, pitch(t - t_ref), yaw)``; ``pitch`` is a :class:`Table1D` (time since
    ``t_ref`` [s] -> pitch [rad]; linear interpolation, end values held). Reference: Griffin & French,
    *Space Vehicle Design*, 2nd ed., ch. 5 (open-loop pitch programs).
    """

    q_eci_ref: jnp.ndarray = _param()  # reference frame fixed in ECI, (4,)
    pitch: Table1D  # time since t_ref [s] -> pitch above the reference x-y plane [rad]
    yaw: jnp.ndarray = _param(0.0)  # [rad]
    t_ref: jnp.ndarray = _param(0.0)  # [s]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_unit_quaternion("PitchProgram.q_eci_ref", self.q_eci_ref)
        check_positive("PitchProgram.throttle", self.throttle, allow_zero=True)

    def __call__(self, nav):
        pitch = self.pitch(nav.t - self.t_ref)
        return attitude_command(attitude_from_euler(self.q_eci_ref, 0.0, pitch, self.yaw), self.throttle)


# --- closed-loop steering ----------------------------------------------------------------------


_MAX_RADIAL_FRACTION = 0.97  # largest radial fraction of the thrust VelocityRequired commands [-]


def rocket_time_to_go(dv, mass, thrust, isp):
    """Burn time [s] to gain ``dv`` [m/s] from ``mass`` [kg] at vacuum ``thrust`` [N] and ``isp`` [s]: the rocket
    equation ``t = (m v_e / F) (1 - exp(-dv / v_e))``, ``v_e = isp g0`` (Tsiolkovsky; constant thrust and Isp)."""
    ve = isp * G0
    return mass * ve / thrust * -jnp.expm1(-dv / ve)


def circle_velocity_to_be_gained(r, v, mu, target_radius):
    """``(v_go, i_r, i_t)``: the velocity to be gained [m/s] (ECI) towards the circular orbit of radius
    ``target_radius`` [m] in the current orbit plane, ``v_go = sqrt(mu r_t) / |r| i_t - v`` (the target
    circle's angular momentum, zero radial rate), and the radial and downrange unit vectors ``i_r = r/|r|``,
    ``i_t = i_h x i_r`` (``i_h`` along ``r x v``)."""
    rn = safe_norm(r)
    i_r = r / jnp.where(rn > 0, rn, 1.0)
    i_h = safe_unit(jnp.cross(r, v))
    i_t = jnp.cross(i_h, i_r)
    return jnp.sqrt(mu * target_radius) / rn * i_t - v, i_r, i_t


def velocity_required_steering(r, v, gravity, mu, mass, target_radius, thrust, isp, min_time_to_go):
    """Explicit velocity-required steering into a circular orbit of radius ``target_radius`` [m] in the
    current orbit plane. ECI position ``r`` [m], velocity ``v`` [m/s], gravitational acceleration
    ``gravity`` [m/s^2], ``mu`` [m^3/s^2], ``mass`` [kg], vacuum ``thrust`` at the commanded throttle [N],
    ``isp`` [s]. Returns ``(v_go, direction, t_go)``: the velocity to be gained [m/s] (ECI), the unit thrust
    direction (ECI) and the time to go [s]. See :class:`VelocityRequired` for the law."""
    v_go, i_r, i_t = circle_velocity_to_be_gained(r, v, mu, target_radius)
    rn = safe_norm(r)
    v_r = jnp.dot(v, i_r)
    v_t = jnp.dot(v, i_t)
    t_go = rocket_time_to_go(safe_norm(v_go), mass, thrust, isp)
    big_t = jnp.maximum(t_go, min_time_to_go)
    a_thrust = thrust / mass
    a_r = -6.0 * (rn - target_radius) / big_t**2 - 4.0 * v_r / big_t
    g_eff = gravity + (v_t * v_t / rn) * i_r  # gravity less centrifugal
    sin_theta = jnp.clip((a_r - jnp.dot(g_eff, i_r)) / a_thrust, -_MAX_RADIAL_FRACTION, _MAX_RADIAL_FRACTION)
    cos_theta = jnp.sqrt(1.0 - sin_theta**2)
    direction = safe_unit((cos_theta - jnp.dot(g_eff, i_t) / a_thrust) * i_t + sin_theta * i_r)
    return v_go, direction, t_go


def _steering_command(nav, direction, throttle, v_go, t_go, converged=1.0):
    """The :class:`GuidanceCommand` of a thrust ``direction`` (ECI, unit; zero roll about it in local NED)."""
    pitch, yaw = steering_angles(nav.q_eci_ned, direction)
    return GuidanceCommand(
        attitude_from_euler(nav.q_eci_ned, jnp.zeros_like(pitch), pitch, yaw), jnp.asarray(throttle, dtype=float),
        v_go, safe_norm(v_go), t_go, jnp.dot(v_go, direction), pitch, yaw, jnp.asarray(converged, dtype=float),
    )


@final
class VelocityRequired(AbstractGuidance):
    """Explicit velocity-required steering into a circular orbit of radius ``target_radius`` [m], terminal-safe.

    Frames: ECI; ``i_r = r/|r|`` (radial), ``i_h`` along ``r x v`` (orbit normal), ``i_t = i_h x i_r``
    (downrange horizontal). The target is a circle of radius ``r_t = target_radius`` in the *current*
    orbit plane (the plane is not steered). Velocity required at the current position: the circle's
    angular momentum and zero radial rate, ``v_req = sqrt(mu r_t)/r i_t``; ``v_go = v_req - v`` (output,
    ECI, in the orbit plane; Battin's velocity to be gained). Time to go from the rocket equation on the
    whole ``|v_go|`` (:func:`rocket_time_to_go`, with ``throttle thrust`` and ``isp``).

    Thrust direction (body x): ``unit((cos(theta) - g_eff . i_t / a_T) i_t + sin(theta) i_r)``,
    ``a_T = throttle thrust / m``: always downrange, so the direction is a continuous function of the state
    (no sign flips). The radial thrust acceleration ``a_T sin(theta) = a_r - g_eff . i_r``
    (``|sin(theta)| <= 0.97``) cancels the apparent gravity ``g_eff = g + ((v . i_t)^2 / r) i_r`` and
    commands ``a_r = -6 (r - r_t)/T^2 - 4 v_r/T`` with ``T = max(t_go, min_time_to_go)``: the
    linear-acceleration terminal law (Cherry's E-guidance) that brings the radius error and the radial
    rate to zero together at burn-out.

    Terminal phase: the gains grow like ``1/T^2``, so the mission freezes the steering a few seconds before
    cut-off: an event on ``guidance.t_go`` falling through a few seconds selects
    :class:`TerminalVelocityRequired` with ``q_eci_ref = "event_attitude"`` (this law's attitude at the
    event), which cuts off on the single, monotone crossing ``guidance.v_go_axial`` (= ``v_go . body x``)
    falling through zero. ``min_time_to_go`` [s] only guards the formula (it is inactive above the freeze).
    Roll: zero about body x relative to the local NED frame. Outputs: ``v_go``, ``|v_go|``, ``t_go``,
    ``v_go_axial``, the steering angles ``pitch``/``yaw`` of body x in local NED.

    References: R. H. Battin, *An Introduction to the Mathematics and Methods of Astrodynamics*, rev. ed.
    (AIAA, 1999), velocity-to-be-gained guidance; G. W. Cherry, "A General, Explicit, Optimizing Guidance
    Law for Rocket-Propelled Spaceflight", AIAA Paper 64-638 (1964); the terminal freeze as in Saturn's
    IGM (D. C. Chandler & I. E. Smith, "Development of the Iterative Guidance Mode with its Application to
    Various Vehicles and Missions", J. Spacecraft 4 (1967) 898).
    """

    target_radius: jnp.ndarray = _param()  # radius of the circular target orbit [m]
    thrust: jnp.ndarray = _param()  # vacuum thrust the flight software assumes at full throttle [N]
    isp: jnp.ndarray = _param()  # vacuum specific impulse the flight software assumes [s]
    min_time_to_go: jnp.ndarray = _param(1.0)  # floor of T in the radial law (inactive above the freeze) [s]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_scalars(self, "target_radius", "thrust", "isp", "min_time_to_go", "throttle")
        check_positive("VelocityRequired.target_radius", self.target_radius)
        check_positive("VelocityRequired.thrust", self.thrust)
        check_positive("VelocityRequired.isp", self.isp)
        check_positive("VelocityRequired.min_time_to_go", self.min_time_to_go)
        check_positive("VelocityRequired.throttle", self.throttle)

    def __call__(self, nav):
        v_go, direction, t_go = velocity_required_steering(
            nav.r_eci, nav.v_eci, nav.gravity_eci, nav.mu, nav.mass, self.target_radius,
            self.throttle * self.thrust, self.isp, self.min_time_to_go,
        )
        return _steering_command(nav, direction, self.throttle, v_go, t_go)


@final
class TerminalVelocityRequired(AbstractGuidance):
    """Terminal phase of :class:`VelocityRequired`: the attitude frozen in ECI, the cut-off quantities live.

    ``q_eci_body = q_eci_ref`` (in a deck ``q_eci_ref = "event_attitude"``: the attitude at t⁻ of the
    selecting event, so the command is continuous there). Outputs as :class:`VelocityRequired`: the same
    ``v_go = sqrt(mu r_t)/r i_t - v`` [m/s] (ECI), ``t_go`` [s] from the rocket equation on ``|v_go|``, and
    ``v_go_axial = v_go . x_body`` [m/s]. With the thrust along the frozen ``x_body``, ``v_go_axial``
    falls at about the thrust acceleration: the cut-off criterion ``guidance.v_go_axial`` falling through 0
    is a single, monotone crossing, aimed at the target itself (no offset), where the velocity along the
    thrust axis equals the required one. Reference: as :class:`VelocityRequired` (IGM's terminal freeze).
    """

    q_eci_ref: jnp.ndarray = _param()  # frozen attitude (body -> ECI), (4,)
    target_radius: jnp.ndarray = _param()  # [m]
    thrust: jnp.ndarray = _param()  # [N]
    isp: jnp.ndarray = _param()  # [s]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_unit_quaternion("TerminalVelocityRequired.q_eci_ref", self.q_eci_ref)
        check_scalars(self, "target_radius", "thrust", "isp", "throttle")
        check_positive("TerminalVelocityRequired.target_radius", self.target_radius)
        check_positive("TerminalVelocityRequired.thrust", self.thrust)
        check_positive("TerminalVelocityRequired.isp", self.isp)
        check_positive("TerminalVelocityRequired.throttle", self.throttle)

    def __call__(self, nav):
        v_go, _, _ = circle_velocity_to_be_gained(nav.r_eci, nav.v_eci, nav.mu, self.target_radius)
        t_go = rocket_time_to_go(safe_norm(v_go), nav.mass, self.throttle * self.thrust, self.isp)
        axis = rotate(self.q_eci_ref, jnp.array([1.0, 0.0, 0.0]))
        pitch, yaw = steering_angles(nav.q_eci_ned, axis)
        return GuidanceCommand(self.q_eci_ref, self.throttle, v_go, safe_norm(v_go), t_go, jnp.dot(v_go, axis),
                               pitch, yaw, jnp.ones(()))


@final
class NullGuidance(AbstractGuidance):
    """Unity transfer: no steering (hold the current attitude), full throttle."""

    def __call__(self, nav):
        return hold_command(nav)
