"""Tests of the event sequencing kernel against the seed's event-sequence lists.

Henderson, "The functional design of a generalized vehicle flight simulation
program", section "Event Sequences"; DESIGN.md section 4.2.

The kernel is driven by a small discrete-event simulation: event i's criterion
crosses zero at time t_i (inf: never). Once monitored at time t_now, it fires at
max(t_i, t_now) (a criterion already past zero fires at once). The earliest
firing time wins; ties are settled by `select_event`. Enumerating all weak
orderings of the crossing times (ties and "never" included) must give exactly
the sequences the seed lists, and no other.
"""

import itertools
import math
import random

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax.executive.sequencing import (
    EventClass,
    event_structure,
    initial_state,
    monitored_mask,
    select_event,
    superseded_mask,
    update,
)

INF = math.inf
OP, OS, RP, RS = "OP", "OS", "RP", "RS"

# Jitted: compiled once per number of events N (eager dispatch would recompile each primitive per shape).
_mask = jax.jit(monitored_mask)
_select = jax.jit(select_event)
_update = jax.jit(update)
_superseded = jax.jit(superseded_mask)


def simulate(structure, times, *, check=None):
    """Run one trajectory; return ((event index, fire time), ...), or None if it never ends.

    `times[i]` is event i's crossing time; event 0 starts the trajectory at t = 0.
    `check(fired, last_primary, monitored)` is called at every step when given.
    """
    n = structure.n_events
    fired, last_primary, done = initial_state(structure)
    log = [(0, 0.0)]
    t_now = 0.0
    while not bool(done):
        monitored = np.asarray(_mask(structure, fired, last_primary))
        fired_np = np.asarray(fired)
        assert not (monitored & fired_np).any(), "a fired event is monitored again"
        if check is not None:
            check(fired_np, int(last_primary), monitored)
        fire_at = np.where(monitored, np.maximum(np.asarray(times, float), t_now), INF)
        t_next = fire_at.min()
        if t_next == INF:
            return None  # the final ordered primary never fires: not a complete trajectory
        at_zero = fire_at == t_next
        hit, index = _select(structure, monitored, at_zero)
        assert bool(hit)
        index = int(index)
        assert monitored[index] and at_zero[index]
        fired, last_primary, done = _update(structure, fired, last_primary, index)
        t_now = float(t_next)
        log.append((index, t_now))
    assert len({i for i, _ in log}) == len(log), "an event fired twice"
    assert log[-1][0] == n - 1
    assert not np.asarray(_mask(structure, fired, last_primary)).any()
    return tuple(log)


def _batch_step(structure, fired, last_primary, done, t_now, times):
    """One event of the simulation for a batch of B trajectories (vmapped kernel)."""
    monitored = jax.vmap(monitored_mask, in_axes=(None, 0, 0))(structure, fired, last_primary)
    fire_at = jnp.where(monitored, jnp.maximum(times, t_now[:, None]), jnp.inf)
    t_next = jnp.min(fire_at, axis=1)
    hit, index = jax.vmap(select_event, in_axes=(None, 0, 0))(structure, monitored, fire_at == t_next[:, None])
    hit = hit & jnp.isfinite(t_next) & ~done
    index = jnp.where(hit, index, -1)
    fired2, last2, done2 = jax.vmap(update, in_axes=(None, 0, 0, 0))(structure, fired, last_primary, index)
    clash = jnp.any(monitored & fired, axis=1)
    return fired2, last2, done2, jnp.where(hit, t_next, t_now), index, clash


_batch_step_jit = jax.jit(_batch_step)


def simulate_batch(structure, times):
    """`simulate` for a batch: times float[B, N] -> list of B logs (None: never ends).

    The same discrete-event simulation, stepped in Python one event at a time,
    with the kernel vmapped over the B trajectories.
    """
    times = np.asarray(times, float)
    b, n = times.shape
    f0, l0, d0 = initial_state(structure)
    fired = np.broadcast_to(np.asarray(f0), (b, n))
    last = np.broadcast_to(np.asarray(l0), (b,))
    done = np.broadcast_to(np.asarray(d0), (b,))
    t_now = np.zeros((b,))
    indices, stamps = [], []
    for _ in range(n - 1):
        fired, last, done, t_now, index, clash = _batch_step_jit(structure, fired, last, done, t_now, times)
        assert not np.asarray(clash).any(), "a fired event is monitored again"
        indices.append(np.asarray(index))
        stamps.append(np.asarray(t_now))
    indices, stamps, done = np.stack(indices, 1), np.stack(stamps, 1), np.asarray(done)
    logs = []
    for k in range(b):
        if not done[k]:
            logs.append(None)
            continue
        log = ((0, 0.0),) + tuple((int(i), float(t)) for i, t in zip(indices[k], stamps[k]) if i >= 0)
        assert len({i for i, _ in log}) == len(log), "an event fired twice"
        assert log[-1][0] == n - 1
        logs.append(log)
    return logs


