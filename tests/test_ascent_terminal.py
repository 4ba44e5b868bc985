"""UPFG's terminal phase (:class:`flightsim_jax.gnc.peg.TerminalAscentGuidance`): an upper stage flown by
:class:`~flightsim_jax.gnc.peg.AscentGuidance` until ``t_go`` falls through the freeze threshold, then with the
thrust direction frozen along the velocity to be gained at that instant (a deck's ``q_eci_ref = "event_v_go"``)
until ``v_go_axial`` falls through zero. The target is not a circle (200 km, 60 m/s above circular speed,
climbing at 0.3 deg) in a plane turned 0.4 deg from the ignition plane; the starts are mid-burn states and an
ignition at thrust-to-weight 0.8, which must loft.

Vacuum, point-mass gravity, non-rotating Earth: the insertion error is then the guidance's alone. Its error model:
thrust along the frozen axis gains no velocity across it, and at the freeze ``v_go`` lies along the axis, so the
velocity to be gained at the cut-off is what changed ``v_go`` across the axis over the ``t_f`` frozen seconds:
gravity less the turn of ``v_req`` with the position, ``|g - V^2 cos^2(gamma) / r|`` (0.143 m/s^2 at this target),
radial, so nearly across the near-horizontal axis."""

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import flightsim_jax as fs  # noqa: E402
from flightsim_jax._math.quaternion import rotate  # noqa: E402
from flightsim_jax.dynamics.kinematics import ThreeDOFAttitude  # noqa: E402
from flightsim_jax.dynamics.vector_field import evaluate  # noqa: E402
from flightsim_jax.environment.earth import EllipsoidalEarth  # noqa: E402
from flightsim_jax.executive.trajectory import velocity_frame  # noqa: E402
from flightsim_jax.environment.gravity import PointMassGravity  # noqa: E402
from flightsim_jax.gnc.peg import AscentGuidance, TerminalAscentGuidance  # noqa: E402
from flightsim_jax.executive.criteria import criterion  # noqa: E402
from flightsim_jax.vehicle.mass import RigidMass  # noqa: E402
from flightsim_jax.vehicle.propulsion import RocketEngine  # noqa: E402

MU = 3.986004418e14
R_T = 6378137.0 + 200e3
V_T = float(np.sqrt(MU / R_T)) + 60.0
GAMMA_T = np.deg2rad(0.3)
THRUST, ISP, BURNOUT = 445.0e3, 316.0, 12e3
FREEZE = 2.0  # t_go at which the steering freezes [s]
PLANE_TURN = np.deg2rad(0.4)

STARTS = [(140e3, 4700.0, 7.0, 60e3), (100e3, 3500.0, 20.0, 55e3), (160e3, 6500.0, 2.0, 35e3),
          (120e3, 5000.0, 10.0, None)]
"""(altitude [m], inertial speed [m/s], flight-path angle [deg], mass [kg]) at 28 deg N: three mid-burn states and
an ignition whose mass (None) makes the thrust-to-weight 0.8 there."""


def _start(alt, speed, gamma_deg, mass):
    lat = np.deg2rad(28.0)
    up = np.array([np.cos(lat), 0.0, np.sin(lat)])
    east = np.array([0.0, 1.0, 0.0])
    if mass is None:
        mass = THRUST / (0.8 * MU / (6378137.0 + alt) ** 2)
    g = np.deg2rad(gamma_deg)
    return (6378137.0 + alt) * up, speed * (np.sin(g) * up + np.cos(g) * east), mass


def _target_plane(r, v):
    """The ignition plane's normal turned by PLANE_TURN about the radius: (normal, inclination, RAAN)."""
    h, u = np.cross(r, v), r / np.linalg.norm(r)
    h /= np.linalg.norm(h)
    h_t = h * np.cos(PLANE_TURN) + np.cross(u, h) * np.sin(PLANE_TURN)
    return h_t, np.arccos(h_t[2]), np.arctan2(h_t[0], -h_t[1])


