"""A stand-in for the deck-path resolver (``studies/paths.py``, written by the lead) until it lands on main.

Same interface (:func:`deck_value`, :func:`with_deck_value`, :func:`resolve`, :class:`Resolution`); the studies
import it only when ``flightsim_jax.studies.paths`` does not exist. It finds the Program leaves a path feeds by
building the deck twice (nominal and with distinct probe values at the path) and comparing leaf by leaf: every
changed element must equal a probe value (identity) or its radians (``*_deg`` keys); the liftoff mass ``y0.m``
follows the mass model's ``liftoff_mass()``. Anything else is refused (``initial.*`` among them: the initial
state depends on it nonlinearly). Delete this file once ``paths.py`` is merged.
"""

import dataclasses
import re
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, deck_error
from ..mission.spec import MissionSpec, SlotInput

_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|(\.)")


def _tokens(path):
    if not isinstance(path, str) or not path:
        raise InputError(f"dispersion path: expected a deck path string, got {path!r}")
    out, pos = [], 0
    for m in _TOKEN.finditer(path):
        if m.start() != pos:
            break
        pos = m.end()
        if m.group(1):
            out.append(m.group(1))
        elif m.group(2):
            out.append(int(m.group(2)))
    if pos != len(path):
        raise deck_error(path, "not a deck path (names separated by dots, [i] for an element)")
    return out


def _locate(spec: MissionSpec, path):
    """(getter, setter(spec, value) -> spec, element index or None) of ``path``."""
    tok = _tokens(path)
    element = tok.pop() if tok and isinstance(tok[-1], int) and not (len(tok) >= 2 and tok[-2] == "criteria") else None
    head = tok[0] if tok else None
    if head in ("solver", "output", "mission"):
        raise deck_error(path, f"{head}.* is static (it selects the compiled program); it cannot be dispersed")
    if head == "tables" and len(tok) == 3 and tok[2] in ("values", "breakpoints"):
        name, key = tok[1], tok[2]
        if name not in spec.tables:
            raise deck_error(path, f"no table {name!r} (tables: {sorted(spec.tables)})")

        def set_table(s, v):
            tables = dict(s.tables)
            tables[name] = {**tables[name], key: np.asarray(v).tolist()}
            return dataclasses.replace(s, tables=tables)

        return (lambda s: s.tables[name][key]), set_table, element
    if head == "initial" and len(tok) == 2:
        raise deck_error(path, "initial.* is not supported by the stop-gap resolver (studies/paths.py is not merged)")
    if head == "events" and len(tok) >= 3:
        ev = tok[1]
        names = [e.name for e in spec.events]
        k = ev if isinstance(ev, int) else (names.index(ev) if ev in names else None)
        if k is None or not 0 <= k < len(names):
            raise deck_error(path, f"no event {ev!r} (events: {names})")
        e = spec.events[k]

        def set_event(s, new_e):
            events = list(s.events)
            events[k] = new_e
            return dataclasses.replace(s, events=tuple(events))

        rest = tok[2:]
        if rest[0] == "criteria" and len(rest) == 3 and isinstance(rest[1], int) and rest[2] in ("target", "scale"):
            j, key = rest[1], rest[2]
            if j >= len(e.criteria):
                raise deck_error(path, f"event {e.name} has {len(e.criteria)} criteria")

            def set_crit(s, v):
                crit = list(e.criteria)
                crit[j] = dataclasses.replace(crit[j], **{key: float(v)})
                return set_event(s, dataclasses.replace(e, criteria=tuple(crit)))

            return (lambda s: getattr(s.events[k].criteria[j], key)), set_crit, element
        if len(rest) == 1 and rest[0] in ("delta_mass", "delta_v"):
            key = rest[0]
            return (lambda s: getattr(s.events[k], key)), (
                lambda s, v: set_event(s, dataclasses.replace(e, **{key: np.asarray(v).tolist() if key == "delta_v"
                                                                     else float(v)}))), element
        if len(rest) == 2 and isinstance(rest[0], str) and isinstance(rest[1], str):
            slot, key = rest
            if slot not in e.inputs:
                raise deck_error(path, f"event {e.name} gives no {slot} input (slots given: {sorted(e.inputs)})")
            params = e.inputs[slot].params
            if key not in params:
                raise deck_error(path, f"parameter not given at event {e.name} (given: {sorted(params)})")
            _refuse_integer(path, spec, k, slot, key)
            if isinstance(params[key], str):
                raise deck_error(path, f"the value is a name ({params[key]!r}), not a number; a table given by name: "
                                 f"disperse tables.{params[key]}.values")

            def set_param(s, v):
                inputs = dict(e.inputs)
                inputs[slot] = SlotInput(model=e.inputs[slot].model, params={**params, key: np.asarray(v).tolist()})
                return set_event(s, dataclasses.replace(e, inputs=inputs))

            return (lambda s: s.events[k].inputs[slot].params[key]), set_param, element
    raise deck_error(path, "not a dispersable deck path (initial.KEY, tables.NAME.values, events.E.SLOT.PARAM, "
                     "events.E.criteria[j].target, events.E.delta_v, events.E.delta_mass)")


