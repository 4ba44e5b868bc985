"""Deck paths: naming a deck input, and resolving it to the :class:`Program` leaves it feeds (DESIGN 7).

A study (Monte Carlo, targeting, sensitivities) varies inputs named as in the deck::

    initial.latitude_deg             initial.velocity_ned[0]
    tables.cd_launch.values          tables.cd_launch.values[3]
    tables.cn_alpha.breakpoints_2_deg    (a 2-D table: values (n1, n2), values[i] row-major)
    events.E4.propulsion.thrust_vac  events[3].propulsion.thrust_vac
    events.E6.guidance.pitch_deg     events.E1.mass.dry_masses[2]
    events.E7.criteria[0].target     events.E5.delta_v[0]   events.E5.delta_mass
    tracking.stations.KWAJ.range_bias    tracking.stations[1].latitude_deg

``[i]`` selects one element (flat, row-major index) of an array value; without it the path names the whole
value. The value must be given in the deck at that place; values are in deck units (degrees for ``*_deg``).

One input can feed many leaves: the event's row of the data region, later rows where a re-selection
re-initialises the model from its running values, ``models`` for the first event, the liftoff mass in
``y0.m``. Rather than mirror that bookkeeping of input processing, :func:`resolve` asks input processing
itself: it rebuilds the program with the inputs nudged and records which leaves moved and by how much.
It accepts a path only if the map is linear, and then :meth:`Resolution.apply` is exact: ``leaf =
leaf_nominal + coefficient * (value - nominal)``. The initial state is re-derived instead, with the same
traceable function input processing uses (:func:`~flightsim_jax.mission.build.initial_state_of`): it is
fed nonlinearly by the initial conditions (geodetic to ECI), which also feed the launch-frame attitude
references (re-derived likewise), and it sums several inputs (the liftoff mass, every stage's masses).

Every element of every path is nudged in the same three builds, each element by its own multiple of its
step (distinct ratios between the first two builds): a leaf element fed by one input element moves in the
two builds in that element's ratio, which names it, and by the first build's change over the step, which is
its coefficient; the third build, with other multiples, checks the whole map (linearity and superposition).
Where that cannot decide (input processing refuses the combined nudge, or a leaf element is fed by several
inputs), each element is nudged alone instead: one build per array element plus one per path (~0.1 s each
for the bundled deck), which also names the path at fault.
"""

import dataclasses
import re
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, deck_error, did_you_mean
from ..dynamics.vector_field import SLOTS
from ..executive.program import Program
from ..mission.build import (SECOND_BREAKPOINTS, build_mission, dated_with_plane, initial_state_of,
                             launch_frame_of)
from ..mission.plane import references as plane_references
from ..mission.spec import MissionSpec
from ..tracking.deck import STATION_KEYS

_SEGMENT = re.compile(r"^([^.\[\]]+)((?:\[\d+\])*)$")
_STATIC_ROOTS = {"solver": "solver settings", "output": "output settings", "mission": "mission metadata"}
_STATIC_EVENT_FIELDS = ("name", "class", "event_class", "description", "jettison", "delta_v_frame", "inputs")
_STATIC_CRITERION_FIELDS = ("quantity", "direction", "since")
_LAUNCH_KEYS = ("latitude_deg", "longitude_deg")
_STEPS = (2.0 ** -3, 2.0 ** -10, 2.0 ** -20)
"""Relative sizes of the nudges :func:`resolve` probes linear inputs with, largest first (exact powers of two:
the larger the nudge, the more exact the coefficient of a linear map)."""
_INITIAL_STEP = 2.0 ** -20
"""Relative nudge of an initial condition (only to find the leaves it feeds)."""


@dataclasses.dataclass(frozen=True)
class _Where:
    """Where a path points in a :class:`MissionSpec`: ``kind`` and its keys, and the flat element ``index``
    (``None``: the whole value)."""

    kind: str  # "initial" | "table" | "param" | "criterion" | "event" | "station"
    keys: tuple
    index: int | None


def _segments(path: str):
    if not isinstance(path, str) or not path:
        raise InputError(f"deck path: expected a string such as 'events.E4.propulsion.thrust_vac', got {path!r}")
    out = []
    for seg in path.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            raise deck_error(path, f"malformed deck path (segment {seg!r}; expected name or name[index])")
        out.append((m.group(1), [int(i) for i in re.findall(r"\d+", m.group(2))]))
    return out


def _one_index(path, indices):
    if len(indices) > 1:
        raise deck_error(path, "give one flat element index, e.g. values[3] (row-major for a 2-D value)")
    return indices[0] if indices else None


