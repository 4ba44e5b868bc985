"""Thrust-vector control and the digital attitude autopilot (issue 10, part 4; DESIGN 8).

One small 6DOF deck (``data/tvc_pitch.toml``): a rigid vehicle with a gimballed engine 5 m aft of its CG, no gravity,
no air, a non-rotating Earth, and a 50 Hz attitude autopilot whose pitch gains are designed for w_n = 2 rad/s,
zeta = 0.5 with the 60 1/s actuator lag (:func:`flightsim_jax.gnc.pd_gains_for`). One compiled program is shared by
the tests: the flight (``run_mission``), flown for the nominal step and a limit-driving case. Each new model's vmap
and gradient are checked in the shared registry test (``test_models.py``) and the sampled executive's under vmap in
``test_sampled.py``; a flight-level vmap and forward-mode gradient of this deck (measured: batch equal to the loop to
1e-13, d(final pitch error)/d(kp) within 1.3e-7 of central differences) cost 87-104 s of compile and are not run in
the suite.
"""

import dataclasses
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from flightsim_jax import InputError
from flightsim_jax._math.quaternion import quat_multiply
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.gnc import AttitudeAutopilot, pd_gains_for, rate_limited_lag
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.vehicle import G0, GimballedRocketEngine, VariableMass

DECK = Path(__file__).parent / "data" / "tvc_pitch.toml"
WN, ZETA, LAG, B = 2.0, 0.5, 60.0, 2.0e5 * 5.0 / 5.0e4  # design: [rad/s], [-], actuator lag [1/s], T l / I [1/s^2]
STEP = 0.05  # commanded pitch [rad]
T_END = 4.0  # [s]
# the limit-driving case: J246's lag and rate limit (60 1/s, 0.085 rad/s), asymmetric position limits narrow
# enough for a 4 s flight to reach both, a 0.5 rad step and 3x the nominal pitch gain
LIMITS = (-0.015, 0.025)  # [rad]
RATE = 0.085  # [rad/s]


def _case(program, kp_pitch=None, rate_limit=None, limits=None, pitch=None):
    """The program with the pitch gain (every breakpoint) [rad/rad], actuator rate limit [rad/s], position limits
    (lower, upper) [rad] and commanded pitch [rad] replaced (traceable; the compiled program is shared)."""
    c = program.models.control
    kp = c.kp.values if kp_pitch is None else c.kp.values.at[:, 1].set(kp_pitch)
    new = (kp, c.rate_limit if rate_limit is None else jnp.asarray(rate_limit, float),
           c.position_limits if limits is None else jnp.asarray(limits, float),
           program.models.guidance.pitch if pitch is None else jnp.asarray(pitch, float))
    return eqx.tree_at(lambda p: (p.models.control.kp.values, p.models.control.rate_limit,
                                  p.models.control.position_limits, p.models.guidance.pitch), program, new)


def _limit_case(program):
    return _case(program, kp_pitch=3 * float(program.models.control.kp.values[0, 1]), rate_limit=RATE, limits=LIMITS,
                 pitch=0.5)


@pytest.fixture(scope="module")
def spec():
    return load_deck(DECK)


@pytest.fixture(scope="module")
def program(spec):
    return build_mission(spec)


@pytest.fixture(scope="module")
def flown(program):
    return jax.device_get(run_mission(program))


@pytest.fixture(scope="module")
def limited(program):
    return jax.device_get(run_mission(_limit_case(program)))


def _grid(program, res):
    t = np.asarray(program.grid)
    return t, t <= float(res.t_final) + 1e-12


# --- 1. gimballed thrust and the moving centre of mass --------------------------------------------------------


