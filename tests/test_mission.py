"""The bundled four-stage mission (Henderson's E1-E10 example) and exact event times."""

import numpy as np
import pytest
from importlib import resources

import jax
import jax.numpy as jnp

from flightsim_jax.analysis import disperse_rocket, run_dispersed_rockets
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.mission.spec import CriterionSpec, EventSpec, MissionSpec, OutputSpec, SlotInput, SolverSpec
from flightsim_jax.gnc.guidance import VelocityRequired
from flightsim_jax.vehicle.propulsion import G0

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
R_EQ = 6378137.0


@pytest.fixture(scope="module")
def mission():
    program = build_mission(load_deck(DECK))
    result = jax.device_get(run_mission(program))
    return program, result


def _slot_of(program, result, name):
    idx = program.layout.event_names.index(name)
    slots = np.where(np.asarray(result.log.index) == idx)[0]
    assert len(slots) == 1, f"{name} fired {len(slots)} times"
    return int(slots[0])


def test_completes_with_every_primary(mission):
    program, result = mission
    assert int(result.status) == 0
    names = [program.layout.event_names[i] for i in result.log.index if i >= 0]
    primaries = [n for n in names if n.startswith("E")]
    assert primaries == [f"E{k}" for k in range(1, 11)]
    assert "R1" in names  # the roving primary fires during the transfer coast


def _guidance_target_radius(program, event):
    """The target radius [m] the velocity-required guidance selected at ``event`` steers to (from the Program)."""
    k = program.layout.event_names.index(event)
    g = program.table.guidance
    (vr,) = [c for c in g.candidates if isinstance(c, VelocityRequired)]
    assert int(g.index[k]) == g.candidates.index(vr), f"{event} does not select velocity-required guidance"
    return float(vr.target_radius[k])


def _criterion_target(program, event, quantity):
    lay = program.layout
    k = lay.event_names.index(event)
    (c,) = [i for i, (e, q) in enumerate(zip(lay.criterion_event, lay.criterion_quantity)) if e == k and q == quantity]
    return float(program.criterion_target[c])


# Apsis errors of the bundled deck (tsit5, rtol 1e-9), measured: parking orbit at E5 apoapsis +122 m,
# periapsis -102 m from the E4 guidance target radius (E5 cuts off on v_go along the frozen thrust axis);
# final orbit at E10 apoapsis +98.8 km, periapsis -98.8 km from E9's semi-major-axis target (the final burn is
# open-loop, along the velocity at E8). Tolerances: about 3x those. (With the earlier deck, whose stage 3
# cut off at |v_go| = 3 m/s aimed 2.5 m/s beyond the circle: +113 m and -1697 m.)
PARKING_APOAPSIS_TOL = 370.0  # [m]
PARKING_PERIAPSIS_TOL = 310.0  # [m]
FINAL_APSIS_TOL = 300.0e3  # [m]


def test_parking_orbit(mission):
    """Both apsides of the parking orbit (at E5 t+) against the radius the E4 guidance targets. E5 fires on
    |v_go| (or the periapsis altitude, or burnout), never on the apoapsis, so neither check holds by
    construction."""
    program, result = mission
    target = _guidance_target_radius(program, "E4")
    k = _slot_of(program, result, "E5")
    s = result.log.summary_plus
    assert abs(s["apoapsis_radius"][k] - target) < PARKING_APOAPSIS_TOL
    assert abs(s["periapsis_radius"][k] - target) < PARKING_PERIAPSIS_TOL


def test_final_orbit(mission):
    """Both apsides of the final orbit (at E10 t-, one revolution after E9) against E9's semi-major-axis
    target. E9 fires on the semi-major axis, so that alone would prove nothing; the apsides also need the
    eccentricity (the final burn's direction and the transfer's accuracy)."""
    program, result = mission
    target = _criterion_target(program, "E9", "semi_major_axis")
    k = _slot_of(program, result, "E10")
    s = result.log.summary_minus
    assert abs(s["apoapsis_radius"][k] - target) < FINAL_APSIS_TOL
    assert abs(s["periapsis_radius"][k] - target) < FINAL_APSIS_TOL


