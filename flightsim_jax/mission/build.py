"""Input processing: a :class:`MissionSpec` -> a validated, compiled-ready :class:`Program`.

Everything a deck can get wrong is checked here, in Python, before anything is traced or compiled, and
errors name the deck field (``events[3].propulsion.isp_vac: ...``). The inputs are compressed into the
data region of DESIGN 4.4: per slot, a table stacked over events (leading axis = event index) and a mask
of which events set which leaves, so that ``params = where(mask[k], table[k], params)`` at t⁰ of event k.
"""

import dataclasses
import typing
from types import MappingProxyType, UnionType

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, check_increasing, deck_error, deck_number, did_you_mean, is_number
from .._math.interp import AbstractTable, Table1D, Table2D
from .._math.quaternion import quat_multiply
from ..dynamics.state import State, initial_state
from ..dynamics.vector_field import SLOTS, Models
from ..gnc._base import is_sampled_class
from ..environment.earth import q_ecef_ned, q_eci_ecef
from ..environment.epoch import earth_angle_at_epoch, parse_epoch
from ..executive.phase import available_quantities, check_quantity
from ..executive.program import SOLVERS, Layout, Program
from ..executive.sampled import initial_discrete
from ..executive.switch import Switch
from ..registry import DEFAULTS, FIXED_SLOTS, MODELS
from ..tracking.deck import radar_from_deck, table_output_names
from ..executive import sequencing as seq
from ..executive.criteria import DIRECTIONS
from ..executive.quantities import ANGULAR_RATE_EXTRA
from .plane import with_plane_values
from .spec import EVENT_CLASSES, MissionSpec, SlotInput

ANGLE_SUFFIX = "_deg"
FROM_EVENT = {"time": 1, "event_attitude": 2, "event_velocity": 3, "event_v_go": 4}
"""Codes of parameter leaves filled at t⁰ from the event itself: ``t_ref`` fields not given take the event
time; an attitude reference ``q_eci_ref = "event_attitude"`` takes the acting attitude at t⁻,
``"event_velocity"`` the velocity frame at t⁻ (body x along the inertial velocity, z toward the Earth), and
``"event_v_go"`` the frame of the guidance's velocity to be gained at t⁻ (body x along ``v_go``, z toward the
Earth: a terminal phase that thrusts along what is left to gain);
``"launch"`` (the default) is the launch-site NED frame at the initial epoch."""
DELTA_V_FRAMES = ("vnb", "eci")
INITIAL = {"latitude_deg": "latitude", "longitude_deg": "number", "altitude_m": "number", "mass_kg": "positive",
           "velocity_ned": 3, "speed": "non-negative", "flight_path_angle_deg": "number", "heading_deg": "number",
           "euler_deg": 3, "body_rates_deg_s": 3, "body_rates_relative_to": ("earth", "eci"), "t0": "number",
           "epoch": "epoch"}
"""The ``[initial]`` keys (:func:`flightsim_jax.dynamics.state.initial_state`'s keywords, ``t0`` [s] and ``epoch``,
the UTC date of ``t0``: :mod:`flightsim_jax.environment.epoch`) and what each must be: a number (finite;
"latitude": within [-90, 90] deg), a vector of that many numbers, one of the names given, or a date."""
NOT_STATE = ("t0", "epoch")
"""``[initial]`` keys that are not :func:`~flightsim_jax.dynamics.state.initial_state`'s keywords."""
INITIAL_REQUIRED = ("latitude_deg", "longitude_deg", "altitude_m")
INITIAL_SPEED = ("speed", "flight_path_angle_deg", "heading_deg")


# --- the checks of plain values (one place: every message is "<deck path>: expected ..., got ...") -------


def _string(path, value, choices=None, what="a string"):
    """A string, one of ``choices`` if given (the nearest suggested)."""
    if not isinstance(value, str):
        raise deck_error(path, f"expected {what}, got {value!r}")
    if choices is not None and value not in choices:
        raise deck_error(path, f"unknown {what} {value!r} (expected one of {list(choices)}){did_you_mean(value, choices)}")
    return value