def crossing_time_orderings(n):
    """Every weak ordering of the crossing times of events 1..n-1, 'never' included."""
    k = n - 1
    values = list(range(k)) + [INF]  # k levels are enough for every weak ordering
    combos = np.array(list(itertools.product(values, repeat=k)), float).reshape(-1, k)
    return np.concatenate([np.zeros((len(combos), 1)), combos], axis=1)


def all_sequences(classes, names):
    """Set of name sequences over all orderings of the crossing times."""
    structure = event_structure(classes)  # unnamed: jitted code is shared by all inputs of length N
    logs = simulate_batch(structure, crossing_time_orderings(len(classes)))
    return {tuple(names[i] for i, _ in log) for log in logs if log is not None}


def seqs(*lines):
    return {tuple(line.split()) for line in lines}


# ---------------------------------------------------------------- the seed's lists

SEQUENCE_1 = seqs("P1 S1 S2 P2", "P1 S1 P2", "P1 P2")

ROVING_PRIMARY_9 = seqs(
    "P1 P1' S1 S2 P2",  # 1
    "P1 S1 P1' S2 P2",  # 2
    "P1 S1 S2 P1' P2",  # 3
    "P1 S1 S2 P2 P1'",  # 4
    "P1 P1' S1 P2",  # 5
    "P1 S1 P1' P2",  # 6
    "P1 S1 P2 P1'",  # 7
    "P1 P1' P2",  # 8
    "P1 P2 P1'",  # 9
)

ROVING_SECONDARY_9 = seqs(
    "P1 S1' S1 S2 P2",  # 1
    "P1 S1' S1 P2",  # 2
    "P1 S1' P2",  # 3
    "P1 S1 S1' S2 P2",  # 4
    "P1 S1 S2 S1' P2",  # 5
    "P1 S1 S1' P2",  # 6
    "P1 S1 S2 P2",  # 7
    "P1 S1 P2",  # 8
    "P1 P2",  # 9
)


def test_sequence_1_ordered_secondaries():
    got = all_sequences([OP, OS, OS, OP], ["P1", "S1", "S2", "P2"])
    assert got == SEQUENCE_1


def test_roving_primary_when_p2_is_not_last():
    got = all_sequences([OP, RP, OS, OS, OP, OP], ["P1", "P1'", "S1", "S2", "P2", "P3"])
    # The seed's 9 sequences for P1..P2 (P1' after P2 still fires, before P3) ...
    expected = {s + ("P3",) for s in ROVING_PRIMARY_9}
    # ... and P1' may also never occur, when P3 comes first.
    expected |= {s + ("P3",) for s in SEQUENCE_1}
    assert got == expected


def test_roving_primary_when_p2_is_last():
    got = all_sequences([OP, RP, OS, OS, OP], ["P1", "P1'", "S1", "S2", "P2"])
    # Sequences 4, 7 and 9 lose P1': the final ordered primary supersedes it.
    lose = {"P1 S1 S2 P2 P1'", "P1 S1 P2 P1'", "P1 P2 P1'"}
    expected = {s for s in ROVING_PRIMARY_9 if " ".join(s) not in lose}
    expected |= {tuple(x for x in s if x != "P1'") for s in ROVING_PRIMARY_9 if " ".join(s) in lose}
    assert len(expected) == 9
    assert got == expected


def test_roving_secondary():
    got = all_sequences([OP, RS, OS, OS, OP], ["P1", "S1'", "S1", "S2", "P2"])
    assert got == ROVING_SECONDARY_9