def _locate(spec: MissionSpec, path: str) -> _Where:
    """The :class:`_Where` of ``path``, with every way it can be wrong reported under the path."""
    segs = _segments(path)
    root, root_idx = segs[0]
    if root in _STATIC_ROOTS:
        raise deck_error(path, f"{_STATIC_ROOTS[root]} are static (they shape the compiled program); only numeric "
                         "inputs under initial, tables, events and tracking can be varied")
    if root == "initial":
        if len(segs) != 2 or root_idx:
            raise deck_error(path, "expected initial.KEY or initial.KEY[i]")
        key, idx = segs[1]
        if key not in spec.initial:
            raise deck_error(path, f"not given in [initial] (given: {sorted(spec.initial)})"
                             f"{did_you_mean(key, spec.initial)}")
        if key == "t0":
            raise deck_error(path, "the initial epoch is static (it sets the output grid)")
        return _Where("initial", (key,), _one_index(path, idx))
    if root == "tables":
        if len(segs) != 3 or root_idx or segs[1][1]:
            raise deck_error(path, "expected tables.NAME.values or tables.NAME.breakpoints (with [i] for one element)")
        (name, _), (field, idx) = segs[1], segs[2]
        if name not in spec.tables:
            raise deck_error(path, f"no table {name!r} (tables: {sorted(spec.tables)}){did_you_mean(name, spec.tables)}")
        _table_field(path, spec.tables[name], field)
        return _Where("table", (name, field), _one_index(path, idx))
    if root == "tracking":
        return _locate_station(spec, path, segs, root_idx)
    if root != "events":
        raise deck_error(path, f"unknown root {root!r} (expected initial, tables, events or tracking)"
                         f"{did_you_mean(root, ('initial', 'tables', 'events', 'tracking'))}")
    names = [e.name for e in spec.events]
    if root_idx:
        k, rest = _one_index(path, root_idx), segs[1:]
        if k >= len(names):
            raise deck_error(path, f"events[{k}]: the deck has {len(names)} events")
    else:
        if len(segs) < 2 or segs[1][1]:
            raise deck_error(path, "expected events.NAME.... or events[k]....")
        if segs[1][0] not in names:
            raise deck_error(path, f"no event {segs[1][0]!r} (events: {names}){did_you_mean(segs[1][0], names)}")
        k, rest = names.index(segs[1][0]), segs[2:]
    event = spec.events[k]
    where = f"events[{k}] ({event.name})"
    if not rest:
        raise deck_error(path, "names an event, not a numeric input of it")
    head, head_idx = rest[0]
    if head == "criteria":
        j = _one_index(path, head_idx)
        if j is None or len(rest) != 2 or rest[1][1]:
            raise deck_error(path, "expected criteria[j].target or criteria[j].scale")
        if j >= len(event.criteria):
            raise deck_error(path, f"{where} has {len(event.criteria)} criteria")
        field = rest[1][0]
        if field in _STATIC_CRITERION_FIELDS:
            raise deck_error(path, f"a criterion's {field} is static (it shapes the compiled program); target and "
                             "scale can be varied")
        if field not in ("target", "scale"):
            raise deck_error(path, f"a criterion has no numeric field {field!r} (target, scale)"
                             f"{did_you_mean(field, ('target', 'scale'))}")
        return _Where("criterion", (k, j, field), None)
    if head in ("delta_mass", "delta_v"):
        if len(rest) != 1:
            raise deck_error(path, f"expected events.NAME.{head}" + ("[i]" if head == "delta_v" else ""))
        return _Where("event", (k, head), _one_index(path, head_idx))
    if head in _STATIC_EVENT_FIELDS:
        raise deck_error(path, f"an event's {head} is static (it shapes the compiled program)")
    if head_idx or len(rest) < 2:
        raise deck_error(path, "expected events.NAME.SLOT.PARAMETER (or criteria[j].target, delta_v[i], delta_mass)")
    if head not in event.inputs:
        hint = (f"{where} gives inputs for {sorted(event.inputs)}" if head in SLOTS else
                f"unknown slot or field {head!r} (slots: {list(SLOTS)})")
        raise deck_error(path, hint + did_you_mean(head, list(event.inputs) or SLOTS))
    params = event.inputs[head].params
    key, idx = rest[1]
    if key == "model":
        raise deck_error(path, "a model selection is static (it shapes the compiled program)")
    if key not in params:
        raise deck_error(path, f"not given at {where}.{head} (given: {sorted(params)}; a study varies values the "
                         f"deck gives){did_you_mean(key, params)}")
    value = params[key]
    if isinstance(value, str):
        advice = (f"vary tables.{value}.values (or .breakpoints)" if value in spec.tables else "it is a name, not a number")
        raise deck_error(path, f"is {value!r}: {advice}")
    if isinstance(value, dict):
        if len(rest) != 3 or idx:
            raise deck_error(path, f"is an inline table: expected {where}.{head}.{key}.values (or .breakpoints)")
        _table_field(path, value, rest[2][0])
        return _Where("param", (k, head, key, rest[2][0]), _one_index(path, rest[2][1]))
    if len(rest) != 2:
        raise deck_error(path, f"{key} is a plain value; nothing below it")
    return _Where("param", (k, head, key), _one_index(path, idx))


