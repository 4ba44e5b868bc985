"""Tests of the guidance models: attitude against hand geometry, a closed-loop orbit injection with
:class:`VelocityRequired`, and for every model in the registry: vmap equals a loop, and reverse-mode
gradients w.r.t. every float parameter match central finite differences.
"""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.flatten_util  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import flightsim_jax as fs  # noqa: E402
from flightsim_jax import Table1D  # noqa: E402
from flightsim_jax._math.orbits import orbital_elements  # noqa: E402
from flightsim_jax._math.quaternion import dcm_from_quat, quat_multiply, rotate_inverse  # noqa: E402
from flightsim_jax.dynamics.kinematics import ThreeDOFAttitude  # noqa: E402
from flightsim_jax.dynamics.state import initial_state  # noqa: E402
from flightsim_jax.dynamics.vector_field import Models  # noqa: E402
from flightsim_jax.environment.earth import (  # noqa: E402
    WGS84_A,
    EllipsoidalEarth,
    dcm_ned_from_ecef,
    ecef_from_eci,
    eci_from_ecef,
    omega_eci,
    q_ecef_ned,
    q_eci_ecef,
)
from flightsim_jax.environment.gravity import J2Gravity, PointMassGravity  # noqa: E402
from flightsim_jax.gnc import (  # noqa: E402
    ConstantAttitude,
    LinearTangent,
    Navigation,
    PitchOver,
    PitchProgram,
    TerminalAscentGuidance,
    TerminalVelocityRequired,
    VelocityRequired,
    VerticalRise,
    ZeroLift,
    launch_frame,
)
from flightsim_jax.gnc.guidance import smooth_kick  # noqa: E402
from flightsim_jax.executive.criteria import criterion  # noqa: E402
from flightsim_jax.vehicle.mass import RigidMass  # noqa: E402
from flightsim_jax.vehicle.propulsion import RocketEngine  # noqa: E402

EARTH = EllipsoidalEarth()
GRAVITY = J2Gravity()
LAT, LON = np.deg2rad(28.5), np.deg2rad(-80.6)  # [rad]
T0 = 1234.0  # epoch of the test states [s] (ECEF and ECI differ)


def navigation(y, t, earth=EARTH, gravity=GRAVITY):
    """The ideal-sensor Navigation the vector field would hand guidance at ``(t, y)``."""
    geo = earth.geodetic_from_ecef(ecef_from_eci(earth, t, y.r))
    q_eci_ned = quat_multiply(q_eci_ecef(earth, t), q_ecef_ned(geo.latitude, geo.longitude))
    v_rel = y.v - jnp.cross(omega_eci(earth), y.r)
    return Navigation(
        jnp.asarray(t, dtype=float), y.r, y.v, v_rel, y.q, y.w, y.m, geo.latitude, geo.longitude, geo.altitude,
        q_eci_ned, gravity(y.r), gravity.mu(),
    )


def make_nav(t=T0, altitude=40e3, speed=1500.0, gamma_deg=30.0, heading_deg=70.0, mass=50e3):
    y = initial_state(
        EARTH, latitude_deg=np.rad2deg(LAT), longitude_deg=np.rad2deg(LON), altitude_m=altitude, mass_kg=mass,
        speed=speed, flight_path_angle_deg=gamma_deg, heading_deg=heading_deg, t0=t,
    )
    return navigation(y, t)


def body_axes(cmd):
    """Body x, y, z unit vectors in ECI (columns of C_eci_body)."""
    c = dcm_from_quat(cmd.q_eci_body)
    return c[:, 0], c[:, 1], c[:, 2]


def ned_axes(nav):
    """North, east, down unit vectors in ECI at the navigated position."""
    c = dcm_from_quat(nav.q_eci_ned)
    return c[:, 0], c[:, 1], c[:, 2]


def direction_ned(pitch, yaw):
    return np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), -np.sin(pitch)])


def pitch_yaw(q_ref, x_eci):
    """Elevation and azimuth [rad] of an ECI vector in the NED-like frame q_ref."""
    u = np.asarray(rotate_inverse(q_ref, x_eci))
    return np.arcsin(-u[2] / np.linalg.norm(u)), np.arctan2(u[1], u[0])


