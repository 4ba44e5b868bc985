"""Input processing: bad decks are refused before anything is compiled, naming the field."""

import copy
import tomllib
from importlib import resources

import pytest

from flightsim_jax import InputError
from flightsim_jax.cli import main
from flightsim_jax.executive import trajectory
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import load_deck, parse_deck

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")


@pytest.fixture(scope="module")
def deck():
    return tomllib.loads(DECK.read_text())


@pytest.fixture(autouse=True)
def no_compile(monkeypatch):
    """Any attempt to run the executive during input processing fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("the executive was called: input errors must come before any compile")

    monkeypatch.setattr(trajectory, "_run", refuse)


def _refused(deck, edit, *fragments):
    d = copy.deepcopy(deck)
    edit(d)
    with pytest.raises(InputError) as err:
        build_mission(parse_deck(d))
    for f in fragments:
        assert f in str(err.value), str(err.value)
    return str(err.value)


def test_bundled_deck_is_valid(deck, capsys):
    spec = parse_deck(deck)
    program = build_mission(spec)
    assert program.layout.event_names[:2] == ("E1", "E2") and program.layout.event_names[-1] == "E10"
    assert main(["validate", str(DECK)]) == 0
    assert "valid" in capsys.readouterr().out


def test_unknown_slot(deck):
    _refused(deck, lambda d: d["events"][1]["inputs"].update({"warp_drive": {"model": "null"}}),
             "events[1] (E2)", "unknown slot 'warp_drive'")


def test_unknown_model(deck):
    _refused(deck, lambda d: d["events"][1]["inputs"]["guidance"].update(model="magic"),
             "events[1] (E2).guidance.model", "unknown guidance model 'magic'")


def test_unknown_parameter(deck):
    _refused(deck, lambda d: d["events"][0]["inputs"]["propulsion"].update(thrust_sl=1.0),
             "events[0] (E1).propulsion.thrust_sl", "unknown parameter of RocketEngine")


def test_missing_parameter(deck):
    _refused(deck, lambda d: d["events"][0]["inputs"]["propulsion"].pop("isp_vac"),
             "events[0] (E1).propulsion.isp_vac: missing", "RocketEngine")


def test_unknown_quantity(deck):
    _refused(deck, lambda d: d["events"][2]["criteria"][0].update(quantity="fuel_left"),
             "events[2] (E3).criteria[0].quantity", "unknown quantity 'fuel_left'")


def test_first_event_not_ordered_primary(deck):
    _refused(deck, lambda d: d["events"][0].update({"class": "roving_primary"}), "events:", "ordered primary")


def test_reference_to_missing_event(deck):
    _refused(deck, lambda d: d["events"][1]["criteria"][0].update(since="E0"),
             "events[1] (E2).criteria[0].since: unknown event name 'E0'")


def test_wrong_shape(deck):
    _refused(deck, lambda d: d["events"][0]["inputs"]["mass"].update(payload_mass=[1500.0, 2.0]),
             "events[0] (E1).mass.payload_mass: must have shape ()")


@pytest.mark.parametrize("event,slot,field,value,message", [
    (0, "mass", "payload_mass", -10.0, "must be >= 0"),
    (0, "propulsion", "isp_vac", -265.0, "must be > 0"),
    (2, "propulsion", "isp_vac", -302.0, "must be > 0"),  # a parameter changed at a later event, model unchanged
    (0, "aerodynamics", "area", -21.0, "must be > 0"),
    (3, "mass", "stage", -1, "must be an index 0 ... 3"),
])
def test_implausible_sign(deck, event, slot, field, value, message):
    """A model's own check is restated under the deck path, with the event: ``events[2] (E3).propulsion.isp_vac``."""
    name = deck["events"][event]["name"]
    _refused(deck, lambda d: d["events"][event]["inputs"][slot].update({field: value}),
             f"events[{event}] ({name}).{slot}.{field}: {message}")


def test_non_monotonic_table(deck):
    _refused(deck, lambda d: d["tables"]["cd_launch"].update(breakpoints=[0.0, 0.6, 0.5, 1.1, 1.3, 2.0, 3.0, 5.0, 10.0]),
             "tables.cd_launch.breakpoints", "strictly increasing")


