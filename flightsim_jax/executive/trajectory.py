"""The trajectory executive: phases chained by event-terminated solves (DESIGN 4).

One compiled program per mission structure: a ``lax.scan`` over N event slots, each slot one trajectory phase
and the event that ends it, in the seed's order (slot 0 is the first event, which starts the trajectory: its
phase has zero length):

1. **phase solve** (:func:`_phase_solve`): one ``diffeqsolve`` of the table-driven vector field, ended by
   the single real-valued criterion ``min`` over the monitored events' normalised criteria, root-found by
   bisection (:data:`~flightsim_jax.executive.phase.EVENT_ROOT_FINDER`), so event times are exact and
   differentiable;
2. **event selection** (:func:`_select_event`): which event fired at the end of the phase, by the seed's
   sequencing rules (:mod:`flightsim_jax.executive.sequencing`), or why none did (the trajectory's status);
3. **t⁰ update** (:func:`_apply_event`): state jumps and the event's inputs
   (``params = where(mask[k], table[k], params)``);
4. **logging**: t⁻ (the state ending the phase) and t⁺ (the state starting the next) with their summaries.

Steps 2-4 share one evaluation of the vector field (:func:`_event_instants`). Compile time is set by how many
copies of the vector field the program holds (XLA inlines every call): one in the Runge-Kutta stages, three
pruned ones in the event criterion (initial value, step end, root finding), one at the events, one for the
output grid (``benchmarks/profile_compile.py`` measures them).

Different samples of a ``vmap`` batch may take different event paths without recompiling.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._config import require_float64
from .._export_cache import traced_once
from .._math.quaternion import quat_from_dcm, safe_norm, safe_unit
from ..dynamics import vector_field
from ..dynamics.state import State
from ..dynamics.vector_field import flatten_outputs
from . import sequencing as seq
from .quantities import quantity_value
from .phase import EVENT_ROOT_FINDER
from .program import SOLVERS, Program

UNMONITORED = 1.0e6  # criterion value standing in for events that are not monitored
IMPACT_SCALE = 1.0e3  # [m], normalises the built-in minimum-altitude criterion
INITIAL_STEP = 1.0e-2  # first step of every adaptive phase [s]; the PID controller grows it (saves diffrax's
# initial-step probe: two vector-field evaluations, and their compile time)
EVENT_TOLERANCE = 1.0e-8  # a normalised criterion within this of zero is "at zero"

STATUS = {0: "completed", 1: "no criterion fired before t_max", 2: "phase step budget exceeded",
          3: "solver failure", 4: "impact (below solver.min_altitude)", 5: "event root finding did not converge"}
"""Per-trajectory status codes of :class:`MissionResult`."""

evaluate = jax.jit(vector_field.evaluate)
"""The vector field as one jitted function: traced once per argument structure and called from every place
the executive needs it (phase RHS, criteria, root finding, outputs), which roughly halves tracing time."""

SUMMARY = ("altitude", "inertial_speed", "earth_relative_speed", "mass", "flight_path_angle",
           "inertial_flight_path_angle", "dynamic_pressure", "air.mach", "latitude", "longitude",
           "semi_major_axis", "eccentricity", "inclination", "apoapsis_radius", "periapsis_radius",
           "argument_of_latitude", "apoapsis_altitude", "periapsis_altitude")
"""Quantities logged at every event's t⁻ and t⁺ (:mod:`flightsim_jax.executive.quantities`). Apsis altitudes
are apsis radii less the Earth model's ``reference_radius()`` (the equatorial radius for WGS-84)."""


