"""The bundled 6DOF ascent ``four_stage_6dof.toml`` (issue 10, part 5): the four-stage vehicle flown to the parking orbit
by the rigid-body equations, gimballed engines, the 50 Hz TVC autopilot and strapdown navigation, through a design
wind.

One compiled flight is shared by every test (``flown``), and ``four_stage.toml``'s (the 3DOF reference, compiled once
for this file and ``test_mission.py``, which run in one worker). No vmap
or gradient of the whole mission here: the models' vmap and gradients are in the registry test (``test_models.py``),
the sampled executive's under vmap in ``test_sampled.py``.
"""

import csv
import dataclasses
from importlib import resources

import jax
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.gnc import pd_gains_for
from flightsim_jax.io.report import attitude_error_angle, event_rows, format_event_table, write_all, write_event_log
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.vehicle import G0

MISSIONS = resources.files("flightsim_jax") / "missions"
EVENTS = ("E1", "E2", "E3", "E4", "F5", "E5")
POSITION_LIMIT, RATE_LIMIT = 0.17, 0.085  # J246's actuator limits, the autopilot's defaults [rad], [rad/s]


@pytest.fixture(scope="module")
def spec():
    return load_deck(MISSIONS / "four_stage_6dof.toml")


@pytest.fixture(scope="module")
def program(spec):
    return build_mission(spec)


@pytest.fixture(scope="module")
def flown(program):
    return jax.device_get(run_mission(program))


@pytest.fixture(scope="module")
def three_dof():
    """``four_stage.toml`` flown (the 3DOF reference): its event rows. The whole deck as ``test_mission.py`` flies it,
    in the same worker process (``conftest.SAME_PROCESS``), so that its compiled flight is reused here."""
    program = build_mission(load_deck(MISSIONS / "four_stage.toml"))
    return {r["name"]: r for r in event_rows(program, jax.device_get(run_mission(program)))}


def _rows(program, flown):
    return {r["name"]: r for r in event_rows(program, flown)}


def _history(flown):
    """The logged outputs on the grid up to the end of flight, and the grid."""
    t = np.asarray(flown.grid)
    keep = t <= float(flown.t_final)
    return t[keep], {k: np.asarray(v)[keep] for k, v in flown.history.items()}


def _quat_multiply(p, q):
    """Hamilton product of (n, 4) scalar-first quaternions (NumPy, independent of the package's)."""
    p0, pv, q0, qv = p[:, :1], p[:, 1:], q[:, :1], q[:, 1:]
    return np.concatenate([p0 * q0 - np.sum(pv * qv, 1, keepdims=True), p0 * qv + q0 * pv + np.cross(pv, qv)], 1)


def _attitude_error_angle(q_body, q_cmd):
    """Angle [rad] of the rotation from the true attitude to the commanded one."""
    r = _quat_multiply(q_body * np.array([1.0, -1.0, -1.0, -1.0]), q_cmd)
    return 2.0 * np.arctan2(np.linalg.norm(r[:, 1:], axis=1), np.abs(r[:, 0]))


# --- the flight -----------------------------------------------------------------------------------------------


def test_deck_validates_flies_to_status_0_and_writes_the_event_table(program, flown, tmp_path):
    """Status 0 (completed), every event fired in order, the burnt-out stages dropped (E3 and E4 fire at propellant 0,
    so the mass after them is the next stage's full mass: 168 500 kg and 51 500 kg, measured to 3.1e-15 relative), the
    event table and event log written with them."""
    assert int(flown.status) == 0
    rows = _rows(program, flown)
    assert tuple(rows) == EVENTS
    np.testing.assert_allclose([rows["E3"]["plus"]["mass"], rows["E4"]["plus"]["mass"]], [168500.0, 51500.0],
                               rtol=1e-14)
    table = format_event_table(program, flown)
    assert all(name in table for name in EVENTS) and "status: completed" in table
    write_event_log(tmp_path / "events.csv", program, flown)
    with open(tmp_path / "events.csv") as f:
        logged = [row["event"] for row in csv.DictReader(f)]
    assert logged == ["E1", "E2", "E2", "E3", "E3", "E4", "E4", "F5", "F5", "E5"]  # t⁻ and t⁺ of each later event