def _models(inclination, raan):
    earth = EllipsoidalEarth(omega=jnp.asarray(0.0))
    upfg = AscentGuidance(target_radius=R_T, target_speed=V_T, target_flight_path_angle=GAMMA_T, steer_plane=1.0,
                          target_inclination=inclination, target_raan=raan, thrust=jnp.array([THRUST]),
                          isp=jnp.array([ISP]), ignition_mass=jnp.array([60e3]), burnout_mass=jnp.array([BURNOUT]))
    return fs.Models(earth=earth, gravity=PointMassGravity(jnp.asarray(MU)), guidance=upfg,
                     propulsion=RocketEngine(jnp.asarray(THRUST), jnp.asarray(ISP)),
                     mass=RigidMass(jnp.eye(3) * 1e4, jnp.asarray(BURNOUT)), rotational=ThreeDOFAttitude())


def _terminal(models, q_freeze):
    g = models.guidance
    return eqx.tree_at(lambda m: m.guidance, models, TerminalAscentGuidance(
        q_eci_ref=q_freeze, target_radius=g.target_radius, target_speed=g.target_speed, thrust=g.thrust[0],
        isp=g.isp[0], target_flight_path_angle=g.target_flight_path_angle, steer_plane=g.steer_plane,
        target_inclination=g.target_inclination, target_raan=g.target_raan))


GRID = 33  # output samples over the terminal phase


@pytest.fixture(scope="module")
def flights():
    """Each start flown to the freeze and on to the cut-off, one vmapped call: the insertion state, the attitude
    just before and after the freeze, the steering's largest turn rate over the UPFG phase (from an output grid),
    ``v_go`` across the frozen axis at the freeze and all of it at the cut-off, and ``v_go_axial`` on a grid over
    the terminal phase and at the cut-off."""
    starts = [_start(*s) for s in STARTS]
    planes = [_target_plane(r, v) for r, v, _ in starts]
    r0, v0, m0 = (jnp.asarray(np.array(x)) for x in zip(*starts))
    incl, raan = jnp.asarray([p[1] for p in planes]), jnp.asarray([p[2] for p in planes])
    unit_x = jnp.array([1.0, 0.0, 0.0])

    def fly(r, v, m, inclination, raan):
        models = _models(inclination, raan)
        y0 = fs.State(r, v, jnp.array([1.0, 0.0, 0.0, 0.0]), jnp.zeros(3), m)
        burn = fs.simulate(models, y0, 1500.0, outputs=(),
                           stop=criterion("guidance.t_go", FREEZE, "falling", scale=10.0))
        t_f, y_f = burn.t_final, burn.y_final
        q_upfg = evaluate(t_f, y_f, models)[1].guidance.q_eci_body
        v_go_f = evaluate(t_f, y_f, _terminal(models, q_upfg))[1].guidance.v_go  # the attitude does not enter v_go
        q_freeze = velocity_frame(y_f.r, v_go_f)  # a deck's q_eci_ref = "event_v_go"
        terminal = _terminal(models, q_freeze)
        coast = fs.simulate(terminal, y_f, t_f + 60.0, t0=t_f, outputs=("guidance.v_go_axial",),
                            stop=criterion("guidance.v_go_axial", 0.0, "falling", scale=10.0))
        t_c = coast.t_final
        grid = t_f + (t_c - t_f) * jnp.linspace(0.0, 1.0, GRID)
        axial = fs.simulate(terminal, y_f, t_c, t0=t_f, ts=grid, outputs=("guidance.v_go_axial",))
        at_cut = evaluate(t_c, coast.y_final, terminal)[1].guidance
        return dict(status=(burn.status, coast.status), r=coast.y_final.r, v=coast.y_final.v, m=coast.y_final.m,
                    r_freeze=y_f.r, v_freeze=y_f.v, axis=rotate(q_freeze, unit_x), axial_cut=at_cut.v_go_axial,
                    law_v_go=v_go_f, upfg_axis=rotate(q_upfg, unit_x),
                    t_freeze=t_f, t_cut=t_c,
                    v_go_axial=axial.outputs["guidance.v_go_axial"])

    out = jax.jit(jax.vmap(fly))(r0, v0, m0, incl, raan)
    out = jax.tree.map(np.asarray, out)
    out["normal"] = np.array([p[0] for p in planes])
    v_go = _v_go(out["r_freeze"], out["v_freeze"], out["normal"])
    out["across"] = np.linalg.norm(np.cross(v_go, out["axis"]), axis=1)
    out["along"] = np.sum(v_go * out["axis"], axis=1)
    out["v_go_cut"] = _v_go(out["r"], out["v"], out["normal"])
    return out


