"""flightsim_jax: a generalized vehicle flight simulation program in JAX.

Where a user starts: :func:`load_deck` (a TOML mission deck) or a :class:`MissionSpec` built in Python,
:func:`build_mission` (input processing) to a :class:`Program`, :func:`run_mission` to a :class:`MissionResult`
(``jax.vmap`` it over Programs, differentiate it; :func:`record_steps` for derivatives of one discrete flight),
and the study verbs over a deck: :func:`run_study` (Monte Carlo), :func:`deck_lincov`, :func:`target`,
:func:`optimize`, :func:`sensitivities`. A single phase of given models: :func:`simulate`.

Importing the package turns on float64 (see :mod:`flightsim_jax._config`); the study verbs are imported on first
use (they bring the studies' dependencies).
"""

import importlib as _importlib

from . import _config  # noqa: F401  (enables float64 before anything else is built)
from ._checks import InputError as InputError
from ._config import Float64Error as Float64Error, require_float64 as require_float64
from ._math.interp import Table1D as Table1D, Table2D as Table2D
from .dynamics import Models as Models, State as State, initial_state as initial_state
from .executive import Solution as Solution, simulate as simulate
from .executive.program import Program as Program
from .executive.trajectory import MissionResult as MissionResult, record_steps as record_steps
from .executive.trajectory import run_mission as run_mission
from .executive.criteria import Criterion as Criterion, criterion as criterion
from .mission.build import build_mission as build_mission
from .mission.deck import load_deck as load_deck, parse_deck as parse_deck
from .mission.spec import EventSpec as EventSpec, MissionSpec as MissionSpec, SlotInput as SlotInput

__version__ = "0.1.0"

_STUDY_VERBS = {
    "run_study": "montecarlo", "load_dataset": "montecarlo", "rerun_sample": "montecarlo",
    "deck_lincov": "lincov", "target": "targeting", "optimize": "optimization", "sensitivities": "sensitivity",
}
"""Study verbs of the front door -> their module under :mod:`flightsim_jax.studies` (imported on first use)."""


def __getattr__(name):
    if name in _STUDY_VERBS:
        return getattr(_importlib.import_module(f".studies.{_STUDY_VERBS[name]}", __name__), name)
    raise AttributeError(f"module 'flightsim_jax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_STUDY_VERBS))
