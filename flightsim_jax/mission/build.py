"""Input processing: a :class:`MissionSpec` -> a validated, compiled-ready :class:`Program`.

Everything a deck can get wrong is checked here, in Python, before anything is traced or compiled, and
errors name the deck field (``events[3].propulsion.isp_vac: ...``). The inputs are compressed into the
data region of DESIGN 4.4: per slot, a table stacked over events (leading axis = event index) and a mask
of which events set which leaves, so that ``params = where(mask[k], table[k], params)`` at t⁰ of event k.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError
from .._math.interp import Table1D
from .._math.quaternion import quat_multiply
from ..dynamics.state import initial_state
from ..dynamics.vector_field import SLOTS, Models
from ..environment.earth import q_ecef_ned, q_eci_ecef
from ..executive.phase import available_quantities, check_quantity
from ..executive.program import SOLVERS, Layout, Program
from ..executive.switch import Switch
from ..registry import DEFAULTS, FIXED_SLOTS, MODELS
from . import _sequencing as seq
from .criteria import DIRECTIONS
from .quantities import ANGULAR_RATE_EXTRA
from .spec import EVENT_CLASSES, MissionSpec

ANGLE_SUFFIX = "_deg"
FROM_EVENT = {"time": 1, "event_attitude": 2, "event_velocity": 3}
"""Codes of parameter leaves filled at t⁰ from the event itself: ``t_ref`` fields not given take the event
time; an attitude reference ``q_eci_ref = "event_attitude"`` takes the acting attitude at t⁻, and
``"event_velocity"`` the velocity frame at t⁻ (body x along the inertial velocity, z toward the Earth);
``"launch"`` (the default) is the launch-site NED frame at the initial epoch."""
DELTA_V_FRAMES = ("vnb", "eci")


# --- parameters ----------------------------------------------------------------------------------


def _fields(cls):
    return {f.name: f for f in dataclasses.fields(cls)}


def _has_default(f):
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _default(f):
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def _convert(path, cls, name, value, tables):
    """Deck value -> model field value (``_deg`` handled by the caller)."""
    f = _fields(cls)[name]
    if isinstance(value, str):
        if value not in tables:
            raise InputError(f"{path}: table {value!r} is not defined in [tables] (have {sorted(tables)})")
        return tables[value]
    if isinstance(value, dict) and set(value) == {"breakpoints", "values"}:
        return Table1D(value["breakpoints"], value["values"], name=path)
    if isinstance(value, Table1D):
        return value
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: expected a number or array, got {value!r}") from None
    if _has_default(f):
        default = np.asarray(_default(f))
        if isinstance(_default(f), Table1D):
            raise InputError(f"{path}: expected a table name or {{breakpoints, values}}, got {value!r}")
        if arr.shape != default.shape:
            raise InputError(f"{path}: expected shape {default.shape}, got {arr.shape}")
        if default.dtype.kind in "iu":
            if not np.all(arr == np.round(arr)):
                raise InputError(f"{path}: expected an integer, got {value!r}")
            return jnp.asarray(arr.astype(default.dtype))
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{path}: must be finite, got {value!r}")
    return jnp.asarray(arr)


def _normalise_params(path, cls, params, tables, launch_frame):
    """Deck parameters -> field values; returns (values, {field: FROM_EVENT code})."""
    fields = _fields(cls)
    out, captured = {}, {}
    for key, value in params.items():
        if key == "q_eci_ref" and isinstance(value, str) and "q_eci_ref" in fields:
            if value == "launch":
                out[key] = launch_frame
            elif value in ("event_attitude", "event_velocity"):
                out[key] = launch_frame  # placeholder, replaced at the event
                captured[key] = FROM_EVENT[value]
            else:
                raise InputError(f"{path}.q_eci_ref: expected 'launch', 'event_attitude' or 'event_velocity', "
                                 f"or a quaternion; got {value!r}")
            continue
        name = key
        if key.endswith(ANGLE_SUFFIX) and key not in fields and key[: -len(ANGLE_SUFFIX)] in fields:
            name = key[: -len(ANGLE_SUFFIX)]
            value = np.deg2rad(np.asarray(value, dtype=float))
        if name not in fields or fields[name].metadata.get("static", False):
            allowed = sorted(n for n, f in fields.items() if not f.metadata.get("static", False))
            raise InputError(f"{path}.{key}: unknown parameter of {cls.__name__} (parameters: {allowed})")
        if name in out:
            raise InputError(f"{path}.{key}: given twice")
        out[name] = _convert(f"{path}.{key}", cls, name, value, tables)
    if "q_eci_ref" in fields and "q_eci_ref" not in out:
        out["q_eci_ref"] = launch_frame
    return out, captured


def _instantiate(path, cls, params):
    missing = [n for n, f in _fields(cls).items() if n not in params and not _has_default(f)]
    if missing:
        raise InputError(f"{path}: model {cls.__name__} needs parameter(s) {missing}")
    try:
        return cls(**params)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None


def _model_class(path, slot, name):
    if slot not in MODELS:
        raise InputError(f"{path}: unknown slot {slot!r} (slots: {list(SLOTS)})")
    if name not in MODELS[slot]:
        raise InputError(f"{path}.model: unknown {slot} model {name!r} (models: {sorted(MODELS[slot])})")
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

    The seed's input processing, in order: the event sequence and its classes; shared tables; each event's
    model selections and parameters per slot; the data region (tables stacked over events with masks);
    the initial state; the criteria; the state jumps; the solver settings and the output grid.
    """
    events = list(spec.events)
    structure = _event_sequence(events)
    names = [e.name for e in events]
    tables = _shared_tables(spec)
    launch_frame = _launch_frame(spec, events)
    selection = _model_selection(events, tables, launch_frame)
    table, mask, from_event, models0 = _data_region(events, selection)
    t0 = float(spec.initial.get("t0", 0.0))
    models0 = jax.tree.map(lambda v, c: jnp.where(c == 1, t0, v).astype(v.dtype), models0,
                           jax.tree.map(lambda c: c[0], from_event))
    y0 = _initial_state(spec, models0)
    layout, targets, scales = _criteria_layout(spec, events, names, models0, y0, selection.candidates)
    jettison, dmass, dv, dv_eci = _jumps(events, selection)
    grid = _output_grid(spec, t0)
    return Program(layout, structure, models0, table, mask, from_event, targets, scales, jettison, dmass, dv, dv_eci,
                   y0, jnp.asarray(t0), jnp.asarray(float(spec.solver.t_max)), jnp.asarray(grid))