class EventLog(eqx.Module):
    """One row per event slot (slot 0 = the first event). Rows of events that did not happen have
    ``index = -1``."""

    index: jnp.ndarray  # (N,) input index of the event fired in this slot, or -1
    time: jnp.ndarray  # (N,) [s]
    minus: State  # t⁻ states, leaves (N, ...)
    plus: State  # t⁺ states
    summary_minus: dict  # name -> (N,) at t⁻ (SUMMARY)
    summary_plus: dict
    steps: jnp.ndarray  # (N,) solver steps of the phase that ended in this slot
    solver_result: jnp.ndarray  # (N,) diffrax result code of that phase (0: successful or event)
    models_minus: object = None  # Models, leaves (N, ...): in force at t⁻ (the phase's), when logged (_run)
    models_plus: object = None  # Models in force at t⁺

    def slot_of(self, k: int):
        """``(slot, fired)``: the slot event ``k`` (input index) fired in, and whether it fired (slot 0 if not).
        Events fire in different slots from sample to sample (roving and superseded events), so a study reads
        an event's values through this, never by input index. Batched logs: over the last axis."""
        hit = self.index == k
        return jnp.argmax(hit, axis=-1), jnp.any(hit, axis=-1)

    def last_slot(self):
        """The last slot that holds a fired event (slots fill in order)."""
        return jnp.maximum(jnp.sum(self.index >= 0, axis=-1) - 1, 0)

    def end_of_flight(self):
        """The slot of the end of flight, one definition for every study (the Monte Carlo's and LinCov's
        ``final.*``, targeting's ``event = "end"``): its t⁺ state and summary are those of the last event that
        fired. For a completed flight that is the state the flight ends in, ``MissionResult.y_final`` at
        ``t_final`` (the executive carries the last event's t⁺ out of its loop), and it equals that event's t⁻
        wherever the event makes no state jump (the seed's last event has no t⁰). For a failed flight (status ≠ 0)
        it is the last event reached, not where the integration stopped (``t_final``). Batched logs: over the last
        axis."""
        return self.last_slot()

    def at(self, event: int, side: str):
        """``(state, summary, fired)`` of one flight's log at event ``event`` (input index), ``side`` ``"minus"``
        (t⁻) or ``"plus"`` (t⁺): the State and the :data:`SUMMARY` values of the slot it fired in, and whether it
        fired (the values are those of slot 0 if not). ``event = -1``: the end of flight (:meth:`end_of_flight`),
        whose side is t⁺ whatever ``side`` says. Traceable; ``vmap`` it over a batch of logs."""
        if side not in ("minus", "plus"):
            raise ValueError(f"side: expected 'minus' or 'plus', got {side!r}")
        slot, fired = self.slot(event)
        side = "plus" if event < 0 else side
        states, summary = (self.minus, self.summary_minus) if side == "minus" else (self.plus, self.summary_plus)
        return jax.tree.map(lambda a: a[slot], states), {q: v[slot] for q, v in summary.items()}, fired

    def slot(self, event: int):
        """``(slot, fired)`` of event ``event`` (input index) as :meth:`at` reads them: ``event = -1`` is the end of
        flight."""
        if event < 0:
            return self.end_of_flight(), jnp.asarray(True)
        return self.slot_of(event)


class MissionResult(eqx.Module):
    """Everything a mission run returns."""

    status: jnp.ndarray  # see STATUS
    t_final: jnp.ndarray  # [s]
    y_final: State
    fired: jnp.ndarray  # (N,) bool
    event_time: jnp.ndarray  # (N,) [s], nan for events that did not fire
    log: EventLog
    grid: jnp.ndarray  # (n,) [s]
    history: dict  # name -> (n, ...); nan past the end


class StepRecord(eqx.Module):
    """The step sequence of a flight, to fly again (:func:`record_steps`, ``run_mission(..., steps=)``).

    Derivatives of an adaptive solve are those of the step sequence it happened to take, and that sequence
    moves with the last bits of the arithmetic: forward mode, reverse mode and a batched run are different
    compiled programs, their accept/reject decisions differ now and then, and so do their derivatives (by
    1e-6 relative on the bundled mission). Flown again on one recorded sequence, every mode differentiates
    the same discrete flight, and finite differences of it are smooth."""

    sizes: jnp.ndarray  # (N, max_steps) [s]: the accepted step sizes of each event slot's phase


# --- criteria ---------------------------------------------------------------------------------------


