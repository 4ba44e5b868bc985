"""TOML mission decks (standard-library ``tomllib``) -> :class:`MissionSpec`.

Layout (every key is checked; an unknown key is an error naming its path)::

    [mission]        name, description
    [initial]        initial_state() keywords: latitude_deg, longitude_deg, altitude_m, mass_kg (optional
                     with a staged mass model), velocity_ned | speed + flight_path_angle_deg + heading_deg,
                     euler_deg, body_rates_deg_s, body_rates_relative_to, t0
    [solver]         solver, rtol, atol, max_steps, t_max, min_altitude, fixed_step
    [output]         dt, quantities
    [tables.NAME]    breakpoints, values            (referenced by name from model parameters); a 2-D table
                     (launch_vehicle's cn_alpha, x_cp: against Mach and α_t) adds breakpoints_2 [rad] or
                     breakpoints_2_deg, with values of one row per breakpoint
    [[events]]       name, class, description, jettison, delta_mass, delta_v, delta_v_frame
      [[events.criteria]]        quantity, target, direction, scale, since
      [events.inputs.SLOT]       model, and the model's parameters (``<field>_deg`` for degrees); a sampled-data
                                 model (DESIGN 8) takes its ``period`` [s] here like any parameter, e.g.
                                 ``[events.inputs.control] model = "pi_rate_discrete"``, ``period = 0.02``
    [[dispersions]]  path (paths), distribution, mode, ...: kept as given, parsed and checked by the studies
                     (:func:`flightsim_jax.studies.dispersions.check`); ``run`` ignores it
    [targeting]      vary / achieve (:func:`flightsim_jax.studies.targeting.problem_from_deck`); ``run`` ignores it
    [optimization]   vary / objective / constraint (:func:`flightsim_jax.studies.optimization.problem_from_deck`);
                     ``run`` ignores it
    [plane]          inclination_deg, pass, raan_deg, insertion_speed: the target orbit plane, whose values
                     ``*_deg`` fields may name (:mod:`flightsim_jax.mission.plane`)
    [[tracking.stations]]  name, latitude_deg, longitude_deg, height_m, mask_deg, period, range_bias, range_sigma,
                     azimuth_bias_deg, azimuth_sigma_deg, elevation_bias_deg, elevation_sigma_deg, range_rate_bias,
                     range_rate_sigma: ground radar stations (:mod:`flightsim_jax.tracking.radar`), in the
                     tracking slot from the first event on
"""

import tomllib
from pathlib import Path

from .._checks import InputError, deck_error, deck_table
from ..tracking.deck import STATION_KEYS, STATION_REQUIRED
from .spec import CriterionSpec, EventSpec, MissionSpec, OutputSpec, SlotInput, SolverSpec

_TOP = {"mission", "initial", "solver", "output", "tables", "events", "dispersions", "targeting", "optimization",
        "tracking", "plane"}
_EVENT = {"name", "class", "description", "criteria", "inputs", "jettison", "delta_mass", "delta_v", "delta_v_frame"}
_CRITERION = {"quantity", "target", "direction", "scale", "since"}
_EVENT_FIELDS = {"class": "event_class", "description": "description", "jettison": "jettison",
                 "delta_mass": "delta_mass", "delta_v": "delta_v", "delta_v_frame": "delta_v_frame"}
"""Deck key -> :class:`EventSpec` field, for the optional keys of an event."""


def _array_of_tables(path, value):
    if not isinstance(value, list):
        raise deck_error(path, f"expected an array of tables ([[...]] or [{{...}}, ...]), got {value!r}")
    return value


def parse_deck(data: dict, source: str = "deck") -> MissionSpec:
    """Parse a decoded TOML document into a :class:`MissionSpec`.

    This step checks the deck's structure: tables where tables belong, no unknown keys (with the nearest valid
    name suggested), the required keys present. The values themselves (types, ranges, names of models,
    quantities and events) are checked by :func:`flightsim_jax.mission.build.build_mission`, which checks a
    :class:`MissionSpec` built in Python the same way.
    """
    deck_table("", data, _TOP, required=("initial", "events"))
    mission = deck_table("mission", data.get("mission", {}), {"name", "description"})
    initial = deck_table("initial", data["initial"])
    solver = deck_table("solver", data.get("solver", {}), SolverSpec.__dataclass_fields__)
    output = dict(deck_table("output", data.get("output", {}), OutputSpec.__dataclass_fields__))
    if isinstance(output.get("quantities"), list):
        output["quantities"] = tuple(output["quantities"])
    tables = deck_table("tables", data.get("tables", {}))
    events = []
    for k, ev in enumerate(_array_of_tables("events", data["events"])):
        deck_table(f"events[{k}]", ev, _EVENT, required=("name",))
        name = ev["name"]
        path = f"events[{k}] ({name})" if isinstance(name, str) else f"events[{k}]"
        criteria = []
        for j, c in enumerate(_array_of_tables(f"{path}.criteria", ev.get("criteria", []))):
            c = deck_table(f"{path}.criteria[{j}]", c, _CRITERION, required=("quantity", "target"))
            criteria.append(CriterionSpec(**c))
        inputs = {}
        for slot, inp in deck_table(f"{path}.inputs", ev.get("inputs", {})).items():
            deck_table(f"{path}.{slot}", inp)
            inputs[slot] = SlotInput(model=inp.get("model"), params={key: v for key, v in inp.items() if key != "model"})
        optional = {field: ev[key] for key, field in _EVENT_FIELDS.items() if key in ev}
        if isinstance(optional.get("delta_v"), list):
            optional["delta_v"] = tuple(optional["delta_v"])
        events.append(EventSpec(name=name, criteria=tuple(criteria), inputs=inputs, **optional))
    tracking = deck_table("tracking", data.get("tracking", {}), {"stations"})
    stations = []
    for i, st in enumerate(_array_of_tables("tracking.stations", tracking.get("stations", []))):
        stations.append(dict(deck_table(f"tracking.stations[{i}]", st, STATION_KEYS, required=STATION_REQUIRED)))
    return MissionSpec(
        name=mission.get("name", source), description=mission.get("description", ""), initial=dict(initial),
        events=tuple(events), tables=dict(tables), output=OutputSpec(**output), solver=SolverSpec(**solver),
        dispersions=tuple(_array_of_tables("dispersions", data.get("dispersions", []))),
        targeting=dict(deck_table("targeting", data["targeting"])) if "targeting" in data else None,
        optimization=dict(deck_table("optimization", data["optimization"])) if "optimization" in data else None,
        plane=dict(deck_table("plane", data["plane"])) if "plane" in data else None,
        tracking=tuple(stations),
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