def _numbers(path, value, shape=None):
    """A number or a (nested, rectangular) array of finite numbers -> float ndarray, of ``shape`` if given."""

    def numeric(x):
        if isinstance(x, (list, tuple)):
            return all(numeric(e) for e in x)
        return is_number(x) or (isinstance(x, (np.ndarray, jax.Array)) and x.dtype.kind in "iuf")

    if not numeric(value):
        raise deck_error(path, f"expected a number or an array of numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except ValueError:
        raise deck_error(path, f"expected a rectangular array of numbers, got {value!r}") from None
    if not np.all(np.isfinite(arr)):
        raise deck_error(path, f"expected finite numbers, got {value!r}")
    if shape is not None and arr.shape != shape:
        raise deck_error(path, f"expected shape {shape}, got {arr.shape} ({value!r})")
    return arr


SECOND_BREAKPOINTS = ("breakpoints_2", "breakpoints_2_deg")
"""The deck keys of a :class:`Table2D`'s second variable (``_deg``: in degrees); a deck table gives at most one."""
TABLE_KEYS = ("breakpoints", *SECOND_BREAKPOINTS, "values")
"""The keys of a deck table: ``breakpoints`` and ``values`` (a :class:`Table1D`), and one of
:data:`SECOND_BREAKPOINTS` for a :class:`Table2D` with ``values`` of one row per breakpoint and one column per
``breakpoints_2`` element."""


def _table(path, value):
    """``{breakpoints = [...], values = [...]}`` -> :class:`Table1D`; with ``breakpoints_2 = [...]`` (or
    ``breakpoints_2_deg``, converted to radians) and ``values = [[...], ...]`` of shape ``(n1, n2)`` ->
    :class:`Table2D`. Breakpoints strictly increasing (in the deck's units, so a complaint names the deck key)."""
    if not isinstance(value, dict):
        raise deck_error(path, f"expected a table {{breakpoints = [...], values = [...]}}, got {value!r}")
    for key in value:
        if key not in TABLE_KEYS:
            raise deck_error(f"{path}.{key}", f"unknown key (a table has {', '.join(TABLE_KEYS)})"
                             f"{did_you_mean(key, TABLE_KEYS)}")
    for key in ("breakpoints", "values"):
        if key not in value:
            raise deck_error(f"{path}.{key}", "missing")
    bp, values = _numbers(f"{path}.breakpoints", value["breakpoints"]), _numbers(f"{path}.values", value["values"])
    second = [key for key in SECOND_BREAKPOINTS if key in value]
    if not second:
        return Table1D(bp, values, name=path)
    if len(second) == 2:
        raise deck_error(f"{path}.breakpoints_2_deg", "give breakpoints_2 or breakpoints_2_deg, not both")
    bp2 = _numbers(f"{path}.{second[0]}", value[second[0]])
    check_increasing(f"{path}.{second[0]}", bp2)
    return Table2D(bp, np.deg2rad(bp2) if second[0].endswith(ANGLE_SUFFIX) else bp2, values, name=path)


def _check_plain_fields(spec, names):
    """Every field that needs no model to check, checked first (cheap, before any model is built or traced):
    the mission's metadata, the initial conditions, each event's plain fields and criteria, the solver
    settings and the output request."""
    _string("mission.name", spec.name)
    _string("mission.description", spec.description)
    _check_initial(spec.initial)
    for k, e in enumerate(spec.events):
        path = f"events[{k}] ({e.name})"
        _string(f"{path}.description", e.description)
        if not isinstance(e.jettison, (bool, np.bool_)):
            raise deck_error(f"{path}.jettison", f"expected true or false, got {e.jettison!r}")
        deck_number(f"{path}.delta_mass", e.delta_mass, minimum=0.0)
        _numbers(f"{path}.delta_v", e.delta_v, shape=(3,))
        _string(f"{path}.delta_v_frame", e.delta_v_frame, DELTA_V_FRAMES, "delta_v frame")
        if k > 0 and not e.criteria:
            raise deck_error(f"{path}.criteria", "missing (an event after the first needs at least one criterion)")
        for j, c in enumerate(e.criteria):
            cpath = f"{path}.criteria[{j}]"
            _string(f"{cpath}.quantity", c.quantity, what="a quantity name")
            deck_number(f"{cpath}.target", c.target)
            _string(f"{cpath}.direction", c.direction, DIRECTIONS, "direction")
            if c.quantity == "guidance.t_go" and c.direction == "falling" and not c.target > 0.0:
                raise deck_error(f"{cpath}.target", f"a terminal threshold on guidance.t_go must be positive seconds "
                                                    f"(t_go falls to 0 at the cut-off, which it never crosses; got "
                                                    f"{c.target!r})")
            deck_number(f"{cpath}.scale", c.scale, minimum=0.0, exclusive=True)
            if c.since is not None:
                _string(f"{cpath}.since", c.since, names, "event name")
    s = spec.solver
    _string("solver.solver", s.solver, sorted(SOLVERS), "solver")
    deck_number("solver.rtol", s.rtol, minimum=0.0, exclusive=True)
    deck_number("solver.atol", s.atol, minimum=0.0, exclusive=True)
    deck_number("solver.max_steps", s.max_steps, minimum=0, exclusive=True, integer=True)
    t0 = float(spec.initial.get("t0", 0.0))
    deck_number("solver.t_max", s.t_max, minimum=t0, exclusive=True)
    if s.min_altitude is not None:
        deck_number("solver.min_altitude", s.min_altitude)
    if s.fixed_step is not None:
        deck_number("solver.fixed_step", s.fixed_step, minimum=0.0, exclusive=True)
    deck_number("output.dt", spec.output.dt, minimum=0.0)
    if not isinstance(spec.output.quantities, (list, tuple)):
        raise deck_error("output.quantities", f"expected an array of quantity names, got {spec.output.quantities!r}")
    for i, q in enumerate(spec.output.quantities):
        _string(f"output.quantities[{i}]", q, what="a quantity name")


def _check_initial(ini):
    """``[initial]``: known keys (see :data:`INITIAL`), each of its kind; position and velocity given."""
    if not isinstance(ini, dict):
        raise deck_error("initial", f"expected a table, got {ini!r}")
    for key, value in ini.items():
        kind = INITIAL.get(key)
        path = f"initial.{key}"
        if kind is None:
            raise deck_error(path, f"unknown key (allowed: {sorted(INITIAL)}){did_you_mean(key, INITIAL)}")
        if isinstance(kind, int):
            _numbers(path, value, shape=(kind,))
        elif isinstance(kind, tuple):
            _string(path, value, kind, "frame")
        elif kind == "epoch":
            parse_epoch(path, value)
        elif kind == "latitude":
            if not (-90.0 <= deck_number(path, value) <= 90.0):
                raise deck_error(path, f"expected a latitude within [-90, 90] deg, got {value!r}")
        else:
            deck_number(path, value, **{"number": {}, "positive": dict(minimum=0.0, exclusive=True),
                                        "non-negative": dict(minimum=0.0)}[kind])
    for key in INITIAL_REQUIRED:
        if key not in ini:
            raise deck_error(f"initial.{key}", "missing")
    by_speed = [k for k in INITIAL_SPEED if k in ini]
    if "velocity_ned" in ini and by_speed:
        raise deck_error(f"initial.{by_speed[0]}", "give velocity_ned, or speed, flight_path_angle_deg and "
                         "heading_deg; not both")
    if "velocity_ned" not in ini and len(by_speed) < len(INITIAL_SPEED):
        missing = "velocity_ned" if not by_speed else next(k for k in INITIAL_SPEED if k not in ini)
        raise deck_error(f"initial.{missing}", "missing (give velocity_ned, or all of speed, flight_path_angle_deg "
                         "and heading_deg)")


# --- parameters ----------------------------------------------------------------------------------


def _fields(cls):
    return {f.name: f for f in dataclasses.fields(cls)}


def _has_default(f):
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _default(f):
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def _table_kinds(f):
    """The table classes a model field takes (its annotation: a table class, or a union such as
    ``Table1D | Table2D``); empty for a field that is not a table."""
    kinds = typing.get_args(f.type) if isinstance(f.type, UnionType) else (f.type,)
    return tuple(k for k in kinds if isinstance(k, type) and issubclass(k, AbstractTable))


def _is_table_field(f):
    return bool(_table_kinds(f))


def _convert(path, cls, name, value, tables, degrees=False):
    """Deck value -> model field value: a table field takes a table name or an inline table, of a kind it takes
    (a 2-D table only where the field takes a :class:`Table2D`); any other field a number or array of numbers (of
    the default's shape and integer kind, where the field has a default), converted from degrees with
    ``degrees``."""
    f = _fields(cls)[name]
    kinds = _table_kinds(f)
    if kinds:
        if isinstance(value, str):
            if value not in tables:
                raise deck_error(path, f"no table {value!r} in [tables] (tables: {sorted(tables)}; so tables.{value} "
                                 f"is not defined){did_you_mean(value, tables)}")
            table, where = tables[value], f" (tables.{value})"
        elif isinstance(value, AbstractTable):
            table, where = value, ""
        elif isinstance(value, dict) and not degrees:
            table, where = _table(path, value), ""
        else:
            raise deck_error(path, f"expected a table name or {{breakpoints = [...], values = [...]}}, got {value!r}")
        if not isinstance(table, kinds):
            raise deck_error(path, f"expected a 1-D table {{breakpoints = [...], values = [...]}} "
                             f"({cls.__name__}.{name} is tabulated against one variable), got a 2-D table{where}, "
                             "with breakpoints_2")
        return table
    arr = _numbers(path, value)
    if degrees:
        arr = np.deg2rad(arr)
    if _has_default(f):
        default = np.asarray(_default(f))
        if arr.shape != default.shape:
            raise deck_error(path, f"expected shape {default.shape}, got {arr.shape} ({value!r})")
        if default.dtype.kind in "iu":
            if not np.all(arr == np.round(arr)):
                raise deck_error(path, f"expected an integer, got {value!r}")
            return jnp.asarray(arr.astype(default.dtype))
    return jnp.asarray(arr)


def _deck_field(cls, key):
    """The model field a deck key sets, and whether it is given in degrees (``<field>_deg``)."""
    fields = _fields(cls)
    if key.endswith(ANGLE_SUFFIX) and key not in fields and key[: -len(ANGLE_SUFFIX)] in fields:
        return key[: -len(ANGLE_SUFFIX)], True
    return key, False


def _normalise_params(path, cls, params, tables, launch_frame, in_force=""):
    """Deck parameters -> field values; returns (values, {field: FROM_EVENT code}). ``in_force`` says where the
    model came from, for the message about a parameter it does not have."""
    fields = _fields(cls)
    out, captured = {}, {}
    for key, value in params.items():
        if key == "q_eci_ref" and isinstance(value, str) and "q_eci_ref" in fields:
            _string(f"{path}.q_eci_ref", value, ("launch",) + tuple(n for n in FROM_EVENT if n != "time"),
                    "attitude reference")
            out[key] = launch_frame  # "event_*": a placeholder, replaced at the event
            if value != "launch":
                captured[key] = FROM_EVENT[value]
            continue
        name, degrees = _deck_field(cls, key)
        if name not in fields or fields[name].metadata.get("static", False):
            allowed = sorted(n for n, f in fields.items() if not f.metadata.get("static", False))
            raise deck_error(f"{path}.{key}", f"unknown parameter of {cls.__name__}{in_force} (parameters: {allowed})"
                             f"{did_you_mean(key, allowed)}")
        if name in out:
            raise deck_error(f"{path}.{key}", "given twice")
        out[name] = _convert(f"{path}.{key}", cls, name, value, tables, degrees)
    if "q_eci_ref" in fields and "q_eci_ref" not in out:
        out["q_eci_ref"] = launch_frame
    return out, captured


def _instantiate(path, cls, params, given={}, in_force=""):  # noqa: B006 - read only
    """``cls(**params)``, complete; a complaint of the model's own checks about one of its fields is restated
    under the deck path of the key that set it, where ``given`` (this input's deck keys) holds it; ``in_force``
    says which model that is when the input did not select one."""
    missing = [n for n, f in _fields(cls).items() if n not in params and not _has_default(f)]
    if missing:
        raise deck_error(f"{path}.{missing[0]}", f"missing (model {cls.__name__} needs {missing})")
    try:
        return cls(**params)
    except InputError as e:
        prefix = f"{cls.__name__}."
        if e.field and e.field.startswith(prefix) and e.problem:
            name, _, part = e.field[len(prefix):].partition(".")
            keys = {_deck_field(cls, key)[0]: key for key in given}
            if name in keys:
                value = given[keys[name]]
                named_table = isinstance(value, str) and _is_table_field(_fields(cls)[name])
                where = f" (in tables.{value}{'.' + part if part else ''})" if named_table else ""
                raise deck_error(f"{path}.{keys[name]}", e.problem + where + in_force) from None
        raise deck_error(path, str(e)) from None


def _model_class(path, slot, name):
    if slot not in MODELS:
        raise deck_error(path, f"unknown slot {slot!r} (slots: {list(SLOTS)}){did_you_mean(slot, SLOTS)}")
    _string(f"{path}.model", name, what="a model name")
    if name not in MODELS[slot]:
        raise deck_error(f"{path}.model", f"unknown {slot} model {name!r} (models: {sorted(MODELS[slot])})"
                         f"{did_you_mean(name, MODELS[slot])}")
    return MODELS[slot][name]


def _leaf_codes(model, codes: dict, default=0):
    """Same structure as ``model``; each leaf gets ``codes[field]`` of the field it lies under."""
    leaves_paths, treedef = jax.tree_util.tree_flatten_with_path(model)
    out = [codes.get(getattr(path[0], "name", None), default) if path else default for path, _ in leaves_paths]
    return jax.tree_util.tree_unflatten(treedef, out)


def _leaf_flags(model, fields_set):
    """Same structure as ``model``, each leaf True iff it lies under a field in ``fields_set``."""
    return _leaf_codes(model, {f: True for f in fields_set}, False)


# --- build: input processing, step by step ---------------------------------------------------------


def build_mission(spec: MissionSpec) -> Program:
    """Validate ``spec`` and compress it into a :class:`Program`. Raises :class:`InputError`.

    The seed's input processing, in order: the event sequence and its classes; the fields that need no model
    (initial conditions, criteria, jumps, solver and output settings); shared tables; each event's
    model selections and parameters per slot; the stage bookkeeping (jettisons against stage indices); the data
    region (tables stacked over events with masks); the initial state; the criteria; the state jumps; the solver
    settings and the output grid.
    """
    structure = _event_sequence(list(spec.events))
    names = [e.name for e in spec.events]
    spec = dated_with_plane(spec)
    events = list(spec.events)
    _check_plain_fields(spec, names)
    t0 = float(spec.initial.get("t0", 0.0))
    radar = _tracking(spec, events, t0)
    tables = _shared_tables(spec)
    launch_frame = _launch_frame(spec, events)
    selection = _model_selection(events, tables, launch_frame)
    _check_requirements(events, selection)
    _check_staging(spec, events, selection)
    table, mask, from_event, models0 = _with_tracking(radar, len(events), *_data_region(events, selection))
    models0 = jax.tree.map(lambda v, c: jnp.where(c == 1, t0, v).astype(v.dtype), models0,
                           jax.tree.map(lambda c: c[0], from_event))
    y0 = _initial_state(spec, models0)
    sampled = _sampled_slots(spec, events, selection, table)
    layout, targets, scales = _criteria_layout(spec, events, names, models0, y0, selection.candidates, sampled,
                                               table_output_names(radar))
    jettison, dmass, dv, dv_eci = _jumps(events)
    grid = _output_grid(spec, t0)
    return Program(layout, structure, models0, table, mask, from_event, targets, scales, jettison, dmass, dv, dv_eci,
                   y0, jnp.asarray(t0), jnp.asarray(float(spec.solver.t_max)), jnp.asarray(grid))


def _tracking(spec, events, t0):
    """The deck's ground stations as the tracking slot's :class:`GroundRadar` (``None`` without any), checked; the
    stations are the mission's, from the first event on, and no event gives the tracking slot inputs."""
    for k, e in enumerate(events):
        if "tracking" in e.inputs:
            raise deck_error(f"events[{k}] ({e.name}).tracking", "ground stations are given in [[tracking.stations]] "
                             "(for the whole mission), not as event inputs")
    if not isinstance(spec.tracking, (list, tuple)):
        raise deck_error("tracking.stations", f"expected an array of tables, got {spec.tracking!r}")
    return radar_from_deck(spec.tracking, t0, float(spec.output.dt))


def _with_tracking(radar, n_events, table, mask, from_event, models0):
    """The data region with the stations in the tracking slot: the same at every event (no event sets them)."""
    if radar is None:
        return table, mask, from_event, models0
    slot = lambda m: m.tracking  # noqa: E731
    stacked = jax.tree.map(lambda x: jnp.asarray(np.broadcast_to(np.asarray(x), (n_events,) + np.shape(x))), radar)
    never = jax.tree.map(lambda x: jnp.zeros(x.shape, bool), stacked)
    zero = jax.tree.map(lambda x: jnp.zeros(x.shape, jnp.int32), stacked)
    return (eqx.tree_at(slot, table, stacked), eqx.tree_at(slot, mask, never), eqx.tree_at(slot, from_event, zero),
            eqx.tree_at(slot, models0, radar))


def _event_sequence(events):
    """Names, classes and the sequencing structure of the events (DESIGN 4.2)."""
    if not events:
        raise deck_error("events", "missing (a mission needs at least one event)")
    names = [e.name for e in events]
    for i, e in enumerate(events):
        if not isinstance(e.name, str) or not e.name:
            raise deck_error(f"events[{i}].name", f"expected a non-empty string, got {e.name!r}")
        if names.count(e.name) > 1:
            raise deck_error(f"events[{i}].name", f"duplicate event name {e.name!r}")
        _string(f"events[{i}] ({e.name}).class", e.event_class, EVENT_CLASSES, "event class")
    try:
        return seq.event_structure([e.event_class for e in events], names=names)
    except ValueError as err:
        raise deck_error("events", str(err)) from None


def _shared_tables(spec):
    """``[tables.NAME]`` -> :class:`Table1D` or :class:`Table2D` (checked: monotonic breakpoints, matching
    shapes; whether the fields that use it take its kind: :func:`_convert`)."""
    if not isinstance(spec.tables, dict):
        raise deck_error("tables", f"expected a table of [tables.NAME] entries, got {spec.tables!r}")
    return {tname: _table(f"tables.{tname}", t) for tname, t in spec.tables.items()}


@dataclasses.dataclass
class _Selection:
    """Which models each slot uses, and what each event gives them (input order)."""

    candidates: dict  # slot -> [model names], the first event's (or the default) first
    selects: list  # per event: slot -> model name selected there
    given: list  # per event: (slot, model) -> (params given, {field: FROM_EVENT code})
    first_complete: dict  # (slot, model) -> its parameters when first selected


def _model_selection(events, tables, launch_frame) -> _Selection:
    """Each event's model selections and parameters, checked: known slots, models and parameters; a model is
    complete (every required parameter given) when it is selected; fixed slots keep their model."""
    current = dict(DEFAULTS)
    origin = {s: f"the default, as events[0] ({events[0].name}).{s}.model is not given" for s in SLOTS}
    sel = _Selection({s: [DEFAULTS[s]] for s in SLOTS}, [], [], {})
    cumulative = {}  # (slot, model) -> params so far, in input order
    for k, e in enumerate(events):
        selects, given = {}, {}
        for slot, inp in e.inputs.items():
            path = f"events[{k}] ({e.name}).{slot}"
            name = inp.model if inp.model is not None else current[slot]
            cls = _model_class(path, slot, name)
            if inp.model is not None:
                if k > 0 and slot in FIXED_SLOTS and name != current[slot]:
                    raise InputError(f"{path}.model: the {slot} model cannot change after the first event")
                selects[slot] = name
                current[slot] = name
                origin[slot] = f"selected at {path}.model"
                if k == 0:
                    sel.candidates[slot] = [name]
                elif name not in sel.candidates[slot]:
                    sel.candidates[slot].append(name)
            in_force = (f" (the model in force, {name!r}: {origin[slot]}; {path}.model is not given)"
                        if inp.model is None else "")
            params, captured = _normalise_params(path, cls, inp.params, tables, launch_frame, in_force)
            cumulative.setdefault((slot, name), {}).update(params)
            given[(slot, name)] = (params, captured)
            if inp.model is not None or inp.params:  # complete and valid when selected; valid where changed
                _instantiate(path, cls, cumulative[(slot, name)], inp.params, in_force)
            if inp.model is not None:
                sel.first_complete.setdefault((slot, name), dict(cumulative[(slot, name)]))
        sel.selects.append(selects)
        sel.given.append(given)
    return sel


def _data_region(events, sel: _Selection):
    """The data region of DESIGN 4.4: every candidate model as it stands after each event, stacked over
    events (``table``), with the leaves each event sets (``mask``) and the values it supplies itself
    (``from_event`` codes). Returns ``(table, mask, from_event, models after the first event)``."""
    running, captured_running = {}, {}
    instances = {}  # (slot, model) -> the candidate as it stands, rebuilt only at the events that give it values
    per_event_models, per_event_mask, per_event_code = [], [], []
    for k, e in enumerate(events):
        for key, (given_k, captured_k) in sel.given[k].items():
            instances.pop(key, None)
            running.setdefault(key, {}).update(given_k)
            captured_running.setdefault(key, {})
            for f in given_k:  # an explicit value ends an earlier "from the event" rule; a new rule starts one
                captured_running[key].pop(f, None)
            captured_running[key].update(captured_k)
        slots_k, mask_k, code_k = {}, {}, {}
        for slot in SLOTS:
            insts, masks, codes_ = [], [], []
            for name in sel.candidates[slot]:
                inst, fields_set, codes = _candidate_after_event(sel, k, slot, name, running, captured_running,
                                                                 instances)
                insts.append(inst)
                masks.append(_leaf_flags(inst, fields_set))
                codes_.append(_leaf_codes(inst, codes))
            if len(sel.candidates[slot]) > 1:
                idx = sel.candidates[slot].index(sel.selects[k].get(slot, sel.candidates[slot][0]))
                slots_k[slot] = Switch(tuple(insts), jnp.asarray(idx, dtype=jnp.int32))
                mask_k[slot] = Switch(tuple(masks), slot in sel.selects[k])
                code_k[slot] = Switch(tuple(codes_), 0)
            else:
                slots_k[slot], mask_k[slot], code_k[slot] = insts[0], masks[0], codes_[0]
        per_event_models.append(Models(**slots_k))
        per_event_mask.append(Models(**mask_k))
        per_event_code.append(Models(**code_k))
    if any(c > 1 for c in jax.tree.leaves(per_event_code[0])):
        captures = "/".join(repr(name) for name in FROM_EVENT if name != "time")
        raise InputError(f"events[0] ({events[0].name}): q_eci_ref {captures} needs a state before the event; use "
                         "'launch' at the first event")

    def stack(trees):  # stacked in NumPy, moved to the device in one call (eager jnp.stack per leaf costs ~0.2 s)
        first = jax.tree.structure(trees[0])
        trees = [t if jax.tree.structure(t) == first else _table_names_of(trees[0], t, f"events[{k}] ({e.name})")
                 for k, (t, e) in enumerate(zip(trees, events))]
        _check_shapes_kept(events, trees)
        return jax.device_put(jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees))

    return stack(per_event_models), stack(per_event_mask), stack(per_event_code), per_event_models[0]