def _summary(t, y, out, flat, models):
    return {n: jnp.asarray(quantity_value(n, t, y, out, flat, models), dtype=float) for n in SUMMARY}


def summary_value(name: str, t, y: State, models):
    """One logged quantity (:data:`SUMMARY`) at ``(t, y)`` under ``models``, as the event log computes it: from the
    state and the models in force (``EventLog.models_minus/plus``), e.g. to differentiate it outside the flight."""
    _, out = evaluate(t, y, models)
    return jnp.asarray(quantity_value(name, t, y, out, flatten_outputs(out), models), dtype=float)


def _criterion_values(program: Program, t, y, out, flat, models):
    """Raw quantity value of every criterion, shape (C,)."""
    names = program.layout.criterion_quantity
    values = {n: jnp.asarray(quantity_value(n, t, y, out, flat, models), dtype=float) for n in dict.fromkeys(names)}
    return jnp.stack([values[n] for n in names])


def _event_g(program: Program, values, ref_values, ref_set):
    """Normalised time-to-go of every event (min over its criteria), shape (N,), from the raw criterion
    values and their reference-event values."""
    lay = program.layout
    values = values - ref_values
    rising = jnp.array([d == "rising" for d in lay.criterion_direction])
    g = jnp.where(rising, program.criterion_target - values, values - program.criterion_target)
    g = g / program.criterion_scale
    g = jnp.where(ref_set, g, UNMONITORED)  # "since E" cannot fire before E
    n = len(lay.event_names)
    owner = jnp.asarray(lay.criterion_event)[:, None] == jnp.arange(n)[None, :]
    return jnp.min(jnp.where(owner, g[:, None], UNMONITORED), axis=0)


def _impact_g(program: Program, out):
    """Normalised height above ``solver.min_altitude`` (the built-in impact criterion)."""
    if program.layout.min_altitude is None:
        return jnp.asarray(UNMONITORED)
    return (out.altitude - program.layout.min_altitude) / IMPACT_SCALE


def _instant(program: Program, t, y, models):
    """One evaluation of the vector field at an event: outputs, raw criterion values, summary."""
    _, out = evaluate(t, y, models)
    flat = flatten_outputs(out)
    return out, _criterion_values(program, t, y, out, flat, models), _summary(t, y, out, flat, models)


# --- 1. the phase solve -----------------------------------------------------------------------------


def _phase_vector_field(t, y, args):
    models = args[0]
    return evaluate(t, y, models)[0]


def _phase_event(program: Program):
    """The phase's single terminating criterion: min over monitored events and the impact check."""

    def cond_fn(t, y, args, **kwargs):
        models, monitored, ref_values, ref_set = args
        _, out = evaluate(t, y, models)
        values = _criterion_values(program, t, y, out, flatten_outputs(out), models)
        g = _event_g(program, values, ref_values, ref_set)
        return jnp.minimum(jnp.min(jnp.where(monitored, g, UNMONITORED)), _impact_g(program, out))

    return diffrax.Event(cond_fn, root_finder=EVENT_ROOT_FINDER, direction=False)


