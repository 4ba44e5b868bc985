"""Derivatives of a whole flight, compiled once per mission structure (DESIGN 5, 7).

Every study that differentiates a mission asks one of two questions of the same flight: how do its results move
along given directions in input space (forward mode), or which input directions move given weighted sums of its
results (reverse mode). Here the directions and the weights are *data*: Program-shaped tangents and
MissionResult-shaped cotangents, :data:`DIRECTIONS` at a time (fewer are padded with zeros). So one compiled
forward program (:func:`flight_jvp`) and one reverse program (:func:`flight_vjp`) per mission structure serve
targeting, optimisation, sensitivities and the tests alike, whatever they vary and whatever they read: what a study
varies enters only through its directions (:func:`directions`, the derivative of its ``program_of(x)``: small
and cheap), what it reads only through the chain rule on the results (:func:`output_jacobian`, also small). A
Jacobian compiled around each study's own varies and outputs would repeat the whole flight's tracing, which no
compilation cache removes.

The flight differentiated is the one on a recorded step sequence (:func:`~.trajectory.record_steps`,
:class:`~.trajectory.StepRecord`), so that forward mode, reverse mode and finite differences all see one discrete
flight. Derivatives are those of the float leaves of the Program (``eqx.is_inexact_array``); the integer and
boolean leaves (the event log's indices, status, masks) are carried along undifferentiated.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._config import require_float64
from .._export_cache import traced_once
from .program import Program
from .trajectory import MissionResult, StepRecord, _run

DIRECTIONS = 8
"""Tangent directions (forward) or cotangents (reverse) per compiled call: fewer are padded with zeros, more take
several calls. A study with up to 8 varies, or up to 8 outputs, differentiates in one pass."""


def _split(tree):
    return eqx.partition(tree, eqx.is_inexact_array)


def _summaries(result):
    return result.log.summary_minus, result.log.summary_plus


def _flight(diff, rest, record, adjoint):
    """The flight on ``record``'s steps as a function of the Program's float leaves, with the models in force at
    every event logged: ``(differentiated part of the result, the rest)``. The logged summaries are in the rest: a
    study reads a logged quantity from the logged state and models instead
    (:func:`~.trajectory.summary_value`), because here every output's cotangent is data, and a zero cotangent
    times the infinite partial of a quantity where it is singular (the Mach number without an atmosphere, the
    inclination of an equatorial orbit) is NaN."""
    return _hold(_run(eqx.combine(diff, rest), None, adjoint, record, True)[0])


def _hold(result):
    """``(the differentiated part of result, the rest)``: the float leaves but the logged summaries, and the rest
    with the summaries (:func:`_result` puts them back together)."""
    differentiated, other = _split(eqx.tree_at(_summaries, result, ({}, {})))
    return differentiated, (other, _summaries(result))


def _result(differentiated, aux):
    other, summaries = aux
    return eqx.tree_at(_summaries, eqx.combine(differentiated, other), summaries)


def replay(program: Program, record: StepRecord) -> MissionResult:
    """The flight on ``record``'s steps, with the models in force at every event logged: the flight that
    :func:`flight_jvp` and :func:`flight_vjp` differentiate."""
    require_float64()
    return _REPLAY(program, None, diffrax.RecursiveCheckpointAdjoint(), record, True)[0]


@eqx.filter_jit
def _jvp(diff, rest, record, tangents):
    def push(tangent):
        return jax.jvp(lambda d: _flight(d, rest, record, diffrax.ForwardMode()), (diff,), (tangent,), has_aux=True)

    return jax.vmap(push, out_axes=(None, 0, None))(tangents)


@eqx.filter_jit
def _vjp(diff, rest, record, cotangents):
    primal, pull, aux = jax.vjp(lambda d: _flight(d, rest, record, diffrax.RecursiveCheckpointAdjoint()), diff,
                                has_aux=True)
    return primal, jax.vmap(lambda c: pull(c)[0])(cotangents), aux


_REPLAY = traced_once("derivatives.replay", _run)
_JVP = traced_once("derivatives.flight_jvp", _jvp)
_VJP = traced_once("derivatives.flight_vjp", _vjp)
"""The shared programs, each traced once per mission structure across processes while a compilation cache is on
(:mod:`flightsim_jax._export_cache`)."""


def _pad(stacked):
    """Pad the leading axis of every array leaf with zeros to :data:`DIRECTIONS`."""
    return jax.tree.map(lambda a: jnp.concatenate([a, jnp.zeros((DIRECTIONS - a.shape[0],) + a.shape[1:], a.dtype)]),
                        stacked)


def _in_chunks(compiled, program, record, stacked):
    """``compiled(diff, rest, record, chunk)`` over ``stacked`` (leading axis) :data:`DIRECTIONS` at a time, the last
    chunk padded with zeros: ``(result, the per-direction outputs, padding dropped)``."""
    require_float64()
    diff, rest = _split(program)
    count = jax.tree.leaves(stacked)[0].shape[0]
    parts, primal = [], None
    for start in range(0, count, DIRECTIONS):
        n = min(DIRECTIONS, count - start)
        primal_f, out, aux = compiled(diff, rest, record, _pad(jax.tree.map(lambda a: a[start:start + n], stacked)))
        parts.append(jax.tree.map(lambda a: a[:n], out))
        primal = _result(primal_f, aux)
    return primal, jax.tree.map(lambda *a: jnp.concatenate(a), *parts)


def flight_jvp(program: Program, record: StepRecord, tangents) -> tuple[MissionResult, MissionResult]:
    """The flight on ``record``'s steps at ``program``, and its tangents along each of ``tangents``: a pytree of the
    Program's float leaves (``eqx.filter(program, eqx.is_inexact_array)``'s structure) with a leading axis of
    directions. Returns ``(result, tangents)``: the tangents are those of the result's float leaves but the logged
    summaries (None elsewhere), with the same leading axis."""
    return _in_chunks(_JVP, program, record, tangents)


def flight_vjp(program: Program, record: StepRecord, cotangents) -> tuple[MissionResult, Program]:
    """The flight on ``record``'s steps at ``program``, and the pull-back of each of ``cotangents`` (pytrees shaped
    like :func:`flight_jvp`'s tangents, with a leading axis) to the Program's float leaves (leading axis kept): one
    reverse pass per :data:`DIRECTIONS` cotangents. Every output's cotangent is back-propagated (they are data), so
    one program serves every study, whatever it reads (compile costs: ``benchmarks/README.md``)."""
    return _in_chunks(_VJP, program, record, cotangents)


@eqx.filter_jit
def evaluate_at(fn: Callable, x):
    """``fn(x)``, compiled (once per ``fn`` structure): e.g. a study's ``program_of`` at its variables."""
    return fn(x)