# --- geometry ----------------------------------------------------------------------------------


def test_launch_frame_is_the_site_ned_frame_at_t0():
    q = launch_frame(EARTH, LAT, LON, T0)
    c_eci_ned = np.asarray(dcm_from_quat(q))
    c_ecef_ned = np.asarray(dcm_ned_from_ecef(LAT, LON)).T
    expect = np.stack([np.asarray(eci_from_ecef(EARTH, T0, c_ecef_ned[:, j])) for j in range(3)], -1)
    np.testing.assert_allclose(c_eci_ned, expect, atol=1e-14)


def test_vertical_rise_body_x_is_geodetic_up():
    nav = make_nav()
    az, roll = 1.1, 0.0
    bx, by, bz = body_axes(VerticalRise(azimuth=az, roll=roll, throttle=0.8)(nav))
    lat, lon = nav.latitude, nav.longitude
    up_ecef = jnp.array([jnp.cos(lat) * jnp.cos(lon), jnp.cos(lat) * jnp.sin(lon), jnp.sin(lat)])
    np.testing.assert_allclose(bx, eci_from_ecef(EARTH, nav.t, up_ecef), atol=1e-14)
    north, east, _ = ned_axes(nav)
    np.testing.assert_allclose(bz, np.cos(az) * north + np.sin(az) * east, atol=1e-14)  # belly downrange


def test_constant_attitude_fixed_in_eci():
    q_ref = launch_frame(EARTH, LAT, LON, 0.0)
    up = ConstantAttitude(q_eci_ref=q_ref, pitch=0.5 * np.pi)
    _, _, down = ned_axes(navigation(initial_state(
        EARTH, latitude_deg=np.rad2deg(LAT), longitude_deg=np.rad2deg(LON), altitude_m=0.0, mass_kg=1.0,
        velocity_ned=jnp.zeros(3)), 0.0))
    for nav in (make_nav(t=0.0), make_nav(t=T0, altitude=90e3)):  # independent of the state
        np.testing.assert_allclose(body_axes(up(nav))[0], -down, atol=1e-14)
    roll, pitch, yaw = 0.3, 0.4, 1.2
    bx, by, _ = body_axes(ConstantAttitude(q_eci_ref=q_ref, roll=roll, pitch=pitch, yaw=yaw)(make_nav()))
    np.testing.assert_allclose(rotate_inverse(q_ref, bx), direction_ned(pitch, yaw), atol=1e-14)
    expect_y = np.array([  # Stevens & Lewis eq. 1.3-20, second column of C_n_b
        np.cos(yaw) * np.sin(pitch) * np.sin(roll) - np.sin(yaw) * np.cos(roll),
        np.sin(yaw) * np.sin(pitch) * np.sin(roll) + np.cos(yaw) * np.cos(roll),
        np.cos(pitch) * np.sin(roll),
    ])
    np.testing.assert_allclose(rotate_inverse(q_ref, by), expect_y, atol=1e-14)


def test_pitch_over_profile():
    rate, kick, blend, t_ref, az = np.deg2rad(0.8), np.deg2rad(4.0), 1.5, 10.0, 1.3
    model = PitchOver(azimuth=az, pitch_rate=rate, kick_angle=kick, t_ref=t_ref, blend_time=blend)
    d = 0.5 * rate * blend
    t_mid = t_ref + 0.5 * kick / rate + 0.5 * blend  # on the straight ramp
    t_end = t_ref + kick / rate + blend
    cases = [(t_ref - 3.0, 0.5 * np.pi), (t_ref, 0.5 * np.pi), (t_mid, 0.5 * np.pi - (rate * (t_mid - t_ref) - d)),
             (t_end, 0.5 * np.pi - kick), (t_end + 100.0, 0.5 * np.pi - kick)]
    for t, expect in cases:
        nav = make_nav(t=t)
        bx, _, _ = body_axes(model(nav))
        pitch, yaw = pitch_yaw(nav.q_eci_ned, bx)
        np.testing.assert_allclose(pitch, expect, atol=1e-12)
        if t > t_ref + 1.0:
            np.testing.assert_allclose(yaw, az, atol=1e-12)
    # continuous, with a continuous slope, at the rounded corners
    k = jax.vmap(jax.grad(lambda x: smooth_kick(x, kick, d)))
    for corner in (0.0, 2 * d, kick, kick + 2 * d):
        x = jnp.array([corner - 1e-9, corner + 1e-9])
        np.testing.assert_allclose(np.diff(jax.vmap(lambda x: smooth_kick(x, kick, d))(x)), 0.0, atol=1e-8)
        np.testing.assert_allclose(np.diff(k(x)), 0.0, atol=1e-6)


