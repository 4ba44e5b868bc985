"""The sampled-data phase executive (DESIGN 8): a phase integrated interval by interval between sample instants.

A mission whose sensors, guidance or control slot holds a sampled-data model
(:class:`~flightsim_jax.gnc._base.AbstractSampled`, listed statically in ``Layout.sampled_slots``) runs each
phase through :func:`sampled_phase_solve` instead of the single solve of
:func:`flightsim_jax.executive.trajectory._phase_solve` (which chooses between the two statically; a mission
without sampled models compiles exactly the program it did before).

Each sampled slot has its own clock ``t_k = t_ref + k T`` (``T = period``, both leaves of the model, so sample
times are exact, dispersable and differentiable; several rates run at once). ``State.discrete[slot]`` holds the
index ``k`` of the slot's next sample, the ``t_ref`` that index counts from (an event that sets the model's
parameters sets a new ``t_ref``, and the count restarts there), and the model's discrete state. One iteration of
the phase loop, at time ``t``:

1. every slot whose next sample instant is ``t`` (within :data:`SAMPLE_TOLERANCE`: coincident instants of
   several rates are one instant) updates its discrete state, in slot order
   (:func:`~flightsim_jax.dynamics.vector_field.sample_update`), drawing its noise from
   ``fold_in(fold_in(program.key, slot), k)``, and counts ``k + 1``;
2. if the samples moved a monitored criterion to or past zero (a held output that a criterion tests jumped), the
   phase ends here, at the sample instant: a jump is no sign change between two steps of a solve, which is all
   that the interval solve's event sees;
3. otherwise one ``diffeqsolve`` of the continuous state from ``t`` to ``min(next sample instant, t_max)``, the discrete
   states held (passed as arguments: they are not integrated, and do not enter the step-size control), ended
   early by the phase's event criterion, root-found exactly as in a single-solve phase. It saves the output-grid
   points from ``t`` on, at most ``Layout.interval_saves`` of them (those of an interval twice the deck's longest
   period), and writes them into the phase's grid states: the cost of an interval does not grow with the grid.
   An interval that would span more grid points (a period dispersed to more than twice the deck's) ends at the
   last of them, a boundary that is no sample instant: the next iteration samples nothing and goes on. Its first
   step is the whole interval, or twice the previous interval's mean accepted step where that is shorter (in a
   phase's first interval: ``INITIAL_STEP``): a loop whose intervals need one step each takes one step each (the
   6DOF ascent to E5: 23,346 steps instead of 46,675 from ``INITIAL_STEP`` in every interval; in one paired
   measurement 1.7 s of run time instead of 3.0).

The loop ends when the event fires, ``t_max`` is reached, an interval solve fails, or the interval budget
``Layout.max_intervals`` is spent (reported as the phase's step budget exceeded). It is
``equinox.internal.while_loop(kind="checkpointed")``, reverse-mode differentiable through any number of
intervals with the default ``RecursiveCheckpointAdjoint`` of each interval solve; with ``diffrax.ForwardMode``
(``jax.jvp``, ``jax.jacfwd``) it is a plain ``lax.while_loop``, which forward mode differentiates.
Sample instants are not events: they have no t⁰ inputs and are not logged.
"""

import diffrax
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp

from ..dynamics import vector_field
from ..dynamics.state import State
from ..dynamics.vector_field import FLIGHT_SOFTWARE, flatten_outputs
from ..gnc._base import is_sampled
from . import trajectory as tr
from .program import SOLVERS, Program

SAMPLE_TOLERANCE = 1.0e-12
"""Sample instants within ``SAMPLE_TOLERANCE (1 + |t|)`` [s] of the current time are taken as due now: the
instants of two rates that coincide in exact arithmetic (``t_ref + k T``) may differ in the last bits."""


class PhaseSolution(eqx.Module):
    """What the trajectory executive reads of a phase solve, shaped as a ``diffrax.Solution`` with
    ``SaveAt(subs=[SubSaveAt(t1=True), SubSaveAt(ts=grid)])``."""

    ts: tuple  # ((1,) end time [s],)
    ys: tuple  # (end state with a leading axis of 1, grid states (n, ...) where the grid lies in the phase)
    result: diffrax.RESULTS
    stats: dict  # "num_steps": solver steps of all intervals; "num_intervals": sample intervals