def _table_field(path, table, field):
    """Refuse ``field`` unless it is one of the table's arrays the deck gives: ``values``, ``breakpoints``, and for a
    2-D table ``breakpoints_2`` or ``breakpoints_2_deg`` (``values`` then of shape ``(n1, n2)``, indexed row-major)."""
    fields = ("values", "breakpoints") + tuple(k for k in SECOND_BREAKPOINTS if isinstance(table, dict) and k in table)
    if field not in fields:
        raise deck_error(path, f"the table has {', '.join(fields)}, not {field!r}{did_you_mean(field, fields)}")


def _locate_station(spec: MissionSpec, path: str, segs, root_idx) -> _Where:
    """``tracking.stations.NAME.KEY`` or ``tracking.stations[i].KEY``: a numeric key of a ground station."""
    if root_idx or len(segs) < 2 or segs[1][0] != "stations":
        raise deck_error(path, "expected tracking.stations.NAME.KEY or tracking.stations[i].KEY")
    names = [st.get("name") for st in spec.tracking]
    if segs[1][1]:
        i, rest = _one_index(path, segs[1][1]), segs[2:]
        if i >= len(names):
            raise deck_error(path, f"tracking.stations[{i}]: the deck has {len(names)} stations")
    else:
        if len(segs) < 3 or segs[2][1]:
            raise deck_error(path, "expected tracking.stations.NAME.KEY or tracking.stations[i].KEY")
        if segs[2][0] not in names:
            raise deck_error(path, f"no station {segs[2][0]!r} (stations: {names}){did_you_mean(segs[2][0], names)}")
        i, rest = names.index(segs[2][0]), segs[3:]
    if len(rest) != 1 or rest[0][1]:
        raise deck_error(path, "expected one numeric key of the station, e.g. range_bias")
    key = rest[0][0]
    if key == "name":
        raise deck_error(path, "a station's name is static (it names the outputs)")
    if key == "period":
        raise deck_error(path, "a station's sample period is static (the output grid holds a whole number of them)")
    if key not in STATION_KEYS:
        raise deck_error(path, f"a station has no key {key!r} (keys: {sorted(STATION_KEYS)})"
                         f"{did_you_mean(key, STATION_KEYS)}")
    if key not in spec.tracking[i]:
        raise deck_error(path, f"not given at tracking.stations[{i}] ({names[i]}) (given: {sorted(spec.tracking[i])}; a "
                         f"study varies values the deck gives)")
    return _Where("station", (i, key), None)


def _raw(spec: MissionSpec, w: _Where):
    """The deck's value (whole) at ``w``."""
    if w.kind == "initial":
        return spec.initial[w.keys[0]]
    if w.kind == "table":
        return spec.tables[w.keys[0]][w.keys[1]]
    if w.kind == "station":
        i, key = w.keys
        return spec.tracking[i][key]
    event = spec.events[w.keys[0]]
    if w.kind == "criterion":
        return getattr(event.criteria[w.keys[1]], w.keys[2])
    if w.kind == "event":
        return getattr(event, w.keys[1])
    value = event.inputs[w.keys[1]].params[w.keys[2]]
    return value[w.keys[3]] if len(w.keys) == 4 else value


def _replace_raw(spec: MissionSpec, w: _Where, new) -> MissionSpec:
    """``spec`` with the whole value at ``w`` replaced by ``new``."""
    if w.kind == "initial":
        return dataclasses.replace(spec, initial={**spec.initial, w.keys[0]: new})
    if w.kind == "table":
        name, field = w.keys
        return dataclasses.replace(spec, tables={**spec.tables, name: {**spec.tables[name], field: new}})
    if w.kind == "station":
        i, key = w.keys
        stations = list(spec.tracking)
        stations[i] = {**stations[i], key: new}
        return dataclasses.replace(spec, tracking=tuple(stations))
    k = w.keys[0]
    event = spec.events[k]
    if w.kind == "criterion":
        criteria = list(event.criteria)
        criteria[w.keys[1]] = dataclasses.replace(criteria[w.keys[1]], **{w.keys[2]: new})
        event = dataclasses.replace(event, criteria=tuple(criteria))
    elif w.kind == "event":
        event = dataclasses.replace(event, **{w.keys[1]: new})
    else:
        slot, key = w.keys[1], w.keys[2]
        inp = event.inputs[slot]
        value = {**inp.params[key], w.keys[3]: new} if len(w.keys) == 4 else new
        inputs = {**event.inputs, slot: dataclasses.replace(inp, params={**inp.params, key: value})}
        event = dataclasses.replace(event, inputs=inputs)
    events = list(spec.events)
    events[k] = event
    return dataclasses.replace(spec, events=tuple(events))