def _refuse_integer(path, spec, k, slot, key):
    """An integer model field (e.g. a stage index) cannot be dispersed."""
    from ..registry import DEFAULTS, MODELS

    name = DEFAULTS[slot]
    for e in spec.events[: k + 1]:
        if slot in e.inputs and e.inputs[slot].model is not None:
            name = e.inputs[slot].model
    cls = MODELS.get(slot, {}).get(name)
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls is not None else {}
    f = fields.get(key)
    if f is not None and f.default_factory is not dataclasses.MISSING:
        if np.asarray(f.default_factory()).dtype.kind in "iub":
            raise deck_error(path, f"an integer field of {cls.__name__}; it cannot be dispersed")


def deck_value(spec: MissionSpec, path: str) -> np.ndarray:
    """The deck's value at ``path``, in deck units (float array; shape () for a scalar)."""
    get, _, element = _locate(spec, path)
    value = np.asarray(get(spec), dtype=float)
    if element is not None:
        if element >= value.size:
            raise deck_error(path, f"index {element} out of range (the value has {value.size} elements)")
        value = value.reshape(-1)[element]
    return np.asarray(value, dtype=float)


def with_deck_value(spec: MissionSpec, path: str, value) -> MissionSpec:
    """A new spec with the value at ``path`` replaced."""
    get, put, element = _locate(spec, path)
    if element is None:
        return put(spec, np.asarray(value, dtype=float))
    full = np.array(get(spec), dtype=float)
    flat = full.reshape(-1)
    flat[element] = float(value)
    return put(spec, flat.reshape(full.shape))


class Resolution(eqx.Module):
    """The Program leaves each path feeds; :meth:`apply` writes deck values into them (pure JAX)."""

    paths: tuple = eqx.field(static=True)
    nominal: tuple
    maps: tuple = eqx.field(static=True)  # per path: ((leaf index, flat positions, source elements, degrees), ...)
    liftoff: bool = eqx.field(static=True)

    def apply(self, program, values: Sequence):
        leaves, treedef = jax.tree_util.tree_flatten(program)
        leaves = list(leaves)
        for maps, value in zip(self.maps, values):
            v = jnp.reshape(jnp.asarray(value, dtype=float), (-1,))
            for leaf_index, positions, sources, degrees in maps:
                leaf = jnp.asarray(leaves[leaf_index])
                src = v[jnp.asarray(sources)]
                if degrees:
                    src = jnp.deg2rad(src)
                leaves[leaf_index] = leaf.reshape(-1).at[jnp.asarray(positions)].set(src.astype(leaf.dtype)).reshape(
                    leaf.shape)
        out = jax.tree_util.tree_unflatten(treedef, leaves)
        if self.liftoff:
            out = eqx.tree_at(lambda p: p.y0.m, out, jnp.asarray(out.models.mass.liftoff_mass(), dtype=float))
        return out


def resolve(spec: MissionSpec, paths: Sequence[str], program=None) -> Resolution:
    """Resolve ``paths`` to the Program leaves they feed (see the module docstring). Raises :class:`InputError`."""
    from ..mission.build import build_mission

    if program is None:
        program = build_mission(spec)
    base = jax.tree_util.tree_leaves(program)
    y0m_index = _y0_m_index(program)
    nominal, maps, liftoff = [], [], False
    for path in paths:
        value = deck_value(spec, path)
        flat = value.reshape(-1)
        probe = flat * (1.5 + 0.01 * np.arange(flat.size)) + 0.5 + np.arange(flat.size)
        probed = build_mission(with_deck_value(spec, path, probe.reshape(value.shape)))
        entries = []
        for i, (a, b) in enumerate(zip(base, jax.tree_util.tree_leaves(probed))):
            a, b = np.asarray(a), np.asarray(b)
            if a.shape != b.shape:
                raise deck_error(path, "changes the shape of a Program leaf; it cannot be dispersed")
            changed = np.flatnonzero(a.reshape(-1) != b.reshape(-1))
            if not changed.size:
                continue
            if i == y0m_index:
                liftoff = True
                continue
            if a.dtype.kind not in "f":
                raise deck_error(path, "feeds an integer or boolean field; it cannot be dispersed")
            got = b.reshape(-1)[changed]
            positions, sources, degrees = [], [], None
            for pos, x in zip(changed, got):
                hit = np.flatnonzero(probe == x)
                deg = False
                if not hit.size:
                    hit = np.flatnonzero(np.deg2rad(probe) == x)
                    deg = True
                if not hit.size or (degrees is not None and deg != degrees):
                    raise deck_error(path, "feeds a Program leaf through a mapping the stop-gap resolver cannot express")
                degrees = deg
                positions.append(int(pos))
                sources.append(int(hit[0]))
            entries.append((i, tuple(positions), tuple(sources), bool(degrees)))
        if not entries:
            raise deck_error(path, "feeds no Program leaf")
        nominal.append(value)
        maps.append(tuple(entries))
    return Resolution(tuple(paths), tuple(nominal), tuple(maps), liftoff and "mass_kg" not in spec.initial)


def _y0_m_index(program):
    marker = object()
    leaves = jax.tree_util.tree_leaves(eqx.tree_at(lambda p: p.y0.m, program, marker),
                                       is_leaf=lambda x: x is marker)
    return next(i for i, x in enumerate(leaves) if x is marker)
