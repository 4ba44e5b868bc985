"""The trajectory-phase executive: a single event-terminated, float64 diffrax solve.

:func:`simulate` integrates one vehicle from ``t0`` to ``t1`` or until a terminating criterion crosses
zero (root-found by bisection on the step's dense output for an exact event time, DESIGN 4.5), saving the state and any
requested outputs on a time grid.
"""

import difflib
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._checks import InputError, check_finite
from .._config import require_float64
from ..dynamics.state import State, check_state
from ..dynamics.vector_field import Models, evaluate, flatten_outputs
from .criteria import Criterion
from .quantities import component_names, quantity_names, quantity_value

class EventBisection(optx.AbstractRootFinder):
    """Bisection for event times that stops on the width of its bracket alone.

    ``optx.Bisection`` also requires ``|g| < atol`` at the midpoint, which a steep or discontinuous
    criterion may never meet at float64 resolution: it then runs to its iteration limit, and the "root" it
    returns is whatever the last midpoint was. Here the bracket ``[lower, upper]`` (``g(lower) > 0 >= g(upper)``,
    ``flip=True``: criteria fall through zero) halves each iteration until it is narrower than
    ``atol + rtol |t|`` [s], so a bracket of width ``W`` (at most one solver step) takes exactly
    ``ceil(log2(W / (atol + rtol |t|)))`` iterations: under 60 for any step of a 1e5 s mission, far inside
    optimistix's 256-step limit. A root finder that stops at its limit therefore means a broken criterion
    (e.g. NaN), and the executive reports it as such. The event-time gradient comes from the implicit function
    theorem at the root (optimistix's ImplicitAdjoint), whichever root finder found it.
    """

    rtol: float
    atol: float
    norm: ClassVar[Callable] = jnp.abs

    def _bisection(self):
        return optx.Bisection(rtol=self.rtol, atol=self.atol, flip=True)

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        return self._bisection().init(fn, y, args, options, f_struct, aux_struct, tags)

    def step(self, fn, y, args, options, state, tags):
        return self._bisection().step(fn, y, args, options, state, tags)

    def terminate(self, fn, y, args, options, state, tags):
        width = jnp.abs(state.upper - state.lower)
        return width < self.atol + self.rtol * jnp.abs(y), optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


EVENT_ROOT_FINDER = EventBisection(rtol=1e-15, atol=1e-12)
"""Root finder of every event time: to within 1e-12 s + 1e-15 t on the step's dense output (the bracket width;
1e-15 t is 4.5 units in the last place of t, so the bracket can always get there). Bisection is robust where
several criteria meet (a min() with a kink at the root, where Newton cycles). The event time is a piecewise
constant function of the inputs at that resolution: with 1e-10 s it was the noise floor of finite differences
of a whole mission (``tests/test_mission_gradients.py``); 1e-12 s costs ~7 bisection steps more per event."""

STATUS = {0: "reached t1", 1: "event", 2: "max steps reached", 3: "solver failure",
          4: "event root finding did not converge"}
"""Status codes of :class:`Solution`."""


class Solution(eqx.Module):
    """Result of :func:`simulate`. Grid entries after an early stop are ``inf`` (diffrax convention)."""

    ts: jnp.ndarray  # save grid [s], (n,)
    outputs: dict  # name -> (n, ...) arrays on the grid
    t_final: jnp.ndarray  # [s]
    y_final: State
    status: jnp.ndarray  # see STATUS
    num_steps: jnp.ndarray


def output_fn(names):
    """``f(t, y, models) -> {name: value}`` for the requested quantity names."""

    def fn(t, y, models):
        _, out = evaluate(t, y, models)
        flat = flatten_outputs(out)
        return {n: quantity_value(n, t, y, out, flat, models) for n in names}

    return fn


def available_quantities(models: Models, y0: State) -> dict:
    """Every quantity the given models provide, and the components ``"NAME[i]"`` of the vector ones: name -> shape
    (traced abstractly, nothing compiled)."""

    def values(m, y):
        t = jnp.zeros(())
        _, out = evaluate(t, y, m)
        flat = flatten_outputs(out)
        return {n: quantity_value(n, t, y, out, flat, m) for n in quantity_names(flat, tuple(y.extras))}

    shapes = {n: v.shape for n, v in jax.eval_shape(values, models, y0).items()}
    return shapes | dict.fromkeys(component_names(shapes), ())


