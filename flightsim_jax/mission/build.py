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
from ..dynamics.state import initial_state
from ..dynamics.vector_field import SLOTS, Models
from ..executive.switch import Switch
from ..registry import DEFAULTS, FIXED_SLOTS, MODELS
from . import _sequencing as seq
from .criteria import DIRECTIONS
from .spec import EVENT_CLASSES, MissionSpec

ANGLE_SUFFIX = "_deg"
FROM_EVENT = {"time": 1, "event_attitude": 2, "event_velocity": 3}
"""Codes of parameter leaves filled at t⁰ from the event itself: ``t_ref`` fields not given take the event
time; an attitude reference ``q_eci_ref = "event_attitude"`` takes the acting attitude at t⁻, and
``"event_velocity"`` the velocity frame at t⁻ (body x along the inertial velocity, z toward the Earth);
``"launch"`` (the default) is the launch-site NED frame at the initial epoch."""
DELTA_V_FRAMES = ("vnb", "eci")
ANGULAR_RATE_EXTRA = "angular_rate"  # integrated |r x v| / r^2: the angle travelled [rad]


class Layout(eqx.Module):
    """Static structure of a compiled mission (hashable; changing it means a new compile)."""

    event_names: tuple = eqx.field(static=True)
    event_classes: tuple = eqx.field(static=True)
    criterion_event: tuple = eqx.field(static=True)  # event index of each criterion
    criterion_quantity: tuple = eqx.field(static=True)
    criterion_direction: tuple = eqx.field(static=True)
    criterion_since: tuple = eqx.field(static=True)  # reference event index or -1
    output_names: tuple = eqx.field(static=True)
    switched_slots: tuple = eqx.field(static=True)
    candidate_names: tuple = eqx.field(static=True)  # per slot: tuple of model names
    solver: str = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    min_altitude: float | None = eqx.field(static=True)
    fixed_step: float | None = eqx.field(static=True)  # constant step [s], or None for adaptive control


class Program(eqx.Module):
    """A mission ready to run: every array a leaf (dispersable under ``vmap``, differentiable)."""

    layout: Layout
    structure: seq.EventStructure
    models: Models  # models and parameters after t⁰ of the first event
    table: Models  # leaves stacked over events: the value each event sets
    mask: Models  # bool leaves stacked over events: which leaves each event sets
    from_event: Models  # int leaves: FROM_EVENT code of values the event supplies itself (0: none)
    criterion_target: jnp.ndarray  # (C,)
    criterion_scale: jnp.ndarray  # (C,)
    jettison: jnp.ndarray  # (N,) bool
    delta_mass: jnp.ndarray  # (N,) [kg]
    delta_v: jnp.ndarray  # (N, 3) [m/s]
    delta_v_eci: jnp.ndarray  # (N,) bool: delta_v in ECI (else VNB)
    y0: object  # State
    t0: jnp.ndarray  # [s]
    t_max: jnp.ndarray  # [s]
    grid: jnp.ndarray  # output grid [s]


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


# --- build ---------------------------------------------------------------------------------------