def _as_array(path, raw) -> np.ndarray:
    def numeric(x):
        if isinstance(x, (list, tuple)):
            return all(numeric(e) for e in x)
        return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))

    if not numeric(raw):
        raise deck_error(path, f"is not numeric (got {raw!r})")
    return np.asarray(raw, dtype=float)


def deck_value(spec: MissionSpec, path: str) -> np.ndarray:
    """The deck's value at ``path`` in deck units (float array; shape ``()`` for a scalar or one element)."""
    w = _locate(spec, path)
    arr = _as_array(path, _raw(spec, w))
    if w.index is None:
        return arr
    if w.index >= arr.size:
        raise deck_error(path, f"index {w.index} out of range (the value has {arr.size} elements)")
    return arr.reshape(-1)[w.index].copy()


def with_deck_value(spec: MissionSpec, path: str, value) -> MissionSpec:
    """``spec`` with the value at ``path`` replaced by ``value`` (deck units; the shape of :func:`deck_value`)."""
    w = _locate(spec, path)
    raw = _raw(spec, w)
    arr = _as_array(path, raw).copy()
    value = np.asarray(value, dtype=float)
    if w.index is not None:
        if w.index >= arr.size:
            raise deck_error(path, f"index {w.index} out of range (the value has {arr.size} elements)")
        arr.reshape(-1)[w.index] = value
    elif value.shape != arr.shape:
        raise deck_error(path, f"expected a value of shape {arr.shape}, got {value.shape}")
    else:
        arr = value
    new = arr.tolist()
    return _replace_raw(spec, w, tuple(new) if isinstance(raw, tuple) else new)


# --- resolution -------------------------------------------------------------------------------------


class Resolution(eqx.Module):
    """Deck paths resolved to the :class:`Program` leaves they feed; :meth:`apply` sets them.

    ``linear``: per entry ``(leaf, positions, path, elements, coefficients)`` over the flattened program (the
    initial state excepted), meaning ``leaf.flat[positions] += coefficients * (value - nominal).flat[elements]``.
    ``initial``: the deck's ``[initial]`` values as ``(key, value)`` pairs, for re-deriving the initial state;
    ``launch_positions``: ``(leaf, positions, components)`` of the launch-frame attitude references.
    ``fed``: per path, the program leaves it feeds (key paths, for reading and reports); ``feeds_initial_state``:
    whether any path does (then ``apply`` re-derives it)."""

    paths: tuple = eqx.field(static=True)
    nominal: tuple = eqx.field(static=True)  # per path: deck-unit nominal value as a nested tuple / float
    shapes: tuple = eqx.field(static=True)
    linear: tuple = eqx.field(static=True)
    initial_paths: tuple = eqx.field(static=True)  # indices of the paths under initial.*
    initial: tuple = eqx.field(static=True)
    launch_positions: tuple = eqx.field(static=True)
    fed: tuple = eqx.field(static=True)
    feeds_initial_state: bool = eqx.field(static=True)

    def nominal_values(self) -> tuple:
        """The deck's values, one float array per path."""
        return tuple(np.asarray(v, dtype=float) for v in self.nominal)

    def apply(self, program: Program, values: Sequence) -> Program:
        """``program`` with the resolved inputs set to ``values`` (deck units, one per path, each of the
        nominal's shape): the Program input processing builds from the deck with those values. Pure JAX."""
        if len(values) != len(self.paths):
            raise ValueError(f"Resolution.apply: {len(self.paths)} paths, {len(values)} values")
        deltas = []
        for path, shape, nominal, v in zip(self.paths, self.shapes, self.nominal_values(), values):
            v = jnp.asarray(v, dtype=float)
            if v.shape != shape:
                raise ValueError(f"Resolution.apply: {path} needs shape {shape}, got {v.shape}")
            deltas.append(jnp.reshape(v - nominal, -1))
        leaves, treedef = jax.tree_util.tree_flatten(program)
        leaves = list(leaves)
        for leaf_index, positions, path_index, elements, coefficients in self.linear:
            leaf = jnp.asarray(leaves[leaf_index])
            change = jnp.asarray(coefficients) * deltas[path_index][np.asarray(elements)]
            leaves[leaf_index] = leaf.reshape(-1).at[np.asarray(positions)].add(change).reshape(leaf.shape)
        if not self.feeds_initial_state:
            return jax.tree_util.tree_unflatten(treedef, leaves)
        nominal_initial = dict(self.initial)
        varied_initial = dict(nominal_initial)
        for i in self.initial_paths:
            key = self.paths[i].split(".")[1].split("[")[0]
            base = jnp.reshape(jnp.asarray(varied_initial[key], dtype=float), -1)
            varied_initial[key] = jnp.reshape(base + _embed(self.paths[i], base.size, deltas[i]),
                                              np.shape(nominal_initial[key]))
        program_now = jax.tree_util.tree_unflatten(treedef, leaves)
        if self.launch_positions:
            earth = program_now.models.earth
            dq = launch_frame_of(varied_initial, earth) - launch_frame_of(nominal_initial, earth)
            for leaf_index, positions, components in self.launch_positions:
                leaf = jnp.asarray(leaves[leaf_index])
                leaves[leaf_index] = leaf.reshape(-1).at[np.asarray(positions)].add(
                    dq[np.asarray(components)]).reshape(leaf.shape)
            program_now = jax.tree_util.tree_unflatten(treedef, leaves)
        y_varied = initial_state_of(varied_initial, program_now.models)
        y_nominal = initial_state_of(nominal_initial, program.models)  # = y0 up to rounding: take the difference
        y0 = jax.tree.map(lambda y, a, b: y + (a - b), program_now.y0, y_varied, y_nominal)
        return eqx.tree_at(lambda p: p.y0, program_now, y0)