def test_roving_primary_stays_monitored_over_intervals():
    classes, names = [OP, RP, OP, OS, OP, OP], ["P1", "P1'", "P2", "S", "P3", "P4"]
    got = all_sequences(classes, names)
    assert all(seq[-1] == "P4" and [x for x in seq if x in ("P1", "P2", "P3", "P4")] == ["P1", "P2", "P3", "P4"]
               for seq in got)
    assert all(seq.index("P2") < seq.index("S") < seq.index("P3") for seq in got if "S" in seq)
    with_rp = {seq for seq in got if "P1'" in seq}
    # P1' can follow P1, P2, S or P3 (any interval up to the final OP), and can be lost.
    assert {seq[seq.index("P1'") - 1] for seq in with_rp} == {"P1", "P2", "S", "P3"}
    assert got - with_rp == seqs("P1 P2 S P3 P4", "P1 P2 P3 P4")
    assert with_rp == seqs(
        "P1 P1' P2 S P3 P4", "P1 P1' P2 P3 P4",  # interval 0
        "P1 P2 P1' S P3 P4", "P1 P2 S P1' P3 P4", "P1 P2 P1' P3 P4",  # interval 1
        "P1 P2 S P3 P1' P4", "P1 P2 P3 P1' P4",  # interval 2
    )
    # P1' at 3.5, after S (3) and P3 (3.2), before P4 (4): it fires in the last interval.
    s = event_structure(classes)
    log = simulate(s, (0, 3.5, 1, 3, 3.2, 4))
    assert [names[i] for i, _ in log] == ["P1", "P2", "S", "P3", "P1'", "P4"]


def test_batch_simulation_matches_single_simulation():
    s = event_structure([OP, RS, RP, OS, OS, OP])
    times = crossing_time_orderings(6)
    sample = times[np.random.default_rng(2).choice(len(times), 150, replace=False)]
    assert simulate_batch(s, sample) == [simulate(s, t) for t in sample]


# ---------------------------------------------------------------- monitored sets


def test_figure_1_monitored_sets():
    names = ["P1", "S1'", "P1'", "S1", "S2", "P2", "P3"]
    s = event_structure([OP, RS, RP, OS, OS, OP, OP])

    def on(mask):
        return {names[i] for i in np.flatnonzero(np.asarray(mask))}

    fired, lp, done = initial_state(s)
    assert not bool(done)
    # "All the criteria associated with events S1', P1', S1, and P2 are monitored as soon as P1 occurs."
    assert on(_mask(s, fired, lp)) == {"S1'", "P1'", "S1", "P2"}
    fired, lp, _ = _update(s, fired, lp, 3)  # S1 fires -> S2 monitored
    assert on(_mask(s, fired, lp)) == {"S1'", "P1'", "S2", "P2"}
    fired, lp, done = _update(s, fired, lp, 5)  # P2: S1', S2 dropped, P1' still monitored
    assert int(lp) == 5 and not bool(done)
    assert on(_mask(s, fired, lp)) == {"P1'", "P3"}
    assert on(_superseded(s, fired, lp)) == {"S1'", "S2"}
    fired, lp, done = _update(s, fired, lp, 6)  # the last event ends the trajectory
    assert bool(done)
    assert on(_mask(s, fired, lp)) == set()
    assert on(_superseded(s, fired, lp)) == {"S1'", "S2", "P1'"}


def test_not_started_state_monitors_only_first_event():
    s = event_structure([OP, OS, OP])
    m = _mask(s, np.zeros(3, bool), -1)
    assert np.asarray(m).tolist() == [True, False, False]
    fired, lp, done = _update(s, np.zeros(3, bool), np.int32(-1), 0)
    assert np.asarray(fired).tolist() == [True, False, False] and int(lp) == 0 and not bool(done)


def test_trivial_trajectory():
    s = event_structure(["OP"])
    fired, lp, done = initial_state(s)
    assert bool(done)
    assert not np.asarray(_mask(s, fired, lp)).any()
    assert simulate(s, (0.0,)) == ((0, 0.0),)


def _reference_monitored(classes, fired, p):
    """The rules of DESIGN 4.2, written directly in Python, for comparison."""
    n = len(classes)
    if p < 0:
        return [i == 0 and not fired[0] for i in range(n)]
    if p == n - 1:
        return [False] * n
    q = next(i for i in range(p + 1, n) if classes[i] == OP)
    out = [False] * n
    out[q] = not fired[q]
    first_os = next((i for i in range(p + 1, q) if classes[i] == OS and not fired[i]), None)
    for i in range(n):
        if fired[i]:
            continue
        if classes[i] == RS and p < i < q:
            out[i] = True
        if classes[i] == RP and i < q:
            out[i] = True
        if i == first_os:
            out[i] = True
    return out


def test_monitored_mask_matches_reference_on_random_inputs():
    rng = random.Random(0)
    for _ in range(40):
        n = rng.randint(3, 7)
        classes = [OP] + [rng.choice([OP, OS, RP, RS]) for _ in range(n - 2)] + [OP]
        s = event_structure(classes)

        def check(fired, p, monitored):
            assert monitored.tolist() == _reference_monitored(classes, fired.tolist(), p), (classes, fired, p)

        for _ in range(5):
            levels = [0.0, 1.0, 2.0, 3.0, rng.random() * 4, INF]
            times = [0.0] + [rng.choice(levels[:-1] if c == OP else levels) for c in classes[1:]]
            log = simulate(s, times, check=check)
            fired_ops = [i for i, _ in log if classes[i] == OP]
            assert fired_ops == [i for i, c in enumerate(classes) if c == OP]  # all OPs, in order
            # ordered secondaries of one interval fire in input order
            os_fired = [i for i, _ in log if classes[i] == OS]
            ivl = np.cumsum([c == OP for c in classes])
            for a, b in zip(os_fired, os_fired[1:]):
                if ivl[a] == ivl[b]:
                    assert a < b


