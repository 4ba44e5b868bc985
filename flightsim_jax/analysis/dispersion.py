"""Dispersing a compiled mission: scale parameter leaves of a :class:`Program` (no recompile; ``vmap``
over the factors for a Monte Carlo batch). :func:`disperse_population` applies the population of issue 7
(every stage's thrust, Isp, dry and propellant mass, drag coefficient, density)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..executive.program import Program
from ..executive.switch import Switch
from ..executive.trajectory import MissionResult, run_mission
from ..vehicle.propulsion import RocketEngine


def _rocket(slot_model):
    """Accessor of the RocketEngine in a propulsion slot (plain or one candidate of a Switch)."""
    if isinstance(slot_model, Switch):
        index = next(i for i, c in enumerate(slot_model.candidates) if isinstance(c, RocketEngine))
        return lambda m: m.candidates[index]
    if isinstance(slot_model, RocketEngine):
        return lambda m: m
    raise ValueError("disperse_rocket: the mission's propulsion slot has no RocketEngine")


def disperse_rocket(program: Program, thrust_factor, isp_factor, thrust_from_event: str | None = None) -> Program:
    """``program`` with the rocket's vacuum Isp scaled by ``isp_factor`` at every event, and its vacuum thrust
    scaled by ``thrust_factor`` in the inputs of ``thrust_from_event`` and later events (all events when
    ``None``; the first event's thrust lives in both ``program.models`` and ``program.table``)."""
    rocket = _rocket(program.models.propulsion)
    first = 0 if thrust_from_event is None else program.layout.event_names.index(thrust_from_event)

    def leaves(p):
        now, table = rocket(p.models.propulsion), rocket(p.table.propulsion)
        return now.thrust_vac, table.thrust_vac, now.isp_vac, table.isp_vac

    thrust_now, thrust_table, isp_now, isp_table = leaves(program)
    if first == 0:
        thrust_now = thrust_now * thrust_factor
    return eqx.tree_at(leaves, program, (thrust_now, thrust_table.at[first:].multiply(thrust_factor),
                                         isp_now * isp_factor, isp_table * isp_factor))


@eqx.filter_jit
def run_dispersed_rockets(program: Program, thrust_factors, isp_factors, thrust_from_event: str | None = None
                          ) -> MissionResult:
    """:func:`run_mission` of :func:`disperse_rocket` ``(program, thrust_factors[i], isp_factors[i],
    thrust_from_event)`` for every ``i``: one vmapped program, compiled once per mission structure, batch size and
    ``thrust_from_event``; the result has a leading batch axis."""
    return jax.vmap(lambda a, b: run_mission(disperse_rocket(program, a, b, thrust_from_event)))(thrust_factors,
                                                                                              isp_factors)


# --- the population of a dispersion study (issue 7) ---------------------------------------------------

POPULATION_3SIGMA = {"thrust": 0.02, "isp": 0.01, "dry_mass": 0.01, "propellant": 0.005, "cd": 0.10,
                     "density": 0.10}
"""Relative 3-sigma dispersions of :func:`population_factors` (normal): vacuum thrust and Isp of every stage,
dry masses, propellant loads, the launch-stack drag coefficient table, the atmosphere density [-]."""

PER_STAGE = ("thrust", "isp", "dry_mass", "propellant")


class PopulationFactors(eqx.Module):
    """Multiplicative dispersion factors [-] of one sample (leading batch axis for a population)."""

    thrust: jax.Array  # per stage, (n_stages,)
    isp: jax.Array  # per stage, (n_stages,)
    dry_mass: jax.Array  # per stage, (n_stages,)
    propellant: jax.Array  # per stage, (n_stages,)
    cd: jax.Array  # drag coefficient table values, ()
    density: jax.Array  # atmosphere density, ()


def population_factors(seed: int, n: int, n_stages: int, three_sigma: dict = POPULATION_3SIGMA,
                       first: int = 0) -> PopulationFactors:
    """Factors of samples ``first .. first + n - 1``: ``1 + (3σ / 3) N(0, 1)`` per dispersion, drawn from
    ``fold_in(fold_in(PRNGKey(seed), i), dispersion)`` (DESIGN 7: a sample reproducible alone, in any chunk;
    adding a dispersion changes no other draw)."""
    root = jax.random.PRNGKey(seed)
    names = list(POPULATION_3SIGMA)

    def one(i):
        key = jax.random.fold_in(root, i)
        draws = {}
        for j, name in enumerate(names):
            shape = (n_stages,) if name in PER_STAGE else ()
            z = jax.random.normal(jax.random.fold_in(key, j), shape, dtype=jnp.float64)
            draws[name] = 1.0 + three_sigma.get(name, 0.0) / 3.0 * z
        return PopulationFactors(**draws)

    return jax.vmap(one)(first + jnp.arange(n))


def _model_of(slot_model, cls):
    """Accessor of the ``cls`` model in a slot (plain or one candidate of a Switch), or None."""
    if isinstance(slot_model, Switch):
        for i, c in enumerate(slot_model.candidates):
            if isinstance(c, cls):
                return lambda m, i=i: m.candidates[i]
        return None
    return (lambda m: m) if isinstance(slot_model, cls) else None


def disperse_population(program: Program, f: PopulationFactors) -> Program:
    """``program`` with the population dispersions ``f`` applied (pure in the Program's leaves: jit, vmap, grad).

    * Stage ``s`` = the mass model's (:class:`StagedMass`) ``stage`` in force after each event: the rocket's
      vacuum thrust and Isp set at that event are scaled by ``f.thrust[s]``, ``f.isp[s]`` (what the engine
      delivers; the guidance models keep the nominal values they assume).
    * Dry and propellant masses of every stage scaled; the initial mass moves by the change of the liftoff mass.
    * The drag coefficient table of :class:`MachTableDrag` scaled by ``f.cd``; the density of
      :class:`US1976Atmosphere` by ``f.density`` (its ``density_scale``).
    """
    from ..environment.atmosphere import US1976Atmosphere
    from ..vehicle.aerodynamics import MachTableDrag
    from ..vehicle.mass import StagedMass

    mass = _model_of(program.models.mass, StagedMass)
    rocket = _model_of(program.models.propulsion, RocketEngine)
    if mass is None or rocket is None:
        raise ValueError("disperse_population: needs a StagedMass mass model and a RocketEngine")
    stage = np.asarray(mass(program.table.mass).stage)  # (N,) stage in force after each event
    stage0 = int(np.asarray(mass(program.models.mass).stage))
    p = program

    def scale(get, factor):
        nonlocal p
        p = eqx.tree_at(get, p, get(p) * factor)

    scale(lambda q: rocket(q.models.propulsion).thrust_vac, f.thrust[stage0])
    scale(lambda q: rocket(q.table.propulsion).thrust_vac, f.thrust[stage])
    scale(lambda q: rocket(q.models.propulsion).isp_vac, f.isp[stage0])
    scale(lambda q: rocket(q.table.propulsion).isp_vac, f.isp[stage])
    liftoff = lambda q: mass(q.models.mass).liftoff_mass()  # noqa: E731
    before = liftoff(p)
    for where in (lambda q: mass(q.models.mass), lambda q: mass(q.table.mass)):
        scale(lambda q, w=where: w(q).dry_masses, f.dry_mass)
        scale(lambda q, w=where: w(q).propellant_masses, f.propellant)
    p = eqx.tree_at(lambda q: q.y0.m, p, p.y0.m + liftoff(p) - before)
    drag = _model_of(program.models.aerodynamics, MachTableDrag)
    if drag is not None:
        scale(lambda q: drag(q.models.aerodynamics).cd.values, f.cd)
        scale(lambda q: drag(q.table.aerodynamics).cd.values, f.cd)
    atm = _model_of(program.models.atmosphere, US1976Atmosphere)
    if atm is not None:
        scale(lambda q: atm(q.models.atmosphere).density_scale, f.density)
        scale(lambda q: atm(q.table.atmosphere).density_scale, f.density)
    return p
