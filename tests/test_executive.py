"""The trajectory executive against the seed's event-sequencing rules, with real event-terminated solves.

Each test runs a batch of criterion-target assignments as one vmapped program (targets are data). Every
run must end with status 0 (or exactly 1 where the trajectory cannot end), and each run's event sequence
and event times must equal what the discrete-event model of ``tests/test_sequencing.py`` (``simulate``)
gives for the same crossing times; the union of the sequences must be the seed's enumeration
(Henderson, "Event Sequences"; DESIGN 4.2).

Two vehicles:

* at rest in vacuum, every criterion a time since the first event (the crossing time is the target);
* a rocket flying in vacuum (no gravity, non-rotating sphere), thrusting along a fixed inertial direction
  30 deg above the launch horizontal, with criteria on altitude, speed, flight-path angle and propellant;
  each crossing time is chosen and the target computed from the closed-form trajectory (Tsiolkovsky).
"""

import itertools
import math
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.executive.sequencing import event_structure
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.spec import CriterionSpec, EventSpec, MissionSpec, OutputSpec, SlotInput, SolverSpec
from flightsim_jax.vehicle.propulsion import G0
from test_sequencing import ROVING_PRIMARY_9, ROVING_SECONDARY_9, SEQUENCE_1
from test_sequencing import simulate as event_model

CLASS = {"P": "ordered_primary", "S": "ordered_secondary", "R": "roving_primary", "Q": "roving_secondary"}
NEVER = 1.0e3  # a crossing time past t_max
T_MAX_AT_REST = 100.0  # [s]
TIME_TOL_AT_REST = 1e-10  # [s]; measured 3.7e-11 s (bisection to 1e-10 s + 1e-14 t)


def _spec(names, kinds):
    """A vehicle at rest in vacuum (no gravity); every event fires on time since the first."""
    events = [EventSpec(names[0], CLASS[kinds[0]])]
    for name, kind in zip(names[1:], kinds[1:]):
        events.append(EventSpec(name, CLASS[kind], criteria=(CriterionSpec("time", 1.0, "rising", 1.0, names[0]),)))
    return MissionSpec("sequences", initial=dict(latitude_deg=0.0, longitude_deg=0.0, altitude_m=0.0, mass_kg=1.0,
                                                 velocity_ned=[0.0, 0.0, 0.0]),
                       events=tuple(events), output=OutputSpec(dt=0.0), solver=SolverSpec(t_max=T_MAX_AT_REST))


def with_targets(program, targets):
    return eqx.tree_at(lambda p: p.criterion_target, program, targets)


def _run_batch(program, targets):
    """One vmapped call over the rows of ``targets`` (C criterion targets each)."""
    batch = jax.vmap(lambda tg: run_mission(with_targets(program, tg)))(jnp.asarray(targets, dtype=float))
    return jax.device_get(batch)


def _compare_with_model(program, kinds, batch, crossing_times, time_tol):
    """Every run against the discrete-event model for its crossing times (event 0 at t = 0).

    A run the model completes must end with status 0, with the model's sequence and event times (to
    ``time_tol`` [s]); a run the model says never ends (the final primary never fires) must end with status
    exactly 1. Returns (set of name sequences of the completed runs, worst event-time difference [s])."""
    structure = event_structure([CLASS[k] for k in kinds])
    names = program.layout.event_names
    sequences, worst = set(), 0.0
    for i, times in enumerate(crossing_times):
        expected = event_model(structure, [0.0] + list(times))
        status = int(batch.status[i])
        if expected is None:
            assert status == 1, f"run {i} (times {times}): the model never ends, status {status}"
            continue
        assert status == 0, f"run {i} (times {times}): status {status}"
        index = np.asarray(batch.log.index[i])
        got = [int(j) for j in index if j >= 0]
        assert got == [j for j, _ in expected], (
            f"run {i} (times {times}): {[names[j] for j in got]} != model {[names[j] for j, _ in expected]}")
        assert np.all(index[len(got):] < 0)  # the fired events fill the first slots
        t_got = np.asarray(batch.log.time[i])[: len(got)]
        t_model = np.array([t for _, t in expected])
        err = float(np.max(np.abs(t_got - t_model)))
        assert err <= time_tol, f"run {i} (times {times}): event times {t_got} != model {t_model}"
        np.testing.assert_array_equal(np.isnan(np.asarray(batch.event_time[i])),
                                      [j not in got for j in range(len(names))])
        worst = max(worst, err)
        sequences.add(tuple(names[j] for j in got))
    return sequences, worst


