"""Strapdown navigation (issue 10): the flight software's navigated state from the IMU's increments.

The flight (``data/strapdown.toml``): 8 s of a 6DOF rocket thrusting along its body x axis (30 m/s² rising to
33 m/s² as it burns) while it turns at a constant inertial pitch rate of 1 deg/s about its principal y axis; no
aerodynamics, no control moment, so the body rate stays exactly constant and the true attitude is
``q(t) = q0 ⊗ exp(w t)``. The sensors slot holds :class:`~flightsim_jax.gnc.navigation.StrapdownIMU` at 128 Hz,
aligned to the truth at t = 0. Every grid point (1/4 s) is a sample instant, where the navigated state is the
navigator's own (no propagation between samples).

Shown: with an ideal IMU the navigation equals the truth (the attitude to the integration tolerance; velocity and
position to the navigator's truncation, second order: doubling the rate quarters it); a constant gyro bias gives
the attitude error of the analytic composition ``exp(-w t) ⊗ exp((w + b) t)``, whose angle is ``|b| t`` to 0.07 %;
a constant accelerometer bias the position error of its analytic double integral, ``½ |b| t²`` to 0.03 %; vmap
equals a loop; reverse-mode derivatives of the navigator over 2000 samples equal forward mode and central
differences; bad input refused with the deck field named before any compile. All runs of the flight share two
compiled programs (one unbatched, one batched).
"""

import dataclasses
import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax._math.quaternion import dcm_from_quat
from flightsim_jax.environment.earth import SphericalEarth
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.gnc._base import Navigation
from flightsim_jax.gnc.imu import IMU
from flightsim_jax.gnc.navigation import StrapdownIMU, rotation_quaternion
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.mission.spec import SlotInput

DECK = Path(__file__).parent / "data" / "strapdown.toml"
W = np.array([0.0, np.deg2rad(1.0), 0.0])  # the constant body rate [rad/s], body axes
GYRO_BIAS = np.array([3e-5, 2e-5, -4e-5])  # [rad/s]
ACCEL_BIAS = np.array([1e-3, -2e-3, 1.5e-3])  # [m/s^2]


def _quat(phi):
    """NumPy quaternion of a rotation vector (scalar first)."""
    n = np.linalg.norm(phi)
    return np.concatenate([[np.cos(n / 2)], np.sin(n / 2) * phi / n]) if n > 0 else np.array([1.0, 0, 0, 0])


def _qmul(p, q):
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return np.array([p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3, p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
                     p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1, p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0])


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _with_sensors(program, **fields):
    """``program`` with the sensors model's fields replaced (traceable values)."""
    names = tuple(fields)
    return eqx.tree_at(lambda p: tuple(getattr(p.models.sensors, n) for n in names), program,
                       tuple(jnp.asarray(v, dtype=float) for v in fields.values()))


CASES = {"ideal": {}, "ideal_64hz": {"period": 1 / 64}, "gyro_bias": {"gyro_bias": GYRO_BIAS},
         "accel_bias": {"accel_bias": ACCEL_BIAS}}


@pytest.fixture(scope="module")
def program():
    return build_mission(load_deck(DECK))


@pytest.fixture(scope="module")
def flights(program):
    """Every case flown by one compiled (unbatched) program."""
    out = {}
    for name, fields in CASES.items():
        out[name] = jax.device_get(run_mission(_with_sensors(program, **fields)))
        assert int(out[name].status) == 0, name
    print(f"load {os.getloadavg()}")
    return out


def _on_grid(program, res, name):
    """A navigation-error output at the grid points of the flight before its end (sample instants), and times."""
    t = np.asarray(program.grid)
    keep = t < float(res.t_final)
    return t[keep], np.asarray(res.history[name])[keep]


