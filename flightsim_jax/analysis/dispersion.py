"""Dispersing a compiled mission: scale parameter leaves of a :class:`Program` (no recompile; ``vmap``
over the factors for a Monte Carlo batch)."""

import equinox as eqx

from ..executive.switch import Switch
from ..executive.program import Program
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