def test_only_mass_jumps_and_only_at_jettisons(mission):
    program, result = mission
    log = result.log
    dry = np.asarray(program.models.mass.dry_masses)
    prop = np.asarray(program.models.mass.propellant_masses)
    payload = float(program.models.mass.payload_mass)
    for slot, idx in enumerate(np.asarray(log.index)):
        if idx <= 0:
            continue
        for field in ("r", "v", "q", "w"):
            np.testing.assert_array_equal(getattr(log.minus, field)[slot], getattr(log.plus, field)[slot])
        drop = float(log.minus.m[slot] - log.plus.m[slot])
        name = program.layout.event_names[idx]
        if bool(program.jettison[idx]):
            stage = int(np.asarray(program.table.mass.stage)[idx]) - 1  # the stage that was burning
            burnout = payload + dry[stage:].sum() + prop[stage + 1:].sum()
            leftover = float(log.minus.m[slot]) - burnout  # propellant left in the dropped stage
            assert leftover >= -1e-6, name
            assert drop == pytest.approx(dry[stage] + leftover, abs=1e-6), name
            if name in ("E3", "E4"):  # burnout events: nothing left
                assert abs(leftover) < 1e-6
        else:
            assert drop == 0.0, name
    assert sum(bool(program.jettison[i]) for i in np.asarray(log.index) if i > 0) == 3


def test_burnout_time_is_exact(mission):
    """E3 is the burnout of a constant-thrust stage: t = m_prop Isp g0 / F_vac, to 1e-9 s."""
    program, result = mission
    k = _slot_of(program, result, "E3")
    t_burnout = 380000.0 * 265.0 * G0 / 10.0e6
    assert abs(float(result.log.time[k]) - t_burnout) < 1e-9


def test_apogee_time_is_exact():
    """Vacuum coast on a Kepler ellipse: the apogee event (inertial flight-path angle falling through 0)
    at the time Kepler's equation gives, to 1e-9 s."""
    mu = 3.986004418e14
    r0, speed = 7.0e6, 8.0e3  # a horizontal start at periapsis-like conditions, eccentric orbit
    spec = MissionSpec(
        "apogee", initial=dict(latitude_deg=0.0, longitude_deg=0.0, altitude_m=r0 - R_EQ, mass_kg=100.0,
                               speed=speed, flight_path_angle_deg=10.0, heading_deg=90.0),
        events=(EventSpec("start", inputs={"earth": SlotInput("wgs84", {"omega": 0.0}),
                                           "gravity": SlotInput("point_mass", {"gm": mu})}),
                EventSpec("apogee", criteria=(CriterionSpec("inertial_flight_path_angle", 0.0, "falling", 0.01),))),
        output=OutputSpec(dt=0.0), solver=SolverSpec(solver="dopri8", rtol=1e-13, atol=1e-13, t_max=1e5))
    program = build_mission(spec)
    res = run_mission(program)
    r, v = np.asarray(program.y0.r), np.asarray(program.y0.v)
    rn = np.linalg.norm(r)
    a = 1.0 / (2.0 / rn - v @ v / mu)
    e_vec = np.cross(v, np.cross(r, v)) / mu - r / rn
    e = np.linalg.norm(e_vec)
    cos_e = (1 - rn / a) / e
    big_e = np.arccos(np.clip(cos_e, -1, 1)) * np.sign(r @ v)  # rising: 0 < E < pi
    mean0 = big_e - e * np.sin(big_e)
    t_apogee = (np.pi - mean0) / np.sqrt(mu / a**3)
    assert int(res.status) == 0
    assert abs(float(res.event_time[1]) - t_apogee) < 1e-9


def _dispersed(program, thrust_factor, isp_factor):
    """Program with the vacuum thrust of the stages set at E4 and later and the Isp of every stage scaled: a
    cheap two-factor dispersion whose samples take both S1 paths. (The population dispersions of every stage,
    booster included, are flown in tests/test_guided_ascent.py and benchmarks/bench_population.py.)"""
    return disperse_rocket(program, thrust_factor, isp_factor, thrust_from_event="E4")


def _factors(n):
    rng = np.random.default_rng(2026)
    return jnp.asarray(1.0 + 0.02 * rng.uniform(-1, 1, n)), jnp.asarray(1.0 + 0.02 * rng.uniform(-1, 1, n))