def _embed(path, size, delta):
    """``delta`` (of the path's element or whole value) as a change of the whole flat value of ``size``."""
    m = re.search(r"\[(\d+)\]$", path)
    if m is None:
        return delta
    return jnp.zeros(size).at[int(m.group(1))].set(delta[0])


def _frozen(value):
    if isinstance(value, (list, tuple, np.ndarray)):
        return tuple(_frozen(v) for v in value)
    return value


def _leaves(spec):
    """Flattened leaves (NumPy), their key paths and tree structure, and the program of ``spec``."""
    program = build_mission(spec)
    with_paths, treedef = jax.tree_util.tree_flatten_with_path(program)
    return ([np.asarray(x) for _, x in with_paths], [jax.tree_util.keystr(kp) for kp, _ in with_paths], treedef,
            program)


def _probe_leaves(spec, path, value, v0):
    """:func:`_leaves` of ``spec`` with ``value`` at ``path``; a refusal is restated under the path."""
    try:
        return _leaves(with_deck_value(spec, path, value.reshape(v0.shape)))
    except InputError as err:
        raise deck_error(path, f"cannot be varied: input processing refuses a value near the deck's ({err})") from None


def _changes(path, base, probe, keys, base_treedef, probe_treedef):
    """``{leaf index: (flat positions, base values, probe values)}`` of the leaves that differ."""
    if probe_treedef != base_treedef or any(a.shape != b.shape for a, b in zip(base, probe)):
        raise deck_error(path, "is static: changing it changes the structure of the compiled program")
    out = {}
    for i, (a, b) in enumerate(zip(base, probe)):
        moved = np.flatnonzero(a.reshape(-1) != b.reshape(-1))
        if moved.size:
            if a.dtype.kind not in "fc":
                raise deck_error(path, f"feeds {keys[i]}, an integer or boolean field: it cannot be varied continuously")
            out[i] = (moved, a.reshape(-1)[moved], b.reshape(-1)[moved])
    return out


def resolve(spec: MissionSpec, paths: Sequence[str], program: Program | None = None) -> Resolution:
    """Resolve deck ``paths`` to the leaves of ``build_mission(spec)`` they feed (see the module docstring).

    Raises :class:`InputError` naming the path for a path that does not exist, is not given in the deck,
    is static, feeds an integer field, or feeds the program nonlinearly (outside the initial state).
    ``program``, if given, must have the structure of ``build_mission(spec)`` (it is the one ``apply`` will
    be used on)."""
    paths = tuple(paths)
    _check_distinct(spec, paths)
    nominal = [deck_value(spec, p) for p in paths]
    base, keys, treedef, base_program = _leaves(spec)
    if program is not None and jax.tree_util.tree_structure(program) != treedef:
        raise ValueError("resolve: the program given does not have the structure of build_mission(spec)")
    y0_leaves = {i for i, k in enumerate(keys) if k.startswith(".y0")}
    launch, initial_paths, fed = [], [], [()] * len(paths)
    for i, (path, v0) in enumerate(zip(paths, nominal)):
        if path.startswith("initial."):
            _refuse_with_plane_values(spec, path)
            initial_paths.append(i)
            launch_i = _probe_initial(spec, path, v0, _steps_of(path, v0), base, keys, treedef, y0_leaves,
                                      base_program.models.earth)
            launch.extend(launch_i)
            fed[i] = tuple(sorted({".y0"} | {keys[j] for j, _, _ in launch_i}))
    linear_paths = [i for i in range(len(paths)) if i not in initial_paths]
    items = [(paths[i], nominal[i]) for i in linear_paths]
    entries = _probe_together(spec, items, base, keys, treedef, y0_leaves)
    if entries is None:  # undecided together: each element alone, which also names the path at fault
        entries = [_probe_linear(spec, path, v0, base, keys, treedef) for path, v0 in items]
    linear = []
    for i, path_entries in zip(linear_paths, entries):
        if not path_entries:
            raise deck_error(paths[i], "feeds nothing in the program (the value is overridden before it is used)")
        fed[i] = tuple(sorted({keys[leaf] for leaf, _, _, _ in path_entries}))
        linear.extend((leaf, pos, i, elem, coef) for leaf, pos, elem, coef in path_entries if leaf not in y0_leaves)
    return Resolution(
        paths=paths, nominal=tuple(_frozen(v.tolist()) for v in nominal), shapes=tuple(v.shape for v in nominal),
        linear=tuple(linear), initial_paths=tuple(initial_paths),
        initial=tuple((k, _frozen(v)) for k, v in dated_with_plane(spec).initial.items()),
        launch_positions=tuple(launch),
        fed=tuple(fed), feeds_initial_state=any(k.startswith(".y0") for f in fed for k in f))