def build_mission(spec: MissionSpec) -> Program:
    """Validate ``spec`` and compress it into a :class:`Program`. Raises :class:`InputError`."""
    events = list(spec.events)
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
        structure = seq.event_structure([e.event_class for e in events], names=names)
    except ValueError as err:
        raise InputError(f"events: {err}") from None
    tables = {}
    for tname, t in spec.tables.items():
        if not isinstance(t, dict) or set(t) != {"breakpoints", "values"}:
            raise InputError(f"tables.{tname}: expected breakpoints = [...] and values = [...]")
        tables[tname] = Table1D(t["breakpoints"], t["values"], name=f"tables.{tname}")

    # which models each slot uses, in input order, and the parameters each event sets
    launch_frame = _launch_frame(spec, events)
    current = dict(DEFAULTS)
    candidates = {s: [DEFAULTS[s]] for s in SLOTS}
    cumulative = {}  # (slot, model) -> params so far, in input order
    first_complete = {}  # (slot, model) -> params when the model is first selected
    selects = []  # per event: slot -> selected model name
    sets = []  # per event: (slot, model) -> set of field names given
    for k, e in enumerate(events):
        sel, given = {}, {}
        for slot, inp in e.inputs.items():
            path = f"events[{k}] ({e.name}).{slot}"
            if slot not in MODELS:
                raise InputError(f"events[{k}] ({e.name}): unknown slot {slot!r} (slots: {list(SLOTS)})")
            name = inp.model if inp.model is not None else current[slot]
            cls = _model_class(path, slot, name)
            if inp.model is not None:
                if k > 0 and slot in FIXED_SLOTS and name != current[slot]:
                    raise InputError(f"{path}.model: the {slot} model cannot change after the first event")
                sel[slot] = name
                current[slot] = name
                if k == 0:
                    candidates[slot] = [name]
                elif name not in candidates[slot]:
                    candidates[slot].append(name)
            params, captured = _normalise_params(path, cls, inp.params, tables, launch_frame)
            cumulative.setdefault((slot, name), {}).update(params)
            given[(slot, name)] = (params, captured)
            if inp.model is not None:
                _instantiate(path, cls, cumulative[(slot, name)])  # complete and valid when selected
                first_complete.setdefault((slot, name), dict(cumulative[(slot, name)]))
        selects.append(sel)
        sets.append(given)

    # candidate instances as they stand after each event (input order)
    running, captured_running = {}, {}
    per_event_models, per_event_mask, per_event_time = [], [], []
    for k, e in enumerate(events):
        for key, (given_k, captured_k) in sets[k].items():
            running.setdefault(key, {}).update(given_k)
            captured_running.setdefault(key, {})
            for f in given_k:  # an explicit value ends an earlier "from the event" rule; a new rule starts one
                captured_running[key].pop(f, None)
            captured_running[key].update(captured_k)
        slots_k, mask_k, time_k = {}, {}, {}
        for slot in SLOTS:
            insts, masks, times = [], [], []
            for name in candidates[slot]:
                cls = MODELS[slot][name]
                key = (slot, name)
                params = dict(first_complete.get(key, {}))
                params.update(running.get(key, {}))
                # values are the ones in force after event k; before a model is first set, its first values
                inst = _instantiate(f"{slot}.{name}", cls, params)
                chosen = selects[k].get(slot) == name
                fields_set, captured = sets[k].get(key, (set(), {}))
                fields_set = set(fields_set)
                if chosen:
                    fields_set |= set(params)  # selecting a model (re)initialises all its given parameters
                codes = dict(captured_running.get(key, {})) if chosen else dict(captured)
                if (chosen or fields_set) and "t_ref" in _fields(cls) and "t_ref" not in sets[k].get(key, ({},))[0]:
                    codes["t_ref"] = FROM_EVENT["time"]
                    fields_set.add("t_ref")
                fields_set |= set(codes)
                insts.append(inst)
                masks.append(_leaf_flags(inst, fields_set))
                times.append(_leaf_codes(inst, codes))
            if len(candidates[slot]) > 1:
                idx = candidates[slot].index(selects[k].get(slot, candidates[slot][0]))
                slots_k[slot] = Switch(tuple(insts), jnp.asarray(idx, dtype=jnp.int32))
                mask_k[slot] = Switch(tuple(masks), slot in selects[k])
                time_k[slot] = Switch(tuple(times), 0)
            else:
                slots_k[slot], mask_k[slot], time_k[slot] = insts[0], masks[0], times[0]
        per_event_models.append(Models(**slots_k))
        per_event_mask.append(Models(**mask_k))
        per_event_time.append(Models(**time_k))

    def stack(trees):
        return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)

    table = stack(per_event_models)
    mask = stack(per_event_mask)
    from_event = stack(per_event_time)
    models0 = per_event_models[0]
    t0 = float(spec.initial.get("t0", 0.0))
    if any(c > 1 for c in jax.tree.leaves(per_event_time[0])):
        raise InputError(f"events[0] ({names[0]}): q_eci_ref 'event_attitude'/'event_velocity' needs a state "
                         "before the event; use 'launch' at the first event")
    models0 = jax.tree.map(lambda v, c: jnp.where(c == 1, t0, v).astype(v.dtype), models0, per_event_time[0])

    y0 = _initial_state(spec, models0)
    layout, targets, scales = _criteria_layout(spec, events, names, models0, y0, candidates, structure)
    jettison, dmass, dv, dv_eci = _jumps(events)
    s = spec.solver
    if not (s.rtol > 0 and s.atol > 0 and s.max_steps > 0 and s.t_max > t0):
        raise InputError("solver: rtol, atol, max_steps must be > 0 and t_max > initial t0")
    if s.fixed_step is not None and not (np.isfinite(s.fixed_step) and s.fixed_step > 0):
        raise InputError(f"solver.fixed_step: must be a step > 0 s, or left out for adaptive steps (got {s.fixed_step!r})")
    from ..executive.trajectory import SOLVERS

    if s.solver not in SOLVERS:
        raise InputError(f"solver.solver: unknown solver {s.solver!r} (solvers: {sorted(SOLVERS)})")
    if spec.output.dt < 0:
        raise InputError("output.dt: must be >= 0 (0 saves no time history)")
    grid = np.arange(t0, s.t_max, spec.output.dt) if spec.output.dt > 0 else np.zeros(0)
    return Program(layout, structure, models0, table, mask, from_event, targets, scales, jettison, dmass, dv, dv_eci,
                   y0, jnp.asarray(t0), jnp.asarray(float(s.t_max)), jnp.asarray(grid))


def _launch_frame(spec, events):
    """q_eci_ned of the launch site at the initial epoch (the default attitude reference)."""
    from .._math.quaternion import quat_multiply
    from ..environment.earth import q_eci_ecef, q_ecef_ned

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


def _criteria_layout(spec, events, names, models0, y0, candidates, structure):
    from ..executive.phase import available_quantities, check_quantity

    available = available_quantities(models0, y0) | {"orbits"}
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
    from ..executive.phase import check_quantity

    for name in spec.output.quantities:
        check_quantity("output.quantities", name, available)
    return spec.output.quantities


def _jumps(events):
    n = len(events)
    jettison = np.zeros(n, bool)
    dmass = np.zeros(n)
    dv = np.zeros((n, 3))
    dv_eci = np.zeros(n, bool)
    for k, e in enumerate(events):
        path = f"events[{k}] ({e.name})"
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
