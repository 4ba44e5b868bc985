"""The trajectory executive: phases chained by event-terminated solves (DESIGN 4).

One compiled program per mission structure: a ``lax.scan`` over N-1 event slots (the first event starts
the trajectory), each slot one ``diffeqsolve`` of the same table-driven vector field. In each phase the
single real-valued criterion is the minimum of the monitored events' normalised criteria, root-found
with Newton's method, so event times are exact and differentiable. Which event fired, and what is
monitored next, follows the seed's sequencing rules (:mod:`flightsim_jax.mission._sequencing`). At each
event: t⁻ (the state ending the phase) is logged; t⁰ applies state jumps and the event's inputs
(``params = where(mask[k], table[k], params)``); t⁺ (the state starting the next phase) is logged.
Different samples of a ``vmap`` batch may take different event paths without recompiling.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._config import require_float64
from .._math.orbits import orbital_elements
from .._math.quaternion import quat_from_dcm, safe_unit
from ..dynamics.state import State
from ..dynamics import vector_field
from ..dynamics.vector_field import flatten_outputs
from ..mission import _sequencing as seq
from ..mission.build import ANGULAR_RATE_EXTRA, Program
from ..mission.quantities import quantity_value
from .phase import EVENT_ROOT_FINDER

UNMONITORED = 1.0e6  # criterion value standing in for events that are not monitored
IMPACT_SCALE = 1.0e3  # [m], normalises the built-in minimum-altitude criterion
INITIAL_STEP = 1.0e-2  # first step of every phase [s]; the PID controller grows it (saves diffrax's
# initial-step probe: two vector-field evaluations, and their compile time)
EVENT_TOLERANCE = 1.0e-8  # a normalised criterion within this of zero is "at zero"

STATUS = {0: "completed", 1: "no criterion fired before t_max", 2: "phase step budget exceeded",
          3: "solver failure", 4: "impact (below solver.min_altitude)"}
"""Per-trajectory status codes of :class:`MissionResult`."""

evaluate = jax.jit(vector_field.evaluate)
"""The vector field as one jitted function: traced once per argument structure and called from every place
the executive needs it (phase RHS, criteria, root finding, outputs), which roughly halves tracing time."""

SOLVERS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8}

SUMMARY = ("altitude", "inertial_speed", "earth_relative_speed", "mass", "flight_path_angle",
           "inertial_flight_path_angle", "dynamic_pressure", "air.mach", "latitude", "longitude")


class EventLog(eqx.Module):
    """One row per event slot (slot 0 = the first event). Rows of events that did not happen have
    ``index = -1``."""

    index: jnp.ndarray  # (N,) input index of the event fired in this slot, or -1
    time: jnp.ndarray  # (N,) [s]
    minus: State  # t⁻ states, leaves (N, ...)
    plus: State  # t⁺ states
    summary_minus: dict  # name -> (N,) at t⁻ (SUMMARY plus orbital elements)
    summary_plus: dict
    steps: jnp.ndarray  # (N,) solver steps of the phase that ended in this slot
    solver_result: jnp.ndarray  # (N,) diffrax result code of that phase (0: successful or event)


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


def _summary(t, y, out, flat, models):
    s = {n: quantity_value(n, t, y, out, flat, models) for n in SUMMARY}
    el = orbital_elements(y.r, y.v, models.gravity.mu())
    s.update({k: el[k] for k in ("semi_major_axis", "eccentricity", "inclination", "apoapsis_radius",
                                 "periapsis_radius", "argument_of_latitude")})
    s["apoapsis_altitude"] = el["apoapsis_radius"] - models.earth.mean_radius()
    s["periapsis_altitude"] = el["periapsis_radius"] - models.earth.mean_radius()
    return s


def _criterion_values(program: Program, t, y, out, flat, models):
    """Raw quantity value of every criterion, shape (C,)."""
    cache = {}
    for name in program.layout.criterion_quantity:
        if name not in cache:
            if name == "orbits":
                cache[name] = y.extras[ANGULAR_RATE_EXTRA] / (2 * jnp.pi)
            else:
                cache[name] = jnp.asarray(quantity_value(name, t, y, out, flat, models), dtype=float)
    return jnp.stack([cache[name] for name in program.layout.criterion_quantity])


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


def _instant(program: Program, t, y, models):
    """One evaluation of the vector field at an event: outputs, raw criterion values, summary."""
    _, out = evaluate(t, y, models)
    flat = flatten_outputs(out)
    return out, _criterion_values(program, t, y, out, flat, models), _summary(t, y, out, flat, models)


def velocity_frame(r, v):
    """Attitude with body x along the inertial velocity, z toward the Earth (in the r-v plane)."""
    x = safe_unit(v)
    z = safe_unit(-r + jnp.dot(r, x) * x)
    y = jnp.cross(z, x)
    return quat_from_dcm(jnp.stack([x, y, z], axis=1))


def _apply_event(program: Program, k, t, y, models, out_minus):
    """t⁰ of event ``k``: state jumps, then the event's inputs replace the parameters."""
    # the acting attitude becomes the state's (a no-op in 6DOF; in 3DOF it keeps the attitude at the event)
    y = eqx.tree_at(lambda s: s.q, y, out_minus.q_eci_body)
    dropped = models.mass.jettison() if hasattr(models.mass, "jettison") else y.m
    m = jnp.where(program.jettison[k], dropped, y.m) - program.delta_mass[k]
    h = jnp.cross(y.r, y.v)
    vhat = safe_unit(y.v)
    nhat = safe_unit(h)
    vnb = jnp.stack([vhat, nhat, jnp.cross(vhat, nhat)], axis=1)  # columns: V, N, B in ECI
    dv = jnp.where(program.delta_v_eci[k], program.delta_v[k], vnb @ program.delta_v[k])
    y = eqx.tree_at(lambda s: (s.m, s.v), y, (m, y.v + dv))
    q_vel = velocity_frame(y.r, y.v)
    q_att = out_minus.q_eci_body

    def update(p, tab, msk, code):
        value = tab[k]
        if value.shape == (4,):
            value = jnp.where(code[k] == 2, q_att, jnp.where(code[k] == 3, q_vel, value))
        elif value.shape == ():
            value = jnp.where(code[k] == 1, t, value)
        return jnp.where(msk[k], value, p).astype(p.dtype)

    new = jax.tree.map(update, models, program.table, program.mask, program.from_event)
    return y, new