def _check_shapes_kept(events, per_event):
    """Every parameter keeps its shape from event to event (a table its number of breakpoints): the data region
    stacks each one over the events. Refused at the first event that changes one, with the deck field named."""
    flat = [jax.tree_util.tree_flatten_with_path(t)[0] for t in per_event]
    for k in range(1, len(flat)):
        for (path, value), (_, before) in zip(flat[k], flat[k - 1]):
            if np.shape(value) != np.shape(before):
                raise deck_error(f"events[{k}] ({events[k].name}).{_parameter_path(path)}",
                                 f"shape {np.shape(value)} here, {np.shape(before)} at events[{k - 1}] "
                                 f"({events[k - 1].name}): a parameter keeps its shape from event to event (a table "
                                 "its number of breakpoints)")


def _parameter_path(key_path):
    """``slot.field[.part]`` of a leaf of Models from its pytree key path (a switched slot's candidate left out: the
    deck names the parameter, not the candidate)."""
    keys = [str(getattr(p, "name", getattr(p, "idx", p))) for p in key_path]
    if keys[1:2] == ["candidates"]:
        keys = keys[:1] + keys[3:]
    return ".".join(keys)


def _table_names_of(first, tree, where):
    """``tree`` with each table (:class:`Table1D`, :class:`Table2D`) named as in ``first``: a table's name is
    static structure (for its error messages), so a table parameter that a later event sets from another named
    table (``x_cp = "x_cp_core"`` after ``"x_cp_launch"``) would otherwise stack as a different pytree. A table
    that changes kind (1-D to 2-D) between events cannot stack: refused, naming the event (``where``), slot and
    field."""
    is_table = lambda x: isinstance(x, AbstractTable)  # noqa: E731

    def renamed(key, a, b):
        if not is_table(a):
            return b
        if type(a) is not type(b):
            raise deck_error(f"{where}.{_parameter_path(key)}", "a table that events set must keep its kind at every "
                             f"event (the events' values are stacked): a {type(a).__name__} at the first event, "
                             f"a {type(b).__name__} here")
        return jax.tree.unflatten(jax.tree.structure(a), jax.tree.leaves(b))

    return jax.tree_util.tree_map_with_path(renamed, first, tree, is_leaf=is_table)