def _phase_solve(program: Program, adjoint, t, y, models, monitored, ref_values, ref_set, skip, steps):
    """Integrate from ``t`` until the first monitored criterion (or impact) crosses zero, or ``t_max``; a
    skipped phase (trajectory done, or an event already at zero) has zero length. Saves the end state and,
    when outputs are requested, the states on the output grid. A mission with sampled-data models (a static
    property of its layout) integrates the phase interval by interval instead (:mod:`.sampled`).

    ``steps``: ``None`` (the deck's step control), ``"record"`` (the same, also saving every accepted step's
    end time) or a ``(max_steps,)`` array of step sizes to replay (:class:`StepRecord`)."""
    if program.layout.sampled_slots:
        if steps is not None:
            raise NotImplementedError("a recorded step sequence (record_steps, run_mission(steps=)) is not available "
                                      "for missions with sampled-data models yet")
        from .sampled import sampled_phase_solve

        return sampled_phase_solve(program, adjoint, t, y, models, monitored, ref_values, ref_set, skip)
    lay = program.layout
    t_end = jnp.where(skip, t, program.t_max)
    subs = [diffrax.SubSaveAt(t1=True)]
    if _saves_history(program):
        subs.append(diffrax.SubSaveAt(ts=jnp.clip(program.grid, t, t_end)))
    if isinstance(steps, str):
        subs.append(diffrax.SubSaveAt(steps=True, fn=lambda t_, y_, args_: jnp.zeros(())))
    if steps is not None and not isinstance(steps, str):
        controller, dt0 = _ReplaySteps(jax.lax.stop_gradient(steps)), None
    elif lay.fixed_step is not None:
        controller, dt0 = diffrax.ConstantStepSize(), lay.fixed_step
    else:
        controller, dt0 = diffrax.PIDController(rtol=lay.rtol, atol=lay.atol), INITIAL_STEP
    return diffrax.diffeqsolve(
        diffrax.ODETerm(_phase_vector_field), SOLVERS[lay.solver](), t, t_end, dt0, y,
        args=(models, monitored, ref_values, ref_set), saveat=diffrax.SaveAt(subs=subs),
        stepsize_controller=controller, event=_phase_event(program), max_steps=lay.max_steps, adjoint=adjoint,
        throw=False,
    )


class _ReplaySteps(diffrax.AbstractStepSizeController):
    """Steps of given sizes [s] from wherever the phase starts: ``t_(i+1) = t_i + dts[i]``, every step
    accepted (the last size repeats past the end of ``dts``). Like diffrax's PID controller, whose step-size
    factor is ``stop_gradient``-ed, the step times move with the phase's start time and nothing else."""

    dts: jnp.ndarray  # (max_steps,) [s]

    def wrap(self, direction):
        return self

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        return t0 + self.dts[0], jnp.asarray(1)

    def adapt_step_size(self, t0, t1, y0, y1_candidate, args, y_error, error_order, controller_state):
        dt = self.dts[jnp.minimum(controller_state, self.dts.shape[0] - 1)]
        return True, t1, t1 + dt, False, controller_state + 1, diffrax.RESULTS.successful


def _step_sizes(sol, t, max_steps):
    """The accepted step sizes [s] of a recorded phase solve (``steps="record"``), for :class:`_ReplaySteps`.

    The last accepted step ended where the event was found, somewhere inside the step the controller chose;
    that step's full size is not saved, so the replay's last step is 1.5 times the part flown (or the step
    before it, if larger): the event then lies inside the step, not on its end, and stays there for nearby
    inputs, which keeps the replayed flight a smooth function of them."""
    ends = sol.ts[-1]  # (max_steps,), inf past the last step
    n = sol.stats["num_accepted_steps"]
    sizes = jnp.diff(jnp.concatenate([jnp.reshape(t, (1,)), ends]))
    i = jnp.arange(max_steps)
    flown = sizes[jnp.clip(n - 1, 0, max_steps - 1)]
    before = jnp.where(n >= 2, sizes[jnp.clip(n - 2, 0, max_steps - 1)], 0.0)
    last = jnp.where(n >= 1, jnp.maximum(1.5 * flown, before), 1.0)
    return jnp.where(i < n - 1, sizes, last)


def _saves_history(program: Program):
    return bool(program.grid.shape[0]) and bool(program.layout.output_names)


def _record_history(program: Program, history, sol, k, t, t_e, done):
    """Keep the grid states that lie in this phase, and remember the slot whose models were in force."""
    if not _saves_history(program):
        return history
    grid = program.grid
    in_phase = (~done) & (grid >= t) & (grid <= t_e)
    states, owner = history

    def keep(new, old):
        return jnp.where(in_phase.reshape(in_phase.shape + (1,) * (old.ndim - 1)), new, old)

    return jax.tree.map(keep, sol.ys[1], states), jnp.where(in_phase, k, owner)


# --- 2. event selection -----------------------------------------------------------------------------