def _event_sequence(events):
    """Names, classes and the sequencing structure of the events (DESIGN 4.2)."""
    if not events:
        raise InputError("events: a mission needs at least one event")
    names = [e.name for e in events]
    for i, e in enumerate(events):
        if not isinstance(e.name, str) or not e.name:
            raise InputError(f"events[{i}].name: must be a non-empty string")
        if names.count(e.name) > 1:
            raise InputError(f"events[{i}].name: duplicate event name {e.name!r}")
        if e.event_class not in EVENT_CLASSES:
            raise InputError(f"events[{i}] ({e.name}).class: unknown event class {e.event_class!r} "
                             f"(classes: {list(EVENT_CLASSES)})")
    try:
        return seq.event_structure([e.event_class for e in events], names=names)
    except ValueError as err:
        raise InputError(f"events: {err}") from None


def _shared_tables(spec):
    """``[tables.NAME]`` -> :class:`Table1D` (checked: monotonic breakpoints, matching lengths)."""
    tables = {}
    for tname, t in spec.tables.items():
        if not isinstance(t, dict) or set(t) != {"breakpoints", "values"}:
            raise InputError(f"tables.{tname}: expected breakpoints = [...] and values = [...]")
        tables[tname] = Table1D(t["breakpoints"], t["values"], name=f"tables.{tname}")
    return tables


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
    sel = _Selection({s: [DEFAULTS[s]] for s in SLOTS}, [], [], {})
    cumulative = {}  # (slot, model) -> params so far, in input order
    for k, e in enumerate(events):
        selects, given = {}, {}
        for slot, inp in e.inputs.items():
            path = f"events[{k}] ({e.name}).{slot}"
            if slot not in MODELS:
                raise InputError(f"events[{k}] ({e.name}): unknown slot {slot!r} (slots: {list(SLOTS)})")
            name = inp.model if inp.model is not None else current[slot]
            cls = _model_class(path, slot, name)
            if inp.model is not None:
                if k > 0 and slot in FIXED_SLOTS and name != current[slot]:
                    raise InputError(f"{path}.model: the {slot} model cannot change after the first event")
                selects[slot] = name
                current[slot] = name
                if k == 0:
                    sel.candidates[slot] = [name]
                elif name not in sel.candidates[slot]:
                    sel.candidates[slot].append(name)
            params, captured = _normalise_params(path, cls, inp.params, tables, launch_frame)
            cumulative.setdefault((slot, name), {}).update(params)
            given[(slot, name)] = (params, captured)
            if inp.model is not None:
                _instantiate(path, cls, cumulative[(slot, name)])  # complete and valid when selected
                sel.first_complete.setdefault((slot, name), dict(cumulative[(slot, name)]))
        sel.selects.append(selects)
        sel.given.append(given)
    return sel


