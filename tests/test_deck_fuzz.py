"""Fuzzed bad input: every field of the bundled deck in turn made wrong, each variant refused by an
:class:`InputError` naming the field (with its event), before anything is compiled — or, for the few
mutations that leave a valid deck, accepted and built.

The fields are enumerated from the decoded TOML of ``flightsim_jax/missions/four_stage.toml`` itself, so the
test follows the deck as it changes. Mutations of a field: a wrong type (a string for a number, a number for a
string, a table or an array for a scalar, a scalar for an array or table), a non-finite value, a negative
value, a non-integer for an integer, an array of the wrong length, and the field removed. Every variant
ends in exactly one of:

- refused: ``InputError`` whose message names the field's deck path (``events[2] (E3).propulsion.isp_vac``);
- refused where the field is used: an allow-listed dependency (:data:`DEPENDENT`), e.g. a removed shared table
  is refused at the parameter that names it, and the message says which input is missing;
- accepted: an allow-listed rule (:data:`ACCEPTED`, each with its reason), and the deck then builds.

Anything else (a traceback, an error naming another field, a silently accepted variant) fails the test.

Building is not flying right (issue 24): the accepted variants of the mass, staging, criteria, event-class and
propulsion fields (:data:`FLOWN`) are flown to the parking-orbit insertion E5, and their mass balance, event sequence,
event times and status checked against a reference model built from the variant's deck
(:func:`test_accepted_variants_fly_right`).
"""

import copy
import dataclasses
import math
import os
import re
import resource
import time
import tomllib
from collections import Counter
from importlib import resources

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax.environment.earth import ecef_from_eci
from flightsim_jax.executive import phase, trajectory
from flightsim_jax.executive.trajectory import run_mission
from flightsim_jax.mission import build
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.registry import DEFAULTS, MODELS
from flightsim_jax.studies import dispersions
from flightsim_jax.vehicle.mass import StagedMass
from flightsim_jax.vehicle.propulsion import G0, NullPropulsion, RocketEngine

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
TABLE = {"breakpoints": [0.0, 1.0], "values": [1.0, 2.0]}  # a well-formed table, where a scalar belongs

ACCEPTED = {
    # (generic deck path pattern, mutation): why the variant is a valid deck
    ("mission", "removed"): "[mission] is optional metadata (the name defaults to the file name)",
    ("mission.*", "removed"): "mission name and description are optional metadata",
    ("initial.latitude_deg", "negative"): "southern latitudes are latitudes",
    ("initial.longitude_deg", "negative"): "longitude: any real",
    ("initial.altitude_m", "negative"): "a launch site may lie below the ellipsoid",
    ("initial.velocity_ned[*]", "negative"): "a velocity component has either sign",
    ("initial.euler_deg", "removed"): "optional: the body axes default to NED (roll, pitch, yaw 0)",
    ("initial.euler_deg[*]", "negative"): "an Euler angle has either sign",
    ("solver", "removed"): "every solver setting has a default (SolverSpec)",
    ("solver.*", "removed"): "every solver setting has a default (SolverSpec)",
    ("output", "removed"): "the output request has defaults (OutputSpec)",
    ("output.*", "removed"): "the output request has defaults (OutputSpec)",
    ("events[*].description", "removed"): "an event's description is optional",
    ("dispersions", "removed"): "[[dispersions]] is optional (studies only; flightsim run ignores it)",
    ("dispersions[*].shared", "removed"): "optional: an array input then gets a draw per element",
    ("events[*].class", "removed"): "the class defaults to ordered_primary (the sequence stays valid)",
    ("events[*].criteria[*].direction", "removed"): "optional: rising",
    ("events[*].criteria[*].scale", "removed"): "optional: 1",
    ("events[*].criteria[*].since", "removed"): "optional: the quantity itself, not its change since an event",
    ("events[*].inputs.*.*_deg", "negative"): "an angle has either sign",
    ("events[*].inputs.guidance.target_flight_path_angle", "negative"): "a flight-path angle has either sign",
    ("events[*].inputs.*.q_eci_ref", "removed"): "the attitude reference defaults to the launch frame",
}
"""Mutations that leave a valid deck, by (generic path, mutation), with the reason. More accepted classes
depend on the deck's content and are decided by :func:`_expect_accepted`: a negated criterion target (any real,
but for a terminal threshold on ``guidance.t_go``, which must be positive), a parameter removed that has a
default or a value in force, a model line removed where that model is in force already, a negated breakpoint
that leaves the breakpoints increasing, and an inline table where a table name was given."""

DEPENDENT = {
    # (generic deck path pattern, mutation): (what the message must name instead, why)
    ("tables.*", "removed"): "refused at the parameter naming the table, saying tables.NAME is not defined",
    ("events[*].inputs.mass.*", "wrong_length"): "stage arrays must agree in length: the model names the one it "
                                          "checks against the other, in the same input",
}
"""Variants refused where the field's absence is first felt, not at the field itself."""

EITHER = {
    ("events[*].inputs", "removed"): "an event's inputs removed",
    ("events[*].inputs.*", "removed"): "a slot's input removed",
    ("events[*].inputs.*.model", "removed"): "a model selection removed",
}
"""Removing a model selection leaves the model in force (or the slot's default) in its place: the deck stays
valid unless a later input sets parameters that model lacks, or a criterion or output asks for a quantity only
the removed model provides. Either outcome is right; a refusal must then say which selection is missing
(``events[0] (E1).mass.model is not given``) or which quantity of the slot is unknown."""


