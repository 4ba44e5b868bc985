"""The vary/achieve layer shared by targeting, optimisation and sensitivities.

A study varies deck inputs (:class:`Vary`: a deck path, a scale, bounds) and reads achieved quantities of the
flight (:class:`Achieve`: a quantity at an event's t⁻ or t⁺, or at the end of flight). Here the varies are checked
against the deck and resolved to the Program (:func:`check_varies`, :func:`resolve_varies`), an achieved quantity is
checked against the mission (:func:`quantity_layout`) and read from a flight's event log (:func:`achieved_values`),
and the derivative mode is chosen from their numbers (:func:`choose_mode`). Nothing here compiles.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError, deck_error, did_you_mean
from ..executive.trajectory import SUMMARY, summary_value
from ..executive.quantities import JUMP_QUANTITIES, STATE_QUANTITIES
from .paths import deck_value, resolve

QUANTITIES = tuple(SUMMARY) + tuple(STATE_QUANTITIES) + tuple(JUMP_QUANTITIES)

JACOBIANS = ("auto", "forward", "reverse")

SIDES = ("minus", "plus")

END = "end"

@dataclasses.dataclass(frozen=True)
class Vary:
    """A varied input: deck ``path`` (e.g. ``events.E7.criteria[0].target``), ``scale`` [deck units] (one unit
    of the solver's variable), optional ``lower``/``upper`` bounds [deck units]. Starts at the deck's value."""

    path: str
    scale: float = 1.0
    lower: float | None = None
    upper: float | None = None

@dataclasses.dataclass(frozen=True)
class Achieve:
    """An achieved quantity: ``quantity`` (a name of :data:`~flightsim_jax.executive.trajectory.SUMMARY`, of
    :data:`~flightsim_jax.executive.quantities.STATE_QUANTITIES` or of
    :data:`~flightsim_jax.executive.quantities.JUMP_QUANTITIES`) at
    ``event``'s t⁻ (``side = "minus"``) or t⁺ (``"plus"``), or ``event = "end"``: at the end of flight (t⁺ of the
    last event that fired: ``EventLog.end_of_flight``), unless the mission has an event named "end"
    (:func:`event_index`); ``desired`` and ``tolerance`` in the quantity's SI units."""

    quantity: str
    desired: float
    tolerance: float
    event: str = END
    side: str = "plus"

    @property
    def label(self) -> str:
        where = "end" if self.event == END else f"{self.event}{'-' if self.side == 'minus' else '+'}"
        return f"{self.quantity}@{where}"

def build_program(spec, program=None):
    """``(spec, program)``: without ``program``, the deck built without its output grid (achieved quantities come
    from the event log), so that every study of a mission shares one compiled Jacobian."""
    from ..mission.build import build_mission

    if program is None:
        spec = spec.without_output_grid()
        program = build_mission(spec)
    return spec, program

def check_varies(spec, varies, section="targeting"):
    """Check ``varies`` (:class:`Vary`) against the deck without building anything: at least one, no path varied
    twice, each path one number the deck gives (a vary starts at it), a positive scale, bounds around the start.
    InputError naming ``{section}.vary[i]``; returns the starts (deck units). What only resolving the paths shows
    (an integer field, a path that feeds nothing) is :func:`resolve_varies`'s."""
    if not varies:
        raise deck_error(f"{section}.vary", "missing (at least one vary)")
    paths = [v.path for v in varies]
    for i, p in enumerate(paths):
        if paths.index(p) != i:
            raise deck_error(f"{section}.vary[{i}].path", f"{p!r} is varied twice")
    start = np.zeros(len(varies))
    for i, v in enumerate(varies):
        try:
            value = deck_value(spec, v.path)
        except InputError as err:
            raise InputError(f"{section}.vary[{i}].path: {err}", field=err.field, problem=err.problem) from None
        if value.size != 1:
            raise deck_error(f"{section}.vary[{i}].path", f"{v.path} is an array of {value.size} values; a vary is one "
                             f"number (name one element, e.g. {v.path}[0])")
        start[i] = float(value.reshape(-1)[0])
        if v.scale <= 0 or not np.isfinite(v.scale):
            raise deck_error(f"{section}.vary[{i}].scale", f"expected a number > 0, got {v.scale!r}")
        if (v.lower is not None and v.lower > start[i]) or (v.upper is not None and v.upper < start[i]):
            raise deck_error(f"{section}.vary[{i}]", f"the bounds [{v.lower}, {v.upper}] exclude the deck's value "
                             f"{float(start[i])!r} of {v.path}")
    return start

