"""``flightsim validate`` checks the sections only the study commands read, with the studies' own parsers and
path checks, so that a deck it calls valid is one ``montecarlo``, ``lincov``, ``target`` and ``optimize`` accept
(and a deck it refuses, they refuse with the same message). Nothing is compiled; the small study deck
``tests/data/burn_to_apoapsis.toml`` is the base."""

from pathlib import Path

import pytest

from flightsim_jax import InputError
from flightsim_jax.cli import main
from flightsim_jax.executive import phase, trajectory
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.studies import dispersions, targeting

BASE = (Path(__file__).parent / "data" / "burn_to_apoapsis.toml").read_text()

TARGETING = """
[targeting]
[[targeting.vary]]
path = "events.MECO.criteria[0].target"
scale = 1.0e4
[[targeting.achieve]]
quantity = "apoapsis_altitude"
event = "APO"
desired = 2.0e6
tolerance = 1.0
"""

OPTIMIZATION = """
[optimization]
[optimization.objective]
sense = "maximize"
quantity = "mass"
event = "APO"
[[optimization.vary]]
path = "events.IGN.guidance.pitch_deg"
scale = 1.0
[[optimization.constraint]]
quantity = "apoapsis_altitude"
event = "APO"
lower = 1.9e6
tolerance = 1.0
"""


@pytest.fixture(autouse=True)
def nothing_compiles(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the executive or a solve was reached: validate compiles nothing")

    for target, name in ((trajectory, "_run"), (trajectory, "evaluate"), (phase, "_solve")):
        monkeypatch.setattr(target, name, refuse)


def _deck(tmp_path, text, name="deck.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _validate(capsys, *argv):
    rc = main(["validate", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_good_deck_passes_with_its_sections_listed(tmp_path, capsys):
    rc, out, err = _validate(capsys, _deck(tmp_path, BASE + TARGETING + OPTIMIZATION))
    assert rc == 0, err
    assert "valid" in out and "dispersions: 4" in out, out
    assert "targeting: 1 varies, 1 achieves" in out and "optimization: 1 varies, 1 constraints" in out, out


def test_dispersion_of_a_value_the_deck_does_not_give_is_refused(tmp_path, capsys):
    """MECO selects the null engine and gives no thrust: nothing there to disperse."""
    text = BASE.replace('path = "events.IGN.propulsion.isp_vac"', 'path = "events.MECO.propulsion.thrust_vac"')
    deck = _deck(tmp_path, text)
    rc, out, err = _validate(capsys, deck)
    assert rc == 2 and "valid" not in out, out
    assert err.startswith("error: dispersions[1].path: events.MECO.propulsion.thrust_vac: not given at events[1] "
                          "(MECO).propulsion"), err
    with pytest.raises(InputError) as study:  # the Monte Carlo study's own refusal (before any build)
        dispersions.prepare(load_deck(deck))
    assert err == f"error: {study.value}\n"


def test_dispersion_of_an_unknown_event_is_refused(tmp_path, capsys):
    rc, _, err = _validate(capsys, _deck(tmp_path, BASE.replace("events.IGN.guidance.pitch_deg",
                                                               "events.IGNITION.guidance.pitch_deg")))
    assert rc == 2 and err.startswith("error: dispersions[2].path: events.IGNITION.guidance.pitch_deg: no event "
                                      "'IGNITION'"), err


def test_targeting_vary_and_achieve_are_checked(tmp_path, capsys):
    deck = _deck(tmp_path, BASE + TARGETING.replace("criteria[0].target", "criteria[2].target"))
    rc, _, err = _validate(capsys, deck)
    assert rc == 2 and err.startswith("error: targeting.vary[0].path: events.MECO.criteria[2].target: "), err
    with pytest.raises(InputError) as study:
        spec = load_deck(deck)
        targeting.prepare(spec, targeting.problem_from_deck(spec.targeting))
    assert err == f"error: {study.value}\n"
    rc, _, err = _validate(capsys, _deck(tmp_path, BASE + TARGETING.replace('event = "APO"', 'event = "APX"')))
    assert rc == 2 and err.startswith("error: targeting.achieve[0].event: unknown event 'APX'"), err
    rc, _, err = _validate(capsys, _deck(tmp_path, BASE + TARGETING.replace("scale = 1.0e4", "scale = -1.0")))
    assert rc == 2 and err.startswith("error: targeting.vary[0].scale: "), err


def test_optimization_constraint_is_checked(tmp_path, capsys):
    text = BASE + OPTIMIZATION.replace("lower = 1.9e6", "lower = 1.9e6\nequal = 2.0e6")
    rc, _, err = _validate(capsys, _deck(tmp_path, text))
    assert rc == 2 and err.startswith("error: optimization.constraint[0]: give either equal or lower/upper"), err
    text = BASE + OPTIMIZATION.replace('path = "events.IGN.guidance.pitch_deg"',
                                       'path = "events.IGN.guidance.pitch_deg"\nlower = 5.0')
    rc, _, err = _validate(capsys, _deck(tmp_path, text))
    assert rc == 2 and err.startswith("error: optimization.vary[0]: the bounds [5.0, None] exclude"), err


def test_resolve_probes_the_paths_as_the_studies_do(tmp_path, capsys):
    """The stage index is given in the deck (the cheap check passes) but is an integer: only resolving the path
    through input processing, as the study does, refuses it."""
    text = BASE.replace('path = "events.IGN.propulsion.thrust_vac"', 'path = "events.IGN.mass.stage"')
    deck = _deck(tmp_path, text)
    rc, _, err = _validate(capsys, deck)
    assert rc == 0, err
    rc, _, err = _validate(capsys, deck, "--resolve")
    assert rc == 2 and err.startswith("error: dispersions[0].path: events.IGN.mass.stage: cannot be varied"), err
