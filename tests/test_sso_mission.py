"""The second bundled mission, ``two_stage_sso.toml`` (a two-stage launcher from Vandenberg to a 500 km
sun-synchronous circle, stage 2 on UPFG to cut-off), and the four-stage deck with its stage 3 on UPFG to cut-off.

The insertion requirements are the mission's (0.5 km of both apsides, 0.01 deg of the plane), not error models: the
guidance's own error model is checked in ``tests/test_ascent_terminal.py``. The population (2000 samples) is flown
by ``benchmarks/bench_sso_population.py``."""

import dataclasses
import math
from importlib import resources

import numpy as np
import pytest

from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.gnc.peg import AscentGuidance, orbit_normal
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.mission.spec import SlotInput

MISSIONS = resources.files("flightsim_jax") / "missions"
R_EQ = 6378137.0


def _insertion(program, result, cut_off="E5"):
    """Apsis altitudes [km] and inclination [deg] at t⁺ of the cut-off, and the orbit normal there (ECI)."""
    k = program.layout.event_names.index(cut_off)
    y, summary, fired = result.log.at(k, "plus")
    assert bool(fired)
    h = np.cross(np.asarray(y.r), np.asarray(y.v))
    return (float(summary["periapsis_altitude"]) / 1e3, float(summary["apoapsis_altitude"]) / 1e3,
            math.degrees(float(summary["inclination"])), h / np.linalg.norm(h))


@pytest.fixture(scope="module")
def sso():
    program = build_mission(load_deck(MISSIONS / "two_stage_sso.toml").without_output_grid())
    return program, run_mission(program)


def test_sso_nominal_insertion(sso):
    """Nominal: every event fires in order (F4 on UPFG's t_go, not a backup), the cut-off puts the stage on the
    500 km circle within 0.5 km of both apsides (measured 499.969 x 499.997 km) and on the plane of [plane] within
    0.01 deg (measured 2e-5 deg): the plane whose normal input processing computed from the launch site at
    liftoff, which contains the site then (checked here from the Earth model's site position)."""
    program, result = sso
    assert int(result.status) == 0
    names = program.layout.event_names
    assert [names[i] for i in np.asarray(result.log.index) if i >= 0] == ["E1", "E2", "E3", "F4", "E5", "E6"]
    terminal = float(result.event_time[names.index("E5")] - result.event_time[names.index("F4")])
    assert 7.0 < terminal < 9.0  # F4 on t_go = 8 s, then about 8 s of thrust to the cut-off
    hp, ha, inclination, normal = _insertion(program, result)
    print("E5 apsides [km]", hp, ha, "inclination [deg]", inclination)
    assert abs(hp - 500.0) < 0.5 and abs(ha - 500.0) < 0.5
    k3 = names.index("E3")
    (i,) = [i for i, c in enumerate(program.table.guidance.candidates) if isinstance(c, AscentGuidance)]
    table = program.table.guidance.candidates[i]
    target = np.asarray(orbit_normal(table.target_inclination[k3], table.target_raan[k3]))
    assert math.degrees(float(table.target_inclination[k3])) == pytest.approx(97.40, abs=1e-12)
    plane_error = math.degrees(math.acos(min(1.0, float(normal @ target))))
    print("plane error [deg]", plane_error)
    assert plane_error < 0.01
    site = np.asarray(program.y0.r)
    assert abs(float(site @ target)) < 1e-9 * np.linalg.norm(site)  # the plane through the site at liftoff


def _stage_3_on_upfg(spec):
    """The four-stage deck with stage 3 (E4) on UPFG instead of velocity-required steering: stage 2's UPFG (E3) kept
    on, its burning stage moved to stage 3, to the same 185 km circle in the current plane; and its terminal phase
    (F5) on UPFG's own (the thrust frozen along v_go)."""
    events = list(spec.events)
    target = dict(target_radius=6563137.0, target_speed=7793.15210744365, target_flight_path_angle=0.0)
    for k, e in enumerate(events):
        if e.name == "E4":
            guidance = SlotInput("ascent", dict(stage=1))  # E3's UPFG (targets and stage tables), on its stage 3
        elif e.name == "F5":
            guidance = SlotInput("ascent_terminal", dict(target, q_eci_ref="event_v_go", thrust=445.0e3, isp=316.0))
        else:
            continue
        events[k] = dataclasses.replace(e, inputs={**e.inputs, "guidance": guidance})
    return dataclasses.replace(spec, events=tuple(events))


def test_four_stage_deck_with_stage_3_on_upfg():
    """The bundled four-stage deck with stage 3 on UPFG to cut-off reaches the 185 km parking circle within 0.5 km
    of both apsides (measured 184.99 x 185.01 km; the deck as bundled, on velocity-required steering: 185.12 x
    184.90 km)."""
    spec = _stage_3_on_upfg(load_deck(MISSIONS / "four_stage.toml").without_output_grid())
    program = build_mission(spec)
    result = run_mission(program)
    assert int(result.status) == 0
    hp, ha, _, _ = _insertion(program, result)
    print("E5 apsides [km]", hp, ha)
    assert abs(hp - 185.0) < 0.5 and abs(ha - 185.0) < 0.5