def _check_distinct(spec, paths):
    """Refuse two paths that name the same input element (``events.E4...`` and ``events[3]...``, or a whole value
    and one of its elements): their changes would both be applied to the leaves it feeds."""
    seen = {}
    for p in paths:
        w = _locate(spec, p)
        for q, v in seen.items():
            if (v.kind, v.keys) == (w.kind, w.keys) and (v.index is None or w.index is None or v.index == w.index):
                raise deck_error(p, "given twice" if p == q else f"names an input that {q} names too")
        seen[p] = w


def _refuse_with_plane_values(spec, path):
    """An initial condition cannot be varied while ``[initial]`` takes a value from ``[plane]``: that value (the
    launch azimuth) moves with the site, which :meth:`Resolution.apply` does not re-derive."""
    named = [where for where, *_ in plane_references(spec) if where.startswith("initial.")]
    if named:
        raise deck_error(path, f"cannot be varied while {named[0]} takes its value from [plane] (it moves with the "
                         "launch site): give that value as a number to vary the initial conditions")


def resolve_accepted(spec: MissionSpec, paths: Sequence[str], program: Program | None = None):
    """``(Resolution of the paths input processing accepts, [(path, reason) for the others])``, the accepted in the
    order given. The paths are nudged together first and the refused ones found by halving the groups that
    input processing refuses (the reason is :func:`resolve`'s of the path alone)."""
    base = _leaves(spec)
    skipped = []

    def screen(group):
        if not group or _accepted_together(spec, group, base):
            return list(group)
        if len(group) == 1:
            try:
                resolve(spec, group, program)
                return list(group)
            except InputError as err:
                skipped.append((group[0], str(err)))
                return []
        half = len(group) // 2
        return screen(group[:half]) + screen(group[half:])

    good = screen(list(paths))
    while good:
        try:
            return resolve(spec, good, program), skipped
        except InputError as err:  # accepted as a value, refused as an input (nonlinear, feeding nothing)
            if err.field not in good:
                raise
            skipped.append((err.field, str(err)))
            good.remove(err.field)
    raise InputError("no numeric deck input could be resolved")


def _steps_of(path, v0):
    """The nudge of each element of ``path`` (flat): the largest of :data:`_STEPS` (relative; :data:`_INITIAL_STEP`
    for an initial condition), of the element's magnitude or 1 where it is 0."""
    flat0 = v0.reshape(-1)
    step = _INITIAL_STEP if path.startswith("initial.") else _STEPS[0]
    return step * np.where(flat0 != 0.0, np.abs(flat0), 1.0)


def _nudged(spec, items, weights):
    """``spec`` with every element of ``items`` (``(path, nominal)``) at ``nominal + weight * step``, and the
    changes made (flat, in ``items`` order)."""
    moved, start = [], 0
    for path, v0 in items:
        flat0 = v0.reshape(-1)
        value = flat0 + weights[start:start + flat0.size] * _steps_of(path, v0)
        spec = with_deck_value(spec, path, value.reshape(v0.shape))
        moved.append(value - flat0)
        start += flat0.size
    return spec, np.concatenate(moved) if moved else np.zeros(0)


def _build_like(spec, keys, treedef, base):
    """The leaves of ``spec``'s program, or None where input processing refuses it, its structure differs from
    ``treedef``'s, or a non-float leaf differs from ``base``."""
    try:
        leaves, _, probe_treedef, _ = _leaves(spec)
    except InputError:
        return None
    if probe_treedef != treedef or any(a.shape != b.shape for a, b in zip(base, leaves)):
        return None
    if any(a.dtype.kind not in "fc" and not np.array_equal(a, b) for a, b in zip(base, leaves)):
        return None
    return leaves