def _select_event(program: Program, sol, monitored, trivial, done, g_e, g_impact):
    """Which event fired at the end of the phase: ``(hit, index, failure status)``.

    The phase ended on its criterion (the root finder converged, or the phase was trivial); the monitored
    event(s) at the minimum fire, by the sequencing rules. Otherwise the status says why nothing fired: impact,
    the step budget, ``t_max`` reached, a root finder that did not converge, or another solver failure.
    """
    result = sol.result
    ended = trivial | (result == diffrax.RESULTS.event_occurred)
    g_min = jnp.minimum(jnp.min(jnp.where(monitored, g_e, UNMONITORED)), g_impact)
    at_zero = ended & (g_e <= jnp.maximum(g_min, 0.0) + EVENT_TOLERANCE)
    impact = (~done) & ended & (g_impact <= jnp.maximum(g_min, 0.0) + EVENT_TOLERANCE)
    hit, index = seq.select_event(program.structure, monitored, at_zero)
    hit = hit & ~done & ~impact
    status = jnp.select(
        [impact, result == diffrax.RESULTS.max_steps_reached, result == diffrax.RESULTS.successful,
         result == diffrax.RESULTS.nonlinear_max_steps_reached],
        [4, 2, 1, 5], 3)
    return hit, jnp.where(hit, index, -1), status


# --- 3. t⁰: the event's state jumps and inputs ------------------------------------------------------


def velocity_frame(r, v):
    """Attitude with body x along ``v`` (the inertial velocity, or another velocity such as ``v_go``), z toward the
    Earth (in the r-v plane)."""
    x = safe_unit(v)
    z = safe_unit(-r + jnp.dot(r, x) * x)
    y = jnp.cross(z, x)
    return quat_from_dcm(jnp.stack([x, y, z], axis=1))


def _apply_event(program: Program, k, t, y, models, out_minus):
    """t⁰ of event ``k``: state jumps, then the event's inputs replace the parameters."""
    # the acting attitude becomes the state's (a no-op in 6DOF; in 3DOF it keeps the attitude at the event)
    y = eqx.tree_at(lambda s: s.q, y, out_minus.q_eci_body)
    m = jnp.where(program.jettison[k], models.mass.jettison(y.m), y.m) - program.delta_mass[k]
    vhat = safe_unit(y.v)
    nhat = safe_unit(jnp.cross(y.r, y.v))
    vnb = jnp.stack([vhat, nhat, jnp.cross(vhat, nhat)], axis=1)  # columns: V, N, B in ECI
    dv = jnp.where(program.delta_v_eci[k], program.delta_v[k], vnb @ program.delta_v[k])
    y = eqx.tree_at(lambda s: (s.m, s.v), y, (m, y.v + dv))
    q_vel = velocity_frame(y.r, y.v)
    v_go = out_minus.guidance.v_go  # zero for laws without one: the velocity frame stands in (never selected)
    q_v_go = velocity_frame(y.r, jnp.where(safe_norm(v_go) > 0.0, v_go, y.v))
    q_att = out_minus.q_eci_body

    def update(p, tab, msk, code):
        value = tab[k]
        if value.shape == (4,):
            value = jnp.select([code[k] == 2, code[k] == 3, code[k] == 4], [q_att, q_vel, q_v_go], value)
        elif value.shape == ():
            value = jnp.where(code[k] == 1, t, value)
        return jnp.where(msk[k], value, p).astype(p.dtype)

    new = jax.tree.map(update, models, program.table, program.mask, program.from_event)
    return y, new


# --- the trajectory executive -----------------------------------------------------------------------


