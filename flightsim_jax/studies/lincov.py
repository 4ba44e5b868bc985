"""Linear covariance analysis (DESIGN 7, "LinCov"): the covariance of the deck's normal dispersions carried
to every event's time, t⁻/t⁺ state and summary quantities, and to the final orbit, by the Jacobian of the flow
map through the events.

The Jacobian is ``jacfwd`` of the whole mission (``diffrax.ForwardMode``) with respect to the dispersed deck
inputs, resolved to Program leaves by :mod:`flightsim_jax.studies.paths`. An event's time is root-found, and
differentiating the root gives its sensitivity ``dt_e/dx = -(∂g/∂x) / (dg/dt)``; the state after the event then
carries the saltation term ``(f⁻ - f⁺) dt_e/dx`` (the vector fields before and after the event differ where a
burn starts or stops) without any special code, because the next phase starts from the differentiated event
state at the differentiated time. Linear propagation assumes that each sample fires the same events in the same
order as the nominal: a dispersion that moves a sample across a sequencing decision (a secondary event
superseded or not, a roving event that fires or not) is outside what it can represent; those outputs are
flagged by :func:`LinCov.table` when their nominal event did not fire.

Reference: Geller, "Linear covariance techniques for orbital rendezvous analysis and autonomous onboard mission
planning", J. Guidance, Control, and Dynamics 29(6), 2006 (event-triggered LinCov with the saltation term).
"""

import dataclasses
from collections.abc import Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError
from ..executive.program import Program
from ..executive.trajectory import SUMMARY, MissionResult, run_mission
from ..mission.spec import MissionSpec
from .paths import Resolution, resolve

STATE_PARTS = (("r", 3), ("v", 3), ("m", 1))
"""The parts of the state reported at each event's t⁻ and t⁺: ECI position [m], velocity [m/s], mass [kg]."""


def output_names(event_names: Sequence[str], quantities: Sequence[str] = SUMMARY) -> tuple:
    """Names of :func:`mission_outputs`, in order: per event ``E.time``, then for ``side`` in (minus, plus)
    ``E.side.r[i]``, ``E.side.v[i]``, ``E.side.m`` and ``E.side.<quantity>``; then ``final.<quantity>``."""
    names = []
    for e in event_names:
        names.append(f"{e}.time")
        for side in ("minus", "plus"):
            for part, n in STATE_PARTS:
                names.extend([f"{e}.{side}.{part}[{i}]" for i in range(n)] if n > 1 else [f"{e}.{side}.{part}"])
            names.extend(f"{e}.{side}.{q}" for q in quantities)
    names.extend(f"final.{q}" for q in quantities)
    return tuple(names)


def mission_outputs(program: Program, result: MissionResult, quantities: Sequence[str] = SUMMARY) -> jax.Array:
    """The outputs named by :func:`output_names` of one mission, as one vector: an event's values come from the
    log slot it fired in (NaN if it did not fire); ``final`` is the end of flight, t⁺ of the last event that fired
    (:meth:`~flightsim_jax.executive.trajectory.EventLog.end_of_flight`, the definition every study shares)."""
    log = result.log
    values = []
    for k in range(len(program.layout.event_names)):
        fired = log.slot_of(k)[1]
        values.append(jnp.where(fired, result.event_time[k], jnp.nan)[None])
        for side in ("minus", "plus"):
            state, summary, _ = log.at(k, side)
            for part, _ in STATE_PARTS:
                values.append(jnp.where(fired, jnp.reshape(getattr(state, part), -1), jnp.nan))
            values.append(jnp.where(fired, jnp.stack([summary[q] for q in quantities]), jnp.nan))
    _, summary, _ = log.at(-1, "plus")
    values.append(jnp.stack([summary[q] for q in quantities]))
    return jnp.concatenate(values)