def _drift_rate(r, v, normal):
    """``d v_go / dt`` less the thrust [m/s^2] at states ``r``, ``v`` (rows): the turn of ``v_req`` as the position
    moves (``d i_r / dt = (v_t / r) i_t``, ``d i_t / dt = -(v_t / r) i_r``, and ``d(1/r)/dt``) less gravity."""
    i_r = r - np.sum(r * normal, axis=1, keepdims=True) * normal
    i_r /= np.linalg.norm(i_r, axis=1, keepdims=True)
    i_t = np.cross(normal, i_r)
    rn = np.linalg.norm(r, axis=1, keepdims=True)
    v_r, v_t = np.sum(v * i_r, axis=1, keepdims=True), np.sum(v * i_t, axis=1, keepdims=True)
    h_t = R_T * V_T * np.cos(GAMMA_T)
    turn = (V_T * np.sin(GAMMA_T) * v_t / rn - h_t * v_r / rn**2) * i_t - h_t * v_t / rn**2 * i_r
    return turn + MU * r / rn**3


def _v_go(r, v, normal):
    """The velocity to be gained [m/s] onto the target orbit at positions ``r`` (rows), computed here from the
    target (not by the law under test): the target's radial rate and angular momentum in the target plane."""
    i_r = r - np.sum(r * normal, axis=1, keepdims=True) * normal
    i_r /= np.linalg.norm(i_r, axis=1, keepdims=True)
    i_t = np.cross(normal, i_r)
    rn = np.linalg.norm(r, axis=1, keepdims=True)
    return V_T * np.sin(GAMMA_T) * i_r + R_T * V_T * np.cos(GAMMA_T) / rn * i_t - v


def test_cut_off_lands_on_the_target(flights):
    """From every start (mid-burn, and an ignition at thrust-to-weight 0.8) the cut-off puts the stage on the
    target: radius, speed, flight-path angle and plane.

    Error model (module docstring): ``|v_go(cut)| = |integral over the frozen t_f of the across-axis part of d v_go /
    dt less the thrust|`` (``_drift_rate``), by the trapezoid rule from the freeze and cut-off states: 0.146-0.237
    m/s, matched to 0.02-0.13 % (the rule's error over 2 s of a slowly turning rate); bound 0.5 %. The insertion
    errors follow from it: speed, flight-path angle (times V) and plane (times V) each within ``|v_go(cut)|`` (plus
    ``V cos(gamma) dr / r`` = 2e-4 m/s), the radius within ``t_f |v_go(cut)|`` (the velocity error over the whole
    frozen phase). Measured worst: 0.23 m, 0.13 m/s, 0.0017 deg of flight-path angle, 1.7e-4 deg of plane. Broken
    on purpose, v_req without its radial rate or the terminal law in the current plane, this fails."""
    assert np.all(flights["status"][0] == 1) and np.all(flights["status"][1] == 1)  # both phases ended on the criterion
    r, v = flights["r"], flights["v"]
    rn, vn = np.linalg.norm(r, axis=1), np.linalg.norm(v, axis=1)
    gamma = np.arcsin(np.sum(r * v, axis=1) / (rn * vn))
    h = np.cross(r, v)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    plane = np.arccos(np.clip(np.sum(h * flights["normal"], axis=1), -1, 1))
    t_f = flights["t_cut"] - flights["t_freeze"]
    residual = np.linalg.norm(flights["v_go_cut"], axis=1)
    axis = flights["axis"]
    mean_rate = 0.5 * (_drift_rate(flights["r_freeze"], flights["v_freeze"], flights["normal"])
                       + _drift_rate(r, v, flights["normal"]))
    drift = t_f * np.linalg.norm(mean_rate - np.sum(mean_rate * axis, axis=1, keepdims=True) * axis, axis=1)
    print("radius", rn - R_T, "speed", vn - V_T, "gamma [deg]", np.rad2deg(gamma - GAMMA_T), "plane [deg]",
          np.rad2deg(plane), "mass at cut-off", flights["m"], "frozen for", t_f, "v_go across the axis at the freeze",
          flights["across"], "|v_go| at the cut-off", residual, "drift", drift)
    assert np.all(flights["m"] > BURNOUT)  # cut off by guidance, not burnout
    # the law's v_go is the target's (here computed independently) to rounding: ulp(7.8 km/s) = 9e-13 m/s
    independent = _v_go(flights["r_freeze"], flights["v_freeze"], flights["normal"])
    assert np.max(np.abs(flights["law_v_go"] - independent)) < 1e-10
    assert np.all(flights["across"] < 1e-9)  # the frozen axis is v_go's direction
    assert np.all(np.abs(residual - drift) <= 5e-3 * drift)
    floor = 2e-4  # V cos(gamma) |dr| / r at |dr| = 0.2 m [m/s]
    assert np.all(np.abs(vn - V_T) <= residual + floor)
    assert np.all(np.abs(gamma - GAMMA_T) * V_T <= residual + floor)
    assert np.all(plane * V_T <= residual + floor)
    assert np.all(np.abs(rn - R_T) <= t_f * residual)


