"""Iterative explicit ascent guidance: linear-tangent steering with a time-to-go iteration over the remaining
stages (Space Shuttle PEG / UPFG), stateless per vector-field evaluation.

Frames and units: ECI, SI. ``i_h`` is the normal of the target orbit plane: the current orbit normal
``unit(r x v)`` (the plane is not steered), or a given target normal, which UPFG then steers into (the target
point lies in the target plane, so ``v_go`` and ``r_go`` carry the out-of-plane velocity and position to
null). Time is measured from *now* (the evaluation instant).

The thrust of the remaining burn is a sequence of constant-thrust, constant-Isp stages: stage ``i`` burns
from ``m0_i`` (the navigated mass for the burning stage, ``ignition_mass[i]`` for later ones) down to at most
``burnout_mass[i]``; the last stage burns as long as needed. Its acceleration ``a(s) = v_e / (tau - s)``,
``tau = m0 v_e / F``, gives the thrust integrals (moments of ``a`` over the remaining burn, ``s`` = time from
now) ``L = ∫a``, ``J = ∫a s``, ``M2 = ∫a s²``, and ``S = L t_go - J``, ``Q = t_go J - M2``, each stage in
closed form: with ``l = -v_e ln(1 - t/tau)``, ``j = tau l - v_e t``, ``k = tau j - v_e t²/2`` over a stage of
duration ``t`` starting at ``T``: ``L += l``, ``J += j + T l``, ``M2 += k + 2 T j + T² l``.

Steering ``u(s) = unit(lambda + lambda_dot (s - J/L))``: ``lambda = unit(v_go)`` gains the velocity,
``lambda_dot = (r_go - S lambda) / (Q - S J / L)`` the position; the downrange component of ``r_go`` is free
(set so that ``lambda . r_go = S``, i.e. ``lambda_dot ⟂ lambda``), so only the radius is constrained. The
command is ``u(0) = unit(lambda - lambda_dot J/L)``. Gravity over the burn: the linear interpolation between the
current gravity and the gravity at the predicted burn-out point (point mass ``mu``):
``v_grav = t_go (g0 + g1)/2``, ``r_grav = t_go² (g0/3 + g1/6)``.

The UPFG cycle (Jaggers 1977; the PEGAS implementation) is: v_go -> stage burn times (rocket equation,
t_go) -> thrust integrals -> steering -> predicted burn-out state ``r_p = r + v t_go + r_grav + r_go``,
``v_p = v + v_grav + lambda L / sqrt(1 + |lambda_dot|² (M2 - J²/L) / L)`` (the turning loss, second order) -> target
at the predicted point (``r_d = r_t unit(r_p in plane)``, ``v_d = V (sin(gamma) i_r,d + cos(gamma) i_t,d)``) ->
``v_go += v_d - v_p``. Flight software runs one cycle per guidance cycle and carries v_go over; here the model
is stateless (a pure function of the navigated state, so ``jit``/``vmap``/``grad`` see one smooth function
and the integrator no discrete state): every evaluation runs ``passes`` cycles from a cold start. See
:class:`AscentGuidance` for why, how many and the cold start.

References: R. F. Jaggers, "An Explicit Solution to the Exoatmospheric Powered Flight Guidance and
Trajectory Optimization Problem for Rocket Propelled Vehicles", AIAA Paper 77-1051 (1977); "Space Shuttle
Orbiter Operational Level C Functional Subsystem Software Requirements: Guidance, Navigation and Control,
Part A: Entry through Landing/Ascent", Rockwell STS 83-0001 (UPFG); PEGAS (github.com/Noiredd/PEGAS,
``unifiedPoweredFlightGuidance.m``); A. E. Bryson & Y.-C. Ho, *Applied Optimal Control* (1975), §2.7 (the
linear tangent law).
"""

from typing import final

import equinox as eqx
import jax
import jax.numpy as jnp

from .._checks import check_index, check_positive, check_scalars, check_unit_quaternion, fail, is_concrete
from .._math.quaternion import rotate, safe_norm, safe_unit
from ..vehicle.propulsion import G0
from ._base import AbstractGuidance, GuidanceCommand
from .guidance import _param, _steering_command, rocket_time_to_go, steering_angles


