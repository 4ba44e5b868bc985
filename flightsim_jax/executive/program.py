"""A compiled-ready mission: the :class:`Program` that input processing builds and the trajectory
executive runs, with its static :class:`Layout`.

Both :mod:`flightsim_jax.mission.build` (which fills it) and :mod:`flightsim_jax.executive.trajectory`
(which runs it) import it from here.
"""

import diffrax
import equinox as eqx
import jax.numpy as jnp

from ..dynamics.state import State
from ..dynamics.vector_field import Models
from . import sequencing as seq

SOLVERS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8}
"""Deck names of the explicit Runge-Kutta solvers the executive offers (``solver.solver``)."""


class Layout(eqx.Module):
    """Static structure of a compiled mission (hashable; changing it means a new compile)."""

    event_names: tuple = eqx.field(static=True)
    event_classes: tuple = eqx.field(static=True)
    criterion_event: tuple = eqx.field(static=True)  # event index of each criterion
    criterion_quantity: tuple = eqx.field(static=True)
    criterion_direction: tuple = eqx.field(static=True)
    criterion_since: tuple = eqx.field(static=True)  # reference event index or -1
    output_names: tuple = eqx.field(static=True)
    switched_slots: tuple = eqx.field(static=True)
    candidate_names: tuple = eqx.field(static=True)  # per slot: tuple of model names
    solver: str = eqx.field(static=True)  # a key of SOLVERS
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)  # step budget of each phase
    min_altitude: float | None = eqx.field(static=True)  # [m]
    fixed_step: float | None = eqx.field(static=True)  # constant step [s], or None for adaptive control
    sampled_slots: tuple = eqx.field(static=True, default=())  # slots holding a sampled-data model (DESIGN 8);
    # empty: every phase is one solve (trajectory._phase_solve), else interval by interval (executive.sampled)
    max_intervals: int = eqx.field(static=True, default=0)  # sample-interval budget of each phase
    interval_saves: int = eqx.field(static=True, default=0)  # output-grid points one sample interval saves (>= 2
    # with an output grid; an interval that would span more ends at the last of them: executive.sampled)


class Program(eqx.Module):
    """A mission ready to run: every array a leaf (dispersable under ``vmap``, differentiable)."""

    layout: Layout
    structure: seq.EventStructure
    models: Models  # the models and parameters in force after t⁰ of the first event
    table: Models  # leaves stacked over events: the value each event sets
    mask: Models  # bool leaves stacked over events: which leaves each event sets
    from_event: Models  # int leaves: FROM_EVENT code of values the event supplies itself (0: none)
    criterion_target: jnp.ndarray  # (C,)
    criterion_scale: jnp.ndarray  # (C,)
    jettison: jnp.ndarray  # (N,) bool
    delta_mass: jnp.ndarray  # (N,) [kg]
    delta_v: jnp.ndarray  # (N, 3) [m/s]
    delta_v_eci: jnp.ndarray  # (N,) bool: delta_v in ECI (else VNB)
    y0: State
    t0: jnp.ndarray  # [s]
    t_max: jnp.ndarray  # [s]
    grid: jnp.ndarray  # output grid [s]
    key: jnp.ndarray = eqx.field(default_factory=lambda: jnp.zeros(2, jnp.uint32))  # the trajectory's PRNG key
    # (raw uint32 key data, jax.random.PRNGKey layout): sampled models draw their noise from
    # fold_in(fold_in(key, slot), sample index); a Monte Carlo study gives each sample its own
