"""The tracking table of a mission run: per station, on the output grid, true and measured values."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .deck import TABLE_QUANTITIES
from .radar import MEASURED, GroundRadar, measure

COLUMNS = ("time", "visible", *TABLE_QUANTITIES[1:], *(f"measured_{q}" for q in MEASURED))
"""The columns of a station's table: time [s], visible [-], range [m], azimuth [rad], elevation [rad], range rate
[m/s], and the measured range, azimuth, elevation and range rate (``nan`` where not visible)."""


def stations(program):
    """The tracking slot's :class:`GroundRadar` of ``program``, or ``None`` when the mission has no stations."""
    radar = program.models.tracking
    return radar if isinstance(radar, GroundRadar) else None


def tracking_table(program, result) -> dict:
    """``{station: {column: (n,) array}}`` on the output grid (:data:`COLUMNS`, SI units, radians), or ``{}``
    without stations or output grid. The measured values are :func:`~flightsim_jax.tracking.radar.measure`'s, with
    the noise of ``program.key``. Past the end of the flight every value is ``nan``. Traceable (``jit``, ``vmap``,
    ``grad`` over the program and the result)."""
    radar = stations(program)
    if radar is None or not all(f"tracking.{n}.range" in result.history for n in radar.names):
        return {}
    true = {n: {q: result.history[f"tracking.{n}.{q}"] for q in TABLE_QUANTITIES} for n in radar.names}
    measured = measure(radar, program.key, result.grid, true)
    return {n: {"time": jnp.where(jnp.isnan(true[n]["range"]), jnp.nan, result.grid), **true[n],
                **{f"measured_{q}": measured[n][q] for q in MEASURED}} for n in radar.names}


_tracking_table_jit = eqx.filter_jit(tracking_table)


def tracking_table_numpy(program, result) -> dict:
    """:func:`tracking_table` (compiled) as NumPy arrays, rows up to the end of the flight (for writers)."""
    if stations(program) is None:
        return {}
    res = jax.device_get(result)
    keep = np.asarray(res.grid) <= float(res.t_final)
    table = jax.device_get(_tracking_table_jit(program, result))
    return {n: {c: np.asarray(table[n][c])[keep] for c in COLUMNS} for n in stations(program).names} if table else {}