def _relative_gaps(one, batch, i):
    """Relative differences of one unbatched run from member ``i`` of a batch: event times (each against
    its own value) and the final position, velocity and mass (vector norms)."""
    t1, tb = np.asarray(one.event_time), np.asarray(batch.event_time[i])
    both = np.isfinite(t1) & np.isfinite(tb)
    gaps = {"event_time": float(np.max(np.abs(t1[both] - tb[both]) / np.maximum(np.abs(tb[both]), 1.0)))}
    for field in ("r", "v", "m"):
        a, b = np.asarray(getattr(one.y_final, field)), np.asarray(getattr(batch.y_final, field)[i])
        gaps[field] = float(np.linalg.norm(a - b) / np.linalg.norm(b))
    return gaps


def test_vmap_batch_equals_one_by_one(mission):
    """16 dispersed missions (thrust, Isp ±2 %) in one vmapped call, including samples where the secondary
    S1 fires and where E7 supersedes it (16, not more: the compile of the vmapped program is the cost, and each
    member is compared with its own unbatched run).

    * No cross-talk between members: the same batch in reversed order gives every member's result to
      1e-12 relative (bit-for-bit here), whatever paths its neighbours take.
    * Against unbatched runs one by one: the same event sequence and status; event times and final states
      within ``N rtol`` relative, N the member's accepted-plus-rejected step count (about 500). The
      mechanism: XLA's batched kernels round some sums differently in the last bit; the adaptive
      controller then now and again takes a different accept/reject decision or step size, and from there
      the two runs follow different step sequences. Each is a valid solution whose local error per step is
      held below ``rtol`` (relative; the position and velocity terms dominate ``atol``), so they differ by
      at most the sum of those local errors, N rtol; the closed-loop guidance damps rather than amplifies
      them and the coasts are neutrally stable. Measured at rtol 1e-9: at most 0.27 N rtol (1.3e-7) over 64 members.
      With constant steps the gap vanishes: :func:`test_fixed_step_batch_equals_one_by_one`.
    """
    program, _ = mission
    kt, ki = _factors(16)
    batch = jax.device_get(run_dispersed_rockets(program, kt, ki, thrust_from_event="E4"))
    reverse = jax.device_get(run_dispersed_rockets(program, kt[::-1], ki[::-1], thrust_from_event="E4"))
    s1 = program.layout.event_names.index("S1")
    fired_s1 = np.asarray(batch.fired[:, s1])
    assert fired_s1.any() and not fired_s1.all(), "the batch must take both event paths"
    assert np.all(np.asarray(batch.status) == 0)
    for name in ("event_time", "t_final"):
        np.testing.assert_allclose(np.asarray(getattr(reverse, name))[::-1], np.asarray(getattr(batch, name)),
                                   rtol=1e-12)
    for field in ("r", "v", "m"):
        np.testing.assert_allclose(np.asarray(getattr(reverse.y_final, field))[::-1],
                                   np.asarray(getattr(batch.y_final, field)), rtol=1e-12)
    rtol = program.layout.rtol
    worst = 0.0
    for i in range(16):
        # run_mission is compiled once per mission structure: these reuse the fixture's executable
        one = jax.device_get(run_mission(_dispersed(program, kt[i], ki[i])))
        assert int(one.status) == int(batch.status[i])
        np.testing.assert_array_equal(np.asarray(one.log.index), np.asarray(batch.log.index[i]))
        bound = int(np.sum(batch.log.steps[i])) * rtol
        gaps = _relative_gaps(one, batch, i)
        worst = max(worst, max(gaps.values()) / bound)
        for name, gap in gaps.items():
            assert gap < bound, (i, name, gap, bound)
    print(f"adaptive steps: worst batched/unbatched gap = {worst:.3g} N rtol")


def _fixed_step_program(step):
    """The bundled deck up to E7 (liftoff to the end of the first stage-4 burn, where S1 is fired or
    superseded) with constant steps of ``step`` [s] and no output grid."""
    import dataclasses

    spec = load_deck(DECK)
    names = [e.name for e in spec.events]
    events = spec.events[: names.index("E7") + 1]
    return build_mission(dataclasses.replace(
        spec, events=events, output=dataclasses.replace(spec.output, dt=0.0),
        solver=dataclasses.replace(spec.solver, fixed_step=step)))