def test_zero_lift_along_earth_relative_velocity():
    nav = make_nav(gamma_deg=25.0, heading_deg=100.0)
    bx, by, _ = body_axes(ZeroLift(throttle=0.7)(nav))
    v = np.asarray(nav.v_rel_eci)
    np.testing.assert_allclose(bx, v / np.linalg.norm(v), atol=1e-14)
    _, _, down = ned_axes(nav)
    np.testing.assert_allclose(np.dot(by, down), 0.0, atol=1e-14)  # zero roll: wings level


def test_zero_lift_finite_at_rest():
    nav = make_nav(speed=0.0)
    nav = eqx.tree_at(lambda n: n.v_rel_eci, nav, jnp.zeros(3))
    cmd = ZeroLift()(nav)
    _, _, down = ned_axes(nav)
    np.testing.assert_allclose(body_axes(cmd)[0], -down, atol=1e-14)

    def f(v_rel):
        return jnp.sum(dcm_from_quat(ZeroLift()(eqx.tree_at(lambda n: n.v_rel_eci, nav, v_rel)).q_eci_body))

    for v_rel in (jnp.zeros(3), -100.0 * down):  # at rest; straight up (no heading)
        assert np.all(np.isfinite(jax.grad(f)(v_rel)))


def test_linear_tangent_tan_pitch_is_linear():
    q_ref = launch_frame(EARTH, LAT, LON, 0.0)
    a, b, yaw, t_ref = 1.5, -0.02, 1.4, 100.0
    model = LinearTangent(q_eci_ref=q_ref, a=a, b=b, yaw=yaw, t_ref=t_ref)
    for t in (100.0, 150.0, 220.0):
        pitch, got_yaw = pitch_yaw(q_ref, body_axes(model(make_nav(t=t)))[0])
        np.testing.assert_allclose(np.tan(pitch), a + b * (t - t_ref), rtol=1e-12)
        np.testing.assert_allclose(got_yaw, yaw, atol=1e-12)


def test_pitch_program_interpolates():
    q_ref = launch_frame(EARTH, LAT, LON, 0.0)
    table = Table1D([0.0, 10.0, 30.0], [1.5, 1.2, 0.4], name="pitch")
    model = PitchProgram(q_eci_ref=q_ref, pitch=table, yaw=0.7, t_ref=50.0)
    for tau, expect in [(-5.0, 1.5), (5.0, 1.35), (20.0, 0.8), (40.0, 0.4)]:
        pitch, yaw = pitch_yaw(q_ref, body_axes(model(make_nav(t=50.0 + tau)))[0])
        np.testing.assert_allclose(pitch, expect, atol=1e-12)
        np.testing.assert_allclose(yaw, 0.7, atol=1e-12)