def _accepted_together(spec, paths, base) -> bool:
    """Whether input processing accepts every path of ``paths`` nudged at once, with the program's structure."""
    leaves, keys, treedef, _ = base
    try:
        items = [(p, deck_value(spec, p)) for p in paths]
        nudged, _ = _nudged(spec, items, np.ones(sum(v.size for _, v in items)))
    except InputError:
        return False
    return _build_like(nudged, keys, treedef, leaves) is not None


def _probe_together(spec, items, base, keys, treedef, y0_leaves):
    """Per item ``(path, nominal)``, the entries ``(leaf, positions, elements, coefficients)`` of
    :func:`_probe_linear`, from three builds with every element nudged (module docstring); the initial state's
    leaves are named where an item feeds them, without coefficients. None where the three builds cannot decide."""
    sizes = [v0.size for _, v0 in items]
    m = sum(sizes)
    if m == 0:
        return []
    ratio = 1.0 - (np.arange(m) + 1.0) / (2.0 * (m + 1))  # distinct, in (1/2, 1)
    weights = (np.ones(m), ratio, 0.5 * ratio[::-1])
    probes = []
    for w in weights:
        try:
            nudged, moved = _nudged(spec, items, w)
        except InputError:
            return None
        leaves = _build_like(nudged, keys, treedef, base)
        if leaves is None:
            return None
        probes.append((leaves, moved))
    (la, moved_a), (lb, moved_b), (lc, moved_c) = probes
    owner = np.repeat(np.arange(len(items)), sizes)
    element = np.concatenate([np.arange(n) for n in sizes])
    per_item = [{} for _ in items]
    for leaf, (a, pa, pb, pc) in enumerate(zip(base, la, lb, lc)):
        if leaf in y0_leaves or a.dtype.kind not in "fc":
            continue
        a, da, db, dc = a.reshape(-1), (pa - a).reshape(-1), (pb - a).reshape(-1), (pc - a).reshape(-1)
        pos = np.flatnonzero(da != 0.0)
        if np.any((da == 0.0) & ((db != 0.0) | (dc != 0.0))):
            return None
        if not pos.size:
            continue
        found = db[pos] / da[pos]
        j = np.clip(np.rint((1.0 - found) * 2.0 * (m + 1) - 1.0).astype(int), 0, m - 1)
        if np.any(np.abs(found - ratio[j]) > 1e-6):
            return None  # a leaf element fed by several input elements
        coef = da[pos] / moved_a[j]
        predicted = a[pos] + coef * moved_c[j]
        actual = pc.reshape(-1)[pos]
        tolerance = 1e-9 * np.abs(predicted - a[pos]) + 16 * np.finfo(float).eps * np.maximum(np.abs(a[pos]),
                                                                                              np.abs(actual))
        if np.any(np.abs(actual - predicted) > tolerance):
            return None  # not linear, or not a sum of each element's effect: decided element by element
        for k in np.unique(owner[j]):
            sel = owner[j] == k
            per_item[k][leaf] = (tuple(pos[sel].tolist()), tuple(element[j][sel].tolist()), tuple(coef[sel].tolist()))
    entries = [[(leaf, *per_item[k][leaf]) for leaf in sorted(per_item[k])] for k in range(len(items))]
    fed_initial = _initial_state_fed(dated_with_plane(spec).initial, entries, base, keys, treedef, y0_leaves)
    for k, y0_keys in enumerate(fed_initial):
        entries[k].extend((leaf, (), (), ()) for leaf in y0_keys)
        entries[k].sort(key=lambda entry: entry[0])
    return entries


def _initial_state_fed(initial, entries, base, keys, treedef, y0_leaves):
    """Per item, the initial-state leaves it feeds through the first event's models (the liftoff mass of the mass
    model; the Earth model): the initial state re-derived from ``initial`` and the models with a unit change of
    each of the item's elements, against the unchanged models. Eagerly, item by item: a few items cost less than
    compiling a batched (``vmap``) or ``jit`` evaluation in a new process."""
    models_leaves = {i for i, k in enumerate(keys) if k.startswith(".models.")}
    y0_order = sorted(y0_leaves)

    def y0_of(leaves):
        y0 = jax.tree.leaves(initial_state_of(initial, jax.tree_util.tree_unflatten(treedef, leaves).models))
        if len(y0) != len(y0_order):
            raise AssertionError("the re-derived initial state has another structure than the program's")
        return [np.asarray(y) for y in y0]

    out, reference = [], None
    for item in entries:
        changed = {leaf: (pos, coef) for leaf, pos, _, coef in item if leaf in models_leaves}
        if not changed:
            out.append(())
            continue
        reference = y0_of(base) if reference is None else reference  # the same arithmetic as each item's
        leaves = list(base)
        for leaf, (pos, coef) in changed.items():
            flat = base[leaf].reshape(-1).copy()
            np.add.at(flat, np.asarray(pos), np.asarray(coef))
            leaves[leaf] = flat.reshape(base[leaf].shape)
        out.append(tuple(i for i, y, r in zip(y0_order, y0_of(leaves), reference) if np.any(y != r)))
    return out