FIXED_STEP = 1.0  # [s]: the longest phase (the 1500 s parking coast) takes 1500 steps


FIXED_STEP_RTOL = 2.6e-11  # batched vs unbatched with constant steps, relative (measured 8.7e-12)


def test_fixed_step_batch_equals_one_by_one():
    """With constant steps every member takes the same steps whatever the rounding, so batched and
    unbatched runs agree to the last-bit rounding carried through the flight (event times and final states),
    unlike the adaptive case. Measured 8.7e-12 relative at most (r; event times 6.0e-12), bound 3x that: the
    PEG/UPFG stage-2 guidance (three cold-started passes per evaluation) carries the batched kernels' last-bit
    differences about 10x further than the open-loop zero-lift stage 2 did (6.3e-13 with that deck), so the
    issue's 1e-12 holds for the paper's selection but not for the guided deck. Event times are still
    root-found (bisection to 1e-10 s + 1e-14 t). 16 dispersed samples, both S1 paths."""
    program = _fixed_step_program(FIXED_STEP)
    kt, ki = _factors(16)
    batch = jax.device_get(run_dispersed_rockets(program, kt, ki, thrust_from_event="E4"))
    assert np.all(np.asarray(batch.status) == 0)
    s1 = program.layout.event_names.index("S1")
    fired_s1 = np.asarray(batch.fired[:, s1])
    assert fired_s1.any() and not fired_s1.all(), "the batch must take both event paths"
    last = program.layout.event_names.index("E7")
    assert np.all(np.asarray(batch.fired[:, last]))
    worst = 0.0
    for i in range(16):
        one = jax.device_get(run_mission(_dispersed(program, kt[i], ki[i])))
        assert int(one.status) == 0
        np.testing.assert_array_equal(np.asarray(one.log.index), np.asarray(batch.log.index[i]))
        np.testing.assert_array_equal(np.asarray(one.log.steps), np.asarray(batch.log.steps[i]))
        gaps = _relative_gaps(one, batch, i)
        worst = max(worst, *gaps.values())
        for name, gap in gaps.items():
            assert gap < FIXED_STEP_RTOL, (i, name, gap)
    print(f"fixed steps: worst batched/unbatched gap = {worst:.3g}")


def test_notebook_executes(mission):
    """``notebooks/four_stage_mission.ipynb`` runs top to bottom (in this process, :mod:`notebook_kernel`: its flight
    of the bundled deck and its batch of 16 reuse the programs compiled for the fixture and the vmap test) and
    reports the fixture's orbits."""
    from notebook_kernel import NOTEBOOKS, execute, texts_and_images

    program, result = mission
    outputs, _ = texts_and_images(execute(NOTEBOOKS / "four_stage_mission.ipynb"))
    k5 = _slot_of(program, result, "E5")
    apo, peri = (float(result.log.summary_plus[k][k5]) / 1e3 for k in ("apoapsis_altitude", "periapsis_altitude"))
    assert f"parking orbit: {apo:.2f} x {peri:.2f} km" in outputs, outputs
    assert "final orbit:" in outputs and outputs.count("S1 fired:") == 16


def test_readme_front_door_example_runs_as_printed(mission, monkeypatch):
    """The README's first Python block ("Using it from Python"), run from the repository root through the
    package's front door: it flies the bundled mission (the program this module's fixture compiled) to the same
    event times, bit for bit, and every study verb it names is there."""
    from pathlib import Path

    import flightsim_jax as fs

    root = Path(__file__).resolve().parents[1]
    text = (root / "README.md").read_text()
    section = text[text.index("## Using it from Python"):]
    start = section.index("```python\n") + len("```python\n")
    block = section[start:section.index("```\n", start)]
    monkeypatch.chdir(root)
    names = {}
    exec(compile(block, "README.md", "exec"), names)  # noqa: S102 - the README's own example
    program, result = mission
    want = dict(zip(program.layout.event_names, np.asarray(result.event_time).tolist()))
    assert names["event_times"].keys() == want.keys()
    assert all(names["event_times"][k] == want[k] or (np.isnan(want[k]) and np.isnan(names["event_times"][k]))
               for k in want)
    for verb in ("run_study", "deck_lincov", "target", "optimize", "sensitivities"):
        assert callable(getattr(fs, verb)) and verb in block