# ---------------------------------------------------------------- ties, zero-length phases


def test_simultaneous_ordered_primary_wins():
    names = ["P1", "S1", "P2"]
    s = event_structure([OP, OS, OP])
    # S1 and P2 cross together: P2 fires, S1 is superseded.
    assert [names[i] for i, _ in simulate(s, (0, 1, 1))] == ["P1", "P2"]
    # A roving primary tied with a non-final OP fires right after it, at the same instant.
    s = event_structure([OP, RP, OP, OP])  # P1, P1', P2, P3
    assert simulate(s, (0, 1, 1, 2)) == ((0, 0.0), (2, 1.0), (1, 1.0), (3, 2.0))
    # ... and is lost when tied with the final OP.
    s = event_structure([OP, RP, OP])
    assert simulate(s, (0, 1, 1)) == ((0, 0.0), (2, 1.0))


def test_simultaneous_secondaries_fire_in_input_order():
    s = event_structure([OP, RS, OS, OP])
    assert simulate(s, (0, 1, 1, 2)) == ((0, 0.0), (1, 1.0), (2, 1.0), (3, 2.0))
    s = event_structure([OP, OS, RS, OP])
    assert simulate(s, (0, 1, 1, 2)) == ((0, 0.0), (1, 1.0), (2, 1.0), (3, 2.0))
    s = event_structure([OP, RP, RS, OS, OP])
    assert simulate(s, (0, 1, 1, 1, 2)) == ((0, 0.0), (1, 1.0), (2, 1.0), (3, 1.0), (4, 2.0))


def test_select_event_rule():
    s = event_structure([OP, RS, OS, RP, OP, OP])
    mon = jnp.array([False, True, True, True, True, False])
    assert [int(x) for x in _select(s, mon, jnp.array([0, 1, 1, 1, 1, 0], bool))] == [1, 4]
    assert [int(x) for x in _select(s, mon, jnp.array([0, 0, 1, 1, 0, 0], bool))] == [1, 2]
    # an unmonitored event at zero is ignored
    assert [int(x) for x in _select(s, mon, jnp.array([1, 0, 0, 0, 0, 1], bool))] == [0, -1]
    fired, lp, _ = initial_state(s)
    f2, lp2, done = _update(s, fired, lp, -1)  # no event: no change
    assert np.array_equal(f2, fired) and int(lp2) == int(lp) and not bool(done)


def test_zero_length_phase():
    s = event_structure([OP, OS, OS, OP])  # P1, S1, S2, P2
    # S2 crossed (t=0.5) before S1 fired (t=1): it fires at once when monitored, at t=1.
    assert simulate(s, (0, 1, 0.5, 2)) == ((0, 0.0), (1, 1.0), (2, 1.0), (3, 2.0))
    # S1 already past zero at the start: it fires at t=0 with P1.
    assert simulate(s, (0, -1, INF, 2)) == ((0, 0.0), (1, 0.0), (3, 2.0))
    # Everything at zero at once: P2 (ordered primary) wins and supersedes S1, S2; all at t=0.
    assert simulate(s, (0, 0, 0, 0)) == ((0, 0.0), (3, 0.0))
    s = event_structure([OP, OP, OP])
    assert simulate(s, (0, -5, -1)) == ((0, 0.0), (1, 0.0), (2, 0.0))


def test_each_event_fires_at_most_once():
    s = event_structure([OP, RP, OS, RS, OP, OP])
    fired, lp, _ = initial_state(s)
    for index in (1, 2, 3):
        fired, lp, _ = _update(s, fired, lp, index)
        assert not bool(_mask(s, fired, lp)[index])
    again, lp_again, _ = _update(s, fired, lp, 1)  # idempotent
    assert np.array_equal(again, fired) and int(lp_again) == int(lp)
    fired, lp, _ = _update(s, fired, lp, 4)
    assert not np.asarray(_mask(s, fired, lp))[:5].any()


# ---------------------------------------------------------------- validation


