"""The iterative explicit ascent guidance (PEG/UPFG, :mod:`flightsim_jax.gnc.peg`) against references: the
rocket-equation stage partition and thrust integrals by hand and by quadrature, the linear-tangent law's
closed form (vacuum, flat Earth, uniform gravity, constant thrust), and convergence of the t_go iteration
from a cold start mid-burn."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy.integrate import quad, solve_ivp  # noqa: E402
from scipy.optimize import fsolve  # noqa: E402

from flightsim_jax.gnc.peg import stage_burns, thrust_integrals, upfg  # noqa: E402

G0 = 9.80665

# the deck's stages 2 and 3 (what the flight software assumes)
THRUST = jnp.array([2.34e6, 445.0e3])
ISP = jnp.array([302.0, 316.0])
M_IGN = jnp.array([168500.0, 51500.0])
M_BO = jnp.array([58500.0, 16500.0])
R_T = 6378137.0 + 185e3
MU = 3.986004418e14
V_T = np.sqrt(MU / R_T)


def test_stage_partition_by_hand():
    """5 km/s from 100 t: stage 0 burns out (60 t of propellant at 1 MN, Isp 300 s), stage 1 gains the rest."""
    thrust, isp = jnp.array([1.0e6, 2.0e5]), jnp.array([300.0, 350.0])
    m_ign, m_bo = jnp.array([0.0, 30e3]), jnp.array([40e3, 10e3])
    t, _, _, gained = stage_burns(jnp.asarray(5000.0), jnp.asarray(100e3), 0, thrust, isp, m_ign, m_bo)
    ve0, ve1 = 300.0 * G0, 350.0 * G0
    dv0 = ve0 * np.log(100.0 / 40.0)
    t0 = 60e3 / (1.0e6 / ve0)  # propellant / mass flow
    t1 = 30e3 * ve1 / 2.0e5 * (1.0 - np.exp(-(5000.0 - dv0) / ve1))
    np.testing.assert_allclose(np.asarray(t), [t0, t1], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(gained), [dv0, 5000.0 - dv0], rtol=1e-12)
    # on the second stage already: the first contributes nothing, the second starts at the navigated mass
    t, _, _, _ = stage_burns(jnp.asarray(1000.0), jnp.asarray(25e3), 1, thrust, isp, m_ign, m_bo)
    np.testing.assert_allclose(np.asarray(t), [0.0, 25e3 * ve1 / 2.0e5 * (1.0 - np.exp(-1000.0 / ve1))], rtol=1e-12)


def test_thrust_integrals_against_quadrature():
    """L, J, M2 = ∫a, ∫a s, ∫a s² over the two-stage acceleration profile a(s) = v_e/(tau - s'), by quadrature."""
    mass = jnp.asarray(120e3)
    t, ve, tau, gained = stage_burns(jnp.asarray(6000.0), mass, 0, THRUST, ISP, M_IGN, M_BO)
    t_go, big_l, big_j, m2 = thrust_integrals(t, ve, tau, gained)
    t, ve, tau = np.asarray(t), np.asarray(ve), np.asarray(tau)
    pieces = [(0.0, t[0], ve[0], tau[0]), (t[0], t[0] + t[1], ve[1], tau[1])]

    def moment(k):
        return sum(quad(lambda s: e / (ta - (s - lo)) * s**k, lo, hi, epsabs=0, epsrel=1e-13)[0]
                   for lo, hi, e, ta in pieces)

    np.testing.assert_allclose(float(t_go), t.sum(), rtol=1e-14)
    np.testing.assert_allclose([float(big_l), float(big_j), float(m2)], [moment(0), moment(1), moment(2)],
                               rtol=1e-10)
    np.testing.assert_allclose(float(big_l), 6000.0, rtol=1e-12)


# --- the linear-tangent closed form ---------------------------------------------------------------------

R_FLAT = 1.0e12  # [m]: an Earth this large is flat over the burn (curvature ~1e-7 rad, v^2/R ~ 1e-6 g)
G_FLAT = 9.0  # [m/s^2]
ACCEL = 12.0  # thrust acceleration [m/s^2] at ignition
ISP_FLAT = 1.0e6  # [s]: the mass hardly changes (a varies by 4e-4 over the burn), both sides use the same a(t)
H_T, V_X_T = 30e3, 3000.0  # target altitude [m] and horizontal speed [m/s], zero vertical speed
X0 = dict(vx=800.0, vy=150.0)


def _flat_accel(t):
    ve = ISP_FLAT * G0
    return ve / (ve / ACCEL - t)


def _flat_flight(p0, c, t1):
    """Altitude, vertical and horizontal speed under tan(pitch) = p0 - c t, uniform gravity, a(t)."""

    def rhs(t, s):
        th = np.arctan(p0 - c * t)
        a = _flat_accel(t)
        return [s[1], a * np.sin(th) - G_FLAT, a * np.cos(th)]

    sol = solve_ivp(rhs, (0.0, t1), [0.0, X0["vy"], X0["vx"]], rtol=1e-12, atol=1e-10, dense_output=True)
    return sol


@pytest.fixture(scope="module")
def linear_tangent_reference():
    """The minimum-time ascent to (altitude, zero vertical speed, horizontal speed), downrange free: the optimal
    steering is linear tangent, tan(pitch) = p0 - c t (Bryson & Ho §2.7); p0, c, t_f from the 3 conditions."""

    def residual(x):
        p0, c, tf = x
        y, vy, vx = _flat_flight(p0, c, tf).y[:, -1]
        return [(y - H_T) / 1e3, vy / 10.0, (vx - V_X_T) / 10.0]

    p0, c, tf = fsolve(residual, [0.5, 0.005, 200.0], xtol=1e-13)
    assert np.max(np.abs(residual([p0, c, tf]))) < 1e-8
    return p0, c, tf, _flat_flight(p0, c, tf)


def _flat_state(sol, t):
    """ECI state on the flat reference at time t: x_eci up, y_eci downrange (x along the track)."""
    y, vy, vx = sol.sol(t)
    downrange = quad(lambda s: sol.sol(s)[2], 0.0, t, epsrel=1e-13)[0] if t > 0 else 0.0
    r = jnp.array([R_FLAT + y, downrange, 0.0])
    v = jnp.array([vy, vx, 0.0])
    return r, v


def _flat_guidance(r, v, t, passes=30):
    ve = ISP_FLAT * G0
    m0 = 1000.0
    mass = m0 * np.exp(-quad(_flat_accel, 0.0, t)[0] / ve) if t > 0 else m0
    return upfg(r, v, G_FLAT * R_FLAT**2, jnp.asarray(mass), 0, jnp.array([ACCEL * m0]), jnp.array([ISP_FLAT]),
                jnp.array([m0]), jnp.array([1.0]), jnp.asarray(R_FLAT + H_T), jnp.asarray(V_X_T), jnp.asarray(0.0),
                passes)


def test_linear_tangent_closed_form(linear_tangent_reference):
    """At five instants along the optimal (linear-tangent) ascent, the guidance commands the optimal pitch
    and the remaining burn time: its commanded tan(pitch) lies on the closed-form line p0 - c t.
    Measured: pitch within 2.0e-3 rad at ignition (UPFG's steering is linear-tangent to first order in the
    turn, which here spans 13 deg from a 51 deg start), shrinking to 7e-5 rad at 90 % of the burn; t_go within
    0.11 s of the optimum's 258 s."""
    p0, c, tf, sol = linear_tangent_reference
    errors_pitch, errors_tgo = [], []
    for frac in (0.0, 0.25, 0.5, 0.75, 0.9):
        t = frac * tf
        r, v = _flat_state(sol, t)
        out = _flat_guidance(r, v, t)
        d = np.asarray(out["direction"])
        pitch = np.arctan2(d[0], d[1])
        errors_pitch.append(pitch - np.arctan(p0 - c * t))
        errors_tgo.append(float(out["t_go"]) - (tf - t))
        assert abs(d[2]) < 1e-12  # in the plane
    print("pitch errors [rad]", errors_pitch, "t_go errors [s]", errors_tgo, "pitch span [deg]",
          np.rad2deg(np.arctan(p0) - np.arctan(p0 - c * tf)))
    assert np.max(np.abs(errors_pitch)) < 6e-3
    assert abs(errors_pitch[-1]) < 2.5e-4
    assert np.max(np.abs(errors_tgo)) < 0.33


MID_BURN = [(40e3, 1900.0, 27.0, 168e3), (90e3, 3200.0, 14.0, 120e3), (140e3, 4700.0, 7.0, 60e3)]
"""(altitude [m], inertial speed [m/s], flight-path angle [deg], mass [kg]) on stage 2: ignition, mid-burn, late."""


@pytest.mark.parametrize("state", MID_BURN)
def test_iteration_converges_in_three_passes_from_cold_start(state):
    """On stage 2 (the deck's stages 2 and 3 ahead), every evaluation starts cold: after 3 passes t_go is
    within 1.5e-3 of the fixed point (measured at most 5.6e-4) and the direction within 6e-4 rad (measured
    2e-4); a single
    pass is further off (so the test can tell)."""
    alt, speed, gamma_deg, mass = state
    lat = np.deg2rad(28.0)
    up = np.array([np.cos(lat), 0.0, np.sin(lat)])
    east = np.array([0.0, 1.0, 0.0])
    r = jnp.asarray((6378137.0 + alt) * up)
    gamma = np.deg2rad(gamma_deg)
    v = jnp.asarray(speed * (np.sin(gamma) * up + np.cos(gamma) * east))
    args = (r, v, MU, jnp.asarray(mass), 0, THRUST, ISP, M_IGN, M_BO, jnp.asarray(R_T), jnp.asarray(V_T),
            jnp.asarray(0.0))
    ref = upfg(*args, 40)
    hist = np.asarray(ref["t_go_history"])
    fixed = hist[-1]
    assert abs(hist[-1] - hist[-2]) < 1e-6 * fixed  # 40 passes: at the fixed point
    three, one = upfg(*args, 3), upfg(*args, 1)
    err3 = abs(float(three["t_go"]) / fixed - 1)
    err1 = abs(float(one["t_go"]) / fixed - 1)
    ang3 = np.arccos(np.clip(np.dot(three["direction"], ref["direction"]), -1, 1))
    print(state, "fixed point", fixed, "s; after 3 passes: rel. dt_go", err3, "direction", ang3, "rad; 1 pass:", err1)
    assert err3 < 1.5e-3
    assert ang3 < 6e-4
    assert err1 > 2 * err3


def test_bad_stage_tables_refused_before_compile():
    """Stage tables of different lengths in the deck: an InputError naming the deck field that disagrees with the
    other stage arrays (with its event), before any compile."""
    import dataclasses
    from importlib import resources

    from flightsim_jax._checks import InputError
    from flightsim_jax.mission.build import build_mission
    from flightsim_jax.mission.deck import load_deck

    spec = load_deck(resources.files("flightsim_jax").joinpath("missions/four_stage.toml"))
    events = list(spec.events)
    e3 = events[2]
    guidance = e3.inputs["guidance"]
    bad = dataclasses.replace(guidance, params={**guidance.params, "isp": [302.0]})
    events[2] = dataclasses.replace(e3, inputs={**e3.inputs, "guidance": bad})
    with pytest.raises(InputError, match=r"^events\[2\] \(E3\)\.guidance\.isp: must have one entry per stage"):
        build_mission(dataclasses.replace(spec, events=tuple(events)))


def _plane_flights(delta_deg):
    """A single-stage vacuum burn to the 185 km circle (point-mass gravity, non-rotating Earth), starting 140 km
    up at 4.7 km/s and a 7 deg climb, with the target plane turned by ``delta_deg`` about the current radius
    (a heading change at the current position): flown once staying in the current plane (``steer_plane = 0``)
    and once steering into the target plane (``steer_plane = 1``), one vmapped call, to t_go = 5 s."""
    import equinox as eqx

    import flightsim_jax as fs
    from flightsim_jax.dynamics.kinematics import ThreeDOFAttitude
    from flightsim_jax.environment.earth import EllipsoidalEarth
    from flightsim_jax.environment.gravity import PointMassGravity
    from flightsim_jax.gnc.peg import AscentGuidance
    from flightsim_jax.executive.criteria import criterion
    from flightsim_jax.vehicle.mass import RigidMass
    from flightsim_jax.vehicle.propulsion import RocketEngine

    earth = EllipsoidalEarth(omega=jnp.asarray(0.0))
    y0 = fs.initial_state(earth, latitude_deg=28.0, longitude_deg=0.0, altitude_m=140e3, mass_kg=60e3, speed=4700.0,
                          flight_path_angle_deg=7.0, heading_deg=90.0)
    r, v = np.asarray(y0.r), np.asarray(y0.v)
    h, u = np.cross(r, v), r / np.linalg.norm(r)
    h /= np.linalg.norm(h)
    d = np.deg2rad(delta_deg)  # Rodrigues: h turned about the radius
    h_t = h * np.cos(d) + np.cross(u, h) * np.sin(d) + u * np.dot(u, h) * (1 - np.cos(d))
    inclination, raan = np.arccos(h_t[2]), np.arctan2(h_t[0], -h_t[1])
    thrust, isp = 445.0e3, 316.0
    guide = AscentGuidance(target_radius=R_T, target_speed=V_T, thrust=jnp.array([thrust]), isp=jnp.array([isp]),
                           ignition_mass=jnp.array([60e3]), burnout_mass=jnp.array([15e3]),
                           target_inclination=inclination, target_raan=raan)
    models = fs.Models(earth=earth, gravity=PointMassGravity(jnp.asarray(MU)), guidance=guide,
                       propulsion=RocketEngine(jnp.asarray(thrust), jnp.asarray(isp)),
                       mass=RigidMass(jnp.eye(3) * 1e4, jnp.asarray(15e3)), rotational=ThreeDOFAttitude())

    def fly(steer_plane):
        m = eqx.tree_at(lambda m: m.guidance.steer_plane, models, steer_plane)
        sol = fs.simulate(m, y0, 1000.0, outputs=(), stop=criterion("guidance.t_go", 5.0, "falling", scale=10.0))
        return sol.y_final.r, sol.y_final.v, sol.status

    r1, v1, status = jax.vmap(fly)(jnp.array([0.0, 1.0]))
    normals = np.cross(np.asarray(r1), np.asarray(v1))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    plane_error = np.rad2deg(np.arccos(np.clip(normals @ h_t, -1.0, 1.0)))
    radius_error = np.linalg.norm(np.asarray(r1), axis=1) - R_T
    return np.asarray(status), plane_error, radius_error


def test_plane_steering_into_a_target_plane():
    """Orbit-plane control: with the target plane turned 0.5 deg, ``steer_plane = 0`` keeps the current plane
    (the plane error stays 0.5 deg: the test's control), ``steer_plane = 1`` steers into the target plane by
    t_go = 5 s (measured there, before the last 5 s of thrust: 0.500 and 0.0193 deg; both radii 9.4 m from
    the target). Breaking the plane input (steering in the current plane whatever ``steer_plane``) leaves 0.5 deg."""
    status, plane_error, radius_error = _plane_flights(0.5)
    assert np.all(status == 1)  # stopped on the t_go criterion
    assert abs(plane_error[0] - 0.5) < 1e-6
    assert plane_error[1] < 0.06
    assert np.all(np.abs(radius_error) < 30.0)