def _at_rest(names, kinds, time_sets):
    """Run the at-rest vehicle over ``time_sets`` and compare each run with the model."""
    program = build_mission(_spec(names, kinds))
    batch = _run_batch(program, time_sets)
    crossing = [[math.inf if t >= NEVER else t for t in row] for row in time_sets]
    seqs, worst = _compare_with_model(program, kinds, batch, crossing, TIME_TOL_AT_REST)
    print(f"{kinds}: {len(time_sets)} runs, worst event-time difference {worst:.2e} s")
    return seqs, batch


def _grid(k, values=(1.0, 2.0, 3.0, NEVER)):
    return list(itertools.product(values, repeat=k))


def _rename(seqs, mapping):
    return {tuple(mapping.get(x, x) for x in s) for s in seqs}


def test_ordered_secondaries():
    """Every assignment, P2 "never" included: those runs cannot end and must report status 1."""
    times = _grid(3)
    seqs, batch = _at_rest(["P1", "S1", "S2", "P2"], "PSSP", times)
    assert seqs == SEQUENCE_1
    never = [i for i, t in enumerate(times) if t[2] == NEVER]
    assert len(never) == 16 and all(int(batch.status[i]) == 1 for i in never)


def test_roving_primary_not_last():
    # P2 at 2.5 or 3.5 and P3 at 4.5 always fire: by construction every run completes
    times = [t + (p2, 4.5) for t in _grid(3, (1.0, 2.0, 3.0, 4.0, NEVER)) for p2 in (2.5, 3.5)]
    seqs, _ = _at_rest(["P1", "R1", "S1", "S2", "P2", "P3"], "PRSSPP", times)
    # the nine sequences of the seed, each ended by P3; and the ones where R1 never fires
    expected = {s + ("P3",) for s in ROVING_PRIMARY_9} | {s + ("P3",) for s in SEQUENCE_1}
    assert seqs == _rename(expected, {"P1'": "R1"})


def test_roving_primary_dropped_by_last_event():
    times = [t for t in _grid(4) if t[3] < NEVER]  # P2, the last event, always fires
    seqs, batch = _at_rest(["P1", "R1", "S1", "S2", "P2"], "PRSSP", times)
    # sequences 4, 7 and 9 of the seed lose P1' when P2 is the last event
    assert seqs == {("P1", "R1", "S1", "S2", "P2"), ("P1", "S1", "R1", "S2", "P2"), ("P1", "S1", "S2", "R1", "P2"),
                    ("P1", "S1", "S2", "P2"), ("P1", "R1", "S1", "P2"), ("P1", "S1", "R1", "P2"),
                    ("P1", "S1", "P2"), ("P1", "R1", "P2"), ("P1", "P2")}
    i = times.index((3.0, 1.0, 2.0, 2.0))  # R1 would cross at 3 s, after the last event at 2 s
    assert not bool(batch.fired[i][1]) and float(batch.t_final[i]) == pytest.approx(2.0, abs=1e-9)


def test_roving_secondary():
    times = [t for t in _grid(4) if t[3] < NEVER]  # P2 always fires
    seqs, _ = _at_rest(["P1", "Q1", "S1", "S2", "P2"], "PQSSP", times)
    assert seqs == _rename(ROVING_SECONDARY_9, {"S1'": "Q1"})