def test_ideal_imu_navigates_the_truth(program, flights):
    """Zero IMU errors: the attitude equals the truth to the integration tolerance (measured 1.28e-14 rad over
    8 s); velocity and position to the navigator's truncation (trapezoids, no sculling: measured 7.84e-7 m/s and
    2.61e-5 m at 128 Hz), which is second order: at 64 Hz it is 4.0x larger (measured order 2.000 and 2.000)."""
    res = flights["ideal"]
    att = np.max(_on_grid(program, res, "navigation_error.attitude_angle")[1])
    vel = np.max(np.linalg.norm(_on_grid(program, res, "navigation_error.velocity")[1], axis=1))
    pos = np.max(np.linalg.norm(_on_grid(program, res, "navigation_error.position")[1], axis=1))
    print(f"ideal IMU, 128 Hz: attitude {att:.2e} rad, velocity {vel:.2e} m/s, position {pos:.2e} m")
    assert att < 4e-14
    assert vel < 2.4e-6
    assert pos < 8e-5
    coarse = flights["ideal_64hz"]
    for name, fine in (("velocity", vel), ("position", pos)):
        err = np.max(np.linalg.norm(_on_grid(program, coarse, f"navigation_error.{name}")[1], axis=1))
        order = np.log2(err / fine)
        print(f"{name}: 64 Hz {err:.3e}, order {order:.3f}")
        assert abs(order - 2.0) < 0.01, (name, order)


def test_gyro_bias_grows_the_attitude_error_as_b_t(program, flights):
    """A constant gyro bias b: the navigator integrates ``w + b``, so the attitude error at ``t`` is
    ``exp(-w t) ⊗ exp((w + b) t)`` (the rate of a fixed direction integrates exactly): measured to 5.2e-15 rad
    (2e-11 of the error). Its angle is ``|b| t`` to 0.2 % (the bias's part across the turn rotates with the body:
    ``2 sin(|w| t / 2) / |w|`` instead of ``t``; measured 0.066 %)."""
    t, att = _on_grid(program, flights["gyro_bias"], "navigation_error.attitude")
    _, angle = _on_grid(program, flights["gyro_bias"], "navigation_error.attitude_angle")
    want = np.array([2.0 * _qmul(_quat(-W * s), _quat((W + GYRO_BIAS) * s))[1:] for s in t])
    gap = np.max(np.abs(att - want))
    law = np.max(np.abs(angle[1:] / (np.linalg.norm(GYRO_BIAS) * t[1:]) - 1.0))
    print(f"gyro bias: attitude error vs composition {gap:.2e} rad (max {np.max(np.abs(want)):.2e}); "
          f"angle vs |b| t {law:.2e}")
    assert gap < 1.6e-14
    assert law < 2e-3
    assert angle[-1] > 3e-4  # the error grew: 8 s x 5.4e-5 rad/s


def test_accelerometer_bias_grows_the_position_error_as_half_b_t2(program, flights):
    """A constant accelerometer bias b (body axes) adds the position error ``C0 D(t) b``, ``D`` the double integral
    of the body's rotation ``exp([w x] u)`` (closed form), to what the ideal IMU's flight has. Measured: within
    5.9e-9 m before 1 s (the rounding of two ECI positions of 6.4e6 m, whose unit in the last place is
    9.3e-10 m, differenced between two flights), and from 1 s on within 7.8e-6 relative, a residual growing as t²:
    the gravity-error feedback (the navigator's gravity at the wrong position, gradient up to 2 mu / r^3 = 3.1e-6 s^-2,
    adds ~ G t² / 12 = 1.6e-5 relative at 8 s), negligible over this span. The magnitude is ``½ |b| t²`` to 0.07 %
    (the bias's part across the turn rotates with the body; measured 0.024 % at most)."""
    t, pos = _on_grid(program, flights["accel_bias"], "navigation_error.position")
    _, pos0 = _on_grid(program, flights["ideal"], "navigation_error.position")
    w = np.linalg.norm(W)
    K = _skew(W)
    c0 = np.asarray(dcm_from_quat(program.y0.q))
    want = np.array([c0 @ ((s**2 / 2) * np.eye(3) + (s - np.sin(w * s) / w) / w**2 * K
                           + (s**2 / 2 - (1 - np.cos(w * s)) / w**2) / w**2 * K @ K) @ ACCEL_BIAS for s in t])
    got = pos - pos0
    gap = np.linalg.norm(got - want, axis=1)
    late = t >= 1.0
    rel = np.max(gap[late] / np.linalg.norm(want[late], axis=1))
    law = np.max(np.abs(np.linalg.norm(got, axis=1)[1:] / (0.5 * np.linalg.norm(ACCEL_BIAS) * t[1:] ** 2) - 1.0))
    print(f"accelerometer bias: position error vs C0 D b: {np.max(gap[~late]):.2e} m before 1 s, {rel:.2e} relative "
          "from 1 s; "
          f"|error| vs b t^2 / 2 {law:.2e}; at 8 s {np.linalg.norm(got[-1]):.4f} m")
    assert np.max(gap[~late]) < 1.8e-8
    assert rel < 2.4e-5
    assert law < 7e-4
    assert np.linalg.norm(got[-1]) > 0.07  # ½ 2.7e-3 m/s² (7.75 s)² = 0.081 m