def _candidate_after_event(sel: _Selection, k, slot, name, running, captured_running, instances):
    """Candidate model ``name`` of ``slot`` as it stands after event ``k`` (before it is first set: its first
    values), the fields event ``k`` sets in it, and the FROM_EVENT codes of the values the event supplies.
    ``instances``: the candidates built so far, by ``(slot, name)``, reused while no event changes their values
    (building a model runs its checks eagerly: most of input processing's time on a many-event deck)."""
    cls = MODELS[slot][name]
    key = (slot, name)
    params = dict(sel.first_complete.get(key, {}))
    params.update(running.get(key, {}))
    if key not in instances:
        instances[key] = _instantiate(f"{slot}.{name}", cls, params)
    inst = instances[key]
    chosen = sel.selects[k].get(slot) == name
    given, captured = sel.given[k].get(key, ({}, {}))
    fields_set = set(given)
    if chosen:
        fields_set |= set(params)  # selecting a model (re)initialises all its given parameters
    codes = dict(captured_running.get(key, {})) if chosen else dict(captured)
    if (chosen or fields_set) and "t_ref" in _fields(cls) and "t_ref" not in given:
        codes["t_ref"] = FROM_EVENT["time"]
        fields_set.add("t_ref")
    fields_set |= set(codes)
    return inst, fields_set, codes