# --- a flying vehicle: criteria on altitude, speed, flight-path angle, propellant ------------------------

R_SPHERE = 6371008.8  # [m]
M0, M_BURNOUT = 1000.0, 400.0  # lift-off and burnout mass [kg]
THRUST, ISP = 20.0e3, 300.0  # vacuum thrust [N], Isp [s]
C_EX = ISP * G0  # effective exhaust velocity [m/s]
MDOT = THRUST / C_EX  # [kg/s]
T_BURNOUT = (M0 - M_BURNOUT) / MDOT  # 88.26 s
ELEVATION = np.deg2rad(30.0)  # thrust (and initial velocity) direction above the launch horizontal, east
V0 = 10.0  # initial speed along it [m/s]
TIME_TOL_FLYING = 3e-10  # [s]; measured 1.1e-10 s (tsit5 at rtol = atol = 1e-12, against the closed form)


def _path_length(t):
    """Distance flown along the thrust line [m] at t [s]: V0 t + c (t + (m/mdot) ln(m/m0))."""
    m = M0 - MDOT * t
    return V0 * t + C_EX * (t + (m / MDOT) * np.log(m / M0))


def _radius(t):
    s = _path_length(t)
    return np.sqrt(R_SPHERE**2 + 2.0 * R_SPHERE * s * np.sin(ELEVATION) + s**2)


FLIGHT = {
    # quantity: (closed form f(t), direction, scale)
    "altitude": (lambda t: _radius(t) - R_SPHERE, "rising", 1.0e3),  # [m]
    "earth_relative_speed": (lambda t: V0 + C_EX * np.log(M0 / (M0 - MDOT * t)), "rising", 100.0),  # [m/s]
    # above the local horizontal: asin(r_hat . u) along the straight line r0 + s u [rad]
    "flight_path_angle": (lambda t: np.arcsin((R_SPHERE * np.sin(ELEVATION) + _path_length(t)) / _radius(t)),
                          "rising", 1.0e-4),
    "propellant": (lambda t: M0 - MDOT * t - M_BURNOUT, "falling", 100.0),  # [kg]
}


def _flying_spec(names, kinds, quantities):
    """The rocket of this section; event 0 is lift-off, event k fires on ``quantities[k - 1]``."""
    events = [EventSpec(names[0], CLASS[kinds[0]], inputs={
        "earth": SlotInput("spherical", {"radius": R_SPHERE, "omega": 0.0}),
        "propulsion": SlotInput("rocket", {"thrust_vac": THRUST, "isp_vac": ISP}),
        "mass": SlotInput("rigid", {"inertia": (100.0 * np.eye(3)).tolist(), "burnout_mass": M_BURNOUT})})]
    for name, kind, q in zip(names[1:], kinds[1:], quantities):
        _, direction, scale = FLIGHT[q]
        events.append(EventSpec(name, CLASS[kind], criteria=(CriterionSpec(q, 0.0, direction, scale),)))
    # body x (the thrust axis) 30 deg above the horizontal, heading east; no moments: the attitude holds
    initial = dict(latitude_deg=0.0, longitude_deg=0.0, altitude_m=0.0, mass_kg=M0, euler_deg=[0.0, 30.0, 90.0],
                   velocity_ned=[0.0, V0 * np.cos(ELEVATION), -V0 * np.sin(ELEVATION)])
    return MissionSpec("flying sequences", initial=initial, events=tuple(events), output=OutputSpec(dt=0.0),
                       solver=SolverSpec(solver="tsit5", rtol=1e-12, atol=1e-12, t_max=200.0))


def _flying(names, kinds, quantities, time_sets):
    """Run the rocket with each row of crossing times turned into targets by the closed form."""
    program = build_mission(_flying_spec(names, kinds, quantities))
    targets = [[FLIGHT[q][0](t) for q, t in zip(quantities, row)] for row in time_sets]
    batch = _run_batch(program, targets)
    return program, batch


