"""Stand-in for :mod:`flightsim_jax.studies.paths` until the lead's resolver lands on this branch.

Same interface (:func:`deck_value`, :func:`with_deck_value`, :func:`resolve`, ``Resolution.apply``), restricted
to scalar deck values (a scalar field, or one element ``[i]`` of an array field) whose Program leaves are
affine in the value (criteria targets, model parameters, ``delta_v``, ``delta_mass``, masses). The map is
found by building the deck at the value +- h (central difference, h = 1e-5 relative): every leaf that moves
is a leaf the value feeds, ``leaf = leaf0 + (value - value0) * coefficient``. Exact (to rounding, ~1e-11) for
affine leaves; for a non-affine one (``initial.latitude_deg`` feeds the initial state through trigonometry)
the map is its tangent at the deck's value: right for derivatives there, not for large changes.
Targeting and sensitivities import the real resolver when it exists.
"""

import dataclasses
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, deck_error, did_you_mean
from ..mission.spec import MissionSpec, SlotInput

_TOKEN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


def _tokens(path):
    out = []
    for part in path.split("."):
        m = _TOKEN.match(part)
        if m is None:
            raise deck_error(path, f"not a deck path (bad part {part!r}; e.g. events.E7.criteria[0].target)")
        out.append((m.group(1), [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]))
    return out


def _event_index(spec, path, name, idx):
    names = [e.name for e in spec.events]
    if name == "events" and idx:
        if idx[0] >= len(names):
            raise deck_error(path, f"no event {idx[0]} (the deck has {len(names)})")
        return idx[0]
    raise deck_error(path, "expected events.NAME or events[i]")


def _locate(spec: MissionSpec, path: str):
    """``(get, set, element index or None)`` for the deck value at ``path``."""
    toks = _tokens(path)
    root, ridx = toks[0]
    if root in ("solver", "output", "mission"):
        raise deck_error(path, f"{root}.* settings are static (they shape the compiled program), not a study input")
    if root == "initial" and len(toks) == 2 and not ridx:
        key, idx = toks[1]
        if key not in spec.initial:
            raise deck_error(path, f"not given in [initial] (given: {sorted(spec.initial)})"
                             f"{did_you_mean(key, spec.initial)}")
        return (lambda s: s.initial[key],
                lambda s, v: dataclasses.replace(s, initial={**s.initial, key: v}), idx)
    if root == "tables" and len(toks) == 3 and not ridx:
        (tname, _), (key, idx) = toks[1], toks[2]
        if tname not in spec.tables:
            raise deck_error(path, f"no table {tname!r} (tables: {sorted(spec.tables)}){did_you_mean(tname, spec.tables)}")
        if key not in ("values", "breakpoints"):
            raise deck_error(path, "expected tables.NAME.values or tables.NAME.breakpoints")
        return (lambda s: s.tables[tname][key],
                lambda s, v: dataclasses.replace(s, tables={**s.tables, tname: {**s.tables[tname], key: v}}), idx)
    if root != "events":
        raise deck_error(path, f"unknown deck section {root!r} (expected initial, tables or events)"
                         f"{did_you_mean(root, ('initial', 'tables', 'events'))}")
    names = [e.name for e in spec.events]
    if ridx:
        k, rest = _event_index(spec, path, root, ridx), toks[1:]
    else:
        if len(toks) < 2 or toks[1][0] not in names:
            got = toks[1][0] if len(toks) > 1 else ""
            raise deck_error(path, f"unknown event {got!r} (events: {names}){did_you_mean(got, names)}")
        k, rest = names.index(toks[1][0]), toks[2:]
    ev = spec.events[k]
    where = f"events.{ev.name}"

    def set_event(s, new_ev):
        evs = list(s.events)
        evs[k] = new_ev
        return dataclasses.replace(s, events=tuple(evs))

    if not rest:
        raise deck_error(path, "a path must name a field of the event")
    (key, idx) = rest[0]
    if key == "criteria" and len(rest) == 2 and len(idx) == 1:
        j = idx[0]
        if j >= len(ev.criteria):
            raise deck_error(path, f"{where} has {len(ev.criteria)} criteria")
        field, fidx = rest[1]
        if field != "target":
            raise deck_error(path, f"only a criterion's target is a study input (got {field!r})")

        def set_target(s, v):
            crit = list(s.events[k].criteria)
            crit[j] = dataclasses.replace(crit[j], target=v)
            return set_event(s, dataclasses.replace(s.events[k], criteria=tuple(crit)))

        return (lambda s: s.events[k].criteria[j].target, set_target, fidx)
    if key in ("delta_v", "delta_mass") and len(rest) == 1:
        return (lambda s: getattr(s.events[k], key),
                lambda s, v: set_event(s, dataclasses.replace(s.events[k], **{key: v})), idx)
    if len(rest) == 2 and not idx:
        slot = key
        if slot not in ev.inputs:
            raise deck_error(path, f"{where} gives no inputs for slot {slot!r} (slots given: {sorted(ev.inputs)})"
                             f"{did_you_mean(slot, ev.inputs)}")
        param, pidx = rest[1]
        params = ev.inputs[slot].params
        if param not in params:
            raise deck_error(path, f"parameter {param!r} is not given at {where}.{slot} (given there: "
                             f"{sorted(params)}){did_you_mean(param, params)}")

        def set_param(s, v):
            inp = s.events[k].inputs[slot]
            new = SlotInput(model=inp.model, params={**inp.params, param: v})
            return set_event(s, dataclasses.replace(s.events[k], inputs={**s.events[k].inputs, slot: new}))

        return (lambda s: s.events[k].inputs[slot].params[param], set_param, pidx)
    raise deck_error(path, "not a study input (expected criteria[j].target, delta_v, delta_mass or SLOT.PARAMETER)")


