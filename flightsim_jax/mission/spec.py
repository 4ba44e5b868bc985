"""The mission profile as Python objects: the one representation both front doors build.

A TOML deck (:mod:`flightsim_jax.mission.deck`) and notebooks build the same :class:`MissionSpec`;
:func:`flightsim_jax.mission.build.build_mission` validates it and compresses it into the event-and-
module-keyed tables the executive runs (DESIGN 4.4). Units: SI, angles in radians — except that any
model parameter or initial-condition value may be given in degrees under the name ``<field>_deg``.
"""

import dataclasses
from dataclasses import dataclass, field

EVENT_CLASSES = ("ordered_primary", "ordered_secondary", "roving_primary", "roving_secondary")


@dataclass(frozen=True)
class CriterionSpec:
    """``quantity`` crosses ``target`` (``direction`` "rising" or "falling").

    With ``since`` naming an event, the quantity is measured from its value at that event (e.g.
    ``quantity="time", since="E5"`` is the time since E5; ``quantity="orbits", since="E9"`` the orbits
    completed since E9). ``scale`` [quantity units] normalises the time-to-go to O(1).
    """

    quantity: str
    target: float
    direction: str = "rising"
    scale: float = 1.0
    since: str | None = None


@dataclass(frozen=True)
class SlotInput:
    """A t⁰ input for one slot: the model to select (``None`` keeps the current one) and parameter values."""

    model: str | None = None
    params: dict = field(default_factory=dict)


@dataclass(frozen=True)
class EventSpec:
    """One event: name, class, criteria (any one fires it) and its t⁰ inputs.

    ``inputs`` maps slot name -> :class:`SlotInput`. State jumps: ``jettison`` drops the burning stage
    (the mass model's ``jettison(m)``; only a model with stages can); ``delta_mass`` [kg] removes mass; ``delta_v`` [m/s] is an impulsive
    velocity change in ``delta_v_frame``: "vnb" (along velocity, orbit normal, binormal) or "eci".
    """

    name: str
    event_class: str = "ordered_primary"
    description: str = ""
    dispersions: tuple = ()  # Monte Carlo dispersions (flightsim_jax.studies.dispersions); ignored by build_mission
    criteria: tuple = ()
    inputs: dict = field(default_factory=dict)
    jettison: bool = False
    delta_mass: float = 0.0
    delta_v: tuple = (0.0, 0.0, 0.0)
    delta_v_frame: str = "vnb"


@dataclass(frozen=True)
class OutputSpec:
    """What the information executive saves: quantities on a time grid of spacing ``dt`` [s]."""

    dt: float = 10.0
    quantities: tuple = ("altitude", "inertial_speed", "earth_relative_speed", "mass", "dynamic_pressure",
                         "air.mach", "flight_path_angle", "latitude", "longitude")


@dataclass(frozen=True)
class SolverSpec:
    """Integration settings: diffrax solver name, tolerances, step budget per phase, ``t_max`` [s], the
    latest time any phase may reach (a mission still running then ends with a status), and
    ``min_altitude`` [m]: a trajectory that falls below it ends at once with status "impact" (``None``:
    no such check, e.g. for a point Earth). ``fixed_step`` [s]: integrate with this constant step instead of
    the adaptive rtol/atol control (every batch member then takes the same steps; events are still
    root-found exactly)."""

    solver: str = "tsit5"
    rtol: float = 1e-9
    atol: float = 1e-9
    max_steps: int = 20_000
    t_max: float = 1.0e5
    min_altitude: float | None = None
    fixed_step: float | None = None


@dataclass(frozen=True)
class MissionSpec:
    """A whole mission: initial conditions, the event sequence, shared tables, outputs, solver (and the inputs of
    studies: ``dispersions``)."""

    name: str
    initial: dict
    events: tuple
    tables: dict = field(default_factory=dict)
    output: OutputSpec = field(default_factory=OutputSpec)
    solver: SolverSpec = field(default_factory=SolverSpec)
    description: str = ""
    dispersions: tuple = ()  # the deck's [[dispersions]] tables as given, or dispersion objects built in Python
    # (flightsim_jax.studies.dispersions parses and checks them: check(spec)); ignored by build_mission
    targeting: dict | None = None  # the deck's [targeting] table, as given (flightsim_jax.studies.targeting reads it)
    optimization: dict | None = None  # the deck's [optimization] table, as given (flightsim_jax.studies.optimization)
    plane: dict | None = None  # the deck's [plane] table, as given (flightsim_jax.mission.plane reads it)
    tracking: tuple = ()  # ground stations, one dict per [[tracking.stations]] entry (deck keys, deck units); checked
    # and built into the tracking slot's GroundRadar by build_mission (flightsim_jax.tracking.radar)

    def without_output_grid(self) -> "MissionSpec":
        """The mission as a study flies it: no output grid (``output.dt = 0``). Studies read the event log, and a
        mission without its grid is one structure for all of them: one compiled flight and one derivative program."""
        return dataclasses.replace(self, output=dataclasses.replace(self.output, dt=0.0))