def run_mission(program: Program, progress=None, *, adjoint: diffrax.AbstractAdjoint | None = None,
                steps: StepRecord | None = None) -> MissionResult:
    """Run a mission (jit-compiled once per mission structure; ``vmap`` it over a batch of Programs).

    ``progress``: an optional callable ``f(event_name, time_s)`` called from the compiled program as each
    event fires (for command-line progress; leave it out under ``vmap``).
    ``adjoint``: how each phase solve is differentiated (DESIGN 5). The default,
    ``diffrax.RecursiveCheckpointAdjoint()``, serves reverse mode (``jax.grad``, ``jax.jacrev``);
    forward mode (``jax.jvp``, ``jax.jacfwd``) needs ``diffrax.ForwardMode()``.
    ``steps``: fly each phase on a recorded step sequence (:func:`record_steps`) instead of the deck's step
    control; the record is data (not differentiated), its steps start wherever each phase starts. Events are
    still root-found inside the steps. Use it for derivatives that agree across modes and with finite
    differences (:class:`StepRecord`); the flight differs from the adaptive one by the solver's tolerance.
    """
    require_float64()
    return _RUN(program, progress, adjoint or diffrax.RecursiveCheckpointAdjoint(), steps)[0]


def record_steps(program: Program) -> tuple[MissionResult, StepRecord]:
    """Fly the mission with the deck's step control and record every phase's accepted steps:
    ``(result, record)``. ``run_mission(p, steps=record)`` then flies the mission again on those steps, for any
    ``p`` near ``program`` (same structure)."""
    require_float64()
    result, sizes = _RECORD(jax.lax.stop_gradient(program), None, diffrax.RecursiveCheckpointAdjoint(), "record")
    return result, StepRecord(sizes)


def _ref_update(program: Program, values, index, ref_values, ref_set):
    """Criteria measured ``since`` event ``index`` take their reference values at its t⁺."""
    hit = jnp.asarray(program.layout.criterion_since, dtype=jnp.int32) == index
    return jnp.where(hit, values, ref_values), ref_set | hit


def _event_instants(program: Program, first, t_e, y_minus, models, sol, monitored, trivial, done, ref_values,
                    ref_set):
    """Steps 2-4 at the event that ends a slot's phase: t⁻, event selection, t⁰, t⁺.

    t⁻ and t⁺ each need one evaluation of the vector field (outputs, criteria, summary), and t⁺ depends on t⁻
    (the event selected there, the acting attitude). Both run through *one* evaluation inside a ``lax.scan`` of
    length 2 (pass 0: t⁻, then selection and t⁰; pass 1: t⁺), so the compiled program holds one copy of the
    vector field here instead of two: XLA inlines every call, and each copy costs compile time. The arithmetic
    is the same as two separate calls.

    Slot 0 is the first event: its phase has zero length, it fires by definition, and its inputs are already in
    ``program.models``, so its t⁻ and t⁺ are the initial state unchanged.
    """
    n = len(program.layout.event_names)

    def one_pass(carry, i):
        y, m = carry
        out, values, summary = _instant(program, t_e, y, m)
        hit, index, phase_status = _select_event(program, sol, monitored, trivial, done,
                                                 _event_g(program, values, ref_values, ref_set),
                                                 _impact_g(program, out))
        hit, index = hit | first, jnp.where(first, 0, index)
        y_plus, models_plus = _apply_event(program, jnp.clip(index, 0, n - 1), t_e, y, m, out)
        apply = hit & ~first
        y_plus = jax.tree.map(lambda a, b: jnp.where(apply, a, b), y_plus, y)
        models_plus = jax.tree.map(lambda a, b: jnp.where(apply, a, b), models_plus, m)
        # the logged t⁻ carries the acting attitude (3DOF); the initial state is logged as given
        y_logged = eqx.tree_at(lambda st: st.q, y, jnp.where(first, y.q, out.q_eci_body))
        new = jax.tree.map(lambda a, b: jnp.where(i == 0, a, b), (y_plus, models_plus), carry)
        return new, (values, summary, hit, index, phase_status, y_logged)

    (y_plus, models_plus), (values, summary, hit, index, phase_status, y_logged) = jax.lax.scan(
        one_pass, (y_minus, models), jnp.arange(2))
    pick = lambda tree, i: jax.tree.map(lambda a: a[i], tree)  # noqa: E731
    return (pick(hit, 0), pick(index, 0), pick(phase_status, 0), pick(y_logged, 0), y_plus, models_plus,
            pick(values, 1), pick(summary, 0), pick(summary, 1))