def _as_array(path, value):
    if isinstance(value, (str, dict, bool)) or value is None:
        raise deck_error(path, f"not a numeric input (the deck gives {value!r})")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise deck_error(path, f"not a numeric input (the deck gives {value!r})") from None


def deck_value(spec: MissionSpec, path: str) -> np.ndarray:
    """The deck's value at ``path`` [deck units], a float array (shape () for a scalar)."""
    get, _, idx = _locate(spec, path)
    arr = _as_array(path, get(spec))
    if idx:
        flat = arr.reshape(-1)
        if idx[0] >= flat.size:
            raise deck_error(path, f"index {idx[0]} out of range (the deck value has {flat.size} elements)")
        return np.asarray(flat[idx[0]])
    return arr


def with_deck_value(spec: MissionSpec, path: str, value) -> MissionSpec:
    """A new spec with the value at ``path`` replaced."""
    get, put, idx = _locate(spec, path)
    if idx:
        arr = _as_array(path, get(spec)).copy()
        arr.reshape(-1)[idx[0]] = float(value)
        old = get(spec)
        return put(spec, arr.tolist() if isinstance(old, (list, tuple)) else arr)
    value = np.asarray(value, dtype=float)
    return put(spec, float(value) if value.shape == () else value.tolist())


class Resolution(eqx.Module):
    """Affine leaf maps of scalar deck values: ``leaf = leaf0 + (value - nominal) * coefficient``."""

    paths: tuple = eqx.field(static=True)
    nominal: tuple
    leaf_index: tuple = eqx.field(static=True)  # per path: indices into the Program's flattened leaves
    coefficient: tuple  # per path: one array per fed leaf [leaf units per deck unit]

    def apply(self, program, values):
        leaves, treedef = jax.tree_util.tree_flatten(program)
        leaves = list(leaves)
        for nom, idxs, coefs, v in zip(self.nominal, self.leaf_index, self.coefficient, values):
            dv = jnp.asarray(v, dtype=float) - nom
            for i, c in zip(idxs, coefs):
                leaves[i] = leaves[i] + dv * c
        return jax.tree_util.tree_unflatten(treedef, leaves)


def resolve(spec: MissionSpec, paths, program=None) -> Resolution:
    """Resolve scalar deck paths to the Program leaves they feed (two builds per path, ~0.7 s each)."""
    from ..mission.build import build_mission

    program = build_mission(spec) if program is None else program
    base = jax.tree_util.tree_leaves(program)
    nominal, leaf_index, coefficient = [], [], []
    for path in paths:
        v0 = deck_value(spec, path)
        if v0.shape != ():
            raise deck_error(path, "the stand-in resolver takes scalar values only (name one element: [i])")
        h = max(abs(float(v0)), 1.0) * 1e-5
        up = jax.tree_util.tree_leaves(build_mission(with_deck_value(spec, path, float(v0) + h)))
        down = jax.tree_util.tree_leaves(build_mission(with_deck_value(spec, path, float(v0) - h)))
        idxs, coefs = [], []
        for i, (a, b, c) in enumerate(zip(base, up, down)):
            a, b, c = np.asarray(a), np.asarray(b), np.asarray(c)
            if a.shape != b.shape or (np.array_equal(a, b) and np.array_equal(a, c)):
                continue
            if a.dtype.kind not in "fc":
                raise deck_error(path, "an integer or boolean field (it selects structure); not a study input")
            idxs.append(i)
            coefs.append(jnp.asarray((b - c) / (2 * h)))
        if not idxs:
            raise deck_error(path, "feeds no Program leaf (a static field?)")
        nominal.append(np.asarray(float(v0)))
        leaf_index.append(tuple(idxs))
        coefficient.append(tuple(coefs))
    return Resolution(tuple(paths), tuple(nominal), tuple(leaf_index), tuple(coefficient))