def test_parking_orbit_within_5_km_of_the_3dof_decks_apsides(program, flown, three_dof):
    """The apsides at E5 against ``four_stage.toml``'s (185.12 x 184.90 km). Measured: apoapsis +0.16 km, periapsis
    -1.46 km (the navigation error at cut-off, 1.2 m/s and 290 m, most of it the 1e-4 rad alignment error tilting the
    7.4 km/s of delta-v: guidance steers the navigated state). Asserted at 3x: 0.5 km and 4.4 km. (The plane is not
    compared: PEG and the velocity-required law steer radius, speed and flight-path angle, not the plane, and the
    crosswind in stage 1 turns the zero-lift heading: inclination 28.87 deg against 28.41 deg; 28.407 deg without
    wind.)"""
    six = _rows(program, flown)["E5"]["minus"]
    three = three_dof["E5"]["minus"]
    d_apo = six["apoapsis_altitude"] - three["apoapsis_altitude"]
    d_peri = six["periapsis_altitude"] - three["periapsis_altitude"]
    assert abs(d_apo) < 0.5e3 and abs(d_peri) < 4.4e3, (d_apo, d_peri)
    assert abs(three["apoapsis_altitude"] - 185.12e3) < 10.0 and abs(three["periapsis_altitude"] - 184.90e3) < 10.0


def test_attitude_error_below_2_deg_through_max_q_with_the_wind(flown):
    """The angle between the true and the commanded attitude (guidance's, from the logged quaternions) while the
    dynamic pressure is above half its maximum (46 kPa at 57.5 s, Mach 1.7; the window 33-87.5 s holds the 68 m/s
    wind peak at 12 km). Measured: 0.39 deg at most (the whole flight: 3.2 deg, at E2's switch to zero-lift steering).
    Asserted at 3x: 1.2 deg. The wind is in the loop: the total angle of attack reaches 6.0 deg in the window (0.03 deg
    without wind)."""
    t, h = _history(flown)
    qbar = h["dynamic_pressure"]
    window = qbar >= 0.5 * qbar.max()
    assert 40.0 > t[window][0] > 25.0 and 95.0 > t[window][-1] > 80.0
    err = _attitude_error_angle(h["q_eci_body"], h["guidance.q_eci_body"])
    assert np.degrees(err[window].max()) < 1.2
    v = h["air.v_air_body"]
    alpha_total = np.arccos(v[:, 0] / np.linalg.norm(v, axis=1))
    assert np.degrees(alpha_total[window].max()) > 3.0
    assert np.linalg.norm(h["wind_ned"][window], axis=1).max() > 60.0


def test_gimbal_angles_are_the_j246_actuators_response_within_the_limits(flown):
    """Both gimbal angles within +-0.17 rad (exactly), the held commands too, and each logged angle the J246 actuator's
    response (60 1/s lag, 0.085 rad/s rate limit; a NumPy closed form here: a ramp at the rate limit, then the
    exponential) from its position at the last sample toward the held command, at grid points 0-15 ms after a
    sample. Measured: 8.5e-22 rad at most (bit for bit at 81 % of the values); asserted: 1e-17 rad. The angles reach
    1.96 deg (0.034 rad), at maximum dynamic pressure: this flight does not reach the position limit (``test_tvc.py``
    drives an actuator to both); one grid point (measured) falls in a rate-limited ramp, where a missing rate limit
    shows."""
    t, h = _history(flown)
    g, d0, cmd, t_k = (h[k] for k in ("control.gimbal", "discrete.control.delta", "discrete.control.delta_cmd",
                                      "discrete.control.t_k"))
    assert np.abs(g).max() <= POSITION_LIMIT and np.abs(cmd).max() <= POSITION_LIMIT
    lag, dt = 60.0, (t - t_k)[:, None]
    e0 = cmd - d0
    threshold = RATE_LIMIT / lag
    t_ramp = np.maximum(np.abs(e0) - threshold, 0.0) / RATE_LIMIT
    ramp = d0 + np.sign(e0) * RATE_LIMIT * np.minimum(dt, t_ramp)
    decay = cmd - np.clip(e0, -threshold, threshold) * np.exp(-lag * np.maximum(dt - t_ramp, 0.0))
    want = np.where(dt <= t_ramp, ramp, decay)
    np.testing.assert_allclose(g, want, rtol=0, atol=1e-17)
    assert np.degrees(np.abs(g).max()) > 0.65
    assert np.sum(dt > 0) > 0.7 * len(t)  # most grid points between samples
    assert np.sum((dt > 0) & (dt < t_ramp)) >= 1  # one (measured) in a rate-limited ramp