@eqx.filter_jit
def directions(program_of: Callable, x):
    """The Program's float leaves moved by each unit step of ``x``: ``d program_of(x) / d x_j`` for every j, stacked
    on a leading axis (``program_of``: scaled study variables -> Program, e.g. a deck-path resolution)."""
    def along(e):
        return jax.jvp(lambda z: _split(program_of(z))[0], (x,), (e,))[1]

    return jax.vmap(along)(jnp.eye(x.shape[0], dtype=x.dtype))


def _outputs(outputs_of, result):
    """``(differentiated part of result, outputs_of as a function of it)``, split as :func:`_flight` splits."""
    differentiated, aux = _hold(result)
    return differentiated, lambda d: outputs_of(_result(d, aux))


@eqx.filter_jit
def _output_jvp(outputs_of, result, tangents):
    diff, of = _outputs(outputs_of, result)
    return jax.vmap(lambda t: jax.jvp(of, (diff,), (t,))[1])(tangents)


@eqx.filter_jit
def _output_cotangents(outputs_of, result):
    diff, of = _outputs(outputs_of, result)
    value, pull = jax.vjp(of, diff)
    return jax.vmap(lambda c: pull(c)[0])(jnp.eye(value.shape[0], dtype=value.dtype))


@jax.jit
def _contract(pulled, moved):
    """``J[i, j] = <pulled_i, moved_j>`` summed over every leaf."""
    terms = jax.tree.map(lambda p, m: jnp.einsum("i...,j...->ij", p, m), pulled, moved)
    return sum(jax.tree.leaves(terms))


def output_jacobian(program_of: Callable, x, outputs_of: Callable, record: StepRecord, mode: str):
    """``d outputs_of(flight(program_of(x))) / d x`` for the flight on ``record``'s steps: ``(J (m, n), the replayed
    flight's result)``. ``program_of(x) -> Program`` and ``outputs_of(result) -> (m,)`` are pure JAX functions; pass
    them as ``jax.tree_util.Partial`` of module-level functions (or equinox Modules), so that their small programs
    compile once too. ``mode`` ``"forward"``: one tangent per column of x; ``"reverse"``: one cotangent per output,
    linearised at the replayed flight (its forward run is compiled once per mission as well). Both go through the
    shared compiled flight programs (:func:`flight_jvp`, :func:`flight_vjp`)."""
    x = jnp.asarray(x, dtype=float)
    program = evaluate_at(program_of, x)
    moved = directions(program_of, x)
    if mode == "forward":
        result, tangents = flight_jvp(program, record, moved)
        jac = _output_jvp(outputs_of, result, tangents).T
    elif mode == "reverse":
        replayed = replay(program, record)
        result, pulled = flight_vjp(program, record, _output_cotangents(outputs_of, replayed))
        jac = _contract(pulled, moved)
    else:
        raise ValueError(f"mode: expected 'forward' or 'reverse', got {mode!r}")
    return np.asarray(jac), result