def test_velocity_required_geometry():
    r_t = WGS84_A + 185e3
    v_circ = np.sqrt(GRAVITY.mu() / r_t)
    # on the target circle (equatorial, so r = r_t exactly), moving at the circular speed: nothing to gain
    y = initial_state(EARTH, latitude_deg=0.0, longitude_deg=0.0, altitude_m=185e3, mass_kg=1e4,
                      velocity_ned=jnp.zeros(3))
    y = eqx.tree_at(lambda s: s.v, y, jnp.array([0.0, v_circ, 0.0]))
    cmd = VelocityRequired(target_radius=r_t, thrust=1e5, isp=300.0)(navigation(y, 0.0, gravity=PointMassGravity()))
    np.testing.assert_allclose(cmd.v_go, 0.0, atol=1e-8)
    assert np.all(np.isfinite(cmd.q_eci_body))
    # below the target (~10 km: unsaturated), slow: v_go in the orbit plane, thrust above the horizon and downrange
    nav = make_nav(altitude=180e3, speed=6500.0, gamma_deg=0.5, heading_deg=90.0, mass=15e3)
    cmd = VelocityRequired(target_radius=r_t, thrust=1e5, isp=300.0)(nav)
    h = np.cross(nav.r_eci, nav.v_eci)
    np.testing.assert_allclose(np.dot(cmd.v_go, h) / np.linalg.norm(h), 0.0, atol=1e-9)
    np.testing.assert_allclose(cmd.v_go_magnitude, np.linalg.norm(cmd.v_go), rtol=1e-14)
    bx = body_axes(cmd)[0]
    elevation = np.arcsin(np.dot(bx, nav.r_eci) / np.linalg.norm(nav.r_eci))
    assert 0.0 < elevation < np.deg2rad(60.0)
    np.testing.assert_allclose(np.dot(bx, h) / np.linalg.norm(h), 0.0, atol=1e-12)  # thrust in the plane
    # far below the target the radial thrust fraction saturates at 0.97
    nav = make_nav(altitude=120e3, speed=6500.0, gamma_deg=0.0, heading_deg=90.0, mass=15e3)
    bx = body_axes(VelocityRequired(target_radius=r_t, thrust=1e5, isp=300.0)(nav))[0]
    np.testing.assert_allclose(np.dot(bx, nav.r_eci) / np.linalg.norm(nav.r_eci), 0.97, atol=1e-3)
    np.testing.assert_allclose(np.dot(body_axes(cmd)[1], ned_axes(nav)[2]), 0.0, atol=1e-14)  # zero roll


# --- closed-loop injection ---------------------------------------------------------------------

TARGET_RADIUS = WGS84_A + 185e3  # [m]


def _inject(thrust_to_weight, freeze=2.0):
    """A third-stage burn into the 185 km circle from 165 km, 6.5 km/s Earth-relative, 0.5 deg climb: velocity
    required steering until t_go falls to ``freeze`` [s], then the frozen terminal phase until v_go along the
    frozen thrust axis falls to zero (two event-terminated solves, as the bundled deck's E4 -> F5 -> E5)."""
    mass0, isp = 20e3, 320.0
    y0 = initial_state(EARTH, latitude_deg=5.0, longitude_deg=0.0, altitude_m=165e3, mass_kg=mass0, speed=6500.0,
                       flight_path_angle_deg=0.5, heading_deg=90.0)
    thrust = thrust_to_weight * mass0 * 9.5  # weight at altitude
    steer = VelocityRequired(target_radius=TARGET_RADIUS, thrust=thrust, isp=isp)
    base = Models(earth=EARTH, gravity=GRAVITY, guidance=steer, propulsion=RocketEngine(jnp.asarray(thrust), jnp.asarray(isp)),
                  mass=RigidMass(jnp.eye(3) * 1e4, jnp.asarray(6e3)), rotational=ThreeDOFAttitude())
    sol1 = fs.simulate(base, y0, 1000.0, stop=criterion("guidance.t_go", freeze, "falling", scale=10.0))
    t1 = sol1.t_final
    frozen = steer(navigation(sol1.y_final, t1)).q_eci_body
    terminal = TerminalVelocityRequired(q_eci_ref=frozen, target_radius=TARGET_RADIUS, thrust=thrust, isp=isp)
    sol2 = fs.simulate(eqx.tree_at(lambda m: m.guidance, base, terminal), sol1.y_final, 1000.0, t0=t1,
                       stop=criterion("guidance.v_go_axial", 0.0, "falling", scale=10.0))
    el = orbital_elements(sol2.y_final.r, sol2.y_final.v, GRAVITY.mu())
    return dict(status=(int(sol1.status), int(sol2.status)), t=float(sol2.t_final), t_freeze=float(t1),
                mass=float(sol2.y_final.m), periapsis=float(el["periapsis_radius"]) - TARGET_RADIUS,
                apoapsis=float(el["apoapsis_radius"]) - TARGET_RADIUS)


