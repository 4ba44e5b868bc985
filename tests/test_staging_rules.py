"""Stage bookkeeping of a staged mass model, checked by input processing before anything is compiled.

:class:`~flightsim_jax.vehicle.mass.StagedMass` counts as propellant ``m - burnout_mass()``, where the burnout
mass assumes every stage below ``stage`` is gone; the mass drops only at an event with ``jettison = true``, by
the model in force before the event (it drops the burning stage, dry mass and any propellant left). The stage
index and the jettisons must therefore move together: a stage change without a jettison counts the dropped
stage's dry mass as propellant of the next (the bundled deck's E3: 182 t instead of 110 t); a jettison without
a stage change leaves a negative propellant (-72 t at E3) and the next burnout criterion fires at once.
"""

import copy
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from flightsim_jax import InputError
from flightsim_jax.executive import phase, trajectory
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck, parse_deck

MISSIONS = resources.files("flightsim_jax").joinpath("missions")
DECK = MISSIONS.joinpath("four_stage.toml")
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def deck():
    data = tomllib.loads(DECK.read_text())
    data.pop("targeting", None)  # read by `flightsim target` only
    return data


@pytest.fixture(autouse=True)
def nothing_compiles(monkeypatch):
    """Input errors come before any compile: reaching the executive or a solve fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("the executive or a solve was reached: input errors must come before any compile")

    for target, name in ((trajectory, "_run"), (trajectory, "evaluate"), (phase, "_solve")):
        monkeypatch.setattr(target, name, refuse)


def _event(deck, name):
    return next(e for e in deck["events"] if e["name"] == name)


def _refused(deck, edit):
    d = copy.deepcopy(deck)
    edit(d)
    with pytest.raises(InputError) as err:
        build_mission(parse_deck(d))
    return str(err.value)


def _builds(deck, edit):
    d = copy.deepcopy(deck)
    edit(d)
    return build_mission(parse_deck(d))


# --- the bundled and test decks --------------------------------------------------------------------


@pytest.mark.parametrize("name, jettisons", [("four_stage.toml", 3), ("four_stage_paper.toml", 3),
                                             ("four_stage_6dof.toml", 0)])  # 6DOF: variable mass, delta_mass drops
def test_bundled_decks_build(name, jettisons):
    program = build_mission(load_deck(MISSIONS.joinpath(name)))
    assert int(program.jettison.sum()) == jettisons  # stages 1-3 dropped; stage 4 stays with the payload


@pytest.mark.parametrize("path", sorted(DATA.glob("*.toml")), ids=lambda p: p.name)
def test_test_decks_build(path):
    build_mission(load_deck(path))


# --- a stage change and a jettison go together -----------------------------------------------------


def test_stage_change_without_jettison_is_refused(deck):
    msg = _refused(deck, lambda d: _event(d, "E3").pop("jettison"))
    assert msg.startswith("events[2] (E3).jettison: "), msg
    assert "from 0 to 1" in msg and "without a jettison" in msg and "jettison = true" in msg, msg


def test_jettison_without_stage_change_is_refused(deck):
    msg = _refused(deck, lambda d: _event(d, "E3")["inputs"]["mass"].pop("stage"))
    assert msg.startswith("events[2] (E3).mass.stage: "), msg
    assert "jettison = true" in msg and "stage = 1" in msg, msg


def test_jettison_of_a_slot_input_removed_names_the_stage(deck):
    """E3's mass input removed altogether: the stage stays 0 at a jettison; the message names the mass input."""
    msg = _refused(deck, lambda d: _event(d, "E3")["inputs"].pop("mass"))
    assert msg.startswith("events[2] (E3).mass.stage: "), msg


def test_stage_skipped_is_refused(deck):
    msg = _refused(deck, lambda d: _event(d, "E3")["inputs"]["mass"].update(stage=2))
    assert msg.startswith("events[2] (E3).mass.stage: "), msg
    assert "from 0 to 2" in msg and "one stage" in msg, msg


