"""Event sequencing kernel: which events are monitored, which one fires next.

A trajectory is a chain of phases bounded by events (Henderson, "The functional
design of a generalized vehicle flight simulation program", section "Event
Sequences"; DESIGN.md section 4.2). Events are given as an ordered input
sequence, each with one of four classes:

* ordered primary (OP): must occur, in absolute order with all other OPs;
* ordered secondary (OS): may occur, only inside the interval bounded by two
  consecutive OPs, and in input order with the other OSs of that interval;
* roving primary (RP): may occur any time after the last OP it follows in the
  input (so also in later intervals), until the trajectory ends;
* roving secondary (RS): may occur inside its interval, in any order with the
  secondaries of that interval.

Rules implemented here. The first event (an OP) starts the trajectory; the last
OP of the input ends it (validation demands that it is also the last event).
Between consecutive OPs ``P_k`` and ``P_k+1`` lies *interval k*. After ``P_k``
fired, the monitored events are

* ``P_k+1``;
* the first not-yet-fired OS of interval k (an OS is monitored only once the
  OS before it in the same interval has fired);
* every RS of interval k that has not fired;
* every RP placed anywhere before ``P_k+1`` in the input that has not fired
  (RPs of earlier intervals included).

When ``P_k+1`` fires, the unfired OS/RS of interval k are dropped for good; the
unfired RPs stay monitored, unless ``P_k+1`` is the last OP, which ends the
trajectory. Each event fires at most once. Several criteria at zero at the
same instant: the (single monitored) ordered primary wins, then input order.
A criterion already at or past zero when it becomes monitored fires at once
(a zero-length phase): that is the caller's business, it simply finds it at
zero at the start of the next phase and calls :func:`select_event` again.

Everything here is pure ``jax.numpy`` with static shapes and no Python control
flow on traced values, so it can run inside ``jit``/``lax.scan``/``vmap``. The
:class:`EventStructure` is built once, in Python, from the class list.

Typical use in an executive, per event slot::

    fired, last_primary, done = initial_state(s)        # the first event fired
    ...
    monitored = monitored_mask(s, fired, last_primary)  # bool[N]
    # integrate the phase with criteria masked by `monitored`, then
    hit, index = select_event(s, monitored, at_zero)    # at_zero: bool[N]
    fired, last_primary, done = update(s, fired, last_primary, index)
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

__all__ = [
    "EventClass",
    "EventStructure",
    "event_structure",
    "initial_state",
    "monitored_mask",
    "select_event",
    "superseded_mask",
    "update",
]


class EventClass(enum.IntEnum):
    """The four event classes of the seed."""

    ORDERED_PRIMARY = 0
    ORDERED_SECONDARY = 1
    ROVING_PRIMARY = 2
    ROVING_SECONDARY = 3


_ABBREVIATIONS = {
    "OP": EventClass.ORDERED_PRIMARY,
    "OS": EventClass.ORDERED_SECONDARY,
    "RP": EventClass.ROVING_PRIMARY,
    "RS": EventClass.ROVING_SECONDARY,
}


def _parse_class(value: object, i: int, label: str) -> EventClass:
    """One class from an ``EventClass``, an int 0..3, ``"OP"``/``"os"``/... or
    ``"ordered_primary"``/``"ordered primary"``/``"ROVING-SECONDARY"``/...."""
    if isinstance(value, EventClass):
        return value
    if isinstance(value, str):
        key = value.strip().upper().replace(" ", "_").replace("-", "_")
        if key in _ABBREVIATIONS:
            return _ABBREVIATIONS[key]
        if key in EventClass.__members__:
            return EventClass[key]
    elif isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)):
        if int(value) in EventClass._value2member_map_:
            return EventClass(int(value))
    choices = ", ".join(f"{a!r} ({c.name.lower()})" for a, c in _ABBREVIATIONS.items())
    raise ValueError(f"event {label}: unknown event class {value!r}; expected one of {choices}")


class EventStructure(eqx.Module):
    """Static description of an event input sequence (N events, K ordered primaries).

    Built by :func:`event_structure`; the arrays are numpy leaves of shape [N],
    indexed by the event's position in the input (0 .. N-1), so jitted code is
    compiled once per N (the class pattern itself is data).

    Attributes:
        event_class: int32[N], the :class:`EventClass` of each event.
        is_op, is_os, is_rp, is_rs: bool[N], one-hot view of ``event_class``.
        interval: int32[N], the interval k each event belongs to: for an OP its
            own rank among the OPs (0 for the first event), for any other event
            the rank of the last OP before it in the input.
        next_op: int32[N], input index of the first OP after event i
            (``N`` for the last OP, which has none).
        prev_os: int32[N], for an OS the input index of the previous OS of the
            same interval (``-1`` when it is the interval's first OS, and for
            events that are not OS).
        names: tuple of N event names (static), for messages and logs.
        last_op: input index of the final OP, which ends the trajectory
            (always ``N - 1``; static).
    """

    event_class: np.ndarray
    is_op: np.ndarray
    is_os: np.ndarray
    is_rp: np.ndarray
    is_rs: np.ndarray
    interval: np.ndarray
    next_op: np.ndarray
    prev_os: np.ndarray
    names: tuple[str, ...] = eqx.field(static=True)
    last_op: int = eqx.field(static=True)

    @property
    def n_events(self) -> int:
        """N, the number of events in the input."""
        return len(self.names)

    @property
    def op_index(self) -> tuple[int, ...]:
        """Input indices of the K ordered primaries, in order (Python side, not under jit)."""
        return tuple(int(i) for i in np.flatnonzero(np.asarray(self.is_op)))


def event_structure(
    classes: Sequence[EventClass | str | int],
    names: Sequence[str] | None = None,
) -> EventStructure:
    """Validate an event input sequence and precompute its :class:`EventStructure`.

    Args:
        classes: the class of each event, in input order: :class:`EventClass`
            members, ints 0..3, or strings (``"OP"``, ``"OS"``, ``"RP"``, ``"RS"``
            or the full names such as ``"ordered_primary"``; case-insensitive).
        names: optional event names (same length), used in error messages.

    Raises:
        ValueError: empty input; wrong number of names; unknown class; first
            event not an ordered primary; any event after the last ordered
            primary (it could never be monitored). The message names the
            offending event index (and name).
    """
    classes = list(classes)
    n = len(classes)
    if n == 0:
        raise ValueError("the event sequence is empty: at least one (ordered primary) event is needed")
    if names is None:
        names_t = tuple(f"event{i}" for i in range(n))
        labels = [f"{i}" for i in range(n)]
    else:
        names_t = tuple(str(x) for x in names)
        if len(names_t) != n:
            raise ValueError(f"{len(names_t)} event names given for {n} events")
        labels = [f"{i} ({nm!r})" for i, nm in enumerate(names_t)]

    cls = [_parse_class(c, i, labels[i]) for i, c in enumerate(classes)]
    if cls[0] != EventClass.ORDERED_PRIMARY:
        raise ValueError(
            f"event {labels[0]} is {cls[0].name.lower()}: the first event starts the trajectory "
            "and must be an ordered primary"
        )
    op_index = [i for i, c in enumerate(cls) if c == EventClass.ORDERED_PRIMARY]
    last_op = op_index[-1]
    if last_op != n - 1:
        raise ValueError(
            f"event {labels[last_op + 1]} ({cls[last_op + 1].name.lower()}) comes after the last "
            f"ordered primary, event {labels[last_op]}, which ends the trajectory: it would never "
            "be monitored"
        )

    event_class = np.array([int(c) for c in cls], dtype=np.int32)
    is_op = event_class == EventClass.ORDERED_PRIMARY
    interval = (np.cumsum(is_op) - 1).astype(np.int32)
    next_op = np.full(n, n, dtype=np.int32)
    nxt = n
    for i in range(n - 1, -1, -1):
        next_op[i] = nxt
        if is_op[i]:
            nxt = i
    prev_os = np.full(n, -1, dtype=np.int32)
    last_os = -1
    for i, c in enumerate(cls):
        if c == EventClass.ORDERED_PRIMARY:
            last_os = -1
        elif c == EventClass.ORDERED_SECONDARY:
            prev_os[i] = last_os
            last_os = i
    return EventStructure(
        event_class=event_class,
        is_op=is_op,
        is_os=event_class == EventClass.ORDERED_SECONDARY,
        is_rp=event_class == EventClass.ROVING_PRIMARY,
        is_rs=event_class == EventClass.ROVING_SECONDARY,
        interval=interval,
        next_op=next_op,
        prev_os=prev_os,
        names=names_t,
        last_op=last_op,
    )


def initial_state(structure: EventStructure) -> tuple[Array, Array, Array]:
    """Sequencing state just after the first event started the trajectory.

    Returns:
        ``(fired, last_primary, done)``: bool[N] with only event 0 set, int32
        scalar 0, and bool scalar (True only for the trivial one-event input,
        whose start is also its end).

    The state ``(zeros(N, bool), -1)`` is also valid and means "not started":
    :func:`monitored_mask` then monitors only event 0.
    """
    n = structure.n_events
    fired = jnp.asarray(np.arange(n) == 0)
    return fired, jnp.asarray(0, jnp.int32), jnp.asarray(n == 1)


def monitored_mask(structure: EventStructure, fired: ArrayLike, last_primary: ArrayLike) -> Array:
    """Events whose criteria are monitored in the current phase.

    Args:
        structure: from :func:`event_structure`.
        fired: bool[N], which events have fired so far.
        last_primary: int scalar, input index of the last ordered primary that
            fired (``-1`` before the start).

    Returns:
        bool[N]. With ``p = last_primary`` and ``q = next_op[p]``: event ``q``;
        each OS in ``(p, q)`` not fired whose previous OS in ``(p, q)`` (if any)
        has fired; each RS in ``(p, q)`` not fired; each RP before ``q`` not
        fired. All False once the last OP fired (``done``); only event 0 when
        ``p == -1``. Fired events are never monitored.
    """
    s = structure
    n = s.n_events
    fired = jnp.asarray(fired, dtype=bool)
    p = jnp.asarray(last_primary)
    idx = jnp.arange(n)
    q = jnp.where(p < 0, 0, jnp.asarray(s.next_op)[jnp.clip(p, 0, n - 1)])
    running = p != s.last_op
    in_interval = (idx > p) & (idx < q)
    prev_os = jnp.asarray(s.prev_os)
    prev_os_fired = jnp.where(prev_os < 0, True, fired[jnp.clip(prev_os, 0, n - 1)])
    monitored = (
        (idx == q)
        | (jnp.asarray(s.is_os) & in_interval & prev_os_fired)
        | (jnp.asarray(s.is_rs) & in_interval)
        | (jnp.asarray(s.is_rp) & (idx < q))
    )
    return monitored & ~fired & running


def select_event(structure: EventStructure, monitored: ArrayLike, at_zero: ArrayLike) -> tuple[Array, Array]:
    """Pick the event that fires among those whose criterion is at/past zero.

    Args:
        structure: from :func:`event_structure`.
        monitored: bool[N], from :func:`monitored_mask`.
        at_zero: bool[N], whether each event's criterion is at or past zero
            (within tolerance) now; entries for unmonitored events are ignored.

    Returns:
        ``(hit, index)``: bool scalar, whether any monitored event is at zero;
        int32 scalar, the event that fires: the ordered primary if it is among
        the candidates, else the candidate with the lowest input index;
        ``-1`` when ``hit`` is False (which :func:`update` treats as a no-op).
    """
    candidates = jnp.asarray(monitored, dtype=bool) & jnp.asarray(at_zero, dtype=bool)
    op_candidates = candidates & jnp.asarray(structure.is_op)
    pick = jnp.where(jnp.any(op_candidates), op_candidates, candidates)
    hit = jnp.any(candidates)
    index = jnp.where(hit, jnp.argmax(pick), -1).astype(jnp.int32)
    return hit, index


def update(
    structure: EventStructure, fired: ArrayLike, last_primary: ArrayLike, index: ArrayLike
) -> tuple[Array, Array, Array]:
    """Record that event ``index`` fired.

    Args:
        structure: from :func:`event_structure`.
        fired: bool[N], events fired so far.
        last_primary: int scalar, input index of the last OP that fired.
        index: int scalar, the event that fires (from :func:`select_event`;
            it should be monitored); ``-1`` (or any index outside ``0..N-1``)
            changes nothing.

    Returns:
        ``(fired', last_primary', done)``: ``fired`` with ``index`` set;
        ``index`` if it is an OP else ``last_primary`` (same dtype as
        ``last_primary``); bool scalar, True once the last OP has fired (the
        trajectory has ended; nothing is monitored any more).
    """
    s = structure
    fired = jnp.asarray(fired, dtype=bool)
    last_primary = jnp.asarray(last_primary)
    hit = jnp.arange(s.n_events) == jnp.asarray(index)
    new_fired = fired | hit
    is_primary = jnp.any(hit & jnp.asarray(s.is_op))
    new_last = jnp.where(is_primary, index, last_primary).astype(last_primary.dtype)
    return new_fired, new_last, new_fired[s.last_op]


def superseded_mask(structure: EventStructure, fired: ArrayLike, last_primary: ArrayLike) -> Array:
    """Events that have not fired and never will (dropped), for logs and reports.

    Args/shapes as :func:`monitored_mask`. Returns bool[N]: the unfired OS and
    RS of intervals already closed (input index below ``last_primary``), and,
    once the last OP fired, every unfired event (e.g. an RP still pending).
    """
    s = structure
    fired = jnp.asarray(fired, dtype=bool)
    p = jnp.asarray(last_primary)
    idx = jnp.arange(s.n_events)
    secondary = jnp.asarray(s.is_os) | jnp.asarray(s.is_rs)
    return ~fired & ((secondary & (idx < p)) | (p == s.last_op))