def stage_burns(dv, mass, stage, thrust, isp, ignition_mass, burnout_mass):
    """Burn time [s] of each stage, ``(n,)``, to gain ``dv`` [m/s] from now (the rocket equation, stage by
    stage): stages before ``stage`` 0, the burning stage from ``mass`` [kg], each stage up to its burn-out mass
    at most, the last as long as needed. Also returns ``(v_e, tau, l)``: exhaust speeds [m/s], ``tau = m0 v_e
    / F`` [s] and the velocity each stage gains [m/s]."""
    n = thrust.shape[0]
    idx = jnp.arange(n)
    active = idx >= stage
    ve = isp * G0
    m0 = jnp.where(idx == stage, mass, ignition_mass)
    full = jnp.where(active, ve * jnp.log(jnp.maximum(m0 / burnout_mass, 1.0)), 0.0)
    before = jnp.cumsum(full) - full
    left = jnp.maximum(dv - before, 0.0)
    gained = jnp.where(active, jnp.where(idx == n - 1, left, jnp.minimum(left, full)), 0.0)
    tau = m0 * ve / thrust
    return tau * -jnp.expm1(-gained / ve), ve, tau, gained


def thrust_integrals(t, ve, tau, gained):
    """``(t_go, L, J, M2)``: total burn time [s] and the moments ``∫a``, ``∫a s``, ``∫a s²`` of the thrust
    acceleration over the stages' burn times ``t`` (module docstring)."""
    start = jnp.cumsum(t) - t
    j = tau * gained - ve * t
    k = tau * j - 0.5 * ve * t * t
    big_l = jnp.sum(gained)
    big_j = jnp.sum(j + start * gained)
    m2 = jnp.sum(k + 2.0 * start * j + start * start * gained)
    return jnp.sum(t), big_l, big_j, m2


def _point_gravity(mu, x):
    rn = safe_norm(x)
    return -mu * x / rn**3


def _target(r_p, i_h, target_radius, target_speed, gamma):
    i_x = safe_unit(r_p - jnp.dot(r_p, i_h) * i_h)
    i_z = jnp.cross(i_h, i_x)
    return target_radius * i_x, target_speed * (jnp.sin(gamma) * i_x + jnp.cos(gamma) * i_z), i_z


def orbit_normal(inclination, raan):
    """Unit normal (ECI) of the orbit plane of ``inclination`` and right ascension of the ascending node
    ``raan`` [rad] (measured in the ECI equator from ECI x): ``(sin i sin Ω, -sin i cos Ω, cos i)``."""
    si = jnp.sin(inclination)
    return jnp.stack([si * jnp.sin(raan), -si * jnp.cos(raan), jnp.cos(inclination)])


def _check_steer_plane(field, steer_plane):
    if is_concrete(steer_plane) and not 0.0 <= float(steer_plane) <= 1.0:
        fail(field, f"must be 0 (current plane) to 1 (target plane) (got {float(steer_plane)})")


def steered_normal(nav, steer_plane, inclination, raan):
    """The unit normal (ECI) a law steers into: the current orbit normal ``unit(r x v)`` blended with the
    target plane's (:func:`orbit_normal`) by ``steer_plane`` (0: the current plane, 1: the target plane)."""
    current = safe_unit(jnp.cross(nav.r_eci, nav.v_eci))
    return safe_unit((1.0 - steer_plane) * current + steer_plane * orbit_normal(inclination, raan))


def target_velocity_to_be_gained(r, v, i_h, target_radius, target_speed, gamma):
    """The velocity to be gained [m/s] (ECI) to be on the target orbit of the insertion point (radius
    ``target_radius`` [m], speed ``target_speed`` [m/s], flight-path angle ``gamma`` [rad]) in the plane of unit
    normal ``i_h``, at the current position ``r`` [m]: ``v_req - v`` with ``v_req = V sin(gamma) i_r + (r_t V
    cos(gamma) / |r|) i_t`` (the target's radial rate and its angular momentum; ``i_r`` the unit of ``r`` in
    the plane, ``i_t = i_h x i_r``). At the target radius this is the insertion velocity itself; for a circle
    (``V = sqrt(mu / r_t)``, ``gamma = 0``) it is :func:`~flightsim_jax.gnc.guidance.circle_velocity_to_be_gained`
    in that plane. The out-of-plane velocity is part of it, so a cut-off on it nulls the plane error too."""
    i_r = safe_unit(r - jnp.dot(r, i_h) * i_h)
    i_t = jnp.cross(i_h, i_r)
    v_req = target_speed * jnp.sin(gamma) * i_r + target_radius * target_speed * jnp.cos(gamma) / safe_norm(r) * i_t
    return v_req - v