def test_stage_going_back_is_refused(deck):
    def edit(d):
        _event(d, "E4")["inputs"]["mass"]["stage"] = 0
        del _event(d, "E4")["jettison"]

    msg = _refused(deck, edit)
    assert msg.startswith("events[3] (E4).mass.stage: "), msg
    assert "from 1 to 0" in msg, msg


def test_stage_change_at_a_later_event_without_jettison_is_refused(deck):
    """The stage index set at an event that is not the jettison (E2, before E3's jettison)."""
    msg = _refused(deck, lambda d: _event(d, "E2")["inputs"].update(mass={"stage": 1}))
    assert msg.startswith("events[1] (E2).jettison: "), msg


def test_jettison_of_the_last_stage_is_refused(deck):
    """The last stage (index 3 of 4) cannot be dropped: no configuration is left with a burning stage."""
    msg = _refused(deck, lambda d: _event(d, "E9").update(jettison=True))
    assert msg.startswith("events[11] (E9).jettison: "), msg
    assert "last stage" in msg, msg


def test_stage_beyond_the_stack_is_refused(deck):
    def edit(d):
        _event(d, "E9").update(jettison=True)
        _event(d, "E9")["inputs"]["mass"] = {"stage": 4}

    msg = _refused(deck, edit)
    assert msg.startswith("events[11] (E9).mass.stage: "), msg


def test_jettison_at_the_first_event_is_refused(deck):
    """The first event's state jumps are never applied (its phase has zero length): nothing to drop there."""
    msg = _refused(deck, lambda d: d["events"][0].update(jettison=True))
    assert msg.startswith("events[0] (E1).jettison: "), msg


@pytest.mark.parametrize("field, value", [("delta_mass", 100.0), ("delta_v", [0.0, 10.0, 0.0])])
def test_a_jump_at_the_first_event_is_refused(deck, field, value):
    """Nor its delta_mass or delta_v: the executive skips the first event's t⁰ jumps (``apply = hit & ~first``), so
    a deck giving one would fly as if it did not."""
    msg = _refused(deck, lambda d: d["events"][0].update({field: value}))
    assert msg.startswith(f"events[0] (E1).{field}: ") and "not applied" in msg, msg


def test_first_stage_other_than_zero_needs_the_initial_mass(deck):
    """Without ``initial.mass_kg`` the flight starts at the liftoff mass, every stage loaded: it starts on stage 0."""
    def edit(d):
        d["events"][0]["inputs"]["mass"]["stage"] = 1
        for e in d["events"][1:]:
            e.pop("jettison", None)
            e.get("inputs", {}).pop("mass", None)

    msg = _refused(deck, edit)
    assert msg.startswith("events[0] (E1).mass.stage: ") and "initial.mass_kg" in msg, msg

    def with_mass(d):
        edit(d)
        d["initial"]["mass_kg"] = 168500.0

    _builds(deck, with_mass)


def test_jettison_needs_stages_before_the_event(deck):
    """The jump runs the mass model in force before the event's inputs: a rigid body selected before a staged
    model's event has nothing to drop there."""
    def edit(d):
        d["initial"]["mass_kg"] = 600000.0
        d["events"][0]["inputs"]["mass"] = {"model": "rigid", "inertia": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]}
        _event(d, "E3")["inputs"]["mass"] = {"model": "staged", "dry_masses": [7000.0, 3000.0, 2000.0],
                                             "propellant_masses": [110000.0, 35000.0, 10000.0],
                                             "payload_mass": 1500.0, "stage": 0}
        for name in ("E4", "E5"):
            _event(d, name)["inputs"]["mass"]["stage"] -= 1
    msg = _refused(deck, edit)
    assert msg.startswith("events[2] (E3).jettison: ") and "'rigid'" in msg, msg


def test_staged_to_rigid_at_a_jettison_builds(deck):
    """Leaving the staged model at a jettison: the jump drops the burning stage (the model in force before)."""
    def edit(d):
        d["initial"]["mass_kg"] = 620500.0  # the liftoff mass (a switched mass model gives none)
        _event(d, "E5")["inputs"]["mass"] = {"model": "rigid", "burnout_mass": 3500.0,  # payload + stage-4 dry
                                             "inertia": [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]}

    program = _builds(deck, edit)
    assert bool(program.jettison[5])