def test_gimballed_thrust_and_moment_against_a_hand_computation():
    """Force and moment of a gimballed engine about an off-axis CG, against the hand computation: thrust
    ``T = throttle F_vac - A_e p``, direction ``(cos dp cos dy, -sin dy, sin dp cos dy)``, moment
    ``(r_nozzle - cg) x F``; mass flow ``throttle F_vac / (Isp g0)``. Measured: the force exactly, the moment to 1.4e-16
    relative."""
    engine = GimballedRocketEngine(jnp.asarray(1.2e6), jnp.asarray(311.0), jnp.array([-8.0, 0.05, -0.03]),
                                   jnp.asarray(0.9), jnp.asarray(0.95))
    gimbal, cg = np.array([0.04, -0.03]), np.array([-3.1, 0.02, -0.01])
    out = jax.jit(lambda g, c: engine(0.0, 0.8, 4.0e4, 1.0e3, g, c))(gimbal, cg)
    thrust = 0.95 * 0.8 * 1.2e6 - 0.9 * 4.0e4
    dp, dy = gimbal
    force = thrust * np.array([np.cos(dp) * np.cos(dy), -np.sin(dy), np.sin(dp) * np.cos(dy)])
    arm = np.array([-8.0, 0.05, -0.03]) - cg
    moment = np.array([arm[1] * force[2] - arm[2] * force[1], arm[2] * force[0] - arm[0] * force[2],
                       arm[0] * force[1] - arm[1] * force[0]])
    np.testing.assert_allclose(np.asarray(out.force_body), force, rtol=1e-15, atol=0)
    np.testing.assert_allclose(np.asarray(out.moment_body), moment, rtol=1e-15, atol=1e-15 * np.abs(moment).max())
    np.testing.assert_allclose(float(out.mass_flow), 0.95 * 0.8 * 1.2e6 / (311.0 * G0), rtol=1e-15)
    # a nozzle aft of the CG: positive pitch deflection -> nose-up (+y) moment, positive yaw -> nose-right (+z)
    aft = GimballedRocketEngine(jnp.asarray(1e5), jnp.asarray(300.0), jnp.array([-5.0, 0.0, 0.0]))
    moments = jax.jit(jax.vmap(lambda g: aft(0.0, 1.0, 0.0, 1.0, g).moment_body))(jnp.array([[0.01, 0.0], [0.0, 0.01]]))
    assert float(moments[0, 1]) > 0 and float(moments[1, 2]) > 0


def test_mass_balance_cg_inertia_and_thrust_moment_in_flight(program, flown):
    """Along the flight: the mass falls at ``F_vac / (Isp g0)`` (hand: 6.7983 kg/s; measured to 2.4e-15 relative);
    the CG and the pitch inertia are the full/burnout values interpolated in the propellant used (by hand from the
    deck's numbers, to 1e-15); the thrust moment is ``(r_nozzle - cg) x F`` of the logged CG and force, and the force
    ``T d(gimbal)`` of the logged gimbal angles (to 1e-15 relative)."""
    t, fly = _grid(program, flown)
    h = {k: np.asarray(v)[fly] for k, v in flown.history.items()}
    m = h["mass.mass"]
    np.testing.assert_allclose(m, 10000.0 - 2.0e5 / (3000.0 * G0) * t[fly], rtol=7e-15, atol=0)
    used = (10000.0 - m) / 6000.0
    cg_x = -3.0 + used * (-4.0 + 3.0)
    np.testing.assert_allclose(h["mass.cg"][:, 0], cg_x, rtol=3e-15, atol=0)
    np.testing.assert_array_equal(h["mass.cg"][:, 1:], 0.0)
    np.testing.assert_allclose(h["mass.inertia"][:, 1, 1], 5.0e4 + used * (2.5e4 - 5.0e4), rtol=3e-15)
    dp, dy = h["control.gimbal"][:, 0], h["control.gimbal"][:, 1]
    force = 2.0e5 * np.stack([np.cos(dp) * np.cos(dy), -np.sin(dy), np.sin(dp) * np.cos(dy)], -1)
    np.testing.assert_allclose(h["propulsion.force_body"], force, rtol=0, atol=3e-15 * 2.0e5)
    arm = np.array([-8.0, 0.0, 0.0]) - h["mass.cg"]
    np.testing.assert_allclose(h["propulsion.moment_body"], np.cross(arm, h["propulsion.force_body"]), rtol=0,
                               atol=3e-15 * 1e6)
    assert np.abs(h["control.gimbal"][:, 0]).max() > 5e-3  # the nozzle did move