def upfg(r, v, mu, mass, stage, thrust, isp, ignition_mass, burnout_mass, target_radius, target_speed, gamma,
         passes, target_normal=None):
    """Stateless UPFG (module docstring): ``passes`` cycles from a cold start; into the plane of unit normal
    ``target_normal`` (ECI) when given, else in the current orbit plane.

    Returns a dict: ``direction`` (unit thrust direction now, ECI), ``v_go`` [m/s] (ECI), ``t_go`` [s] and
    ``t_go_history`` (``(passes + 1,)``: the cold-start estimate, then after each cycle) [s].
    """
    i_h = safe_unit(jnp.cross(r, v)) if target_normal is None else target_normal
    g0 = _point_gravity(mu, r)
    burns = lambda dv: stage_burns(dv, mass, stage, thrust, isp, ignition_mass, burnout_mass)  # noqa: E731
    # cold start: the target velocity at the current radius direction sets a first t_go; the burn-out point
    # is where the mean of the current and target velocities carries the vehicle in that time; v_go then
    # includes the gravity loss to it
    _, v_d, _ = _target(r, i_h, target_radius, target_speed, gamma)
    t_go = thrust_integrals(*burns(safe_norm(v_d - v)))[0]
    r_d, v_d, i_z = _target(r + 0.5 * (v + v_d) * t_go, i_h, target_radius, target_speed, gamma)
    v_go = v_d - v - 0.5 * t_go * (g0 + _point_gravity(mu, r_d))

    def cycle(carry, _):
        v_go, r_d, i_z = carry
        t, ve, tau, gained = burns(safe_norm(v_go))
        t_go, big_l, big_j, m2 = thrust_integrals(t, ve, tau, gained)
        big_s = big_l * t_go - big_j
        big_q = t_go * big_j - m2
        lam = safe_unit(v_go)
        g1 = _point_gravity(mu, r_d)
        v_grav = t_go * 0.5 * (g0 + g1)
        r_grav = t_go * t_go * (g0 / 3.0 + g1 / 6.0)
        r_go = r_d - (r + v * t_go + r_grav)
        r_go = r_go + (big_s - jnp.dot(lam, r_go)) / jnp.dot(lam, i_z) * i_z  # downrange free: lam . r_go = S
        lam_dot = (r_go - big_s * lam) / (big_q - big_s * big_j / big_l)
        direction = safe_unit(lam - lam_dot * big_j / big_l)
        # the turning loss, second order in the steering angle, kept positive and bounded for the large
        # lambda_dot of a far-off first pass: L / sqrt(1 + x) = L (1 - x/2 + ...)
        spread = jnp.dot(lam_dot, lam_dot) * (m2 - big_j**2 / big_l) / big_l
        v_thrust = lam * big_l / jnp.sqrt(1.0 + spread)
        v_p = v + v_grav + v_thrust
        r_p = r + v * t_go + r_grav + r_go
        r_d, v_d, i_z = _target(r_p, i_h, target_radius, target_speed, gamma)
        return (v_go + (v_d - v_p), r_d, i_z), (t_go, direction)

    (v_go, _, _), (t_gos, directions) = jax.lax.scan(cycle, (v_go, r_d, i_z), None, length=passes)
    t_go = thrust_integrals(*burns(safe_norm(v_go)))[0]
    return dict(direction=directions[-1], v_go=v_go, t_go=t_go, t_go_history=jnp.concatenate([t_gos, t_go[None]]))