def _data_region(events, sel: _Selection):
    """The data region of DESIGN 4.4: every candidate model as it stands after each event, stacked over
    events (``table``), with the leaves each event sets (``mask``) and the values it supplies itself
    (``from_event`` codes). Returns ``(table, mask, from_event, models after the first event)``."""
    running, captured_running = {}, {}
    per_event_models, per_event_mask, per_event_code = [], [], []
    for k, e in enumerate(events):
        for key, (given_k, captured_k) in sel.given[k].items():
            running.setdefault(key, {}).update(given_k)
            captured_running.setdefault(key, {})
            for f in given_k:  # an explicit value ends an earlier "from the event" rule; a new rule starts one
                captured_running[key].pop(f, None)
            captured_running[key].update(captured_k)
        slots_k, mask_k, code_k = {}, {}, {}
        for slot in SLOTS:
            insts, masks, codes_ = [], [], []
            for name in sel.candidates[slot]:
                inst, fields_set, codes = _candidate_after_event(sel, k, slot, name, running, captured_running)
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
        raise InputError(f"events[0] ({events[0].name}): q_eci_ref 'event_attitude'/'event_velocity' needs a state "
                         "before the event; use 'launch' at the first event")

    def stack(trees):
        return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)

    return stack(per_event_models), stack(per_event_mask), stack(per_event_code), per_event_models[0]


def _candidate_after_event(sel: _Selection, k, slot, name, running, captured_running):
    """Candidate model ``name`` of ``slot`` as it stands after event ``k`` (before it is first set: its first
    values), the fields event ``k`` sets in it, and the FROM_EVENT codes of the values the event supplies."""
    cls = MODELS[slot][name]
    key = (slot, name)
    params = dict(sel.first_complete.get(key, {}))
    params.update(running.get(key, {}))
    inst = _instantiate(f"{slot}.{name}", cls, params)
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
    """Solver settings checked, and the output grid [s] (``output.dt = 0``: none)."""
    s = spec.solver
    if not (s.rtol > 0 and s.atol > 0 and s.max_steps > 0 and s.t_max > t0):
        raise InputError("solver: rtol, atol, max_steps must be > 0 and t_max > initial t0")
    if s.fixed_step is not None and not (np.isfinite(s.fixed_step) and s.fixed_step > 0):
        raise InputError(f"solver.fixed_step: must be a step > 0 s, or left out for adaptive steps (got {s.fixed_step!r})")
    if s.solver not in SOLVERS:
        raise InputError(f"solver.solver: unknown solver {s.solver!r} (solvers: {sorted(SOLVERS)})")
    if spec.output.dt < 0:
        raise InputError("output.dt: must be >= 0 (0 saves no time history)")
    return np.arange(t0, s.t_max, spec.output.dt) if spec.output.dt > 0 else np.zeros(0)


def _launch_frame(spec, events):
    """q_eci_ned of the launch site at the initial epoch (the default attitude reference)."""
    ini = spec.initial
    earth_in = events[0].inputs.get("earth")
    name = earth_in.model if earth_in is not None and earth_in.model else DEFAULTS["earth"]
    cls = _model_class(f"events[0] ({events[0].name}).earth", "earth", name)
    params = {} if earth_in is None else dict(earth_in.params)
    earth_model = _instantiate("events[0].earth", cls, {k: jnp.asarray(v, dtype=float) for k, v in params.items()})
    for key in ("latitude_deg", "longitude_deg"):
        if key not in ini:
            raise InputError(f"initial.{key}: missing")
    lat, lon = (np.deg2rad(float(ini[k])) for k in ("latitude_deg", "longitude_deg"))
    return quat_multiply(q_eci_ecef(earth_model, float(ini.get("t0", 0.0))), q_ecef_ned(lat, lon))