@pytest.mark.parametrize("thrust_to_weight, apoapsis_bound", [(0.5, 1.5e3), (0.7, 3.5e3), (1.0, 8.0e3)])
def test_velocity_required_injection(thrust_to_weight, apoapsis_bound):
    """The terminal-safe law with its frozen terminal phase injects without any offset. Measured (J2, 2 s
    freeze): periapsides 68, 91, 106 m below the circle, apoapsides 0.48, 1.17, 2.59 km above it at
    thrust-to-weight 0.5, 0.7, 1.0 (bounds 3x): from 20 km below the target a short burn still has radial
    acceleration to follow when the steering freezes; the bundled deck's stage 3
    injects within 0.12 km (tests/test_guided_ascent.py)."""
    res = _inject(thrust_to_weight)
    print(thrust_to_weight, res)
    assert res["status"] == (1, 1)  # the freeze, then the cut-off: neither t1 nor a failure
    assert res["mass"] > 6e3 + 100.0  # propellant left
    assert 1.0 < res["t"] - res["t_freeze"] < 3.0  # the frozen phase lasts about the frozen t_go
    assert abs(res["periapsis"]) < 0.35e3
    assert abs(res["apoapsis"]) < apoapsis_bound


def test_velocity_required_direction_is_continuous():
    """The thrust direction is a continuous function of the state where the horizontal shortfall changes sign
    (the seed law flipped the horizontal thrust by 180 deg there) and the time to go is the rocket equation's
    burn time for the whole |v_go|, by hand."""
    r_t = TARGET_RADIUS
    mu = float(PointMassGravity().mu())
    v_circ = np.sqrt(mu / r_t)
    y = initial_state(EARTH, latitude_deg=0.0, longitude_deg=0.0, altitude_m=185e3, mass_kg=1e4,
                      velocity_ned=jnp.zeros(3))
    law = VelocityRequired(target_radius=r_t, thrust=1e5, isp=300.0)

    def command(dv_t, v_r=3.0):
        yy = eqx.tree_at(lambda s: s.v, y, jnp.array([v_r, v_circ + dv_t, 0.0]))
        return law(navigation(yy, 0.0, gravity=PointMassGravity()))

    below, above = command(-1e-3), command(1e-3)
    angle = np.arccos(np.clip(np.dot(body_axes(below)[0], body_axes(above)[0]), -1, 1))
    assert angle < 1e-4  # a flip would be ~pi
    # rocket equation by hand: |v_go| = sqrt(0.5^2 + 3^2) m/s, m = 1e4 kg, F = 1e5 N, Isp = 300 s
    cmd = command(-0.5)
    dv = np.hypot(0.5, 3.0)
    ve = 300.0 * 9.80665
    t_hand = 1e4 * ve / 1e5 * (1.0 - np.exp(-dv / ve))
    np.testing.assert_allclose(float(cmd.v_go_magnitude), dv, rtol=1e-9)
    np.testing.assert_allclose(float(cmd.t_go), t_hand, rtol=1e-9)


# --- registry: vmap and gradients --------------------------------------------------------------

Q_REF = launch_frame(EARTH, LAT, LON, 0.0)
ASCENT_NAV = make_nav(t=T0 + 12.0, altitude=3e3, speed=300.0, gamma_deg=80.0, heading_deg=95.0)
ORBIT_NAV = make_nav(t=T0, altitude=160e3, speed=6500.0, gamma_deg=0.5, heading_deg=90.0, mass=18e3)