def _output_grid(spec, t0):
    """The output grid [s] (``output.dt = 0``: none); the settings were checked by :func:`_check_plain_fields`."""
    return np.arange(t0, spec.solver.t_max, spec.output.dt) if spec.output.dt > 0 else np.zeros(0)


def dated_with_plane(spec: MissionSpec) -> MissionSpec:
    """``spec`` as input processing reads it: the first event's Earth model turned to ``initial.epoch``'s Earth
    rotation angle (:func:`_dated_earth`), and the values that name the ``[plane]`` put in
    (:func:`flightsim_jax.mission.plane.with_plane_values`). Unchanged for a deck with neither."""
    events = _dated_earth(spec, list(spec.events))
    spec = dataclasses.replace(spec, events=tuple(events))
    return with_plane_values(spec, lambda: _first_earth(events))


def _dated_earth(spec, events):
    """``events`` with the first event's Earth model turned to the epoch's Earth rotation angle, where ``[initial]``
    gives an epoch: ``theta0 = ERA(epoch) - omega t0``, so that the angle is ERA(epoch) at ``t0``. An Earth model
    given its own ``theta0`` then is refused (one orientation of ECEF)."""
    if "epoch" not in spec.initial:
        return events
    for k, e in enumerate(events):
        earth_in = e.inputs.get("earth")
        given = [key for key in (earth_in.params if earth_in is not None else {}) if key in ("theta0", "theta0_deg")]
        if given:
            raise deck_error(f"events[{k}] ({e.name}).earth.{given[0]}", "the Earth's rotation angle comes from "
                             "initial.epoch here: give one or the other")
    omega = float(_first_earth(events).omega)
    t0 = deck_number("initial.t0", spec.initial.get("t0", 0.0))
    theta0 = earth_angle_at_epoch("initial.epoch", spec.initial["epoch"]) - omega * t0
    earth_in = events[0].inputs.get("earth")
    dated = (SlotInput(None, {"theta0": theta0}) if earth_in is None
             else dataclasses.replace(earth_in, params={**earth_in.params, "theta0": theta0}))
    return [dataclasses.replace(events[0], inputs={**events[0].inputs, "earth": dated}), *events[1:]]