def test_unknown_key_and_event_class(deck):
    _refused(deck, lambda d: d["events"][3].update(jetison=True), "events[3].jetison: unknown key",
             "did you mean 'jettison'?")
    _refused(deck, lambda d: d["events"][3].update({"class": "primary"}), "events[3] (E4).class",
             "unknown event class 'primary'")


@pytest.mark.parametrize("edit,field,suggestion", [
    (lambda d: d["events"][2]["criteria"][0].update(quantity="propelant"), "events[2] (E3).criteria[0].quantity",
     "propellant"),
    (lambda d: d["events"][1]["inputs"]["guidance"].update(model="zero_lft"), "events[1] (E2).guidance.model",
     "zero_lift"),
    (lambda d: d["events"][1]["inputs"].update(guidnce={"model": "zero_lift"}), "events[1] (E2).guidnce", "guidance"),
    (lambda d: d["events"][2]["inputs"]["propulsion"].update(isp_vca=300.0), "events[2] (E3).propulsion.isp_vca",
     "isp_vac"),
    (lambda d: d["events"][0]["inputs"]["aerodynamics"].update(cd="cd_lanch"), "events[0] (E1).aerodynamics.cd",
     "cd_launch"),
    (lambda d: d["events"][6]["criteria"][0].update(since="E55"), "events[6] (E6).criteria[0].since", "E5"),
    (lambda d: d["events"][2]["criteria"][0].update(direction="falling_"), "events[2] (E3).criteria[0].direction",
     "falling"),
    (lambda d: d["solver"].update(solver="tsit"), "solver.solver", "tsit5"),
    (lambda d: d["initial"].update(latitude=28.0), "initial.latitude", "latitude_deg"),
    (lambda d: d.update(solvr={}), "solvr", "solver"),
    (lambda d: d["tables"]["cd_launch"].update(value=[0.3]), "tables.cd_launch.value", "values"),
])
def test_did_you_mean(deck, edit, field, suggestion):
    _refused(deck, edit, f"{field}:", f"did you mean '{suggestion}'")


@pytest.mark.parametrize("edit,message", [
    (lambda d: d["solver"].update(rtol="tight"), "solver.rtol: expected a number > 0, got 'tight'"),
    (lambda d: d["solver"].update(rtol=0.0), "solver.rtol: expected a number > 0, got 0.0"),
    (lambda d: d["output"].update(dt=-1.0), "output.dt: expected a number >= 0, got -1.0"),
    (lambda d: d["initial"].update(latitude_deg=91.0), "initial.latitude_deg: expected a latitude within [-90, 90]"),
    (lambda d: d["events"][5]["criteria"][1].update(target=float("nan")), "events[5] (E5).criteria[1].target: "
     "expected a finite number, got nan"),
    (lambda d: d["events"][1].update(inputs="none"), "events[1] (E2).inputs: expected a table, got 'none'"),
    (lambda d: d["events"][0]["inputs"]["mass"].update(dry_masses=[72000.0, "7000", 3000.0, 2000.0]),
     "events[0] (E1).mass.dry_masses: expected a number or an array of numbers"),
    (lambda d: d["events"][0]["inputs"]["propulsion"].update(thrust_vac="cd_launch"),
     "events[0] (E1).propulsion.thrust_vac: expected a number or an array of numbers, got 'cd_launch'"),
    (lambda d: d["events"][0]["inputs"]["aerodynamics"].update(cd=0.3),
     "events[0] (E1).aerodynamics.cd: expected a table name or {breakpoints = [...], values = [...]}"),
])
def test_wrong_type_or_range(deck, edit, message):
    """The issue's cases and their kin: a clear message, path first, what was expected, what was given."""
    _refused(deck, edit, message)


def test_validate_prints_the_field_not_a_traceback(deck, tmp_path, capsys):
    """``flightsim validate`` on ``rtol = "tight"``: exit status 2 and one line naming solver.rtol."""
    text = DECK.read_text().replace("rtol = 1e-9", 'rtol = "tight"', 1)
    assert 'rtol = "tight"' in text
    p = tmp_path / "tight.toml"
    p.write_text(text)
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "error: solver.rtol: expected a number > 0, got 'tight'", err


def test_bad_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[mission\nname = 1")
    with pytest.raises(InputError, match="not valid TOML"):
        load_deck(p)
    with pytest.raises(InputError, match="no such deck file"):
        load_deck(tmp_path / "missing.toml")
    assert main(["validate", str(tmp_path / "missing.toml")]) == 2