def initial_discrete(models) -> dict:
    """``State.discrete`` before the first sample of every sampled slot of ``models`` (empty without one)."""
    return {slot: {"k": jnp.zeros(()), "t_ref": jnp.asarray(getattr(models, slot).t_ref, dtype=float),
                   "state": getattr(models, slot).init_discrete()}
            for slot in FLIGHT_SOFTWARE if is_sampled(getattr(models, slot))}


def _with_discrete(y: State, discrete: dict) -> State:
    return State(y.r, y.v, y.q, y.w, y.m, y.extras, discrete)


def _continuous(y: State) -> State:
    return State(y.r, y.v, y.q, y.w, y.m, y.extras)


def _interval_vector_field(t, y, args):
    models, discrete = args[0], args[1]
    return tr.evaluate(t, _with_discrete(y, discrete), models)[0]


def _interval_event(program: Program):
    """The phase's terminating criterion (as :func:`trajectory._phase_event`), the discrete states held."""

    def cond_fn(t, y, args, **kwargs):
        models, discrete, monitored, ref_values, ref_set = args
        y = _with_discrete(y, discrete)
        _, out = tr.evaluate(t, y, models)
        values = tr._criterion_values(program, t, y, out, flatten_outputs(out), models)
        g = tr._event_g(program, values, ref_values, ref_set)
        return jnp.minimum(jnp.min(jnp.where(monitored, g, tr.UNMONITORED)), tr._impact_g(program, out))

    return diffrax.Event(cond_fn, root_finder=tr.EVENT_ROOT_FINDER, direction=False)


def _restart_clocks(slots, y: State, models) -> State:
    """A slot whose model has a new ``t_ref`` (set at an event) counts its samples from there: ``k = 0``."""
    discrete = dict(y.discrete)
    for slot in slots:
        model, d = getattr(models, slot), discrete[slot]
        same = d["t_ref"] == model.t_ref
        discrete[slot] = {**d, "k": jnp.where(same, d["k"], 0.0), "t_ref": jnp.asarray(model.t_ref, dtype=float)}
    return _with_discrete(y, discrete)


def _next_instants(slots, y: State, models) -> dict:
    return {s: getattr(models, s).t_ref + y.discrete[s]["k"] * getattr(models, s).period for s in slots}