# --- derivatives of the navigator over many samples ------------------------------------------------------------

SAMPLES = 2000
T = 0.01  # [s]
F_BODY = np.array([25.0, 1.0, -2.0])  # [m/s^2]
W_BODY = np.array([0.01, 0.03, -0.02])  # [rad/s]


def _navigate(theta):
    """The navigator's state after 2000 samples (20 s) of a body turning at a constant rate with a constant
    specific force (the IMU's integrals exact), and its output propagated 0.3 T past the last sample, as a weighted
    scalar; ``theta``: gyro bias (3), accelerometer bias (3), gyro scale (3), the navigator's gm (1, scaled by 1e14)."""
    nav = StrapdownIMU(period=T, gyro_bias=theta[0:3], accel_bias=theta[3:6], gyro_scale=theta[6:9],
                       nav_gm=theta[9] * 1e14, nav_j2=1.08e-3, gyro_arw=1e-4, accel_vrw=1e-3)
    earth = SphericalEarth()
    r0, v0 = jnp.array([6.5e6, 1e5, -2e5]), jnp.array([100.0, 7.5e3, 300.0])
    q0 = jnp.array([0.9, 0.1, -0.3, 0.3]) / jnp.linalg.norm(jnp.array([0.9, 0.1, -0.3, 0.3]))
    z = jnp.zeros(3)

    def truth(k):
        t = k * T
        return Navigation(t, r0, v0, v0, q0, jnp.asarray(W_BODY), 1000.0, 0.0, 0.0, 0.0, q0, z, 0.0,
                          {"body_rate": jnp.asarray(W_BODY) * t, "specific_force_body": jnp.asarray(F_BODY) * t})

    key = jax.random.PRNGKey(5)

    def step(d, k):
        return nav.update(d, k, k * T, truth(k), earth, key=jax.random.fold_in(key, k)), None

    d, _ = jax.lax.scan(step, nav.init_discrete(), jnp.arange(SAMPLES, dtype=jnp.uint32))
    last = truth(SAMPLES - 1)
    out = nav.output(d, dataclasses.replace(last, t=last.t + 0.3 * T), earth)
    return (jnp.sum(out.r_eci * jnp.array([1e-3, -2e-3, 1e-3])) + jnp.sum(out.v_eci * jnp.array([0.1, 0.2, -0.1]))
            + jnp.sum(out.q_eci_body * jnp.array([10.0, -20.0, 5.0, 15.0])) + out.altitude * 1e-3)


def test_navigator_reverse_mode_equals_forward_mode_and_differences():
    """d(scalar)/d(gyro bias, accel bias, gyro scale, gm) through 2000 navigator samples: reverse mode against forward
    mode along a direction (measured: 2.6e-14 relative) and a Richardson central difference (measured: 2.7e-9
    relative).
    (Through the whole sampled flight, reverse against forward mode agree to 9.5e-14: measured once; the compiled
    reverse-mode flight costs minutes, too much for the suite, and test_sampled shows it for the executive.)"""
    theta = jnp.array([1e-4, 2e-4, -1e-4, 1e-3, -2e-3, 3e-3, 1e-4, -2e-4, 3e-4, 3.986004418])
    direction = jnp.array([1e-4, -1e-4, 2e-4, 1e-3, 1e-3, -1e-3, 1e-4, 1e-4, -1e-4, 1e-3])
    @jax.jit
    def derivatives(th, d):  # one compiled program: the value, reverse mode, forward mode along d
        value, grad = jax.value_and_grad(_navigate)(th)
        return value, grad, jax.jvp(_navigate, (th,), (d,))[1]

    _, grad, fwd = derivatives(theta, direction)
    grad, fwd = np.asarray(grad), float(fwd)
    assert np.all(np.abs(grad) > 0)
    ad = float(grad @ np.asarray(direction))
    rel = abs(ad / fwd - 1.0)

    def central(h):
        return (float(derivatives(theta + h * direction, direction)[0])
                - float(derivatives(theta - h * direction, direction)[0])) / (2 * h)

    # steps of 5-10 % of the biases: smaller ones drown in the rounding of 2000 steps of a 6.5e6 m position
    fd = (4.0 * central(0.05) - central(0.1)) / 3.0  # Richardson
    print(f"reverse vs forward {rel:.2e}; AD {ad:.12e} vs central difference {fd:.12e} ({abs(ad / fd - 1):.2e})")
    assert rel < 7.5e-14
    assert abs(ad / fd - 1) < 9e-9