# --- 2. the actuator ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("delta0, cmd", [(0.0, 0.1), (0.05, -0.12), (0.01, 0.0105), (-0.02, -0.021)])
def test_actuator_closed_form_solves_the_rate_limited_lag(delta0, cmd):
    """:func:`rate_limited_lag` against an adaptive integration (scipy LSODA, rtol 1e-12) of
    ``d delta/dt = clip(a (cmd - delta), -R, R)`` (J246: a = 60 1/s, R = 0.085 rad/s) over 2 s: saturated starts
    (a ramp, then the lag) and small ones (the lag alone). Measured: 2.1e-13 rad at most."""
    ts = np.linspace(0.0, 2.0, 401)
    ref = scipy.integrate.solve_ivp(lambda t, d: np.clip(60.0 * (cmd - d), -0.085, 0.085), (0.0, 2.0), [delta0],
                                    t_eval=ts, method="LSODA", rtol=1e-12, atol=1e-14, max_step=1e-3).y[0]
    got = np.asarray(jax.jit(jax.vmap(rate_limited_lag, (None, None, 0, None, None)))(delta0, cmd, ts, 60.0, 0.085))
    np.testing.assert_allclose(got, ref, rtol=0, atol=7e-13)


def test_actuator_limits_respected_exactly(program, limited):
    """The limit-driving flight (J246's lag and rate limit, position limits (-0.015, +0.025) rad, a 0.5 rad step at
    3x the gain): both gimbal angles stay within the position limits exactly and reach both of them (the pitch one
    lies on each for a while); between grid points the pitch rate never exceeds 0.085 rad/s (by more than rounding,
    1e-12 relative) and reaches it (ramps)."""
    assert int(limited.status) == 0
    t, fly = _grid(program, limited)
    g = np.asarray(limited.history["control.gimbal"])[fly]
    lo, hi = LIMITS
    assert g.min() >= lo and g.max() <= hi
    pitch = g[:, 0]
    assert pitch.max() == hi and pitch.min() == lo  # reaches both, exactly
    assert np.sum(pitch == hi) >= 5 and np.sum(pitch == lo) >= 5
    rate = np.diff(pitch) / np.diff(t[fly])
    assert np.abs(rate).max() <= RATE * (1 + 1e-12)
    assert np.abs(rate).max() >= RATE * (1 - 1e-9)  # rate limited somewhere, in both directions
    assert rate.max() >= RATE * (1 - 1e-9) and rate.min() <= -RATE * (1 - 1e-9)
    # the commands asked for more: the limits did act
    cmd_raw = np.asarray(limited.history["discrete.control.delta_cmd"])[fly][:, 0]
    assert cmd_raw.max() == hi and cmd_raw.min() == lo


# --- 3. the autopilot ---------------------------------------------------------------------------------------


def test_deck_gains_are_the_design():
    """The deck's pitch gains are :func:`pd_gains_for` (w_n = 2 rad/s, zeta = 0.5, lag 60 1/s, b = 20 1/s^2)."""
    kp, kd = pd_gains_for(WN, ZETA, B, LAG)
    np.testing.assert_allclose((kp, kd), (0.19333333333333333, 0.1), rtol=1e-15)
    # the design places (w_n, zeta) and a third root at -(a - 2 zeta w_n) of s^3 + a s^2 + a b kd s + a b kp
    roots = np.roots([1.0, LAG, LAG * B * kd, LAG * B * kp])
    pair = roots[np.argmax(np.abs(roots.imag))]
    np.testing.assert_allclose((abs(pair), -pair.real / abs(pair)), (WN, ZETA), rtol=1e-12)


