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
"""

import copy
import dataclasses
import math
import os
import re
import time
import tomllib
from collections import Counter
from importlib import resources

import diffrax
import jax
import numpy as np
import pytest

from flightsim_jax import InputError
from flightsim_jax.executive import phase, trajectory
from flightsim_jax.mission import build
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.registry import MODELS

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
    ("events[*].criteria[*].target", "negative"): "a target is any real (one already passed fires at once)",
    ("events[*].criteria[*].direction", "removed"): "optional: rising",
    ("events[*].criteria[*].scale", "removed"): "optional: 1",
    ("events[*].criteria[*].since", "removed"): "optional: the quantity itself, not its change since an event",
    ("events[*].inputs.*.*_deg", "negative"): "an angle has either sign",
    ("events[*].inputs.guidance.target_flight_path_angle", "negative"): "a flight-path angle has either sign",
    ("events[*].inputs.*.q_eci_ref", "removed"): "the attitude reference defaults to the launch frame",
}
"""Mutations that leave a valid deck, by (generic path, mutation), with the reason. More accepted classes
depend on the deck's content and are decided by :func:`_expect_accepted`: a parameter removed that has a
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


FUZZ_COUNTS = (1798, 1634, 164)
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
                if repr(spec) != repr(base):  # an edit that changes nothing (a default removed) is the bundled deck
                    build_mission(spec)
            except InputError as err:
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