def sampled_phase_solve(program: Program, adjoint, t, y, models, monitored, ref_values, ref_set, skip):
    """The phase from ``t`` [s], interval by interval (see the module docstring); a skipped phase has zero length
    and samples nothing. Same arguments as :func:`trajectory._phase_solve`; returns a :class:`PhaseSolution`."""
    lay = program.layout
    slots = lay.sampled_slots
    t_end = jnp.where(skip, t, program.t_max)
    saves = tr._saves_history(program)
    grid = program.grid
    n_grid, n_saves = grid.shape[0], max(lay.interval_saves, 2)
    solver = SOLVERS[lay.solver]()
    controller = (diffrax.ConstantStepSize() if lay.fixed_step is not None
                  else diffrax.PIDController(rtol=lay.rtol, atol=lay.atol))
    term = diffrax.ODETerm(_interval_vector_field)
    event = _interval_event(program)
    y = _restart_clocks(slots, y, models)

    def body(carry):
        t, y, result, steps, n, states, dt_hint, _ = carry
        # 1. the samples due at t, in slot order
        tol = SAMPLE_TOLERANCE * (1.0 + jnp.abs(t))
        due = {s: tk <= t + tol for s, tk in _next_instants(slots, y, models).items()}
        keys = {s: jax.random.fold_in(jax.random.fold_in(program.key, FLIGHT_SOFTWARE.index(s)),
                                      y.discrete[s]["k"].astype(jnp.uint32)) for s in slots}
        discrete = vector_field.sample_update(t, y, models, due, keys)
        discrete = {s: {**discrete[s], "k": discrete[s]["k"] + due[s]} for s in slots}
        y = _with_discrete(y, discrete)
        # a criterion that the samples moved to or past zero (a held output jumped) ends the phase at this instant:
        # the interval solve only sees sign changes from one of its steps to the next
        args = (models, discrete, monitored, ref_values, ref_set)
        jumped = event.cond_fn(t, _continuous(y), args) <= tr.EVENT_TOLERANCE
        # 2. the continuous state to the next sample instant (or the event)
        t1 = jnp.minimum(jnp.min(jnp.stack(list(_next_instants(slots, y, models).values()))), t_end)
        t1 = jnp.where(jumped, t, t1)
        subs = [diffrax.SubSaveAt(t1=True)]
        if saves:  # the grid points from t on, at most n_saves of them (an interval spanning more ends at the last)
            idx = jnp.searchsorted(grid, t, side="left") + jnp.arange(n_saves)
            t_idx = grid[jnp.minimum(idx, n_grid - 1)]
            beyond = idx[-1] + 1 < n_grid
            t1 = jnp.where(beyond & (grid[jnp.minimum(idx[-1] + 1, n_grid - 1)] <= t1), jnp.minimum(t1, t_idx[-1]), t1)
            subs.append(diffrax.SubSaveAt(ts=jnp.clip(t_idx, t, t1)))
        # the first step: the whole interval, or twice the previous interval's mean step if that is shorter
        dt0 = lay.fixed_step if lay.fixed_step is not None else jnp.minimum(t1 - t, jax.lax.stop_gradient(2.0 * dt_hint))
        sol = diffrax.diffeqsolve(
            term, solver, t, t1, dt0, _continuous(y), args=args,
            saveat=diffrax.SaveAt(subs=subs), stepsize_controller=controller, event=event, max_steps=lay.max_steps,
            adjoint=adjoint, throw=False,
        )
        t_new = sol.ts[0][-1]
        y_new = _with_discrete(jax.tree.map(lambda a: a[-1], sol.ys[0]), discrete)
        if saves:
            here = (idx < n_grid) & (t_idx >= t) & (t_idx <= t_new)
            grid_states = _with_discrete(sol.ys[1], jax.tree.map(lambda a: jnp.broadcast_to(a, idx.shape + a.shape),
                                                                 discrete))
            states = jax.tree.map(
                lambda a, b: b.at[idx].set(jnp.where(here.reshape(here.shape + (1,) * (b.ndim - 1)), a,
                                                     b[jnp.minimum(idx, n_grid - 1)]), mode="drop"),
                grid_states, states)
        result = diffrax.RESULTS.where(jumped, diffrax.RESULTS.event_occurred, sol.result)
        stop = jumped | (result != diffrax.RESULTS.successful) | (t_new >= t_end)
        accepted = sol.stats["num_accepted_steps"]
        dt_hint = jnp.where(accepted > 0, (t_new - t) / jnp.maximum(accepted, 1), dt_hint)
        return (t_new, y_new, result, (steps + sol.stats["num_steps"]).astype(steps.dtype), n + 1, states, dt_hint,
                stop)

    states0 = jax.tree.map(lambda a: jnp.zeros(grid.shape + a.shape, a.dtype), y) if saves else None
    t, states0, dt_hint0 = tr.perturbed_together((t, states0, jnp.asarray(tr.INITIAL_STEP / 2)), y, models)
    init = (t, y, diffrax.RESULTS.successful, jnp.asarray(0), jnp.asarray(0), states0, dt_hint0, t >= t_end)
    kind = "lax" if isinstance(adjoint, diffrax.ForwardMode) else "checkpointed"
    t_f, y_f, result, steps, n, states, _, stopped = eqxi.while_loop(
        lambda c: ~c[-1], body, init, max_steps=lay.max_intervals, kind=kind)
    # the interval budget spent before the phase ended: reported as a step budget exceeded
    result = diffrax.RESULTS.where(stopped, result, diffrax.RESULTS.max_steps_reached)
    ys = (jax.tree.map(lambda a: a[None], y_f), states)
    return PhaseSolution((t_f[None],), ys, result, {"num_steps": steps, "num_intervals": n})