def test_cut_off_criterion_crosses_zero_once(flights):
    """Over the terminal phase ``v_go_axial`` falls monotonically (at about the thrust acceleration) from a positive
    value at the freeze to zero at the cut-off: one crossing, no earlier touch. At the cut-off it is zero to the
    event's bisection (1e-12 s at <= 30 m/s^2) and the rounding of ``v_req - v`` (ulp(7.8 km/s) = 9e-13 m/s, a few
    operations): ~4e-11 m/s, bound 2e-10 (measured 1.7e-11)."""
    axial = flights["v_go_axial"]
    print("v_go_axial at the freeze", axial[:, 0], "largest step", np.max(np.diff(axial, axis=1)))
    assert np.all(axial[:, 0] > 10.0)
    assert np.all(np.diff(axial, axis=1) < 0.0)
    print("v_go_axial at the cut-off", flights["axial_cut"])
    assert np.all(np.abs(flights["axial_cut"]) < 2e-10)


def test_the_freeze_step_is_the_last_steering_angle_of_upfg(flights):
    """The one step of the thrust direction is at the freeze: from UPFG's command ``u(0)`` to ``v_go``'s direction,
    the angle the linear-tangent steering would still have turned through over the remaining burn, small because
    UPFG has not swung away from ``v_go`` before the freeze (measured at most 0.81 deg; the failure this guards
    against left the steering more than 90 deg away). Bound 1.5 deg."""
    step = np.rad2deg(np.arccos(np.clip(np.sum(flights["upfg_axis"] * flights["axis"], axis=1), -1.0, 1.0)))
    print("freeze step [deg]", step)
    assert np.all(step < 1.5)


@pytest.mark.parametrize("threshold", [0.0, -2.0])
def test_a_terminal_threshold_that_is_not_positive_is_refused(threshold, nothing_compiles):
    """The freeze event's criterion on ``guidance.t_go`` falling through a threshold <= 0 s could never fire (t_go
    reaches 0 at the cut-off): refused naming the criterion's target, before any compile."""
    import dataclasses
    from importlib import resources

    from flightsim_jax._checks import InputError
    from flightsim_jax.mission.build import build_mission
    from flightsim_jax.mission.deck import load_deck

    spec = load_deck(resources.files("flightsim_jax") / "missions/four_stage.toml")
    events = list(spec.events)
    k = next(i for i, e in enumerate(events) if e.name == "F5")
    criteria = [dataclasses.replace(events[k].criteria[0], target=threshold)]
    events[k] = dataclasses.replace(events[k], criteria=tuple(criteria))
    with pytest.raises(InputError, match=rf"^events\[{k}\] \(F5\)\.criteria\[0\]\.target: a terminal threshold on "
                                         r"guidance\.t_go must be positive"):
        build_mission(dataclasses.replace(spec, events=tuple(events)))