def test_update_schedules_gains_in_time_and_feeds_back_the_rates():
    """One sample of the autopilot against the hand computation: gains interpolated at the sample's flight time
    between table breakpoints, ``u = kp e + ki x - kd w`` per channel, the roll channel a moment, the pitch/yaw
    commands clipped to the position limits, and the actuators' positions then their closed-form response from the
    previous sample. (Nose-up command 0.01 rad about body y, 0.004 rad about z; body rates (0.01, -0.02, 0.005).)"""
    from flightsim_jax import Table1D
    from flightsim_jax._math.quaternion import quat_about_axis

    ap = AttitudeAutopilot(kp=Table1D([0.0, 10.0], [[2e4, 0.2, 0.3], [4e4, 0.6, 0.5]]),
                           kd=Table1D([0.0, 10.0], [[1e4, 0.1, 0.2], [3e4, 0.3, 0.2]]),
                           ki=Table1D([0.0, 10.0], [[0.0, 0.05, 0.0], [0.0, 0.15, 0.0]]),
                           position_limits=jnp.array([-0.01, 0.003]))
    q_body = jnp.array([1.0, 0.0, 0.0, 0.0])
    q_cmd = quat_multiply(quat_about_axis(1, 0.01), quat_about_axis(2, 0.004))
    w = jnp.array([0.01, -0.02, 0.005])
    nav = type("Nav", (), {"q_eci_body": q_body, "w_body": w, "t": 2.5})
    cmd = type("Cmd", (), {"q_eci_body": q_cmd, "throttle": 1.0})
    d0 = {**ap.init_discrete(), "x": jnp.array([0.0, 0.02, 0.0]), "delta": jnp.array([0.001, -0.002]),
          "delta_cmd": jnp.array([0.002, 0.001]), "t_k": jnp.asarray(2.48)}
    d = ap.update(d0, 124.0, 2.5, cmd, nav, key=None)
    out = ap.output(d, cmd, nav)
    e = np.asarray(d["error"])
    qc = np.asarray(q_cmd)  # the body is at the identity: the error is 2 vec(q_cmd), close to (0, 0.01, 0.004)
    np.testing.assert_allclose(e, 2 * qc[1:], rtol=1e-15)
    np.testing.assert_allclose(e, [0.0, 0.01, 0.004], rtol=0, atol=3e-5)
    kp, kd, ki = (np.array([np.interp(2.5, [0, 10], col) for col in np.array(v).T]) for v in (
        [[2e4, 0.2, 0.3], [4e4, 0.6, 0.5]], [[1e4, 0.1, 0.2], [3e4, 0.3, 0.2]], [[0, 0.05, 0], [0, 0.15, 0]]))
    u = kp * e + ki * np.array([0.0, 0.02, 0.0]) - kd * np.asarray(w)
    np.testing.assert_allclose(np.asarray(d["u"]), u, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(d["delta_cmd"]), np.clip(u[1:], -0.01, 0.003), rtol=1e-14)
    assert float(d["delta_cmd"][0]) == 0.003  # the pitch command clipped at the upper limit
    # anti-windup: the clipped pitch channel, its error pushing further into the limit, holds its integral; roll and
    # yaw (unclipped) integrate T e
    np.testing.assert_array_equal(np.asarray(d["x"]), np.array([0.0, 0.02, 0.0]) + np.array([0.02, 0.0, 0.02]) * e)
    np.testing.assert_allclose(float(out.moment_body[0]), u[0], rtol=1e-14)  # the roll channel: a moment
    # the actuators at the sample: 20 ms of their response to the previous command
    np.testing.assert_allclose(np.asarray(d["delta"]), np.asarray(rate_limited_lag(
        jnp.array([0.001, -0.002]), jnp.array([0.002, 0.001]), 2.5 - 2.48, 60.0, 0.085)), rtol=1e-15)


