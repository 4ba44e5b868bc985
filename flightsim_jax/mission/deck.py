"""TOML mission decks (standard-library ``tomllib``) -> :class:`MissionSpec`.

Layout (every key is checked; an unknown key is an error naming its path)::

    [mission]        name, description
    [initial]        initial_state() keywords: latitude_deg, longitude_deg, altitude_m, mass_kg (optional
                     with a staged mass model), velocity_ned | speed + flight_path_angle_deg + heading_deg,
                     euler_deg, body_rates_deg_s, body_rates_relative_to, t0
    [solver]         solver, rtol, atol, max_steps, t_max, min_altitude, fixed_step
    [output]         dt, quantities
    [tables.NAME]    breakpoints, values            (referenced by name from model parameters)
    [[events]]       name, class, description, jettison, delta_mass, delta_v, delta_v_frame
      [[events.criteria]]        quantity, target, direction, scale, since
      [events.inputs.SLOT]       model, and the model's parameters (``<field>_deg`` for degrees)
"""

import tomllib
from pathlib import Path

from .._checks import InputError
from .spec import CriterionSpec, EventSpec, MissionSpec, OutputSpec, SlotInput, SolverSpec

_TOP = {"mission", "initial", "solver", "output", "tables", "events"}
_EVENT = {"name", "class", "description", "criteria", "inputs", "jettison", "delta_mass", "delta_v", "delta_v_frame"}
_CRITERION = {"quantity", "target", "direction", "scale", "since"}


def _check_keys(path, table, allowed):
    if not isinstance(table, dict):
        raise InputError(f"{path}: expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise InputError(f"{path}: unknown key(s) {unknown} (allowed: {sorted(allowed)})")


def _typed(path, value, types: tuple, what):
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
        raise InputError(f"{path}: expected {what}, got {value!r}")
    return value


def parse_deck(data: dict, source: str = "deck") -> MissionSpec:
    """Parse a decoded TOML document into a :class:`MissionSpec`."""
    _check_keys(source, data, _TOP)
    mission = data.get("mission", {})
    _check_keys("mission", mission, {"name", "description"})
    if "initial" not in data:
        raise InputError("initial: missing (the initial conditions)")
    if "events" not in data:
        raise InputError("events: missing (the event sequence, as [[events]] tables)")
    solver = data.get("solver", {})
    _check_keys("solver", solver, SolverSpec.__dataclass_fields__)
    output = data.get("output", {})
    _check_keys("output", output, OutputSpec.__dataclass_fields__)
    if "quantities" in output:
        output = dict(output, quantities=tuple(output["quantities"]))
    tables = data.get("tables", {})
    if not isinstance(tables, dict):
        raise InputError("tables: expected a table of [tables.NAME] entries")
    events = []
    raw_events = data["events"]
    if not isinstance(raw_events, list):
        raise InputError("events: expected an array of tables ([[events]])")
    for k, ev in enumerate(raw_events):
        path = f"events[{k}]"
        _check_keys(path, ev, _EVENT)
        if "name" not in ev:
            raise InputError(f"{path}.name: missing")
        name = _typed(f"{path}.name", ev["name"], (str,), "a string")
        path = f"events[{k}] ({name})"
        criteria = []
        for j, c in enumerate(ev.get("criteria", [])):
            cpath = f"{path}.criteria[{j}]"
            _check_keys(cpath, c, _CRITERION)
            for req in ("quantity", "target"):
                if req not in c:
                    raise InputError(f"{cpath}.{req}: missing")
            criteria.append(CriterionSpec(
                quantity=_typed(f"{cpath}.quantity", c["quantity"], (str,), "a quantity name"),
                target=float(_typed(f"{cpath}.target", c["target"], (int, float), "a number")),
                direction=c.get("direction", "rising"),
                scale=float(_typed(f"{cpath}.scale", c.get("scale", 1.0), (int, float), "a number")),
                since=c.get("since"),
            ))
        inputs = {}
        for slot, inp in ev.get("inputs", {}).items():
            if not isinstance(inp, dict):
                raise InputError(f"{path}.inputs.{slot}: expected a table (model = ..., parameters)")
            params = {key: v for key, v in inp.items() if key != "model"}
            inputs[slot] = SlotInput(model=inp.get("model"), params=params)
        events.append(EventSpec(
            name=name, event_class=ev.get("class", "ordered_primary"), description=ev.get("description", ""), criteria=tuple(criteria), inputs=inputs,
            jettison=bool(_typed(f"{path}.jettison", ev.get("jettison", False), (bool,), "true or false")),
            delta_mass=float(ev.get("delta_mass", 0.0)), delta_v=tuple(ev.get("delta_v", (0.0, 0.0, 0.0))),
            delta_v_frame=ev.get("delta_v_frame", "vnb"),
        ))
    return MissionSpec(
        name=mission.get("name", source), description=mission.get("description", ""), initial=dict(data["initial"]),
        events=tuple(events), tables=dict(tables), output=OutputSpec(**output), solver=SolverSpec(**solver),
    )


def load_deck(path) -> MissionSpec:
    """Read and parse a TOML deck file."""
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"{p}: no such deck file") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{p}: not valid TOML: {err}") from None
    return parse_deck(data, source=str(p))