def test_aerodynamic_force_and_moment_in_flight_about_the_moving_cg(spec, program, flown):
    """The logged aerodynamic force and moment against a NumPy recomputation from the logged air data (Mach, dynamic
    pressure, air-relative velocity and rate: the wind already subtracted) and the logged CG, with the deck's tables:
    stage 1 (launch stack, 21 m^2) and stage 2 (core, 7.3 m^2, its own centre of pressure). The CG moves 3 m in stage 1
    and 12 m in stage 2. Measured: 2.9e-16 of the largest force and moment; asserted: 1e-15."""
    t, h = _history(flown)
    times = {r["name"]: r["time"] for r in event_rows(program, flown)}
    tab = {k: (np.asarray(v["breakpoints"]), np.asarray(v["values"])) for k, v in spec.tables.items()}
    aero1 = spec.events[0].inputs["aerodynamics"].params
    stages = ((0.0, times["E3"], "x_cp_launch", 21.0, 1e6), (times["E3"], times["E4"], "x_cp_core", 7.3, 1e4))
    for lo, hi, x_cp_name, area, least in stages:
        sel = (t > lo) & (t < hi)
        mach, qbar, v, w, cg = (h[k][sel] for k in ("air.mach", "dynamic_pressure", "air.v_air_body", "air.w_air_body",
                                                    "mass.cg"))
        speed = np.linalg.norm(v, axis=1)
        ca, cna, xcp = (np.interp(mach, *tab[name]) for name in ("ca_launch", "cn_alpha_launch", x_cp_name))
        force = -qbar[:, None] * area * np.column_stack([ca, cna[:, None] * v[:, 1:] / speed[:, None]])
        arm = np.column_stack([xcp, np.zeros((len(xcp), 2))]) - cg
        damping = qbar * area * aero1["length"] ** 2 * aero1["cmq"] / (2 * speed)
        moment = np.cross(arm, force) + np.column_stack([np.zeros(len(xcp)), damping[:, None] * w[:, 1:]])
        scale_f, scale_m = np.abs(force).max(), np.abs(moment).max()
        np.testing.assert_allclose(h["aerodynamics.force_body"][sel], force, rtol=0, atol=1e-15 * scale_f)
        np.testing.assert_allclose(h["aerodynamics.moment_body"][sel], moment, rtol=0, atol=1e-15 * scale_m)
        assert np.ptp(cg[:, 0]) > 2.5  # the CG moved
        assert scale_m > least  # [N m]: not a vacuous comparison


def test_navigation_error_stays_navigation_grade(flown):
    """The strapdown navigator's error (navigated minus true) at cut-off: measured 292 m, 1.24 m/s; attitude 0.0095 deg
    at most (the 1.5e-4 rad alignment error, carried). Asserted at 3x, and that the IMU errors act (> 30 m, 0.1 m/s)."""
    _, h = _history(flown)
    pos, vel = h["navigation_error.position_norm"][-1], h["navigation_error.velocity_norm"][-1]
    assert 30.0 < pos < 900.0 and 0.1 < vel < 3.7
    assert np.degrees(h["navigation_error.attitude_angle"]).max() < 0.03


def test_deck_gains_are_pd_gains_for_the_decks_vehicle(spec):
    """Every row of the deck's gain tables recomputed from the deck's own vehicle (the mass, inertia, CG, thrust, Isp
    and nozzle of each stage's event): pitch and yaw :func:`pd_gains_for` (w_n 1.5 rad/s in stage 1, 0.6 rad/s after,
    zeta 0.7, lag 60 1/s) on ``b = T_vac l / I_yy`` at the nominal mass of each breakpoint time; ki = kp w_n / 5 in
    stage 1, 0 after; roll kp = I_xx, kd = 1.4 I_xx. Measured: 4.6e-6 relative (the deck's 6 significant digits)."""
    stages, t_ign = [], 0.0
    for name, wn in (("E1", 1.5), ("E3", 0.6), ("E4", 0.6)):
        ev = next(e for e in spec.events if e.name == name)
        mass, prop = ev.inputs["mass"].params, ev.inputs["propulsion"].params
        mdot = prop["thrust_vac"] / (prop["isp_vac"] * G0)
        burn = (mass["full_mass"] - mass["burnout_mass"]) / mdot
        stages.append((t_ign, t_ign + burn, mdot, mass, prop, wn))
        t_ign += burn
    tables = {k: np.asarray(spec.tables[k]["values"]) for k in ("kp", "kd", "ki")}
    want = {k: [] for k in tables}
    for t in spec.tables["kp"]["breakpoints"]:
        t0, _, mdot, mass, prop, wn = next(s for s in stages if t < s[1])
        used = mdot * (t - t0) / (mass["full_mass"] - mass["burnout_mass"])
        inertia = (1 - used) * np.asarray(mass["inertia_full"]) + used * np.asarray(mass["inertia_burnout"])
        cg = (1 - used) * mass["cg_full"][0] + used * mass["cg_burnout"][0]
        b = prop["thrust_vac"] * (cg - prop["nozzle_position"][0]) / inertia[1, 1]
        kp, kd = pd_gains_for(wn, 0.7, b, 60.0)
        ki = kp * wn / 5 if t0 == 0.0 else 0.0
        want["kp"].append([inertia[0, 0], kp, kp])
        want["kd"].append([1.4 * inertia[0, 0], kd, kd])
        want["ki"].append([0.0, ki, ki])
    for k in tables:
        np.testing.assert_allclose(tables[k], want[k], rtol=1.5e-5, atol=0, err_msg=k)