def test_class_parsing():
    s = event_structure([EventClass.ORDERED_PRIMARY, "os", "Roving Primary", 3, "ordered-primary"])
    assert s.event_class.tolist() == [0, 1, 2, 3, 0]
    assert s.next_op.tolist() == [4, 4, 4, 4, 5]
    assert s.interval.tolist() == [0, 0, 0, 0, 1]
    assert s.op_index == (0, 4) and s.last_op == 4 and s.n_events == 5
    assert s.names == tuple(f"event{i}" for i in range(5))
    assert event_structure(["op", "op"], names=["launch", "impact"]).names == ("launch", "impact")


@pytest.mark.parametrize(
    "classes, names, match",
    [
        ([], None, "empty"),
        ([OS, OP], None, r"event 0 is ordered_secondary"),
        ([RP, OP], ["launch", "end"], r"event 0 \('launch'\).*must be an ordered primary"),
        ([OP, OS, OP, RS], None, r"event 3 \(roving_secondary\) comes after the last ordered primary, event 2"),
        ([OP, OP, RP, OS], ["a", "b", "c", "d"], r"event 2 \('c'\).*after the last ordered primary, event 1 \('b'\)"),
        ([OP, "XS", OP], None, r"event 1: unknown event class 'XS'"),
        ([OP, "OS", OP], ["a", "b", "c"], None),
        ([OP, True, OP], None, "unknown event class True"),
        ([OP, 7, OP], ["a", "b", "c"], r"event 1 \('b'\): unknown event class 7"),
        ([OP, OP], ["a"], "1 event names given for 2 events"),
    ],
)
def test_validation_errors(classes, names, match):
    if match is None:
        event_structure(classes, names=names)
        return
    with pytest.raises(ValueError, match=match):
        event_structure(classes, names=names)


# ---------------------------------------------------------------- jit / vmap


def test_jit_and_vmap_match_a_loop():
    classes = [OP, RS, OS, OP, RP, OS, OP]
    s = event_structure(classes)
    n = len(classes)
    rng = np.random.default_rng(1)
    b = 24
    fired = rng.random((b, n)) < 0.4
    last = rng.choice(np.array([-1, 0, 3, 6], np.int32), size=b)
    at_zero = rng.random((b, n)) < 0.3
    index = rng.integers(-1, n, size=b).astype(np.int32)

    mask_v = jax.jit(jax.vmap(monitored_mask, in_axes=(None, 0, 0)))(s, fired, last)
    sel_v = jax.jit(jax.vmap(lambda m, z: select_event(s, m, z)))(mask_v, at_zero)
    upd_v = jax.jit(jax.vmap(update, in_axes=(None, 0, 0, 0)))(s, fired, last, index)
    for k in range(b):  # one state at a time (jitted, no vmap)
        mask_k = _mask(s, fired[k], last[k])
        assert np.array_equal(mask_v[k], mask_k)
        hit_k, idx_k = _select(s, mask_k, at_zero[k])
        assert bool(sel_v[0][k]) == bool(hit_k) and int(sel_v[1][k]) == int(idx_k)
        f_k, l_k, d_k = _update(s, fired[k], last[k], index[k])
        assert np.array_equal(upd_v[0][k], f_k)
        assert int(upd_v[1][k]) == int(l_k) and bool(upd_v[2][k]) == bool(d_k)
    # eager (no jit) gives the same
    assert np.array_equal(monitored_mask(s, fired[0], last[0]), mask_v[0])

    # The whole sequencer as a jitted lax.scan step, vmapped over crossing-time samples.
    def run(times):
        def step(carry, _):
            fired, lp, done, t_now = carry
            mon = monitored_mask(s, fired, lp)
            fire_at = jnp.where(mon, jnp.maximum(times, t_now), jnp.inf)
            t_next = jnp.min(fire_at)
            hit, idx = select_event(s, mon, fire_at == t_next)
            fired, lp, done = update(s, fired, lp, jnp.where(done, -1, idx))
            return (fired, lp, done, jnp.where(hit, t_next, t_now)), jnp.where(hit, idx, -1)

        f0, l0, d0 = initial_state(s)
        _, order = jax.lax.scan(step, (f0, l0, d0, jnp.zeros((), times.dtype)), None, length=n)
        return order

    samples = rng.choice(np.array([0.0, 1.0, 2.0, 3.0, np.inf]), size=(32, n))
    samples[:, 0] = 0.0
    samples[:, s.is_op] = np.minimum(samples[:, s.is_op], 4.0)  # every OP eventually fires
    orders = np.asarray(jax.jit(jax.vmap(run))(jnp.asarray(samples)))
    for k in range(32):
        log = simulate(s, samples[k])
        assert [i for i, _ in log[1:]] == [i for i in orders[k] if i >= 0]