def perturbed_together(carry, *sources):
    """``carry`` (part of a loop's initial value) unchanged in value and derivative, with every float leaf made to
    depend on every float leaf of ``carry`` and ``sources`` (through ``where(False, sum, 0)``: exactly zero, with a
    zero derivative). Differentiating a loop, JAX (``scan``) and equinox (its checkpointed ``while_loop``s,
    ``_resolve_perturb_val``) find which carry leaves have a non-zero tangent by a fixpoint that re-traces or
    re-transforms the loop body once more for every round in which that set grows, and every round traces the nested
    solves inside again. Leaves that start at a constant (a zero time history, a step-size hint) and take a
    perturbed value in the first iteration cost a round each; started perturbed, they cost none (measured: the
    sampled-data reverse test's equinox passes 37 -> 29; the loops inside diffrax keep theirs). Only leaves that any
    differentiated flight perturbs by its end belong here: a leaf perturbed needlessly costs derivative work at run
    time. Values are unchanged."""
    floats = [a for a in jax.tree.leaves((carry, sources)) if eqx.is_inexact_array(a)]
    if not floats:
        return carry
    zero = jnp.where(False, sum(jnp.sum(a) for a in floats), 0.0)
    return jax.tree.map(lambda a: a + zero.astype(a.dtype) if eqx.is_inexact_array(a) else a, carry)


@eqx.filter_jit
def _run(program: Program, progress, adjoint, steps=None, log_models=False):
    """The executive: ``(MissionResult, recorded step sizes or None)``; ``steps`` as for :func:`_phase_solve`
    (``None``, ``"record"``, or a :class:`StepRecord` to replay). ``log_models``: also log the models in force at
    every t⁻ and t⁺ (``EventLog.models_minus/plus``; :mod:`.derivatives` reads the logged quantities from them)."""
    lay = program.layout
    s = program.structure
    n = len(lay.event_names)
    replay = isinstance(steps, StepRecord)

    def slot(carry, xs):
        k, sizes = xs
        t, y, models, values, fired, last_primary, done, ref_values, ref_set, history, status = carry
        first = k == 0
        monitored = seq.monitored_mask(s, fired, last_primary)
        trivial = jnp.any(monitored & (_event_g(program, values, ref_values, ref_set) <= EVENT_TOLERANCE))
        # 1. phase solve (zero length in slot 0: the first event starts the trajectory)
        sol = _phase_solve(program, adjoint, t, y, models, monitored, ref_values, ref_set, done | trivial | first,
                           sizes if replay else steps)
        t_e = sol.ts[0][-1]
        y_minus = jax.tree.map(lambda a: a[-1], sol.ys[0])
        history = _record_history(program, history, sol, k, t, t_e, done | first)
        # 2-4. event selection, t⁰ update (only where an event fired), logging of t⁻ and t⁺
        hit, index, phase_status, y_minus, y_plus, models_plus, values_plus, summary_minus, summary_plus = (
            _event_instants(program, first, t_e, y_minus, models, sol, monitored, trivial, done, ref_values,
                            ref_set))
        failed = (~done) & (~hit)
        status = jnp.where(failed & (status == 0), phase_status, status)
        ref_values, ref_set = _ref_update(program, values_plus, index, ref_values, ref_set)
        fired_new, last_primary_new, done_new = seq.update(s, fired, last_primary, index)
        fired, last_primary, done_new = jax.tree.map(lambda a, b: jnp.where(first, a, b), (fired, last_primary, done),
                                                     (fired_new, last_primary_new, done_new))
        if progress is not None:
            jax.debug.callback(lambda i, te: progress(lay.event_names[int(i)], float(te)) if i >= 0 else None,
                               jnp.where(first, -1, index), t_e)
        solver_result = jnp.where(sol.result == diffrax.RESULTS.event_occurred, 0, sol.result._value)
        row = (index, jnp.where(hit, t_e, jnp.nan), y_minus, y_plus, summary_minus, summary_plus, models,
               models_plus if log_models else None, sol.stats["num_steps"], solver_result,
               _step_sizes(sol, t, lay.max_steps) if isinstance(steps, str) else None)
        carry = (t_e, y_plus, models_plus, values_plus, fired, last_primary, done | done_new | failed, ref_values,
                 ref_set, history, status)
        return carry, row

    # slot 0 is the first event (its inputs are already in program.models): the scan starts in its sequencing
    # state, and its reference values are set at its t⁺ like any other event's
    t, y, models = program.t0, program.y0, program.models
    fired, last_primary, done = seq.initial_state(s)
    n_criteria = len(lay.criterion_quantity)
    values0 = jnp.zeros(n_criteria)
    ref_set = jnp.asarray(lay.criterion_since, dtype=jnp.int32).reshape(n_criteria) < 0
    # the time history: states on the grid, and the slot whose models were in force there
    history = (jax.tree.map(lambda a: jnp.zeros(program.grid.shape + a.shape, a.dtype), y),
               jnp.full(program.grid.shape, -1, jnp.int32))
    # the models are left as they are: a leaf the flight's inputs do not move stays without a tangent
    t, y, values0, ref_values0, history = perturbed_together((t, y, values0, jnp.zeros(n_criteria), history), models)
    carry = (t, y, models, values0, fired, last_primary, done, ref_values0, ref_set, history, jnp.asarray(0))
    carry, rows = jax.lax.scan(slot, carry, (jnp.arange(n, dtype=jnp.int32), steps.sizes if replay else None))
    t_f, y_f, _, _, fired, _, done, _, _, (states, owner), status = carry
    index, time, minus, plus, sm, sp, phase_models, plus_models, num_steps, result_codes, recorded = rows
    history = _history_outputs(program, states, owner, phase_models)
    event_time = jnp.full(n, jnp.nan).at[jnp.where(index >= 0, index, n)].set(time, mode="drop")
    status = jnp.where((status == 0) & ~fired[s.last_op], 1, status)
    log = EventLog(index, time, minus, plus, sm, sp, num_steps, result_codes,
                   phase_models if log_models else None, plus_models)
    return MissionResult(status, t_f, y_f, fired, event_time, log, program.grid, history), recorded