def _mutations(value, in_table):
    """(kind, new value) pairs for one field; ``None`` as the new value removes it."""
    out = []
    if isinstance(value, bool):
        out += [("string", "yes"), ("number", 1.0), ("table", dict(TABLE)), ("list", [value])]
    elif isinstance(value, (int, float)):
        out += [("string", "fast"), ("table", dict(TABLE)), ("list", [value, value]), ("nan", math.nan),
                ("inf", math.inf)]
        if value >= 0:
            out.append(("negative", -value if value > 0 else -1.0))
        if isinstance(value, int):
            out.append(("fraction", value + 0.5))
    elif isinstance(value, str):
        out += [("number", 1.0), ("table", dict(TABLE)), ("list", [value])]
    elif isinstance(value, dict):
        out += [("string", "fast"), ("number", 1.0), ("list", [value])]
    elif isinstance(value, list):
        out += [("string", "fast"), ("number", 1.0)]
        if value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            out += [("table", {"x": 1.0}), ("wrong_length", value + [value[-1]])]
        else:
            out.append(("table", value[0] if value and isinstance(value[0], dict) else {"x": 1.0}))
    if in_table:
        out.append(("removed", None))
    return out


def _fields(node, path=()):
    """Every field of the decoded deck, as (path, value, parent is a table); elements of arrays included."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield path + (key,), value, isinstance(node, dict)
        if isinstance(value, (dict, list)):
            yield from _fields(value, path + (key,))


def _deck_path(deck, path):
    """The deck path the messages use: ``events[2] (E3).propulsion.isp_vac`` (no ``inputs``)."""
    out = ""
    for i, p in enumerate(path):
        if isinstance(p, int):
            out += f"[{p}]"
            if path[:1] == ("events",) and i == 1 and path[2:3] != ("name",) and len(path) > 2:
                out += f" ({deck['events'][p]['name']})"
        elif path[:1] == ("events",) and i == 2 and p == "inputs" and len(path) > 3:
            continue
        else:
            out += f".{p}" if out else p
    return out


def _generic(path):
    """The path with array indices as ``*``, slot inputs kept under ``inputs``: ``events[*].inputs.mass.stage``."""
    return "".join("[*]" if isinstance(p, int) else (f".{p}" if i else p) for i, p in enumerate(path))


def _matches(pattern, generic):
    """``pattern`` matches the generic path: ``[*]`` is an array index, any other ``*`` part of one key."""
    rx = re.escape(pattern.replace("[*]", "\0")).replace(r"\*", r"[^.\[]*").replace("\0", r"\[\*\]")
    return re.fullmatch(rx, generic) is not None


def _rule(table, path, kind):
    g = _generic(path)
    for (pattern, k), reason in table.items():
        if k == kind and _matches(pattern, g):
            return pattern, reason
    return None


def _names(message, field):
    """``message`` names ``field`` as a whole path (followed by ``:``, ``.``, ``[``, a space or the end)."""
    return re.search(re.escape(field) + r"($|[:.\[ )])", message) is not None


def _model_in_force(deck, k, slot):
    """The model name of ``slot`` after event ``k``'s inputs (None: the default)."""
    model = None
    for ev in deck["events"][: k + 1]:
        model = ev.get("inputs", {}).get(slot, {}).get("model", model)
    return model


def _expect_accepted(deck, path, kind):
    """Deck-dependent accepted classes (see :data:`ACCEPTED`), with the reason, or None."""
    value = _get(deck, path)
    if kind == "negative" and _matches("events[*].criteria[*].target", _generic(path)):
        criterion = _get(deck, path[:-1])
        if criterion["quantity"] == "guidance.t_go" and criterion.get("direction") == "falling":
            return None  # a terminal threshold: t_go falls to 0 at the cut-off, so it must be positive
        return "a target is any real (one already passed fires at once)"
    if kind == "table" and isinstance(value, str) and value in deck.get("tables", {}):
        return "an inline {breakpoints, values} table instead of a named one"
    if kind == "negative" and _matches("tables.*.breakpoints[*]", _generic(path)):
        bp = list(_get(deck, path[:-1]))
        bp[path[-1]] = -value if value > 0 else -1.0
        if all(b > a for a, b in zip(bp, bp[1:])):
            return "a negative breakpoint that keeps the breakpoints increasing"
    if kind != "removed" or path[:1] != ("events",) or len(path) != 5 or path[2] != "inputs":
        return None
    k, slot, key = path[1], path[3], path[4]
    if slot == "mass" and key == "stage" and k > 0:
        return None  # the stage index follows the jettisons: a later event's, removed, is refused (test_staging_rules.py)
    if key == "model":
        if _model_in_force(deck, k - 1, slot) == value:
            return "a model line removed where that model is in force already"
        return None
    cls = MODELS[slot].get(_model_in_force(deck, k, slot))
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls else {}
    name = key[:-4] if key.endswith("_deg") and key[:-4] in fields else key
    if name in fields and (fields[name].default is not dataclasses.MISSING
                           or fields[name].default_factory is not dataclasses.MISSING):
        return f"a parameter with a default ({cls.__name__}.{name})"
    if any(key in ev.get("inputs", {}).get(slot, {}) and _model_in_force(deck, j, slot) == _model_in_force(deck, k, slot)
           for j, ev in enumerate(deck["events"][:k])):
        return "a parameter given at an earlier event to the same model: that value stays in force"
    return None


def _get(node, path):
    for p in path:
        node = node[p]
    return node


def _set(node, path, value):
    for p in path[:-1]:
        node = node[p]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value


@pytest.fixture(scope="module")
def deck():
    data = tomllib.loads(DECK.read_text())
    data.pop("targeting", None)  # read by `flightsim target` only (build ignores it); its checks: test_targeting.py
    return data


@pytest.fixture
def nothing_compiles(monkeypatch):
    """Any solve, the compiled executive or the jitted vector field fails the variant: refusals come first."""

    def refuse(*args, **kwargs):
        raise AssertionError("the executive or a solve was reached: input errors must come before any compile")

    for target, name in ((diffrax, "diffeqsolve"), (trajectory, "_run"), (trajectory, "evaluate"),
                         (phase, "_solve")):
        monkeypatch.setattr(target, name, refuse)


@pytest.fixture
def shared_data_region(monkeypatch):
    """Build's data region (a deterministic function of its arguments, the costliest step after the abstract
    trace build already remembers) memoised on the exact values of those arguments, so that the many variants
    that differ outside the events' inputs share it. A variant it refuses is never memoised."""
    memo, original = {}, build._data_region

    def key(events, sel):
        leaves, treedef = jax.tree.flatten((sel.candidates, sel.selects, sel.given, sel.first_complete))
        return (tuple(e.name for e in events), str(treedef),
                tuple((type(x).__name__, np.asarray(x).dtype.str, np.shape(x), np.asarray(x).tobytes()) for x in leaves))

    def memoised(events, sel):
        k = key(events, sel)
        if k not in memo:
            memo[k] = original(events, sel)
        return memo[k]

    monkeypatch.setattr(build, "_data_region", memoised)
    return memo


def _classify(deck, path, kind, message):
    """How a refused variant names its field: "named", the DEPENDENT or EITHER class it falls in, or None."""
    field = _deck_path(deck, path if not isinstance(path[-1], int) or isinstance(_get(deck, path), dict) else path[:-1])
    if _names(message, field):
        return "refused, naming the field"
    dep = _rule(DEPENDENT, path, kind)
    if dep and _dependent_ok(deck, path, message, dep[0]):
        return f"refused where used: {dep[1]}"
    either = _rule(EITHER, path, kind)
    if either and _selection_missing(deck, path, message):
        return f"refused: {either[1]}, named where needed"
    return None


FUZZ_COUNTS = (1798, 1635, 163)
"""(variants tried, refused, accepted) for the bundled deck: pinned, so that a change of what input processing accepts
shows here (a change of the deck changes them too, on purpose)."""


def test_fuzzed_deck_fields(deck, nothing_compiles, shared_data_region):
    base = parse_deck(deck)
    build_mission(base)  # the bundled deck itself is valid
    counts, failures = Counter(), []
    t_start = time.perf_counter()
    for path, value, in_table in list(_fields(deck)):
        for kind, new in _mutations(value, in_table):
            counts["tried"] += 1
            variant = copy.deepcopy(deck)
            _set(variant, path, new)
            label = f"{_generic(path)} = {new!r} ({kind}) at {path}"
            accepted = _rule(ACCEPTED, path, kind)
            accepted = accepted[1] if accepted else _expect_accepted(deck, path, kind)
            either = _rule(EITHER, path, kind)
            try:
                spec = parse_deck(variant)
                dispersions.dispersions_from_deck(spec.dispersions)  # the [[dispersions]] tables, which studies parse
                program = None
                if repr(spec) != repr(base):  # an edit that changes nothing (a default removed) is the bundled deck
                    program = build_mission(spec)
                if _flown(deck, path):
                    _BUILT[(path, kind)] = program  # flown by test_accepted_variants_fly_right (None: the bundled deck)
            except InputError as err:
                if _flown(deck, path):
                    _BUILT[(path, kind)] = err
                how = _classify(deck, path, kind, str(err))
                if how is None:
                    failures.append(f"{label}: refused naming another field: {err}")
                elif accepted:
                    failures.append(f"{label}: refused, but allow-listed ({accepted}): {err}")
                else:
                    counts[how] += 1
                continue
            except Exception as err:  # noqa: BLE001 - the point: anything but InputError is a failure
                failures.append(f"{label}: {type(err).__name__}: {err}")
                continue
            if accepted:
                counts[f"accepted: {accepted}"] += 1
            elif either:
                counts[f"accepted: {either[1]}, the model in force (or the default) takes its place"] += 1
            else:
                failures.append(f"{label}: accepted")
    elapsed = time.perf_counter() - t_start
    refused = sum(v for k, v in counts.items() if k.startswith("refused"))
    accepted_n = sum(v for k, v in counts.items() if k.startswith("accepted"))
    print(f"\n{counts['tried']} variants tried in {elapsed:.1f} s (load {os.getloadavg()}): {refused} refused, "
          f"{accepted_n} accepted; data regions built: {len(shared_data_region)}")
    for k, v in sorted(counts.items()):
        print(f"  {v:4d}  {k}")
    if os.environ.get("FUZZ_FAILURES"):
        with open(os.environ["FUZZ_FAILURES"], "w") as fh:
            fh.write("\n".join(failures))
    assert not failures, f"{len(failures)} of {counts['tried']} variants mishandled:\n" + "\n".join(failures)
    assert counts["tried"] == refused + accepted_n
    assert (counts["tried"], refused, accepted_n) == FUZZ_COUNTS
    assert refused > 5 * accepted_n  # the allow-list stays small


def _selection_missing(deck, path, msg):
    """A refusal after a model selection was removed names it (``... .mass.model not given``) or a quantity of
    that slot; after a jettison's inputs were removed, the stage index the jettison needs (``... .mass.stage``)."""
    k = path[1]
    event = re.escape(f"events[{k}] ({deck['events'][k]['name']})")
    slot = path[3] if len(path) > 3 else r"\w+"
    return (re.search(event + rf"\.{slot}\.model is not given", msg) is not None
            or (len(path) > 3 and f"unknown quantity '{slot}." in msg)
            or (deck["events"][k].get("jettison", False) and re.match(event + r"\.mass\.stage: ", msg) is not None))


def _dependent_ok(deck, path, msg, pattern):
    """A refusal of a field at its first use names what is wrong (see :data:`DEPENDENT`)."""
    if pattern == "tables.*":
        return re.search(rf"tables\.{re.escape(path[1])} is not defined", msg) is not None
    k = path[1]
    return msg.startswith(f"events[{k}] ({deck['events'][k]['name']}).{path[3]}.")


# --- issue 24: "it builds" is not "it is right": the accepted variants of mass, staging and criteria, flown ----------

FLOWN = ("events[*].inputs.mass", "events[*].inputs.mass.*", "events[*].jettison", "events[*].delta_mass",
         "events[*].criteria", "events[*].criteria[*]", "events[*].criteria[*].*", "events[*].class",
         "events[*].inputs.propulsion", "events[*].inputs.propulsion.*")
"""The fields whose accepted variants :func:`test_accepted_variants_fly_right` flies (generic paths, as the rules above
name them): the mass model (stack, stage index), the staging jumps, the criteria and event classes (what ends each
phase, which events are monitored), and the propulsion inputs (the mass flow: the propellant the mass model says is
burned). An event's whole ``inputs`` removed counts where they hold the mass or the propulsion slot."""

_BUILT = {}
"""(path, mutation) -> what :func:`test_fuzzed_deck_fields` got for a variant of :data:`FLOWN`: its Program, None (the
spec is the bundled deck's) or the InputError; the flight test reuses them (one missing, as when that test runs alone,
it builds itself)."""

CUT = 600.0
"""[s] ``solver.t_max`` of the flights: they end after the parking-orbit insertion E5, in the coast that follows. Past
the latest E5 of any variant (E5 comes at the latest at the stage-3 burnout, and the three stages burn for 481.7 s at
the deck's thrust and Isp, less with any of the propulsion variants) and before E6 (1500 s after E5, unless a variant
fires it at once): asserted on every flight."""

CUT_LAST = "E5"
"""The last ordered primary of a flight that reaches :data:`CUT`."""

OUTCOMES = {
    ("events[1] (E2).criteria[0].target", "negative"): (
        "impact", "E2 fires at once at liftoff (the time since E1 rising through -12 s): zero-lift steering from rest, "
        "where the flight-path angle turns at g cos(gamma) / V with V -> 0, so the stack pitches over within 1.5 s and "
        "flies into the ground on stage 1 (the deck's 12 s vertical rise exists for this)"),
    ("events[5] (E5).criteria[0].direction", "removed"): (
        "impact", "rising through 0 m/s, v_go along the thrust axis (above 0 once E5 is monitored) has passed: E5 "
        "fires at once at stage 2's burnout (E4), drops stage 3 with its 35 t of propellant, and the rest coasts on a "
        "suborbital arc back to the ground"),
    ("events[5] (E5).criteria[1].direction", "removed"): (
        "impact", "rising through 0 kg, stage 3's propellant has passed: E5 fires at once at E4, as criteria[0]'s"),
    ("events[5] (E5).propulsion", "removed"): (
        "unended burn", "the stage-3 engine stays on after E5 (its null selection gone) and the coast monitors no "
        "propellant criterion: the mass model's propellant goes negative once stage 4's 10 t are burned, and the "
        "engine, which never cuts itself off (propulsion.py), burns on until the mass is ~0 and the step budget runs "
        "out. Not completed; the mass balance holds to the end"),
    ("events[5] (E5).propulsion.model", "removed"): ("unended burn", "as with events[5] (E5).propulsion removed"),
}
"""Flown variants whose flight legitimately does not reach :data:`CUT` with every primary up to :data:`CUT_LAST`
fired, by deck path and mutation: (outcome, why)."""

EPS = np.finfo(float).eps
_MISSING = object()


def _flown(deck, path):
    g = _generic(path)
    if any(_matches(p, g) for p in FLOWN):
        return True
    return g == "events[*].inputs" and bool({"mass", "propulsion"} & set(deck["events"][path[1]].get("inputs", {})))


def _accepted_flown(deck):
    """(path, mutation, new value, reason) of every variant of :data:`FLOWN` that the rules above accept (the EITHER
    ones that are refused are dropped where they are built)."""
    for path, value, in_table in _fields(deck):
        if not _flown(deck, path):
            continue
        for kind, new in _mutations(value, in_table):
            rule = _rule(ACCEPTED, path, kind)
            reason = rule[1] if rule else _expect_accepted(deck, path, kind)
            either = _rule(EITHER, path, kind)
            if reason or either:
                yield path, kind, new, reason or either[1]


def _cut(program):
    """The Program with ``solver.t_max = CUT`` and ``output.dt = 0`` (no time history): the two leaves they set (the
    test asserts it against a build of such a deck)."""
    return eqx.tree_at(lambda p: (p.t_max, p.grid), program, (jnp.asarray(CUT, dtype=float), jnp.zeros(0)))


def _structure(program):
    """What ``run_mission``'s jit compiles on (equinox.filter_jit): the static structure and the leaves' shapes."""
    leaves, treedef = jax.tree.flatten(program)
    return treedef, tuple((np.shape(x), np.asarray(x).dtype.str) for x in leaves)


def _same_program(a, b):
    return _structure(a) == _structure(b) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _field_default(cls, name):
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    return np.asarray(f.default if f.default is not dataclasses.MISSING else f.default_factory())


def _vehicles(deck, fired):
    """The vehicle after each fired event (slot order), from the deck's inputs alone (not the Program): the staged mass
    model's stack and stage index, and the mass flow [kg/s] of the engine in force (vacuum thrust / (Isp g0), the
    throttle 1). An event's inputs apply when it fires; a slot's values carry over per model, as input processing
    defines them."""
    current = {slot: DEFAULTS[slot] for slot in ("mass", "propulsion")}
    running, out = {}, []
    for e in fired:
        inputs = deck["events"][e].get("inputs", {})
        assert "throttle" not in inputs.get("guidance", {}), "a guidance throttle: the mass flow here assumes 1"
        for slot in current:
            if slot in inputs:
                current[slot] = inputs[slot].get("model", current[slot])
                running.setdefault((slot, current[slot]), {}).update(
                    {k: v for k, v in inputs[slot].items() if k != "model"})
        mass_cls, prop_cls = MODELS["mass"][current["mass"]], MODELS["propulsion"][current["propulsion"]]
        assert mass_cls is StagedMass and prop_cls in (RocketEngine, NullPropulsion), (
            f"no reference model here for mass {current['mass']!r}, propulsion {current['propulsion']!r}")
        mp, pp = running[("mass", current["mass"])], running.get(("propulsion", current["propulsion"]), {})
        mdot = 0.0
        if prop_cls is RocketEngine:
            throttle = float(pp.get("throttle", _field_default(RocketEngine, "throttle")))
            mdot = throttle * float(pp["thrust_vac"]) / (float(pp["isp_vac"]) * G0)
        out.append({"dry": np.asarray(mp["dry_masses"], float), "load": np.asarray(mp["propellant_masses"], float),
                    "payload": float(mp["payload_mass"]), "mdot": mdot,
                    "stage": int(mp.get("stage", _field_default(StagedMass, "stage")))})
    return out


def _burnout(v):
    """[kg] The stack with the burning stage's propellant gone (the stages below it dropped)."""
    s = v["stage"]
    return v["payload"] + v["dry"][s:].sum() + v["load"][s + 1:].sum()


def _mass_bound(steps, m0, mdot, t1, dt):
    """[kg] How far the integrated mass may be from ``m0 - mdot dt`` after a phase of ``steps`` solver steps ending at
    ``t1``. The mass flow is constant within a phase, so each Runge-Kutta step and the dense output at the event are
    exact but for rounding: a step (and the event's interpolation and this difference, the +2) rounds the mass once
    (eps |m|: half an ulp, margin 2) and its end time once (moving the mass by mdot eps |t|); the increment
    h sum(b_i k_i) over Tsit5's 7 stages carries at most 8 relative roundings: 8 eps mdot dt over the phase."""
    return (steps + 2) * EPS * (abs(m0) + mdot * abs(t1)) + 8 * EPS * mdot * dt


def _root_width(t):
    """[s] The event root finder's bracket at ``t`` (atol + rtol |t|, EVENT_ROOT_FINDER) and the criterion's rounding in
    time (4 eps |t|)."""
    return phase.EVENT_ROOT_FINDER.atol + phase.EVENT_ROOT_FINDER.rtol * abs(t) + 4 * EPS * abs(t)


def _criteria_at(deck, e, v, m0, t0, steps, event_time):
    """Event ``e``'s criteria at the start ``t0`` of a phase (mass ``m0``, vehicle ``v``, ``steps`` solver steps), for
    those the deck alone predicts (time, propellant): ``(one already at or past its target, the earliest predicted
    crossing [s], its bound [s], every criterion predicted)``. One measured ``since`` an event not fired is not
    monitored."""
    passed, t_cross, bound, all_known = False, math.inf, 0.0, True
    names = [ev["name"] for ev in deck["events"]]
    for c in deck["events"][e].get("criteria", []):
        target, scale = float(c["target"]), float(c.get("scale", 1.0))
        rising, since = c.get("direction", "rising") == "rising", c.get("since")
        if c["quantity"] == "time":
            t_ref = 0.0 if since is None else event_time.get(names.index(since))
            if t_ref is None:
                continue
            value, rate = t0 - t_ref, 1.0
        elif c["quantity"] == "propellant" and since is None:
            value, rate = m0 - _burnout(v), -v["mdot"]
        else:
            all_known = False
            continue
        if (target - value if rising else value - target) / scale <= trajectory.EVENT_TOLERANCE:
            passed = True
        elif rate != 0.0 and (rate > 0) == rising:
            t = t0 + (target - value) / rate
            b = _root_width(t) + (0.0 if c["quantity"] == "time" else _mass_bound(steps, m0, v["mdot"], t, t - t0)
                                  / v["mdot"])
            if t < t_cross:
                t_cross, bound = t, b
    return passed, t_cross, bound, all_known


def _check_flight(deck, program, result, at_once_also, outcome, worst, tag):
    """The physics of one flight against the variant's deck (see :func:`test_accepted_variants_fly_right`): the
    failures, as strings. ``at_once_also``: events the variant fires at once that :func:`_criteria_at` cannot predict
    (guidance quantities; the structure-equivalents say which). ``worst``: the largest residual / bound per check,
    ``tag`` naming the flight."""
    fail = []

    def bounded(name, residual, bound, where):
        residual, bound = float(residual), float(bound)
        ratio = residual / bound if bound > 0 else (0.0 if residual == 0 else math.inf)
        if name not in worst or ratio > worst[name][0]:
            worst[name] = (ratio, residual, bound, f"{tag}: {where}")
        if not residual <= bound:
            fail.append(f"{where}: {name}: {residual:.4g} > bound {bound:.4g}")

    def require(ok, what):
        if not ok:
            fail.append(what)

    names, log = program.layout.event_names, result.log
    index = np.asarray(log.index)
    n = int(np.sum(index >= 0))
    fired = [int(i) for i in index[:n]]
    require(np.all(index[n:] < 0), f"slots fill in order: {index}")
    t = np.asarray(log.time, float)[:n]
    m_minus, m_plus = np.asarray(log.minus.m, float)[:n], np.asarray(log.plus.m, float)[:n]
    steps = np.asarray(log.steps)
    veh = _vehicles(deck, fired)
    classes = [ev.get("class", "ordered_primary") for ev in deck["events"]]
    ops = [k for k, c in enumerate(classes) if c == "ordered_primary"]
    targets = [float(c["target"]) for ev in deck["events"] for c in ev.get("criteria", [])
               if c["quantity"] == "propellant"]
    p_low = min([0.0, *targets])  # the lowest propellant any criterion waits for (a negated target: -1 kg)
    liftoff = float(deck["initial"].get("mass_kg", veh[0]["payload"] + veh[0]["dry"].sum() + veh[0]["load"].sum()))
    stack_bound = 20 * EPS * liftoff  # a sum of the stack's 9 masses here and in the model: <= 10 roundings each of
    # at most half an ulp of the liftoff mass, margin 2
    bounded("liftoff mass", abs(m_plus[0] - liftoff), stack_bound, names[fired[0]])
    require(fired[0] == 0 and t[0] == float(program.t0) and m_minus[0] == m_plus[0],
            "the first event starts the flight")
    last = names.index(CUT_LAST)
    cut_slot = fired.index(last) if last in fired else None
    event_time, carried = {0: t[0]}, 0.0  # carried: the mass bounds so far (what the stack's propellant may be off by)
    for j in range(1, n):
        e, v, where = fired[j], veh[j - 1], f"{names[fired[j]]} (slot {j})"
        dt = t[j] - t[j - 1]
        mass_bound = _mass_bound(int(steps[j]), m_plus[j - 1], v["mdot"], t[j], dt)
        # times: monotone; at once exactly where the variant says so; as predicted; within the phase's window
        passed, t_pred, t_bound, all_known = _criteria_at(deck, e, v, m_plus[j - 1], t[j - 1], int(steps[j]),
                                                          event_time)
        at_once = passed or e in at_once_also
        if at_once:
            require(dt == 0.0, f"{where}: the variant says it fires at once, but {dt:.6g} s after the phase starts")
            for f in ("r", "v", "m"):
                require(np.array_equal(getattr(log.minus, f)[j], getattr(log.plus, f)[j - 1]),
                        f"{where}: its zero-length phase moved {f}")
        else:
            require(dt > 0, f"{where}: fires at {t[j]}, {dt:.6g} s after {names[fired[j - 1]]}: at once, and nothing "
                    "in the variant says so")
            if all_known:
                bounded("event time - predicted crossing", abs(t[j] - t_pred), t_bound, where)
            elif math.isfinite(t_pred):
                bounded("event time past a predicted crossing", max(t[j] - t_pred, 0.0), t_bound, where)
        if v["mdot"] > 0:  # no event of a burn after the burning stage ran dry (to the lowest propellant target)
            t_dry = t[j - 1] + (m_plus[j - 1] - _burnout(v) - p_low) / v["mdot"]
            bounded("event time past the burning stage's propellant", max(t[j] - t_dry, 0.0),
                    _root_width(t_dry) + mass_bound / v["mdot"], where)
        require(t[j] <= CUT, f"{where}: fires after t_max")
        # mass: the phase burns mdot dt; the event drops the burning stage (jettison) and delta_mass
        bounded("mass balance over a phase", abs(m_minus[j] - (m_plus[j - 1] - v["mdot"] * dt)), mass_bound, where)
        carried += mass_bound
        ev, s = deck["events"][e], v["stage"]
        delta = float(ev.get("delta_mass", 0.0))
        if ev.get("jettison", False):
            below = _burnout(v)  # the stack as it would be with the burning stage's propellant gone
            residual = m_minus[j] - below  # the propellant left in the dropped stage
            bounded("residual propellant below the lowest target", max(p_low - residual, 0.0), stack_bound + carried,
                    where)
            bounded("jettison drop - (dry mass + residual propellant + delta_mass)",
                    abs((m_minus[j] - m_plus[j]) - (v["dry"][s] + residual + delta)), stack_bound, where)
            bounded("stack after a jettison - payload and the stages above", abs(
                m_plus[j] - (v["payload"] + v["dry"][s + 1:].sum() + v["load"][s + 1:].sum() - delta)), stack_bound,
                where)
        else:
            bounded("mass jump without a jettison - delta_mass", abs((m_minus[j] - m_plus[j]) - delta),
                    EPS * m_minus[j] if delta else 0.0, where)
        require(np.array_equal(log.minus.r[j], log.plus.r[j]), f"{where}: the position jumps")
        if not np.any(ev.get("delta_v", [0.0, 0.0, 0.0])):
            require(np.array_equal(log.minus.v[j], log.plus.v[j]), f"{where}: the velocity jumps")
        # the stack: the mass model's propellant of the burning stage, at t- and t+, within [lowest target, its load]
        for m, vv, side in ((m_minus[j], v, "t-"), (m_plus[j], veh[j], "t+")):
            prop = m - _burnout(vv)
            bounded("propellant of the burning stage outside [lowest target, load]",
                    max(p_low - prop, prop - vv["load"][vv["stage"]], 0.0), stack_bound + carried, f"{where} {side}")
        event_time[e] = t[j]
        # sequence: primaries in input order, a secondary inside its interval, a roving primary after the primary
        # before it; after the cut's last primary only what fires at once
        earlier_ops = [k for k in fired[:j] if classes[k] == "ordered_primary"]
        if classes[e] == "ordered_primary":
            require(ops.index(e) == ops.index(earlier_ops[-1]) + 1, f"{where}: primaries out of order: "
                    f"{[names[k] for k in fired]}")
        elif classes[e] in ("ordered_secondary", "roving_secondary"):
            require(earlier_ops[-1] == max(k for k in ops if k < e), f"{where}: fired outside its interval")
        else:
            require(earlier_ops[-1] >= max(k for k in ops if k < e), f"{where}: fired before the primary before it")
        if cut_slot is not None and j > cut_slot:
            require(at_once, f"{where}: fires after {CUT_LAST}, and not at once")
    # the phase still running at the end, to t_final
    v, t_f, m_f = veh[n - 1], float(result.t_final), float(result.y_final.m)
    bounded("mass balance over a phase", abs(m_f - (m_plus[n - 1] - v["mdot"] * (t_f - t[n - 1]))),
            _mass_bound(int(steps[n]) if n < len(steps) else 0, m_plus[n - 1], v["mdot"], t_f, t_f - t[n - 1]),
            "the end of the flight")
    status, events = int(result.status), [names[k] for k in fired]
    if outcome is None:
        require(status == 1 and t_f == CUT and cut_slot is not None and t[cut_slot] < CUT,
                f"status {status} ({trajectory.STATUS.get(status)}) at {t_f} s, events {events}: expected to reach "
                f"t_max = {CUT} s ('{trajectory.STATUS[1]}') with {CUT_LAST} fired")
    elif outcome == "impact":
        earth = program.models.earth
        r, vel = np.asarray(result.y_final.r), np.asarray(result.y_final.v)
        h = float(earth.geodetic_from_ecef(ecef_from_eci(earth, t_f, r)).altitude)
        rate = np.linalg.norm(vel) + float(earth.omega) * np.linalg.norm(r)  # bounds |dh/dt|
        require(status == 4 and t_f < CUT, f"status {status} at {t_f} s, events {events}: expected an impact")
        bounded("impact altitude - solver.min_altitude", abs(h - program.layout.min_altitude),
                rate * _root_width(t_f) + 1e-9 + 8 * EPS * np.linalg.norm(r), "the end of the flight")
    elif outcome == "unended burn":
        require(status not in (0, 1), f"status {status} ({trajectory.STATUS.get(status)}): reported as flown")
        require(m_f - _burnout(v) < p_low, "the burn after the last event did not run past its stage's load")
    else:
        raise AssertionError(f"unknown outcome {outcome!r}")
    return fail


def _equivalent(deck, path, kind, base, base_result):
    """A variant whose Program differs from the bundled deck's in structure (its own compile, ~22 CPU-s each) flown
    through the bundled deck's: ``(a Program of that structure whose flight to the cut is the variant's, events the
    variant fires at once that only this shows, why)``, the premises asserted on the bundled deck's flight; an
    AssertionError where there is none (then the variant needs its own compile)."""
    names, lay = base.layout.event_names, base.layout
    index = np.asarray(base_result.log.index)
    fired = [int(i) for i in index[index >= 0]]
    t = np.asarray(base_result.log.time)[: len(fired)]
    classes = [ev.get("class", "ordered_primary") for ev in deck["events"]]
    ops = [k for k, c in enumerate(classes) if c == "ordered_primary"]
    k = path[1]
    unreached = min(op for op in ops if op not in fired)
    if k > unreached:
        return base, set(), (f"{names[k]} comes after {names[unreached]}, which the bundled flight does not reach "
                             "before the cut: nothing after it is monitored until it fires")
    crit = deck["events"][k]["criteria"][path[3]] if path[2:3] == ("criteria",) and len(path) == 5 else None
    if crit is not None and kind == "removed" and path[4] == "since" and crit["quantity"] == "time":
        ref = names.index(crit["since"])
        t_ref = t[fired.index(ref)] if ref in fired else None
        if t_ref == 0.0:
            return base, set(), f"the time since {crit['since']}, which fires at t = 0, is the time"
        if crit["target"] >= CUT and (t_ref is None or t_ref + crit["target"] >= CUT):
            return base, set(), "crosses after the cut, measured since the event or not"
    if crit is not None and kind == "removed" and path[4] == "direction" and crit.get("direction") == "falling":
        opener = max(op for op in ops if op < k)
        first_os = classes[k] == "ordered_primary" or k == min(
            i for i in range(opener + 1, len(classes)) if classes[i] == "ordered_secondary")
        slot = fired.index(opener)
        # monitored from the t+ of the primary before it (the next primary, or the interval's first secondary); there
        # the bundled flight's phase did not end at once, so the quantity lay above the target: rising, it has passed
        assert first_os and len(fired) > slot + 1 and t[slot + 1] > t[slot], (names[k], "premise")
        c = [i for i, ev in enumerate(lay.criterion_event) if ev == k][path[3]]
        program = eqx.tree_at(lambda p: p.criterion_target, base, base.criterion_target.at[c].set(1.0e30))
        return program, {k}, (f"rising through {crit['target']} from above once monitored (at t+ of {names[opener]}): "
                              "fires at once, as the bundled criterion with its target moved past (falling through "
                              "1e30); it is not monitored again")
    if kind == "removed" and path[2:] == ("class",) and classes[k] == "ordered_secondary":
        opener, closer = max(op for op in ops if op < k), min(op for op in ops if op > k)
        assert [i for i in range(opener + 1, closer) if classes[i] != "ordered_primary"] == [k], (names[k], "premise")
        assert k in fired and fired.index(k) < fired.index(closer), (names[k], "premise")
        return base, set(), (f"the only secondary of its interval, fired before {names[closer]} in the bundled flight: "
                             f"as a primary it ends the same phase, and {names[closer]} is monitored from there on")
    raise AssertionError(f"{_deck_path(deck, path)} {kind}: no structure-equivalent flight (needs its own compile)")


def test_accepted_variants_fly_right(deck):
    """Issue 24: every accepted variant of :data:`FLOWN` is flown to the parking-orbit insertion E5 and the coast after
    it (``solver.t_max`` = :data:`CUT`) and its flight checked against the variant's own deck, by a reference model of
    the stack and the engines built from the deck alone (:func:`_vehicles`):

    * mass balance: over every phase ``m(t- of k+1) = m(t+ of k) - mdot dt`` (mdot = thrust / (Isp g0) of the engine in
      force: the propellant the mass model burns), to :func:`_mass_bound`; at a jettison the drop is the burning stage's
      dry mass plus the propellant left in it (plus delta_mass), the stack after it the payload and the loaded stages
      above, the residual not below the lowest propellant target; elsewhere the mass does not jump (delta_mass 0), nor
      the position or the velocity; the mass model's propellant of the burning stage stays within [lowest propellant
      target, the stage's load] at every t- and t+ (a stage kept on board, or dropped twice, falls outside);
    * events: in order (primaries in input order, a secondary inside its interval), at monotone times; at once (the
      same instant and state as the previous t+) exactly where the variant says so, a criterion already past its
      target when monitored; an event whose criteria the deck predicts (time, propellant) at the predicted crossing,
      any event of a burn before the burning stage ran dry, to the root finder's bracket and the mass bound;
    * status: t_max reached with every primary up to E5 fired, or the outcome of :data:`OUTCOMES`.

    Cost (CPU s, measured on the shared 2-core machine at load ~4): the variants that differ from the bundled deck only
    in values (56) fly one by one through one compiled program, ``run_mission``'s jit cache hit by every later call
    (asserted): ~22 s to compile, ~0.07 s a flight. Vmapped as one batch they compiled in ~40 s, and a batch runs every
    lane for the longest member's steps (the unended burn: 4096), so one by one is cheaper. The builds are
    :func:`test_fuzzed_deck_fields`'s (:data:`_BUILT`; ~25 s when this test runs alone). The 14 variants whose structure
    differs (a criterion's direction or ``since``, an event's class: static in the Layout) would need 14 compiles
    (~22 s each, ~310 s); each flies instead through a Program of the bundled structure that flies the same flight to
    the cut (:func:`_equivalent`: the bundled flight itself, or its criterion with the target moved past), the premise
    of each equivalence asserted on the bundled flight. Trade-off: their own Programs are never run, so a fault of the
    executive that shows only with those static settings would not show here (spot checks outside the suite: the
    E3 direction, F5 class and E5 direction variants compiled and flown gave the same event sequence and status, and
    the same event times, t-/t+ masses and t- positions to the last bit, as their equivalents)."""

    def cpu():
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    c_start = cpu()
    base_spec = parse_deck(deck)
    base = _cut(build_mission(base_spec))
    cut_deck = copy.deepcopy(deck)
    cut_deck["solver"]["t_max"], cut_deck["output"]["dt"] = CUT, 0.0
    assert _same_program(base, build_mission(parse_deck(cut_deck))), "the cut is not t_max and dt = 0 of the deck"
    e6 = deck["events"][[ev["name"] for ev in deck["events"]].index(CUT_LAST) + 1]
    assert e6["criteria"][0].get("since") == CUT_LAST and e6["criteria"][0]["target"] > CUT, "the cut is not before E6"
    key = _structure(base)
    direct, structural, identical, refused = [], [], [], 0
    for path, kind, new, reason in _accepted_flown(deck):
        got = _BUILT.get((path, kind), _MISSING)
        if got is _MISSING:
            try:
                spec = parse_deck(_mutated(deck, path, new))
                got = None if repr(spec) == repr(base_spec) else build_mission(spec)
            except InputError as err:
                got = err
        if isinstance(got, InputError):
            refused += 1  # an EITHER variant refused: test_fuzzed_deck_fields checks the refusal
            continue
        label = (_deck_path(deck, path), kind)
        if got is None:
            identical.append(label)
            continue
        program = _cut(got)
        entry = (label, _generic(path), path, kind, _mutated(deck, path, new), program)
        (direct if _structure(program) == key else structural).append(entry)
    c_built = cpu()
    jitted = getattr(getattr(trajectory._run, "_cached", None), "_cache_size", lambda: None)
    before = jitted()
    base_result = jax.device_get(run_mission(base))
    c_compiled = cpu()
    flights = [(label, generic, kind, variant, program, set(), "direct", jax.device_get(run_mission(program)))
               for label, generic, path, kind, variant, program in direct]
    for label, generic, path, kind, variant, program in structural:
        eq, at_once, why = _equivalent(deck, path, kind, base, base_result)
        result = base_result if eq is base else jax.device_get(run_mission(eq))
        flights.append((label, generic, kind, variant, eq, at_once, f"equivalent: {why}", result))
    if before is not None:
        assert jitted() - before <= 1, "variants of one structure compiled more than once"
    c_flown = cpu()
    worst, failures, by_class = {}, [], Counter()
    failures += [f"the bundled deck: {f}" for f in _check_flight(deck, base, base_result, set(), None, worst,
                                                                                      "the bundled deck")]
    for label, generic, kind, variant, program, at_once, how, result in flights:
        outcome = OUTCOMES.get(label, (None,))[0]
        tag = f"{label[0]} {kind}"
        failures += [f"{tag}: {f}" for f in _check_flight(variant, program, result, at_once, outcome, worst, tag)]
        by_class[(generic, kind, "direct" if how == "direct" else "structure-equivalent")] += 1
    for label in identical:
        by_class[(label[0], label[1], "the bundled deck's spec")] += 1
    compiles = "?" if before is None else jitted() - before
    print(f"\n{len(flights)} variants flown ({len(direct)} through the bundled structure, {len(structural)} through a "
          f"structure-equivalent), {len(identical)} whose spec is the bundled deck's (its flight), {refused} refused; "
          f"CPU s: builds {c_built - c_start:.1f}, compile ({compiles}) and bundled flight {c_compiled - c_built:.1f}, "
          f"{len(flights)} flights {c_flown - c_compiled:.1f}, checks {cpu() - c_flown:.1f}")
    for (generic, kind, how), count in sorted(by_class.items()):
        print(f"  {count:3d}  {generic} {kind} ({how})")
    for label, generic, kind, variant, program, at_once, how, result in flights:
        if how != "direct" or label in OUTCOMES:
            print(f"  {label[0]} {kind}: {OUTCOMES[label][1] if label in OUTCOMES else how}")
    print("  worst residual / bound:")
    for name, (ratio, residual, bound, where) in sorted(worst.items()):
        print(f"    {ratio:9.3g}  {residual:10.3g} / {bound:10.3g}  {name} ({where})")
    assert not failures, f"{len(failures)} failures:\n" + "\n".join(failures)
    assert not set(OUTCOMES) - {f[0] for f in flights}, "an OUTCOMES entry flies no variant"


def _mutated(deck, path, new):
    variant = copy.deepcopy(deck)
    _set(variant, path, new)
    return variant