@final
class AscentGuidance(AbstractGuidance):
    """Iterative explicit ascent guidance (PEG/UPFG linear-tangent steering, module docstring) to insertion at
    radius ``target_radius`` [m], speed ``target_speed`` [m/s] and flight-path angle
    ``target_flight_path_angle`` [rad] (inertial, above the local horizontal), in the current orbit plane or,
    with ``steer_plane = 1``, in the plane of ``target_inclination`` and ``target_raan`` [rad] (ECI; see
    :func:`orbit_normal`). ``steer_plane`` between 0 and 1 blends the two normals (a continuous input, so that
    it can be dispersed or differentiated like any other; decks use 0 or 1).

    The remaining stages are inputs (the values the flight software assumes; set them at events as the
    vehicle stages): vacuum ``thrust`` [N], ``isp`` [s], ``ignition_mass`` [kg] (mass at ignition, after the
    jettison below; unused for the burning stage, whose mass is navigated) and ``burnout_mass`` [kg], all
    ``(n,)``; ``stage`` is the index of the burning stage.

    Stateless by choice: each evaluation runs ``passes`` UPFG cycles from a cold start (v_go to the target
    velocity at the current radius direction). A carried v_go would be a discrete state updated between
    integrator steps (DESIGN 8's sampled-data machinery) and the guidance would no longer be one smooth
    function of the state; a cold start from the same cheap guess at every evaluation is (the guess: the
    target velocity at the current radius direction gives a first t_go, the mean of the current and target
    velocities over it a first burn-out point and the gravity loss to it). From mid-burn on the deck's stages
    2-3 it converges in 3 passes to within 6e-4 of the fixed point's t_go (tests/test_ascent_guidance.py),
    so the default ``passes = 3`` costs three cheap cycles per evaluation; the turning loss is kept bounded
    (``L / sqrt(1 + x)`` for the second-order ``L (1 - x/2)``) so that a far-off first pass cannot make the
    iteration oscillate. ``converged`` is 1 when the last pass changed t_go by less than ``tolerance``
    (relative; PEGAS uses 1e-2).

    Terminal: ``lambda_dot`` grows like ``1/t_go`` as the position constraint tightens, so the law is not
    flown to cut-off: an event on ``guidance.t_go`` falling through a few seconds selects
    :class:`TerminalAscentGuidance` (the thrust frozen along ``v_go``, the cut-off on the law's own target).
    Outputs: ``v_go``, ``t_go``, ``v_go_axial``, ``pitch``/``yaw`` of body x in local NED, ``converged``.
    References: module docstring.
    """

    target_radius: jnp.ndarray = _param()  # [m]
    target_speed: jnp.ndarray = _param()  # [m/s]
    thrust: jnp.ndarray = _param()  # vacuum thrust of each remaining stage [N], (n,)
    isp: jnp.ndarray = _param()  # vacuum Isp of each stage [s], (n,)
    ignition_mass: jnp.ndarray = _param()  # mass at each stage's ignition [kg], (n,)
    burnout_mass: jnp.ndarray = _param()  # mass at each stage's burn-out [kg], (n,)
    target_flight_path_angle: jnp.ndarray = _param(0.0)  # [rad]
    steer_plane: jnp.ndarray = _param(0.0)  # 1: steer into the target plane below; 0: stay in the current plane
    target_inclination: jnp.ndarray = _param(0.0)  # of the target plane [rad]
    target_raan: jnp.ndarray = _param(0.0)  # of the target plane, from ECI x [rad]
    stage: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(0))  # burning stage index [-]
    tolerance: jnp.ndarray = _param(1e-3)  # relative t_go change of the last pass that counts as converged [-]
    throttle: jnp.ndarray = _param(1.0)  # [-]
    passes: int = eqx.field(static=True, default=3)  # UPFG cycles per evaluation

    def __check_init__(self):
        per_stage = ("thrust", "isp", "ignition_mass", "burnout_mass")
        shapes = [jnp.shape(getattr(self, name)) for name in per_stage]
        n = max(set(shapes), key=shapes.count)  # the length most per-stage arrays agree on
        for name, shape in zip(per_stage, shapes):
            if len(shape) != 1 or shape[0] < 1:
                fail(f"AscentGuidance.{name}", f"must be a 1-D array over the remaining stages (got shape {shape})")
            if shape != n:
                fail(f"AscentGuidance.{name}", f"must have one entry per stage, like the other stage arrays "
                                               f"(shape {n}; got {shape})")
        check_scalars(self, "target_radius", "target_speed", "target_flight_path_angle", "steer_plane",
                      "target_inclination", "target_raan", "stage", "tolerance", "throttle")
        for name in ("target_radius", "target_speed") + per_stage + ("tolerance", "throttle"):
            check_positive(f"AscentGuidance.{name}", getattr(self, name))
        check_index("AscentGuidance.stage", self.stage, n[0])
        _check_steer_plane("AscentGuidance.steer_plane", self.steer_plane)
        if not isinstance(self.passes, int) or self.passes < 1:
            fail("AscentGuidance.passes", f"must be an integer >= 1 (got {self.passes!r})")

    def __call__(self, nav):
        normal = steered_normal(nav, self.steer_plane, self.target_inclination, self.target_raan)
        out = upfg(nav.r_eci, nav.v_eci, nav.mu, nav.mass, self.stage, self.throttle * self.thrust, self.isp,
                   self.ignition_mass, self.burnout_mass, self.target_radius, self.target_speed,
                   self.target_flight_path_angle, self.passes, normal)
        hist = out["t_go_history"]
        converged = jnp.abs(hist[-1] - hist[-2]) < self.tolerance * jnp.abs(hist[-1])
        return _steering_command(nav, out["direction"], self.throttle, out["v_go"], out["t_go"], converged)