# Crossing times [s]: the at-rest grids at 10 s per level, each event offset so that no two cross together;
# "never" is a crossing after the last event (t = 100 s plus the offset; the closed form still holds there).
LEVELS = (10.0, 20.0, 30.0, 40.0, 100.0)


@pytest.fixture(scope="module")
def flying_roving_primary():
    """P1 lift-off, R1 altitude, S1 speed, S2 flight-path angle, P2 propellant (25.5 or 35.5 s), P3 burnout
    (propellant through 0, at 88.26 s)."""
    names, kinds = ["P1", "R1", "S1", "S2", "P2", "P3"], "PRSSPP"
    quantities = ["altitude", "earth_relative_speed", "flight_path_angle", "propellant", "propellant"]
    times = [tuple(lv + off for lv, off in zip(t, (1.0, 2.0, 3.0))) + (p2, T_BURNOUT)
             for t in itertools.product(LEVELS, repeat=3) for p2 in (25.5, 35.5)]
    program, batch = _flying(names, kinds, quantities, times)
    return program, kinds, batch, times


@pytest.fixture(scope="module")
def flying_roving_secondary():
    """P1 lift-off, Q1 altitude, S1 speed, S2 flight-path angle, P2 propellant (10.5, 20.5 or 30.5 s)."""
    names, kinds = ["P1", "Q1", "S1", "S2", "P2"], "PQSSP"
    quantities = ["altitude", "earth_relative_speed", "flight_path_angle", "propellant"]
    times = [tuple(lv + off for lv, off in zip(t, (1.0, 2.0, 3.0))) + (p2,)
             for t in itertools.product((10.0, 20.0, 30.0, 100.0), repeat=3) for p2 in (10.5, 20.5, 30.5)]
    program, batch = _flying(names, kinds, quantities, times)
    return program, kinds, batch, times


def test_flying_closed_form_is_the_solved_trajectory(flying_roving_secondary):
    """The closed form that sets the targets is the trajectory the executive integrates: the final state of
    every run (at P2) against it."""
    _, _, batch, times = flying_roving_secondary
    t = np.array([row[-1] for row in times])
    r = np.asarray(batch.y_final.r)
    speed = FLIGHT["earth_relative_speed"][0](t)
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), _radius(t), rtol=0, atol=6e-8)  # measured 2.0e-8 m
    np.testing.assert_allclose(np.linalg.norm(np.asarray(batch.y_final.v), axis=1), speed, rtol=0,
                               atol=6e-9)  # measured 1.8e-9 m/s
    np.testing.assert_allclose(np.asarray(batch.y_final.m), M0 - MDOT * t, rtol=0, atol=7e-10)  # measured 2.4e-10 kg
    assert np.all(np.asarray(batch.t_final) == np.asarray(batch.event_time)[:, -1])  # the run ends at P2


def test_flying_roving_primary(flying_roving_primary):
    program, kinds, batch, times = flying_roving_primary
    seqs, worst = _compare_with_model(program, kinds, batch, times, TIME_TOL_FLYING)
    print(f"flying {kinds}: {len(times)} runs, worst event-time difference {worst:.2e} s, load {os.getloadavg()}")
    expected = {s + ("P3",) for s in ROVING_PRIMARY_9} | {s + ("P3",) for s in SEQUENCE_1}
    assert seqs == _rename(expected, {"P1'": "R1"})


def test_flying_roving_secondary(flying_roving_secondary):
    program, kinds, batch, times = flying_roving_secondary
    seqs, worst = _compare_with_model(program, kinds, batch, times, TIME_TOL_FLYING)
    print(f"flying {kinds}: {len(times)} runs, worst event-time difference {worst:.2e} s")
    assert seqs == _rename(ROVING_SECONDARY_9, {"S1'": "Q1"})


# --- single runs ----------------------------------------------------------------------------------------