def test_a_clipped_channel_stops_integrating_only_toward_its_limit():
    """Anti-windup by conditional integration: with the pitch command on its upper limit, a nose-up error (which
    would wind the integral further up) leaves the integral as it is; a nose-down error (which leads off the
    limit) is integrated. Unclipped, both are."""
    from flightsim_jax import Table1D
    from flightsim_jax._math.quaternion import quat_about_axis

    gains = dict(kp=Table1D([0.0, 1.0], [[0.0, 0.5, 0.5]] * 2), kd=Table1D([0.0, 1.0], [[0.0, 0.0, 0.0]] * 2),
                 ki=Table1D([0.0, 1.0], [[0.0, 1.0, 1.0]] * 2))
    nav = type("Nav", (), {"q_eci_body": jnp.array([1.0, 0.0, 0.0, 0.0]), "w_body": jnp.zeros(3), "t": 0.5})
    x0 = jnp.array([0.0, 0.2, 0.0])  # ki x alone puts the pitch command at 0.2 rad, past a 0.17 rad limit

    def pitch_integral(error, limit):
        ap = AttitudeAutopilot(**gains, position_limits=jnp.array([-limit, limit]))
        cmd = type("Cmd", (), {"q_eci_body": quat_about_axis(1, error), "throttle": 1.0})
        d = ap.update({**ap.init_discrete(), "x": x0}, 25.0, 0.5, cmd, nav, key=None)
        return float(d["x"][1]), float(d["delta_cmd"][0]), float(d["error"][1])

    x, delta, e = pitch_integral(0.01, 0.17)
    assert delta == 0.17 and e > 0 and x == 0.2  # clipped, the error winding up: held
    x, delta, e = pitch_integral(-0.01, 0.17)
    assert delta == 0.17 and e < 0 and x == pytest.approx(0.2 + 0.02 * e, rel=1e-15)  # leading off it: integrated
    x, delta, e = pitch_integral(0.01, 0.5)
    assert delta < 0.5 and x == pytest.approx(0.2 + 0.02 * e, rel=1e-15)  # unclipped: integrated


def _step_metrics(t, theta):
    """Damping from the overshoot, natural frequency from the damped half-period between the first two crossings of
    the commanded value (linear interpolation on the grid)."""
    overshoot = theta.max() / STEP - 1.0
    zeta = -np.log(overshoot) / np.sqrt(np.pi**2 + np.log(overshoot) ** 2)
    e = theta - STEP
    i = np.flatnonzero(np.sign(e[1:]) != np.sign(e[:-1]))
    crossings = t[i] - e[i] * (t[i + 1] - t[i]) / (e[i + 1] - e[i])
    wd = np.pi / (crossings[1] - crossings[0])
    return wd / np.sqrt(1 - zeta**2), zeta


def test_pitch_loop_shows_the_designed_frequency_and_damping(program, flown):
    """The 6DOF flight's pitch step response (the 3-2-1 pitch w.r.t. the launch-site NED frame, which the vehicle's
    non-rotating frame stays in) shows the designed w_n and zeta within 5 %: measured w_n +0.92 %, zeta -1.04 % (the
    50 Hz zero-order hold, outside the design, lowers the damping). Asserted at 3x that: 2.8 % and 3.2 %."""
    assert int(flown.status) == 0
    t, fly = _grid(program, flown)
    theta = np.asarray(flown.history["euler_ned"])[fly][:, 1]
    wn, zeta = _step_metrics(t[fly], theta)
    assert abs(wn / WN - 1) < 0.028 and abs(zeta / ZETA - 1) < 0.032
    assert abs(wn / WN - 1) > 1e-3 or abs(zeta / ZETA - 1) > 1e-3  # not the continuous design's exact values