def _phase_vector_field(t, y, args):
    models = args[0]
    return evaluate(t, y, models)[0]


def run_mission(program: Program, progress=None, *, adjoint: diffrax.AbstractAdjoint | None = None) -> MissionResult:
    """Run a mission (jit-compiled once per mission structure; ``vmap`` it over a batch of Programs).

    ``progress``: an optional callable ``f(event_name, time_s)`` called from the compiled program as each
    event fires (for command-line progress; leave it out under ``vmap``).
    ``adjoint``: how each phase solve is differentiated (DESIGN 5). The default,
    ``diffrax.RecursiveCheckpointAdjoint()``, serves reverse mode (``jax.grad``, ``jax.jacrev``);
    forward mode (``jax.jvp``, ``jax.jacfwd``) needs ``diffrax.ForwardMode()``.
    """
    require_float64()
    return _run(program, progress, adjoint or diffrax.RecursiveCheckpointAdjoint())


@eqx.filter_jit
def _run(program: Program, progress, adjoint) -> MissionResult:
    lay = program.layout
    s = program.structure
    n = len(lay.event_names)
    ncrit = len(lay.criterion_event)
    solver = SOLVERS[lay.solver]()
    controller = (diffrax.ConstantStepSize() if lay.fixed_step is not None
                  else diffrax.PIDController(rtol=lay.rtol, atol=lay.atol))
    since = jnp.asarray(lay.criterion_since, dtype=jnp.int32)
    names = lay.output_names
    grid = program.grid

    def outputs_fn(t, y, args):
        models = args[0]
        _, out = evaluate(t, y, models)
        flat = flatten_outputs(out)
        return {nm: jnp.asarray(quantity_value(nm, t, y, out, flat, models), dtype=float) for nm in names}

    def impact_g(out):
        if lay.min_altitude is None:
            return jnp.asarray(UNMONITORED)
        return (out.altitude - lay.min_altitude) / IMPACT_SCALE

    def cond_fn(t, y, args, **kwargs):
        models, monitored, ref_values, ref_set = args
        _, out = evaluate(t, y, models)
        values = _criterion_values(program, t, y, out, flatten_outputs(out), models)
        g = _event_g(program, values, ref_values, ref_set)
        return jnp.minimum(jnp.min(jnp.where(monitored, g, UNMONITORED)), impact_g(out))

    event = diffrax.Event(cond_fn, root_finder=EVENT_ROOT_FINDER, direction=False)

    def ref_update(values, index, ref_values, ref_set):
        hit = since == index
        return jnp.where(hit, values, ref_values), ref_set | hit

    # the first event: its inputs are already in program.models; its t⁺ starts the trajectory
    t = program.t0
    y = program.y0
    models = program.models
    ref_values = jnp.zeros(ncrit)
    ref_set = since < 0
    _, values0, summary0 = _instant(program, t, y, models)
    ref_values, ref_set = ref_update(values0, jnp.asarray(0, jnp.int32), ref_values, ref_set)
    fired, last_primary, done = seq.initial_state(s)
    # the time history: states on the grid, and the slot whose models were in force there
    history = (jax.tree.map(lambda a: jnp.zeros(grid.shape + a.shape, a.dtype), y),
               jnp.full(grid.shape, -1, jnp.int32))
    status = jnp.asarray(0)

    def slot(carry, k):
        t, y, models, values, fired, last_primary, done, ref_values, ref_set, history, status = carry
        monitored = seq.monitored_mask(s, fired, last_primary)
        g0 = _event_g(program, values, ref_values, ref_set)
        trivial = jnp.any(monitored & (g0 <= EVENT_TOLERANCE))
        skip = done | trivial
        t_end = jnp.where(skip, t, program.t_max)
        subs = [diffrax.SubSaveAt(t1=True)]
        if grid.shape[0] and names:
            subs.append(diffrax.SubSaveAt(ts=jnp.clip(grid, t, t_end)))
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(_phase_vector_field), solver, t, t_end, lay.fixed_step or INITIAL_STEP, y,
            args=(models, monitored, ref_values, ref_set),
            saveat=diffrax.SaveAt(subs=subs),
            stepsize_controller=controller,
            event=event, max_steps=lay.max_steps, adjoint=adjoint, throw=False,
        )
        t_e = sol.ts[0][-1]
        y_minus = jax.tree.map(lambda a: a[-1], sol.ys[0])
        if len(subs) > 1:
            in_phase = (~done) & (grid >= t) & (grid <= t_e)
            states, owner = history
            states = jax.tree.map(lambda new, old: jnp.where(in_phase.reshape(in_phase.shape + (1,) * (old.ndim - 1)),
                                                             new, old), sol.ys[1], states)
            history = (states, jnp.where(in_phase, k, owner))
        # which event fired
        out_minus, values_minus, summary_minus = _instant(program, t_e, y_minus, models)
        g_e = _event_g(program, values_minus, ref_values, ref_set)
        # the phase ended on its criterion (a root finder that stopped at its iteration limit still
        # located the crossing); the event(s) at the minimum of the monitored criteria fire
        ended = trivial | (sol.result == diffrax.RESULTS.event_occurred) | (
            sol.result == diffrax.RESULTS.nonlinear_max_steps_reached)
        g_impact = impact_g(out_minus)
        g_min = jnp.minimum(jnp.min(jnp.where(monitored, g_e, UNMONITORED)), g_impact)
        at_zero = ended & (g_e <= jnp.maximum(g_min, 0.0) + EVENT_TOLERANCE)
        impact = (~done) & ended & (g_impact <= jnp.maximum(g_min, 0.0) + EVENT_TOLERANCE)
        hit, index = seq.select_event(s, monitored, at_zero)
        hit = hit & ~done & ~impact
        index = jnp.where(hit, index, -1)
        failed = (~done) & (~hit)
        phase_status = jnp.select(
            [impact, sol.result == diffrax.RESULTS.max_steps_reached, sol.result == diffrax.RESULTS.successful],
            [4, 2, 1], 3)
        status = jnp.where(failed & (status == 0), phase_status, status)
        y_plus, models_plus = _apply_event(program, jnp.clip(index, 0, n - 1), t_e, y_minus, models, out_minus)
        y_plus = jax.tree.map(lambda a, b: jnp.where(hit, a, b), y_plus, y_minus)
        models_plus = jax.tree.map(lambda a, b: jnp.where(hit, a, b), models_plus, models)
        y_minus = eqx.tree_at(lambda st: st.q, y_minus, out_minus.q_eci_body)  # log the acting attitude (3DOF)
        _, values_plus, summary_plus = _instant(program, t_e, y_plus, models_plus)
        ref_values, ref_set = ref_update(values_plus, index, ref_values, ref_set)
        fired, last_primary, done_new = seq.update(s, fired, last_primary, index)
        if progress is not None:
            jax.debug.callback(lambda i, te: progress(lay.event_names[int(i)], float(te)) if i >= 0 else None,
                               index, t_e)
        row = (index, jnp.where(hit, t_e, jnp.nan), y_minus, y_plus, summary_minus, summary_plus, models,
               sol.stats["num_steps"], jnp.where(sol.result == diffrax.RESULTS.event_occurred, 0,
                                                  sol.result._value))
        carry = (t_e, y_plus, models_plus, values_plus, fired, last_primary, done | done_new | failed, ref_values, ref_set,
                 history, status)
        return carry, row

    first_row = (jnp.asarray(0, jnp.int32), t, y, y, summary0, summary0, models, jnp.asarray(0),
                 jnp.asarray(0, jnp.int32))
    carry = (t, y, models, values0, fired, last_primary, done, ref_values, ref_set, history, status)
    carry, rows = jax.lax.scan(slot, carry, jnp.arange(1, n, dtype=jnp.int32))
    t_f, y_f, _, _, fired, _, done, _, _, (states, owner), status = carry
    rows = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first_row, rows)
    index, time, minus, plus, sm, sp, phase_models, steps, result_codes = rows
    # outputs on the grid, each from the models of the phase it lies in (slot k's phase ends at its event)
    if grid.shape[0] and names:
        point_models = jax.tree.map(lambda a: a[jnp.clip(owner, 0, n - 1)], phase_models)
        values = jax.vmap(lambda tt, yy, mm: outputs_fn(tt, yy, (mm,)))(grid, states, point_models)
        history = {k: jnp.where((owner >= 0).reshape(owner.shape + (1,) * (v.ndim - 1)), v, jnp.nan)
                   for k, v in values.items()}
    else:
        history = {}
    event_time = jnp.full(n, jnp.nan).at[jnp.where(index >= 0, index, n)].set(time, mode="drop")
    status = jnp.where((status == 0) & ~fired[s.last_op], 1, status)
    return MissionResult(status, t_f, y_f, fired, event_time, EventLog(index, time, minus, plus, sm, sp, steps, result_codes), grid,
                         history)