@final
class TerminalAscentGuidance(AbstractGuidance):
    """Terminal phase of :class:`AscentGuidance`: the thrust direction frozen, a single monotone cut-off on the
    law's own target (radius, speed, flight-path angle and plane, whatever orbit they make).

    ``q_eci_body = q_eci_ref``: in a deck ``q_eci_ref = "event_v_go"``, body x along UPFG's ``v_go`` at t⁻ of the
    selecting event (an event on ``guidance.t_go`` falling through a few seconds). The thrust then gains what is
    left to gain and nothing across it; the step at the freeze, from UPFG's ``u(0)`` to ``v_go``, is the angle the
    linear-tangent steering would still have turned through. Freezing UPFG's own command instead (``"event_attitude"``:
    no step) leaves ``v_go``'s component across that axis, about ``|v_go| omega t_f / 2`` (``omega`` the steering
    rate), ungained.
    ``v_go`` [m/s] (ECI) is :func:`target_velocity_to_be_gained` into the plane of :func:`steered_normal`; ``t_go``
    [s] the rocket equation on ``|v_go|`` with the burning stage's ``throttle thrust`` [N] and ``isp`` [s] (the
    values the flight software assumes); ``v_go_axial = v_go . x_body`` [m/s]. With the thrust along the frozen
    ``x_body`` and gravity nearly balanced by the turn of ``v_req`` with the position (near the target orbit),
    ``v_go_axial`` falls at about the thrust acceleration, whatever the thrust-to-weight ratio: the cut-off
    criterion ``guidance.v_go_axial`` falling through 0 crosses once, where the velocity along the thrust axis
    equals the required one. What is left at the cut-off is what changed ``v_go`` across the axis over the frozen
    ``t_f``: gravity less the turn of ``v_req``, ``~ t_f |g - V^2 cos^2(gamma) / r|`` (zero for a circle).

    Outputs: as :class:`AscentGuidance` (``converged`` is 1). Reference: the terminal freeze of Shuttle UPFG
    and Saturn's IGM (module docstring; Chandler & Smith, J. Spacecraft 4 (1967) 898).
    """

    q_eci_ref: jnp.ndarray = _param()  # frozen attitude (body -> ECI), (4,)
    target_radius: jnp.ndarray = _param()  # [m]
    target_speed: jnp.ndarray = _param()  # [m/s]
    thrust: jnp.ndarray = _param()  # vacuum thrust of the burning stage the flight software assumes [N]
    isp: jnp.ndarray = _param()  # its vacuum Isp [s]
    target_flight_path_angle: jnp.ndarray = _param(0.0)  # [rad]
    steer_plane: jnp.ndarray = _param(0.0)  # as AscentGuidance
    target_inclination: jnp.ndarray = _param(0.0)  # [rad]
    target_raan: jnp.ndarray = _param(0.0)  # [rad]
    throttle: jnp.ndarray = _param(1.0)  # [-]

    def __check_init__(self):
        check_unit_quaternion("TerminalAscentGuidance.q_eci_ref", self.q_eci_ref)
        check_scalars(self, "target_radius", "target_speed", "thrust", "isp", "target_flight_path_angle",
                      "steer_plane", "target_inclination", "target_raan", "throttle")
        for name in ("target_radius", "target_speed", "thrust", "isp", "throttle"):
            check_positive(f"TerminalAscentGuidance.{name}", getattr(self, name))
        _check_steer_plane("TerminalAscentGuidance.steer_plane", self.steer_plane)

    def __call__(self, nav):
        normal = steered_normal(nav, self.steer_plane, self.target_inclination, self.target_raan)
        v_go = target_velocity_to_be_gained(nav.r_eci, nav.v_eci, normal, self.target_radius, self.target_speed,
                                            self.target_flight_path_angle)
        t_go = rocket_time_to_go(safe_norm(v_go), nav.mass, self.throttle * self.thrust, self.isp)
        axis = rotate(self.q_eci_ref, jnp.array([1.0, 0.0, 0.0]))
        pitch, yaw = steering_angles(nav.q_eci_ned, axis)
        return GuidanceCommand(self.q_eci_ref, jnp.asarray(self.throttle, dtype=float), v_go, safe_norm(v_go), t_go,
                               jnp.dot(v_go, axis), pitch, yaw, jnp.ones(()))