def test_run_writes_the_event_table_and_the_flight_control_figures(program, flown, tmp_path):
    """What ``flightsim run four_stage_6dof.toml --out DIR`` writes (:func:`write_all`): the event log, history,
    summary and figures, among them ``gnc.png`` (attitude error, gimbal angles, angle of attack, navigation error);
    its attitude error is this file's independent computation (measured: identical; asserted: 1e-15 rad)."""
    pytest.importorskip("matplotlib")
    files = {p.name for p in write_all(tmp_path, program, flown)}
    assert {"events.csv", "history.csv", "summary.json", "time_history.png", "ground_track.png", "gnc.png"} <= files
    assert (tmp_path / "gnc.png").stat().st_size > 10_000
    _, h = _history(flown)
    q, q_cmd = h["q_eci_body"], h["guidance.q_eci_body"]
    np.testing.assert_allclose(attitude_error_angle(q, q_cmd), _attitude_error_angle(q, q_cmd), rtol=0, atol=1e-15)


# --- bad input, refused before any compile --------------------------------------------------------------------


def _with_aero(spec, k, **params):
    ev = list(spec.events)
    aero = ev[k].inputs["aerodynamics"]
    ev[k] = dataclasses.replace(ev[k], inputs={**ev[k].inputs, "aerodynamics": dataclasses.replace(
        aero, params={**aero.params, **params})})
    return dataclasses.replace(spec, events=tuple(ev))


@pytest.mark.parametrize("k, params, message", [
    (0, {"area": -21.0}, r"events\[0\] \(E1\)\.aerodynamics\.area: must be > 0"),
    (2, {"area": -7.3}, r"events\[2\] \(E3\)\.aerodynamics\.area: must be > 0"),
    (0, {"length": 0.0}, r"events\[0\] \(E1\)\.aerodynamics\.length: must be > 0"),
    (0, {"x_cp": {"breakpoints": [0.0, 2.0, 1.0], "values": [-15.0, -14.0, -13.0]}},
     r"events\[0\] \(E1\)\.aerodynamics\.x_cp\.breakpoints must be strictly increasing"),
    (0, {"ca": {"breakpoints": [-1.0, 2.0], "values": [0.3, 0.3]}},
     r"events\[0\] \(E1\)\.aerodynamics\.ca: Mach breakpoints must be >= 0"),
    (0, {"cn_alpha": {"breakpoints": [0.0, 2.0], "values": [-0.3, 0.3]}},
     r"events\[0\] \(E1\)\.aerodynamics\.cn_alpha: values must be >= 0"),
])
def test_bad_aerodynamics_refused_with_the_deck_field_named(spec, nothing_compiles, k, params, message):
    with pytest.raises(InputError, match=message):
        build_mission(_with_aero(spec, k, **params))


def test_non_monotonic_mach_table_refused_with_the_table_named(spec, nothing_compiles):
    tables = dict(spec.tables)
    bp = list(tables["cn_alpha_launch"]["breakpoints"])
    bp[2] = 0.5  # 0.0, 0.6, 0.5, ...
    tables["cn_alpha_launch"] = {**tables["cn_alpha_launch"], "breakpoints": bp}
    with pytest.raises(InputError, match=r"tables\.cn_alpha_launch\.breakpoints must be strictly increasing"):
        build_mission(dataclasses.replace(spec, tables=tables))