def resolve_varies(spec, varies, program, section="targeting"):
    """Check ``varies`` (:func:`check_varies`) and resolve their paths against the mission: ``(resolution, start,
    scale, lower, upper)``, the bounds scaled (``x = (value - start) / scale``; -inf/inf where none). InputError
    naming ``{section}.vary[i]``; no compile. Shared by targeting and optimisation."""
    check_varies(spec, varies, section)
    paths = [v.path for v in varies]
    try:
        resolution = resolve(spec, paths, program)
    except InputError as err:
        i = next((i for i, p in enumerate(paths) if p in str(err)), None)
        raise InputError(f"{section}.vary[{i}].path: {err}" if i is not None else str(err)) from None
    start = np.array([float(np.asarray(n)) for n in resolution.nominal])
    scale = np.array([v.scale for v in varies], dtype=float)
    lower = np.array([-np.inf if v.lower is None else (v.lower - s) / c for v, s, c in zip(varies, start, scale)])
    upper = np.array([np.inf if v.upper is None else (v.upper - s) / c for v, s, c in zip(varies, start, scale)])
    return resolution, start, scale, lower, upper

def event_index(event, names):
    """The index of ``event`` among the mission's event ``names``; -1 for the end of flight (``event = "end"``);
    None if neither. An event that is itself named "end" is that event: a deck's own name wins over the keyword."""
    if event in names:
        return list(names).index(event)
    return -1 if event == END else None

def quantity_layout(path, quantity, event, side, names):
    """One achieved quantity checked against the mission (InputError naming ``path.quantity``, ``path.event`` or
    ``path.side``): ``(event index or -1 for the end, side, quantity)``, the layout :func:`achieved_values`
    reads. The one definition of "an achieved quantity", shared by targeting's achieves and optimisation's
    objective and constraints."""
    if quantity not in QUANTITIES:
        raise deck_error(f"{path}.quantity", f"unknown achieve quantity {quantity!r} (quantities: "
                         f"{list(QUANTITIES)}){did_you_mean(quantity, QUANTITIES)}")
    k = event_index(event, names)
    if k is None:
        raise deck_error(f"{path}.event", f"unknown event {event!r} (events: {list(names)} or 'end')"
                         f"{did_you_mean(event, names)}")
    if side not in SIDES:
        raise deck_error(f"{path}.side", f"expected 'minus' (t⁻) or 'plus' (t⁺), got {side!r}")
    if quantity in JUMP_QUANTITIES:
        if k < 0:
            raise deck_error(f"{path}.event", f"{quantity!r} is a jump across an event (t⁻ to t⁺): name the event")
        if k == 0:
            raise deck_error(f"{path}.event", f"the first event ({names[0]}) has no t⁻, so no jump {quantity!r}")
    elif k == 0 and side == "minus":
        raise deck_error(f"{path}.side", f"the first event ({names[0]}) has no t⁻")
    return k, side, quantity

def choose_mode(jacobian, n, m):
    """``"forward"`` (jacfwd: n tangents) when ``n <= m``, else ``"reverse"`` (jacrev: m rows), unless
    ``jacobian`` names one."""
    if jacobian == "auto":
        return "forward" if n <= m else "reverse"
    return jacobian

def achieved_values(result, event, side, quantity, logged=True):
    """The achieved quantities of a :class:`MissionResult`: per achieve, the quantity at ``side`` of the slot where
    ``event`` fired, or at t⁺ of the end of flight (``event = -1``: ``EventLog.end_of_flight``). Also returns
    whether every named event fired (nan values where one did not). ``logged=False``: the summary quantities
    evaluated again from the logged state and the models in force there (``EventLog.models_minus/plus``, which
    :mod:`~flightsim_jax.executive.derivatives` logs), the values it differentiates."""
    log = result.log
    values, ok = [], []
    for k, s, q in zip(event, side, quantity):
        state, summary, fired = log.at(k, s)
        if q in JUMP_QUANTITIES:
            slot, _ = log.slot(k)
            value = JUMP_QUANTITIES[q](*(jax.tree.map(lambda a: a[slot], st) for st in (log.minus, log.plus)))
        elif q in STATE_QUANTITIES:
            value = STATE_QUANTITIES[q](state.r, state.v)
        elif logged:
            value = summary[q]
        else:
            slot, _ = log.slot(k)
            models = log.models_minus if s == "minus" and k >= 0 else log.models_plus
            value = summary_value(q, jnp.where(fired, log.time[slot], 0.0), state,
                                  jax.tree.map(lambda a: a[slot], models))
        values.append(jnp.where(fired, value, jnp.nan))
        ok.append(fired)
    return jnp.stack(values), jnp.all(jnp.stack(ok))