REGISTRY = {
    "ConstantAttitude": (ConstantAttitude(q_eci_ref=Q_REF, roll=0.2, pitch=1.3, yaw=1.6, throttle=0.9), ASCENT_NAV),
    "VerticalRise": (VerticalRise(azimuth=1.6, roll=0.3, throttle=0.9), ASCENT_NAV),
    "PitchOver": (  # 4 s after t_ref: inside the closing corner of the kick
        PitchOver(azimuth=1.6, pitch_rate=0.02, kick_angle=0.07, t_ref=T0 + 8.0, blend_time=2.0, throttle=0.9),
        ASCENT_NAV,
    ),
    "ZeroLift": (ZeroLift(throttle=0.9), ASCENT_NAV),
    "LinearTangent": (LinearTangent(q_eci_ref=Q_REF, a=2.0, b=-0.03, yaw=1.6, t_ref=T0, throttle=0.9), ASCENT_NAV),
    "PitchProgram": (PitchProgram(q_eci_ref=Q_REF, pitch=Table1D([0.0, 10.0, 30.0], [1.5, 1.2, 0.4]), yaw=1.6,
                                  t_ref=T0, throttle=0.9), ASCENT_NAV),
    "VelocityRequired": (VelocityRequired(target_radius=TARGET_RADIUS, thrust=1.4e5, isp=320.0, throttle=0.9),
                         ORBIT_NAV),
    "TerminalVelocityRequired": (TerminalVelocityRequired(q_eci_ref=Q_REF, target_radius=TARGET_RADIUS, thrust=1.4e5,
                                                          isp=320.0, throttle=0.9), ORBIT_NAV),
    "TerminalAscentGuidance": (TerminalAscentGuidance(q_eci_ref=Q_REF, target_radius=TARGET_RADIUS, target_speed=7850.0,
                                                      thrust=1.4e5, isp=320.0, target_flight_path_angle=0.005,
                                                      steer_plane=0.7, target_inclination=0.6, target_raan=0.3,
                                                      throttle=0.9), ORBIT_NAV),
}
W = jnp.asarray(np.random.default_rng(0).normal(size=(3, 3)))


def scalar(model, nav):
    """A scalar of every command output: the attitude (all of C_eci_body), throttle, |v_go|, t_go, v_go_axial."""
    cmd = model(nav)
    return (jnp.sum(W * dcm_from_quat(cmd.q_eci_body)) + 0.3 * cmd.throttle + 1e-3 * cmd.v_go_magnitude
            + 1e-2 * cmd.t_go + 1e-3 * cmd.v_go_axial)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_vmap_equals_loop(name):
    model, nav = REGISTRY[name]
    params, static = eqx.partition(model, eqx.is_inexact_array)
    flat, unravel = jax.flatten_util.ravel_pytree(params)
    scales = 1.0 + 0.01 * np.random.default_rng(1).uniform(-1, 1, size=(4, flat.size))
    models = [eqx.combine(unravel(flat * s), static) for s in scales]
    batched = jax.tree.map(lambda *xs: jnp.stack(xs), *models)
    got = eqx.filter_jit(eqx.filter_vmap(lambda m: m(nav)))(batched)
    call = eqx.filter_jit(lambda m: m(nav))
    for i, m in enumerate(models):
        expect = call(m)
        jax.tree.map(lambda g, e: np.testing.assert_allclose(g[i], e, rtol=1e-13, atol=1e-13), got, expect)
        assert np.all(np.isfinite(expect.q_eci_body))
    np.testing.assert_allclose(np.linalg.norm(call(model).q_eci_body), 1.0, rtol=1e-12)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_gradients_match_finite_differences(name):
    model, nav = REGISTRY[name]
    params, static = eqx.partition(model, eqx.is_inexact_array)
    flat, unravel = jax.flatten_util.ravel_pytree(params)
    f = jax.jit(lambda p: scalar(eqx.combine(unravel(p), static), nav))
    grad = np.asarray(jax.jit(jax.grad(f))(flat))
    x = np.asarray(flat)
    size = np.maximum(np.abs(x), 0.1)  # a parameter's scale
    step = 1e-4 * size

    def central(i, h):
        return (f(flat.at[i].add(h)) - f(flat.at[i].add(-h))) / (2 * h)

    # central differences, Richardson-extrapolated (error O(h^4))
    fd = np.array([(4 * central(i, 0.5 * step[i]) - central(i, step[i])) / 3 for i in range(x.size)])
    assert np.all(np.isfinite(grad))
    assert np.any(grad != 0.0)
    # sensitivities to a relative change of each parameter, to 1e-6 relative
    np.testing.assert_allclose(grad * size, fd * size, rtol=1e-6, atol=1e-9)