@dataclasses.dataclass(frozen=True)
class LinCov:
    """The linear covariance of a mission's outputs.

    ``paths`` and ``input_names`` (one per flat element) name the inputs, ``input_nominal`` their deck values
    and ``input_cov`` their covariance (deck units); ``names`` and ``nominal`` the outputs
    (:func:`output_names`); ``jacobian`` is d outputs / d inputs and ``cov = J Σ Jᵀ``."""

    paths: tuple
    input_names: tuple
    input_nominal: np.ndarray
    input_cov: np.ndarray
    names: tuple
    nominal: np.ndarray
    jacobian: np.ndarray

    @property
    def cov(self) -> np.ndarray:
        """``J Σ Jᵀ``; rows of outputs not differentiable at the nominal (NaN derivatives, e.g. the inclination
        of an equatorial orbit, arccos at 1) are NaN."""
        with np.errstate(invalid="ignore"):
            return self.jacobian @ self.input_cov @ self.jacobian.T

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no output {name!r} (outputs are named like {self.names[0]!r}, "
                           f"'E5.plus.periapsis_altitude', 'final.eccentricity')") from None

    def sigma(self, name: str) -> float:
        """1σ of output ``name`` [its units]."""
        i = self.index(name)
        with np.errstate(invalid="ignore"):
            return float(np.sqrt(self.jacobian[i] @ self.input_cov @ self.jacobian[i]))

    def covariance(self, names: Sequence[str]) -> np.ndarray:
        """Covariance of the outputs ``names`` (e.g. an event's t⁺ position and velocity)."""
        rows = self.jacobian[[self.index(n) for n in names]]
        return rows @ self.input_cov @ rows.T

    def table(self, names: Sequence[str]) -> str:
        """Nominal and 1σ of ``names``, with the input contributing most to each."""
        lines = [f"{'output':<36} {'nominal':>16} {'1 sigma':>14}  largest contributor"]
        for name in names:
            i = self.index(name)
            share = self.jacobian[i] * np.sqrt(np.diag(self.input_cov))
            top = int(np.nanargmax(np.abs(share))) if np.any(np.isfinite(share)) else 0
            note = ("  (event did not fire at the nominal)" if not np.isfinite(self.nominal[i]) else
                    "  (not differentiable at the nominal)" if not np.all(np.isfinite(self.jacobian[i])) else "")
            lines.append(f"{name:<36} {self.nominal[i]:>16.6g} {self.sigma(name):>14.6g}  {self.input_names[top]}{note}")
        return "\n".join(lines)


def input_names(resolution: Resolution) -> tuple:
    """One name per flat input element: the path, with ``[i]`` for the elements of an array value."""
    out = []
    for path, shape in zip(resolution.paths, resolution.shapes):
        size = int(np.prod(shape))
        out.extend([path] if shape == () else [f"{path}[{i}]" for i in range(size)])
    return tuple(out)


def outputs_function(program: Program, resolution: Resolution, quantities: Sequence[str] = SUMMARY):
    """``x -> (outputs, outputs)``: the mission's :func:`mission_outputs` as a function of the resolved inputs
    flattened in the order of :func:`input_names` (deck units), flown with ``diffrax.ForwardMode`` so that
    ``jax.jacfwd(..., has_aux=True)`` of it gives the Jacobian and the nominal outputs in one call."""
    shapes = resolution.shapes
    sizes = [int(np.prod(s)) for s in shapes]

    def outputs(x):
        values, start = [], 0
        for shape, size in zip(shapes, sizes):
            values.append(jnp.reshape(x[start:start + size], shape))
            start += size
        p = resolution.apply(program, values)
        y = mission_outputs(p, run_mission(p, adjoint=diffrax.ForwardMode()), quantities)
        return y, y

    return outputs


def flow_jacobian(program: Program, resolution: Resolution, quantities: Sequence[str] = SUMMARY):
    """``(nominal outputs, d outputs / d inputs)`` at the deck's values, in one compiled forward-mode call
    (inputs flattened in the order of :func:`input_names`)."""
    x0 = np.concatenate([v.reshape(-1) for v in resolution.nominal_values()])
    jac, nominal = _flow_jacobian(program, resolution, tuple(quantities), jnp.asarray(x0))
    return np.asarray(nominal), np.asarray(jac)


