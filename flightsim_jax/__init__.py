"""flightsim_jax: a generalized vehicle flight simulation program in JAX.

Importing the package turns on float64 (see :mod:`flightsim_jax._config`).
"""

from . import _config  # noqa: F401  (enables float64 before anything else is built)
from ._checks import InputError as InputError
from ._config import Float64Error as Float64Error, require_float64 as require_float64
from ._math.interp import Table1D as Table1D, Table2D as Table2D
from .dynamics import Models as Models, State as State, initial_state as initial_state
from .executive import Solution as Solution, simulate as simulate
from .mission import Criterion as Criterion, criterion as criterion

__version__ = "0.1.0"