# --- the model and its deck --------------------------------------------------------------------------------------


def test_strapdown_imu_has_the_imu_fields():
    """The IMU part of the model is the IMU's: same fields, same defaults (the deck keys of both models)."""
    imu, nav = IMU(), StrapdownIMU()
    for f in dataclasses.fields(IMU):
        np.testing.assert_array_equal(getattr(nav, f.name), getattr(imu, f.name), err_msg=f.name)
    assert rotation_quaternion(jnp.zeros(3)).tolist() == [1.0, 0.0, 0.0, 0.0]


def _deck_with(spec, **params):
    ev = list(spec.events)
    sensors = ev[0].inputs["sensors"]
    ev[0] = dataclasses.replace(ev[0], inputs={**ev[0].inputs, "sensors": SlotInput(sensors.model, {
        **sensors.params, **params})})
    return dataclasses.replace(spec, events=tuple(ev))


@pytest.mark.parametrize("params, message", [
    ({"period": 0.0}, r"sensors\.period: must be > 0"),
    ({"period": -0.01}, r"sensors\.period: must be > 0"),
    ({"gyro_arw": [-1e-4, 0.0, 0.0]}, r"sensors\.gyro_arw: must be >= 0"),
    ({"nav_radius": -6.4e6}, r"sensors\.nav_radius: must be > 0"),
    ({"nav_gm": 0.0}, r"sensors\.nav_gm: must be > 0"),
    ({"align_attitude_error": [0.0, 0.0]}, r"sensors\.align_attitude_error: expected shape \(3,\)"),
])
def test_bad_navigator_input_refused(nothing_compiles, params, message):
    spec = load_deck(DECK)
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\." + message):
        build_mission(_deck_with(spec, **params))


def test_strapdown_navigation_in_3dof_refused(nothing_compiles):
    """In 3DOF the acting attitude is the command and the gyros sense no rotation: nothing to navigate."""
    spec = load_deck(DECK)
    ev = list(spec.events)
    ev[0] = dataclasses.replace(ev[0], inputs={**ev[0].inputs, "rotational": SlotInput("3dof", {})})
    with pytest.raises(InputError, match=r"events\[0\] \(start\)\.sensors\.model: 'imu_strapdown' needs the "
                                         r"rotational model '6dof' \(in force: '3dof'"):
        build_mission(dataclasses.replace(spec, events=tuple(ev)))


def test_navigation_errors_are_criteria_quantities(nothing_compiles):
    """The navigation errors are quantities an event may test (checked against what the models provide before any
    compile); an unknown one is refused with the criterion named."""
    spec = load_deck(DECK)
    start, end = spec.events
    crit = dataclasses.replace(end.criteria[0], quantity="navigation_error.position_norm", target=0.05, scale=0.01)
    ok = dataclasses.replace(spec, events=(start, dataclasses.replace(end, criteria=(end.criteria[0], crit))))
    assert build_mission(ok).layout.criterion_quantity == ("time", "navigation_error.position_norm")
    bad = dataclasses.replace(crit, quantity="navigation_error.position_nrm")
    with pytest.raises(InputError, match=r"events\[1\] \(end\)\.criteria\[1\]\.quantity: unknown quantity "
                                         r"'navigation_error\.position_nrm'; did you mean "
                                         r"'navigation_error\.position_norm'"):
        build_mission(dataclasses.replace(spec, events=(start, dataclasses.replace(end, criteria=(end.criteria[0],
                                                                                                    bad)))))