@eqx.filter_jit
def _flow_jacobian(program, resolution, quantities, x0):
    """Compiled once per program structure and resolution (a study and the command line share it)."""
    return jax.jacfwd(outputs_function(program, resolution, quantities), has_aux=True)(x0)


def lincov(spec: MissionSpec, paths: Sequence[str], input_cov, *, quantities: Sequence[str] = SUMMARY,
           resolution: Resolution | None = None, program: Program | None = None) -> LinCov:
    """Linear covariance of the mission ``spec`` for inputs ``paths`` (deck paths) with covariance ``input_cov``
    over their flattened elements, in deck units: a matrix, or a vector of 1σ for independent inputs."""
    from ..mission.build import build_mission

    resolution = resolution if resolution is not None else resolve(spec, paths)
    program = program if program is not None else build_mission(spec)
    names = input_names(resolution)
    cov = np.asarray(input_cov, dtype=float)
    cov = np.diag(cov**2) if cov.ndim == 1 else cov
    if cov.shape != (len(names), len(names)):
        raise ValueError(f"lincov: input_cov must be ({len(names)}, {len(names)}) or ({len(names)},) for inputs "
                         f"{list(names)}; got shape {np.shape(input_cov)}")
    if not np.allclose(cov, cov.T) or np.min(np.linalg.eigvalsh(cov)) < -1e-12 * np.max(np.abs(cov)):
        raise ValueError("lincov: input_cov must be symmetric positive semi-definite")
    nominal, jac = flow_jacobian(program, resolution, quantities)
    x0 = np.concatenate([v.reshape(-1) for v in resolution.nominal_values()])
    return LinCov(resolution.paths, names, x0, cov, output_names(program.layout.event_names, quantities), nominal, jac)


# --- the deck's dispersions as an input covariance ---------------------------------------------------


def dispersion_moments(dset) -> tuple:
    """``(mean, covariance)`` of the dispersed inputs of a :class:`~flightsim_jax.studies.dispersions.DispersionSet`
    (deck units, flattened in the order of its ``paths``): block-diagonal, each dispersion's block its exact
    ``value_moments`` (its mode applied to its distribution's moments)."""
    blocks, means = [], []
    for d, (a, b), extra in zip(dset.dispersions, dset.slices, dset.extra):
        v0 = np.concatenate([np.reshape(np.asarray(v, dtype=float), -1) for v in dset.nominal[a:b]])
        mean, cov = d.value_moments(v0, extra)
        means.append(mean)
        blocks.append(cov)
    n = sum(len(m) for m in means)
    cov, i = np.zeros((n, n)), 0
    for block in blocks:
        cov[i:i + len(block), i:i + len(block)] = block
        i += len(block)
    return np.concatenate(means), cov


def deck_lincov(spec: MissionSpec, *, quantities: Sequence[str] = SUMMARY, program: Program | None = None) -> tuple:
    """LinCov of the deck's own ``[[dispersions]]``: ``(LinCov, input mean)``, the covariance from each
    distribution's exact moments (:func:`dispersion_moments`), linearised at the deck's values. The output mean
    to first order is ``lc.nominal + lc.jacobian @ (mean - lc.input_nominal)`` (nonzero for a biased or skewed
    distribution)."""
    from .dispersions import prepare

    if not spec.dispersions:
        raise InputError("dispersions: missing (the deck has no [[dispersions]] to propagate)", field="dispersions",
                         problem="missing")
    dset = prepare(spec, program=program)
    mean, cov = dispersion_moments(dset)
    return lincov(spec, dset.paths, cov, quantities=quantities, resolution=dset.resolution, program=program), mean


def default_report_names(event_names: Sequence[str]) -> tuple:
    """What ``flightsim lincov`` prints: every event's time, then the final orbit."""
    return tuple(f"{e}.time" for e in event_names) + tuple(
        f"final.{q}" for q in ("semi_major_axis", "eccentricity", "inclination", "apoapsis_altitude",
                               "periapsis_altitude"))