_RECORD = traced_once("trajectory.record_steps", _run)
""":func:`record_steps`'s flight, traced once per mission structure across processes while a compilation cache is on
(:mod:`flightsim_jax._export_cache`)."""
_RUN = traced_once("trajectory.run_mission", lambda *args: _run(*args))
""":func:`run_mission`'s flight, likewise (a flight with a progress callback is not exported: it is traced every
time). ``_run`` is looked up at each call, so that a test can stand in for the executive."""


def _history_outputs(program: Program, states, owner, phase_models):
    """The requested outputs on the grid, each from the models of the phase it lies in (slot k's phase ends
    at its event); nan outside the flight. Evaluated after the flight in one vmapped pass.

    (Tried: ``lax.map`` over the grid points, so that each point runs only its phase's selected models. In one
    process on the bundled deck it ran 2x slower, 239 ms against 120 ms best of 7, and did not compile faster,
    26.0 s against 23.1 s CPU; the vmapped pass stays.)"""
    if not _saves_history(program):
        return {}
    names = program.layout.output_names
    point_models = jax.tree.map(lambda a: a[jnp.clip(owner, 0, len(program.layout.event_names) - 1)], phase_models)

    def outputs(t, y, models):
        _, out = evaluate(t, y, models)
        flat = flatten_outputs(out)
        return {nm: jnp.asarray(quantity_value(nm, t, y, out, flat, models), dtype=float) for nm in names}

    values = jax.vmap(outputs)(program.grid, states, point_models)
    flying = owner >= 0
    return {k: jnp.where(flying.reshape(flying.shape + (1,) * (v.ndim - 1)), v, jnp.nan) for k, v in values.items()}