def _first_earth(events):
    """The Earth model in force after the first event's t⁰ (its inputs, or the default)."""
    earth_in = events[0].inputs.get("earth")
    name = earth_in.model if earth_in is not None and earth_in.model else DEFAULTS["earth"]
    path = f"events[0] ({events[0].name}).earth"
    cls = _model_class(path, "earth", name)
    given = {} if earth_in is None else earth_in.params
    return _instantiate(path, cls, _normalise_params(path, cls, given, {}, None)[0], given)


def _launch_frame(spec, events):
    """q_eci_ned of the launch site at the initial epoch (the default attitude reference)."""
    return launch_frame_of(spec.initial, _first_earth(events))


def launch_frame_of(initial: dict, earth):
    """q_eci_ned (4,) of the launch site of ``initial`` (the ``[initial]`` values, deck units: degrees) at its
    epoch ``t0`` [s], for the Earth model ``earth``; traceable in the latitude and longitude."""
    lat, lon = (jnp.deg2rad(jnp.asarray(initial[k], dtype=float)) for k in ("latitude_deg", "longitude_deg"))
    return quat_multiply(q_eci_ecef(earth, float(initial.get("t0", 0.0))), q_ecef_ned(lat, lon))


def _initial_state(spec, models0):
    if "mass_kg" not in spec.initial and getattr(models0.mass, "liftoff_mass", None) is None:
        raise deck_error("initial.mass_kg", f"missing (the mass model {type(models0.mass).__name__} gives no "
                         "liftoff mass)")
    return initial_state_of(spec.initial, models0)


def initial_state_of(initial: dict, models0):
    """The initial :class:`State` from the ``[initial]`` values (deck units) and the models in force after the
    first event's t⁰ (the Earth model; the mass model's liftoff mass when ``mass_kg`` is not given). Traceable
    in the numeric values, so that a study can re-derive the state of dispersed initial conditions."""
    kwargs = {key: tuple(value) if isinstance(value, list) else value for key, value in initial.items()
              if key not in NOT_STATE}
    if "mass_kg" not in kwargs:
        kwargs["mass_kg"] = models0.mass.liftoff_mass()
    kwargs["extras"] = {ANGULAR_RATE_EXTRA: 0.0}
    for slot in SLOTS:  # the integrals a sampled model reads its true increments from (an IMU's), from zero
        kwargs["extras"].update({n: np.zeros(3) for n in getattr(getattr(models0, slot), "integrated_outputs", ())})
    y = initial_state(models0.earth, t0=float(initial.get("t0", 0.0)), **kwargs)
    discrete = initial_discrete(models0)  # sampled-data models' states (DESIGN 8); none: the state as before
    return State(y.r, y.v, y.q, y.w, y.m, y.extras, discrete) if discrete else y