def _initial_state(spec, models0):
    ini = dict(spec.initial)
    ini.pop("t0", None)
    kwargs = {}
    for key, value in ini.items():
        kwargs[key] = tuple(value) if isinstance(value, list) else value
    if "mass_kg" not in kwargs:
        liftoff = getattr(models0.mass, "liftoff_mass", None)
        if liftoff is None:
            raise InputError("initial.mass_kg: required (the mass model gives no liftoff mass)")
        kwargs["mass_kg"] = float(liftoff())
    kwargs.setdefault("extras", {})[ANGULAR_RATE_EXTRA] = 0.0
    try:
        return initial_state(models0.earth, t0=float(spec.initial.get("t0", 0.0)), **kwargs)
    except TypeError as err:
        raise InputError(f"initial: {err}") from None


def _criteria_layout(spec, events, names, models0, y0, candidates):
    """Every criterion checked (a known quantity, direction, reference event; finite target, positive scale)
    and laid out, with the output requests and solver settings, in the static :class:`Layout`."""
    available = available_quantities(models0, y0)
    ev, qty, direc, since, targets, scales = [], [], [], [], [], []
    for k, e in enumerate(events):
        if k > 0 and not e.criteria:
            raise InputError(f"events[{k}] ({e.name}).criteria: an event after the first needs at least one criterion")
        for j, c in enumerate(e.criteria):
            path = f"events[{k}] ({e.name}).criteria[{j}]"
            check_quantity(f"{path}.quantity", c.quantity, available)
            if c.direction not in DIRECTIONS:
                raise InputError(f"{path}.direction: must be one of {DIRECTIONS} (got {c.direction!r})")
            if c.since is not None and c.since not in names:
                raise InputError(f"{path}.since: no event named {c.since!r} (events: {names})")
            if not np.isfinite(c.target):
                raise InputError(f"{path}.target: must be finite")
            if not c.scale > 0:
                raise InputError(f"{path}.scale: must be > 0 (got {c.scale})")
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
        output_names=tuple(_check_outputs(spec, available)), switched_slots=tuple(
            sl for sl in SLOTS if len(candidates[sl]) > 1), candidate_names=tuple(tuple(candidates[sl]) for sl in SLOTS),
        solver=s.solver, rtol=float(s.rtol), atol=float(s.atol), max_steps=int(s.max_steps),
        min_altitude=None if s.min_altitude is None else float(s.min_altitude),
        fixed_step=None if s.fixed_step is None else float(s.fixed_step),
    )
    return layout, jnp.asarray(targets, dtype=float), jnp.asarray(scales, dtype=float)


def _check_outputs(spec, available):
    for name in spec.output.quantities:
        check_quantity("output.quantities", name, available)
    return spec.output.quantities


def _jumps(events, sel: _Selection):
    """The state jumps of each event's t⁰: jettison (only where the mass model in force has stages),
    delta_mass [kg], delta_v [m/s] and its frame."""
    n = len(events)
    mass_model = DEFAULTS["mass"]
    jettison = np.zeros(n, bool)
    dmass = np.zeros(n)
    dv = np.zeros((n, 3))
    dv_eci = np.zeros(n, bool)
    for k, e in enumerate(events):
        path = f"events[{k}] ({e.name})"
        mass_model = sel.selects[k].get("mass", mass_model)
        if e.jettison and not MODELS["mass"][mass_model].has_stages:
            raise InputError(f"{path}.jettison: the mass model in force ({mass_model!r}) has no stages to drop "
                             f"(stages: {sorted(n for n, c in MODELS['mass'].items() if c.has_stages)})")
        jettison[k] = bool(e.jettison)
        if not (np.isfinite(e.delta_mass) and e.delta_mass >= 0):
            raise InputError(f"{path}.delta_mass: must be >= 0 kg (got {e.delta_mass})")
        dmass[k] = e.delta_mass
        v = np.asarray(e.delta_v, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise InputError(f"{path}.delta_v: expected 3 finite components [m/s], got {e.delta_v!r}")
        dv[k] = v
        if e.delta_v_frame not in DELTA_V_FRAMES:
            raise InputError(f"{path}.delta_v_frame: must be one of {DELTA_V_FRAMES} (got {e.delta_v_frame!r})")
        dv_eci[k] = e.delta_v_frame == "eci"
    return jnp.asarray(jettison), jnp.asarray(dmass), jnp.asarray(dv), jnp.asarray(dv_eci)