def check_quantity(field: str, name: str, available) -> None:
    """Raise :class:`InputError` naming ``field`` unless ``name`` is one of the ``available`` quantities; the
    message suggests the nearest names (``difflib``), or those containing the last part of ``name``."""
    if isinstance(name, str) and name in available:
        return
    if not isinstance(name, str):
        raise InputError(f"{field}: expected a quantity name, got {name!r}", field=field)
    close = difflib.get_close_matches(name, sorted(available), n=3)
    close = close or sorted(a for a in available if name.split(".")[-1] in a)[:3]
    hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    raise InputError(f"{field}: unknown quantity {name!r}{hint}", field=field)


def _vector_field(t, y, models):
    return evaluate(t, y, models)[0]


def _status(result):
    return jnp.select(
        [result == diffrax.RESULTS.successful, result == diffrax.RESULTS.event_occurred,
         result == diffrax.RESULTS.max_steps_reached, result == diffrax.RESULTS.nonlinear_max_steps_reached],
        [0, 1, 2, 4],
        3,
    )


@eqx.filter_jit
def _solve(models, y0, t0, t1, ts, stop, names, solver, rtol, atol, max_steps, adjoint):
    event = None
    if stop is not None:

        def cond_fn(t, y, args, **kwargs):
            _, out = evaluate(t, y, args)
            return stop.g(quantity_value(stop.quantity, t, y, out, flatten_outputs(out), args))

        # direction=False: fire only when g goes from > 0 to <= 0, i.e. the quantity crosses its target in
        # the criterion's direction (with None, any sign change fires: a "falling" criterion would fire on a
        # rising crossing, and one that starts at exactly zero, e.g. ground altitude, at the first step).
        event = diffrax.Event(cond_fn, root_finder=EVENT_ROOT_FINDER, direction=False)
    fn = output_fn(names)
    saveat = diffrax.SaveAt(
        subs=[diffrax.SubSaveAt(t1=True), diffrax.SubSaveAt(ts=ts, fn=lambda t, y, args: fn(t, y, args))]
    )
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(_vector_field),
        solver,
        t0,
        t1,
        None,
        y0,
        args=models,
        saveat=saveat,
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        event=event,
        max_steps=max_steps,
        adjoint=adjoint,
        throw=False,
    )
    final, grid = sol.ys
    y_final = jax.tree.map(lambda x: x[-1], final)
    return Solution(ts, grid, sol.ts[0][-1], y_final, _status(sol.result), sol.stats["num_steps"])


def simulate(
    models: Models,
    y0: State,
    t1,
    *,
    t0=0.0,
    ts=None,
    outputs=("altitude",),
    stop: Criterion | None = None,
    solver=None,
    rtol=1e-10,
    atol=1e-10,
    max_steps=100_000,
    adjoint=None,
) -> Solution:
    """Integrate ``y0`` under ``models`` from ``t0`` to ``t1`` [s], or until ``stop`` fires.

    Args:
        models: the model in each slot.
        y0: initial state (ECI, SI).
        t1: final time [s] (the end when ``stop`` never fires).
        ts: save grid [s] within ``[t0, t1]``; default ``[t0, t1]``.
        outputs: quantity names to save on the grid (see :mod:`flightsim_jax.executive.quantities`).
        stop: terminating criterion, root-found to an exact event time.
        solver: a diffrax solver (default ``Tsit5``); rtol/atol: step-size control tolerances.
        adjoint: diffrax adjoint (default ``RecursiveCheckpointAdjoint``, reverse-mode differentiable).
    """
    require_float64()
    check_state(y0)
    t0 = jnp.asarray(t0, dtype=float)
    t1 = jnp.asarray(t1, dtype=float)
    ts = jnp.stack([t0, t1]) if ts is None else jnp.asarray(ts, dtype=float)
    check_finite("simulate.ts", ts)
    available = available_quantities(models, y0)
    for name in outputs:
        check_quantity("simulate.outputs", name, available)
    if stop is not None:
        check_quantity("simulate.stop.quantity", stop.quantity, available)
    if not isinstance(ts, jax.core.Tracer) and (np.any(np.diff(np.asarray(ts)) < 0)):
        raise InputError("simulate.ts must be non-decreasing")
    return _solve(
        models, y0, t0, t1, ts, stop, tuple(outputs), solver or diffrax.Tsit5(), rtol, atol, max_steps,
        adjoint or diffrax.RecursiveCheckpointAdjoint(),
    )