def _sampled_slots(spec, events, sel: _Selection, table):
    """The slots holding a sampled-data model (DESIGN 8), the sample-interval budget of a phase and the output-grid
    points one interval saves: ``((slots), max_intervals, interval_saves)``. A sampled model is selected at the
    first event and stays (its parameters, the period among them, may change at events): its discrete state lives in
    the state from the start. ``interval_saves``: the grid points an interval of twice the longest period the deck
    gives spans (``Layout.interval_saves``; an interval is at most the shortest period in force)."""
    slots, min_period, max_period = [], np.inf, 0.0
    for slot in SLOTS:
        names = sel.candidates[slot]
        if not any(is_sampled_class(MODELS[slot][n]) for n in names):
            continue
        if len(names) > 1:
            k = next(k for k, chosen in enumerate(sel.selects) if chosen.get(slot) in names[1:])
            raise deck_error(f"events[{k}] ({events[k].name}).{slot}.model", f"the {slot} model cannot change at a "
                             f"later event when a sampled-data model is among {names} (select the sampled model "
                             "at the first event and keep it; its parameters may change)")
        slots.append(slot)
        min_period = min(min_period, float(np.min(np.asarray(getattr(table, slot).period))))
        max_period = max(max_period, float(np.max(np.asarray(getattr(table, slot).period))))
    if not slots:
        return (), 0, 0
    span = float(spec.solver.t_max) - float(spec.initial.get("t0", 0.0))
    budget = int(np.ceil(span / min_period)) + 2
    if budget > MAX_INTERVALS:
        raise deck_error("solver.t_max", f"{span:g} s of flight at the shortest sample period {min_period:g} s is "
                         f"{budget} sample intervals (at most {MAX_INTERVALS}); shorten t_max or lengthen the period")
    saves = int(np.ceil(2.0 * max_period / float(spec.output.dt))) + 1 if spec.output.dt > 0 else 0
    return tuple(slots), budget, saves


def _check_requirements(events, sel: _Selection):
    """A model that declares ``requires_rotational`` (the rotational models it works with, e.g. strapdown
    navigation: 6DOF) is refused, at the event that selects it, when the rotational model (a fixed slot) is another."""
    rotational = sel.candidates["rotational"][0]
    for k, chosen in enumerate(sel.selects):
        for slot, name in chosen.items():
            need = getattr(MODELS[slot][name], "requires_rotational", None)
            if need is not None and rotational not in need:
                raise deck_error(f"events[{k}] ({events[k].name}).{slot}.model", f"{name!r} needs the rotational "
                                 f"model {' or '.join(repr(n) for n in need)} (in force: {rotational!r}; in 3DOF the "
                                 "acting attitude is the command and the gyros sense no rotation)")


def _stage_bookkeeping(cls):
    """Whether mass model ``cls`` counts its propellant by a stage index (``stage`` into ``dry_masses``, as
    :class:`~flightsim_jax.vehicle.mass.StagedMass`), so that the index must follow the jettisons."""
    return cls.has_stages and {"stage", "dry_masses"} <= set(_fields(cls))


def _stage_index(params, cls):
    """The stage index [-] in model parameters ``params`` (checked values), the field's default if not given."""
    return int(np.asarray(params.get("stage", _default(_fields(cls)["stage"]))))


def _check_staging(spec, events, sel: _Selection):
    """Jettisons and the stage index of a staged mass model move together (refused at the event, naming the field).

    The jump at t⁰ of event ``k`` runs ``jettison(m)`` of the mass model in force *before* the event's inputs: it
    drops that model's burning stage ``s`` (dry mass and any propellant left) and leaves the stack above it. The
    model then counts as propellant ``m - burnout_mass()``, which assumes every stage below its ``stage`` index is
    gone. So while a staged model stays in force, the index after an event is ``s + 1`` at a jettison and ``s``
    otherwise: without the jettison the dropped stage's dry mass would count as propellant of the next stage, with
    a jettison but no new index the propellant would be negative by the dropped dry mass (a burnout criterion then
    fires at once), and a skipped or lowered index miscounts whole stages. The last stage cannot be dropped while
    the model stays in force (no stage would be left to burn); selecting another mass model at that event can.
    The first event's jumps are not applied (the flight starts there), so it has no jettison, delta_mass or
    delta_v; and without
    ``initial.mass_kg`` the flight starts at the liftoff mass, every stage loaded, so on stage 0."""
    mass = MODELS["mass"]
    running = {}  # mass model name -> its parameters as they stand (the values given so far)
    before = None  # the mass model in force before event k (after event k - 1)
    for k, e in enumerate(events):
        path = f"events[{k}] ({e.name})"
        after = sel.selects[k].get("mass", before or DEFAULTS["mass"])
        old = dict(running.get(after, {}))
        for (slot, name), (params, _) in sel.given[k].items():
            if slot == "mass":
                running.setdefault(name, {}).update(params)
        cls = mass[after]
        if k == 0:
            if e.jettison:
                raise deck_error(f"{path}.jettison", "the first event has no jettison: the flight starts there and its "
                                 "state jumps are not applied (nothing has flown to drop)")
            if e.delta_mass != 0.0:
                raise deck_error(f"{path}.delta_mass", f"got {e.delta_mass!r}, but the first event's state jumps are "
                                 "not applied (the flight starts there): give the starting mass as initial.mass_kg")
            if np.any(np.asarray(e.delta_v, dtype=float) != 0.0):
                raise deck_error(f"{path}.delta_v", f"got {list(np.asarray(e.delta_v, dtype=float))}, but the first "
                                 "event's state jumps are not applied (the flight starts there): give the starting "
                                 "velocity in [initial]")
            s0 = _stage_index(running.get(after, {}), cls) if _stage_bookkeeping(cls) else 0
            if s0 != 0 and "mass_kg" not in spec.initial:
                raise deck_error(f"{path}.mass.stage", f"the flight starts on stage {s0}, but without initial.mass_kg "
                                 f"it starts at the liftoff mass with every stage loaded (stages 0 ... {s0 - 1} "
                                 "included, which would count as propellant): give initial.mass_kg, or start on "
                                 "stage 0")
            before = after
            continue
        if e.jettison and not mass[before].has_stages:
            selected = f"; this event selects {after!r}, which takes over after the jump" if after != before else ""
            raise deck_error(f"{path}.jettison", f"the mass model in force ({before!r}) has no stages to drop (the "
                             f"jump runs the model in force before the event's inputs{selected}; models with stages: "
                             f"{sorted(n for n, c in mass.items() if c.has_stages)})")
        if after == before and _stage_bookkeeping(cls):
            s_old, s_new = _stage_index(old, cls), _stage_index(running[after], cls)
            n = int(np.shape(running[after]["dry_masses"])[0])
            if e.jettison and s_new == s_old:
                if s_old == n - 1:
                    raise deck_error(f"{path}.jettison", f"stage {s_old} is the last stage (dry_masses has {n}): a "
                                     "jettison would leave no stage to burn while the staged model stays in force "
                                     "(select another mass model at this event to drop it)")
                raise deck_error(f"{path}.mass.stage", f"{e.name} jettisons stage {s_old} (jettison = true) but the "
                                 f"stage index stays {s_old}; expected stage = {s_old + 1} (the dropped stage's dry "
                                 "mass would make the propellant negative)")
            if e.jettison and s_new != s_old + 1:
                raise deck_error(f"{path}.mass.stage", f"stage changes from {s_old} to {s_new} at {e.name}: a jettison "
                                 f"drops one stage, the burning one; expected stage = {s_old + 1}")
            if not e.jettison and s_new == s_old + 1:
                raise deck_error(f"{path}.jettison", f"stage changes from {s_old} to {s_new} at {e.name} without a "
                                 f"jettison; expected jettison = true (stage {s_old} would stay on board, its dry mass "
                                 f"counted as propellant of stage {s_new})")
            if not e.jettison and s_new != s_old:
                raise deck_error(f"{path}.mass.stage", f"stage changes from {s_old} to {s_new} at {e.name} without a "
                                 f"jettison; the stage index stays {s_old} here, or moves on by one (to "
                                 f"{s_old + 1}) at a jettison")
        before = after