def test_zero_length_phase_and_exact_times():
    """S2's criterion is already past zero when S1 fires: S2 fires at once, at S1's time (a trivial phase);
    times are root-found exactly."""
    program = build_mission(_spec(["P1", "S1", "S2", "P2"], "PSSP"))
    res = run_mission(with_targets(program, jnp.array([1.5, 0.7, 2.25])))
    assert int(res.status) == 0
    assert [int(i) for i in res.log.index] == [0, 1, 2, 3]
    np.testing.assert_allclose(np.asarray(res.event_time), [0.0, 1.5, 1.5, 2.25], rtol=0, atol=1e-9)
    assert float(res.event_time[2]) == float(res.event_time[1])  # the same instant: a zero-length phase


def test_simultaneous_primary_wins():
    """S1 and P2 cross at the same instant: the ordered primary wins and S1 is superseded."""
    program = build_mission(_spec(["P1", "S1", "P2"], "PSP"))
    res = run_mission(with_targets(program, jnp.array([2.0, 2.0])))
    assert int(res.status) == 0
    assert [int(i) for i in res.log.index if i >= 0] == [0, 2]
    assert not bool(res.fired[1])


def test_hung_mission_reports_status():
    """No criterion can fire before t_max: the trajectory ends with status 1, never silently."""
    program = build_mission(_spec(["P1", "P2"], "PP"))
    res = run_mission(with_targets(program, jnp.array([NEVER])))
    assert int(res.status) == 1
    assert float(res.t_final) == pytest.approx(100.0)


def test_event_log_reads_each_event_where_it_fired(flying_roving_secondary):
    """``EventLog.at`` (the one reader of the log every study uses) finds each event in the slot it fired in, which
    differs from run to run for the roving events, and reads the end of flight (``event = -1``) from the last slot
    that fired: the flight's final state, at t⁺ whatever side is asked."""
    program, _, batch, _ = flying_roving_secondary
    index = np.asarray(batch.log.index)
    runs = np.arange(index.shape[0])
    # these events make no state jumps (t⁻ = t⁺): mark the t⁺ rows, so that reading the wrong side shows
    log = eqx.tree_at(lambda lg: (lg.plus.r, lg.summary_plus["altitude"]), batch.log,
                      (batch.log.plus.r + 1e3, batch.log.summary_plus["altitude"] + 1e3))
    for k in range(len(program.layout.event_names)):
        hit = index == k
        fired_runs = np.flatnonzero(hit.any(axis=1))
        slot = np.argmax(hit, axis=1)[fired_runs]
        for side, states, summaries in (("minus", log.minus, log.summary_minus), ("plus", log.plus, log.summary_plus)):
            state, summary, fired = jax.vmap(lambda one: one.at(k, side))(log)
            np.testing.assert_array_equal(np.asarray(fired), hit.any(axis=1))
            np.testing.assert_array_equal(np.asarray(state.r)[fired_runs], np.asarray(states.r)[fired_runs, slot])
            np.testing.assert_array_equal(np.asarray(state.m)[fired_runs], np.asarray(states.m)[fired_runs, slot])
            np.testing.assert_array_equal(np.asarray(summary["altitude"])[fired_runs],
                                          np.asarray(summaries["altitude"])[fired_runs, slot])
    for side in ("minus", "plus"):
        end, summary, fired = jax.vmap(lambda one: one.at(-1, side))(batch.log)
        assert np.all(np.asarray(fired))
        np.testing.assert_array_equal(np.asarray(end.r), np.asarray(batch.y_final.r))
        np.testing.assert_array_equal(np.asarray(end.v), np.asarray(batch.y_final.v))
        end_marked = jax.vmap(lambda one: one.at(-1, side))(log)[0]
        np.testing.assert_array_equal(np.asarray(end_marked.r), np.asarray(batch.y_final.r) + 1e3)
    last = np.asarray(log.end_of_flight())
    assert np.all(index[runs, last] >= 0) and np.all((last == index.shape[1] - 1) | (index[runs, np.minimum(
        last + 1, index.shape[1] - 1)] < 0))