def _probe_linear(spec, path, v0, base, keys, treedef):
    """Entries ``(leaf, positions, elements, coefficients)`` of a path that feeds the program linearly. Each
    element is nudged alone by the largest of :data:`_STEPS` (relative) that input processing accepts, which
    gives its coefficients to ~1e-15; a nudge of all elements together by half as much checks linearity and
    superposition."""
    flat0 = v0.reshape(-1)
    scale = np.where(flat0 != 0.0, np.abs(flat0), 1.0)
    per_leaf, moved = {}, np.zeros_like(flat0)
    for e in range(flat0.size):
        for step in [sign * s * scale[e] for s in _STEPS for sign in (1.0, -1.0)]:
            value = flat0.copy()
            value[e] += step
            try:
                probe, _, probe_treedef, _ = _leaves(with_deck_value(spec, path, value.reshape(v0.shape)))
                break
            except InputError as err:
                refusal = err
        else:
            raise deck_error(path, "cannot be varied: input processing refuses every nearby value (relative "
                             f"changes of ±{_STEPS[-1]:.2g} and more), e.g. {refusal.problem or refusal}") from None
        moved[e] = value[e] - flat0[e]
        for leaf, (pos, a, b) in _changes(path, base, probe, keys, treedef, probe_treedef).items():
            entry = per_leaf.setdefault(leaf, ([], [], []))
            entry[0].extend(pos.tolist())
            entry[1].extend([e] * pos.size)
            entry[2].extend(((b - a) / moved[e]).tolist())
    half = flat0 + 0.5 * moved
    probe, _, probe_treedef, _ = _probe_leaves(spec, path, half, v0)
    changed = _changes(path, base, probe, keys, treedef, probe_treedef)
    for leaf in set(changed) | set(per_leaf):
        a = base[leaf].reshape(-1)
        predicted = a.copy()
        if leaf in per_leaf:
            pos, elem, coef = (np.asarray(x) for x in per_leaf[leaf])
            np.add.at(predicted, pos, coef * (half - flat0)[elem])
        actual = probe[leaf].reshape(-1)
        tolerance = 1e-9 * np.abs(predicted - a) + 16 * np.finfo(float).eps * np.maximum(np.abs(a), np.abs(actual))
        if np.any(np.abs(actual - predicted) > tolerance):
            raise deck_error(path, f"feeds {keys[leaf]} nonlinearly: a study can vary only inputs the program uses "
                             "linearly (or the initial conditions)")
    return [(leaf, tuple(pos), tuple(elem), tuple(coef)) for leaf, (pos, elem, coef) in sorted(per_leaf.items())]


def _probe_initial(spec, path, v0, steps, base, keys, treedef, y0_leaves, earth):
    """An initial condition feeds the initial state (re-derived by ``apply``) and, for the launch site, the
    launch-frame attitude references: their positions ``(leaf, positions, quaternion components)``."""
    key = path.split(".")[1].split("[")[0]
    flat0 = v0.reshape(-1)
    value = flat0 + steps
    probe, _, probe_treedef, _ = _probe_leaves(spec, path, value, v0)
    probe_spec = with_deck_value(spec, path, value.reshape(v0.shape))
    changed = {leaf: c for leaf, c in _changes(path, base, probe, keys, treedef, probe_treedef).items()
               if leaf not in y0_leaves}
    if not changed:
        return []
    if key not in _LAUNCH_KEYS:
        raise deck_error(path, f"feeds {keys[min(changed)]} besides the initial state: not supported")
    q_probe = np.asarray(launch_frame_of(probe_spec.initial, earth))
    out = []
    for leaf, (pos, _, _) in sorted(changed.items()):
        if base[leaf].shape[-1:] != (4,):
            raise deck_error(path, f"feeds {keys[leaf]}, which is not a launch-frame attitude reference: not supported")
        whole = (np.unique(pos // 4)[:, None] * 4 + np.arange(4)).reshape(-1)  # every component of a moved quaternion
        components = whole % 4
        if np.max(np.abs(probe[leaf].reshape(-1)[whole] - q_probe[components])) > 4 * np.finfo(float).eps:
            raise deck_error(path, f"feeds {keys[leaf]}, which is not a launch-frame attitude reference: not supported")
        out.append((leaf, tuple(whole.tolist()), tuple(components.tolist())))
    return out