MAX_INTERVALS = 10_000_000
"""The most sample intervals a phase may hold (the static bound of the sampled-phase loop)."""


def _criteria_layout(spec, events, names, models0, y0, candidates, sampled=((), 0, 0), extra_outputs=()):
    """Every criterion's quantity checked against the quantities the models provide (the rest of each
    criterion was checked by :func:`_check_plain_fields`) and laid out, with the output requests and solver settings, in the static :class:`Layout`."""
    available = _available_quantities(models0, y0)
    ev, qty, direc, since, targets, scales = [], [], [], [], [], []
    for k, e in enumerate(events):
        for j, c in enumerate(e.criteria):
            field = f"events[{k}] ({e.name}).criteria[{j}].quantity"
            check_quantity(field, c.quantity, available)
            if available[c.quantity] != ():
                raise deck_error(field, f"{c.quantity!r} is a vector of shape {available[c.quantity]} and a criterion "
                                 f"tests a scalar: name one component, e.g. '{c.quantity}[0]'")
            ev.append(k)
            qty.append(c.quantity)
            direc.append(c.direction)
            since.append(-1 if c.since is None else names.index(c.since))
            targets.append(float(c.target))
            scales.append(float(c.scale))
    s = spec.solver
    layout = Layout(
        event_names=tuple(names), event_classes=tuple(e.event_class for e in events), criterion_event=tuple(ev),
        criterion_quantity=tuple(qty), criterion_direction=tuple(direc), criterion_since=tuple(since),
        output_names=tuple(dict.fromkeys((*_check_outputs(spec, available), *extra_outputs))) if spec.output.dt > 0
        else tuple(_check_outputs(spec, available)), switched_slots=tuple(
            sl for sl in SLOTS if len(candidates[sl]) > 1), candidate_names=tuple(tuple(candidates[sl]) for sl in SLOTS),
        solver=s.solver, rtol=float(s.rtol), atol=float(s.atol), max_steps=int(s.max_steps),
        min_altitude=None if s.min_altitude is None else float(s.min_altitude),
        fixed_step=None if s.fixed_step is None else float(s.fixed_step),
        sampled_slots=sampled[0], max_intervals=sampled[1], interval_saves=sampled[2],
    )
    return layout, jnp.asarray(targets, dtype=float), jnp.asarray(scales, dtype=float)


_AVAILABLE = {}


def _available_quantities(models0, y0):
    """:func:`available_quantities`, remembered by the models' and state's structure and leaf shapes (all the
    abstract trace it runs depends on), so that building many variants of a deck traces the vector field once."""
    leaves, treedef = jax.tree.flatten((models0, y0))
    key = (treedef, tuple((np.shape(x), jnp.result_type(x).name) for x in leaves))
    try:
        hash(key)
    except TypeError:  # a static field that cannot be hashed: no memory
        return available_quantities(models0, y0)
    if key not in _AVAILABLE:
        _AVAILABLE[key] = MappingProxyType(available_quantities(models0, y0))
    return _AVAILABLE[key]


def _check_outputs(spec, available):
    for i, name in enumerate(spec.output.quantities):
        check_quantity(f"output.quantities[{i}]", name, available)
    return spec.output.quantities


def _jumps(events):
    """The state jumps of each event's t⁰ (checked by :func:`_check_plain_fields` and :func:`_check_staging`):
    jettison, delta_mass [kg], delta_v [m/s] and its frame."""
    n = len(events)
    jettison = np.zeros(n, bool)
    dmass = np.zeros(n)
    dv = np.zeros((n, 3))
    dv_eci = np.zeros(n, bool)
    for k, e in enumerate(events):
        jettison[k] = bool(e.jettison)
        dmass[k] = e.delta_mass
        dv[k] = np.asarray(e.delta_v, dtype=float)
        dv_eci[k] = e.delta_v_frame == "eci"
    return jnp.asarray(jettison), jnp.asarray(dmass), jnp.asarray(dv), jnp.asarray(dv_eci)