def _sampled_linear_reference(ts, kp, kd, T=0.02):
    """The pitch loop linearised (``theta'' = b delta``, ``delta' = a (delta_c - delta)``, constant b) and sampled
    exactly: zero-order hold of ``delta_c = kp (theta_c - theta) - kd q`` every ``T``, matrix exponentials between
    samples. Returns theta at ``ts``."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, B], [0.0, 0.0, -LAG]])
    Bu = np.array([0.0, 0.0, LAG])
    x, out, k = np.zeros(3), np.empty(len(ts)), 0
    for j, t in enumerate(ts):
        while (k + 1) * T <= t + 1e-12:
            u = kp * (STEP - x[0]) - kd * x[1]
            x = _zoh(A, Bu, T) @ np.append(x, u)
            k += 1
        u = kp * (STEP - x[0]) - kd * x[1]
        out[j] = (_zoh(A, Bu, t - k * T) @ np.append(x, u))[0]
    return out


def _zoh(A, Bu, dt):
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = A, Bu
    return scipy.linalg.expm(M * dt)[:3]


def test_pitch_loop_matches_the_sampled_linear_model(program, flown):
    """The flight's pitch against the linearised loop sampled exactly (independent: matrix exponentials, scipy).
    They differ by what linearisation leaves out: the mass, CG and inertia moving (b rises by 0.14 % over the flight),
    ``sin``/small-angle terms. Measured: 2.87e-5 rad at most (0.06 % of the step)."""
    t, fly = _grid(program, flown)
    theta = np.asarray(flown.history["euler_ned"])[fly][:, 1]
    kp, kd = pd_gains_for(WN, ZETA, B, LAG)
    ref = _sampled_linear_reference(t[fly][::10], kp, kd)
    np.testing.assert_allclose(theta[::10], ref, rtol=0, atol=9e-5)


def test_gimbal_commands_change_only_at_the_50_hz_samples(program, flown):
    """The held gimbal command (the autopilot's output, ``discrete.control.delta_cmd``) changes only at multiples of
    0.02 s on the 5 ms grid, and at nearly every one of them; the actuator position between them moves."""
    t, fly = _grid(program, flown)
    cmd = np.asarray(flown.history["discrete.control.delta_cmd"])[fly][:, 0]
    changes = t[fly][1:][np.diff(cmd) != 0.0]
    k = changes / 0.02
    np.testing.assert_allclose(k, np.round(k), rtol=0, atol=1e-9)
    assert len(changes) >= 0.9 * T_END / 0.02
    gimbal = np.asarray(flown.history["control.gimbal"])[fly][:, 0]
    between = np.abs(t[fly] / 0.02 - np.round(t[fly] / 0.02)) > 0.1
    assert np.sum(np.diff(gimbal)[between[1:]] != 0.0) > 0.9 * np.sum(between[1:])


# --- bad input, refused before any compile --------------------------------------------------------------------


def _deck_with(spec, **params):
    ev = spec.events[0]
    control = ev.inputs["control"]
    inputs = {**ev.inputs, "control": dataclasses.replace(control, params={**control.params, **params})}
    return dataclasses.replace(spec, events=(dataclasses.replace(ev, inputs=inputs),) + spec.events[1:])


@pytest.mark.parametrize("params, message", [
    ({"position_limits": [0.17, -0.17]}, r"control\.position_limits: must be \(lower, upper\) with lower < 0 < upper"),
    ({"rate_limit": -0.085}, r"control\.rate_limit: must be > 0"),
    ({"lag": -60.0}, r"control\.lag: must be > 0"),
    ({"lag": 0.0}, r"control\.lag: must be > 0"),
    ({"kp": {"breakpoints": [0.0, 10.0, 5.0], "values": [[1, 1, 1], [1, 1, 1], [1, 1, 1]]}},
     r"control\.kp\.breakpoints must be strictly increasing"),
    ({"kd": {"breakpoints": [0.0, 10.0], "values": [[1, 1], [1, 1]]}},
     r"control\.kd: must have shape \(n, 3\) \(got \(2, 2\)\)"),
    ({"period": -0.02}, r"control\.period: must be > 0"),
])
def test_bad_autopilot_input_refused_with_the_field_named(spec, nothing_compiles, params, message):
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\." + message):
        build_mission(_deck_with(spec, **params))


def test_bad_mass_model_input_refused(spec, nothing_compiles):
    ev = spec.events[0]
    mass = dataclasses.replace(ev.inputs["mass"], params={**ev.inputs["mass"].params, "burnout_mass": 12000.0})
    bad = dataclasses.replace(spec, events=(dataclasses.replace(ev, inputs={**ev.inputs, "mass": mass}),)
                              + spec.events[1:])
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\.mass\.burnout_mass: must be < full_mass"):
        build_mission(bad)


def test_model_defaults_are_j246s():
    """The actuator defaults are J246's: lag 60 1/s, rate limit 0.085 rad/s, position limits +-0.17 rad; the engine
    and mass models keep the CG at the reference point unless told."""
    ap = AttitudeAutopilot()
    assert (float(ap.lag), float(ap.rate_limit)) == (60.0, 0.085)
    np.testing.assert_array_equal(np.asarray(ap.position_limits), [-0.17, 0.17])
    vm = VariableMass(jnp.asarray(2.0), jnp.asarray(1.0), jnp.eye(3), jnp.eye(3))
    np.testing.assert_array_equal(np.asarray(vm.cg_full), 0.0)
