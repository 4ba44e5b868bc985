"""Batched targeting: every dispersed sample of a study retargeted under one ``vmap``.

The samples are the Monte Carlo study's (the deck's ``[[dispersions]]``, its draws and trajectory keys,
:func:`~.dispersions.sample_program`). One compiled function vmaps the single-case problem's value and Jacobian
(:func:`~.targeting.flight_residual_and_jacobian`: the dispersion resolution applied to the Program, then the varies)
over the samples; the Gauss-Newton step is ``jnp.linalg.lstsq`` under ``vmap``. The loop stays on the host with a
fixed batch: per sample, a step is accepted when the residual norm drops, else halved; a converged (or stalled, or
failed) sample freezes, and later passes evaluate it at its frozen point. Under ``vmap`` every pass costs the whole
batch, so the loop runs until the slowest sample stops, and the result reports the per-sample iteration counts and
statuses.
"""

import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import deck_error
from . import dispersions as disp
from .targeting import STATUS, Prepared, TargetingProblem, flight_residual_and_jacobian, prepare

BATCH_STATUS = {**STATUS, 1: "iteration budget spent", 2: "stalled (8 halvings of the step did not reduce the residual)"}
"""Per-sample outcomes of :func:`solve_batched` (0 converged)."""


@eqx.filter_jit
def _batched_value_and_jacobian(x, values, keys, program, c, dres, mode):
    """The residuals and Jacobians of every sample (``mode``: ``"forward"`` or ``"reverse"``, static: one compiled
    program each), each sample's Program its dispersed values and trajectory key."""
    def one(z, vals, key):
        return flight_residual_and_jacobian(z, disp.sample_program(dres, program, vals, key), c, mode)

    return jax.vmap(one)(x, values, keys)


@jax.jit
def _batched_step(jac, r):
    """Per sample: the least-squares / minimum-norm solution of ``J dx = -r`` (``jnp.linalg.lstsq``, batched) and
    the 2-norm condition number of J from the same SVD."""
    def one(j, res):
        dx, _, _, sv = jnp.linalg.lstsq(j, -res)
        return dx, sv[0] / sv[-1]

    return jax.vmap(one)(jac, r)


@dataclasses.dataclass
class BatchedTargetingResult:
    """Per sample (leading axis B): ``status`` (:data:`BATCH_STATUS`; 0 converged), ``iterations`` (accepted Newton
    steps), the final varies [deck units], achieved quantities and residuals [tolerance units], and the dispersed
    values drawn (one array per dispersed path, leading axis B). ``passes``: batched evaluations of the whole
    population (each with its Jacobians); ``active``: samples still iterating at each pass (under vmap every pass
    costs the whole batch: the loop runs until its slowest sample stops)."""

    status: np.ndarray
    iterations: np.ndarray
    values: np.ndarray
    achieved: np.ndarray
    residual: np.ndarray
    condition: np.ndarray
    dispersed: tuple
    indices: np.ndarray
    passes: int
    active: list
    paths: tuple
    labels: tuple
    dispersed_paths: tuple
    mode: str
    compile_seconds: float
    seconds: float

    @property
    def converged(self) -> np.ndarray:
        return self.status == 0


def prepare_batched(spec, problem: TargetingProblem, dispersions=None):
    """``(Prepared, DispersionSet)``: the targeting problem (:func:`prepare`) and the deck's ``[[dispersions]]`` (or
    ``dispersions``) bound to the same Program (:func:`flightsim_jax.studies.dispersions.prepare`). No compile."""
    prep = prepare(spec, problem)
    dset = disp.prepare(prep.spec, dispersions, prep.program)
    if not dset.paths:
        raise deck_error("dispersions", "missing (batched targeting retargets dispersed samples: give [[dispersions]])")
    overlap = set(dset.paths) & set(prep.paths)
    if overlap:
        raise deck_error("dispersions", f"{sorted(overlap)} both dispersed and varied by the targeting")
    return prep, dset


def solve_batched(prep: Prepared, dset, *, seed=0, indices=None, samples=None, max_passes=None,
                  max_halvings=8, callback=None) -> BatchedTargetingResult:
    """Retarget every dispersed sample (``indices``, or ``range(samples)``, of the study with root ``seed``: the
    Monte Carlo study's draws and trajectory keys, :func:`~.dispersions.sample_program`) from the deck's values, all
    under one ``vmap``.

    One compiled, vmapped :func:`~.targeting.flight_residual_and_jacobian` (``jacfwd``/``jacrev`` as
    ``prep.mode``) evaluates the whole population per pass; the Gauss-Newton step is batched (``jnp.linalg.lstsq``
    under ``vmap``). Per sample: a trial point is accepted when its residual norm drops (then a new full step from
    its Jacobian), else the step is halved (``max_halvings`` times, then "stalled"); a sample freezes once converged
    (every ``|r_i| <= 1``), stalled or failed, and its later evaluations are at its frozen point. The iteration budget: ``max_passes`` batched
    evaluations (default ``2 x max_iterations``) and ``max_iterations`` accepted steps per sample.
    ``callback(pass, active, max_abs_residual)`` after each pass."""
    if indices is None:
        indices = np.arange(int(samples))
    indices = np.asarray(indices, dtype=np.int64)
    b, n = indices.size, len(prep.paths)
    max_iterations = prep.problem.max_iterations
    max_passes = 2 * max_iterations if max_passes is None else int(max_passes)
    dispersed = jax.device_get(disp.draw(dset, seed, indices))
    values_dev = tuple(jnp.asarray(v) for v in dispersed)
    keys_dev = disp.draw_keys(seed, indices)  # each sample its Monte Carlo trajectory key (its sensors' noise)
    lower, upper = prep.lower[None, :], prep.upper[None, :]

    def evaluate(x):
        r, jac, (ach, status, fired) = jax.device_get(_batched_value_and_jacobian(
            jnp.asarray(x), values_dev, keys_dev, prep.program, prep.compiled, dset.resolution, prep.mode))
        r, jac, ach = np.asarray(r), np.asarray(jac), np.asarray(ach)
        ok = (np.asarray(status) == 0) & np.asarray(fired) & np.all(np.isfinite(r), 1) & np.all(np.isfinite(jac), (1, 2))
        return r, jac, ach, ok

    t0 = time.perf_counter()
    x = np.zeros((b, n))
    r, jac, ach, ok = evaluate(x)
    compile_s = time.perf_counter() - t0
    status = np.where(ok, -1, 3)  # -1: still iterating
    status[ok & np.all(np.abs(r) <= 1.0, axis=1)] = 0
    cost = 0.5 * np.sum(r * r, axis=1)
    step, cond = (np.asarray(a) for a in jax.device_get(_batched_step(jnp.asarray(np.where(ok[:, None, None], jac, 0.0)),
                                                                      jnp.asarray(np.where(ok[:, None], r, 0.0)))))
    iterations = np.zeros(b, dtype=int)
    halvings = np.zeros(b, dtype=int)
    active_log = [int(np.sum(status == -1))]
    passes = 1
    while np.any(status == -1) and passes < max_passes:
        active = status == -1
        x_try = np.where(active[:, None], np.clip(x + step, lower, upper), x)
        r_t, jac_t, ach_t, ok_t = evaluate(x_try)
        passes += 1
        cost_t = np.where(ok_t, 0.5 * np.sum(np.where(ok_t[:, None], r_t, 0.0) ** 2, axis=1), np.inf)
        better = active & ok_t & (cost_t < cost)
        x = np.where(better[:, None], x_try, x)
        r = np.where(better[:, None], r_t, r)
        jac = np.where(better[:, None, None], jac_t, jac)
        ach = np.where(better[:, None], ach_t, ach)
        cost = np.where(better, cost_t, cost)
        iterations += better
        new_step, new_cond = (np.asarray(a) for a in jax.device_get(_batched_step(jnp.asarray(jac), jnp.asarray(r))))
        step = np.where(better[:, None], new_step, np.where(active[:, None], 0.5 * step, step))
        cond = np.where(better, new_cond, cond)
        halvings = np.where(better, 0, halvings + (active & ~better))
        status[better & np.all(np.abs(r) <= 1.0, axis=1)] = 0
        status[(status == -1) & (halvings >= max_halvings)] = 2
        status[(status == -1) & (iterations >= max_iterations)] = 1
        active_log.append(int(np.sum(status == -1)))
        if callback:
            callback(passes, active_log[-1], float(np.max(np.abs(r))))
    status[status == -1] = 1
    deck_values = np.asarray(prep.compiled.start) + np.asarray(prep.compiled.scale) * x
    return BatchedTargetingResult(status, iterations, deck_values, ach, r, cond, tuple(dispersed), indices,
                                  passes, active_log, prep.paths, prep.labels, dset.paths, prep.mode, compile_s,
                                  time.perf_counter() - t0)


def format_batched(res: BatchedTargetingResult) -> str:
    """Summary: converged fraction, per-status counts, the distribution of accepted iterations, passes."""
    lines = [f"{int(res.converged.sum())}/{res.status.size} samples converged "
             f"({100.0 * res.converged.mean():.1f} %) in {res.passes} batched passes ({res.mode} Jacobians)"]
    for s in sorted(set(res.status.tolist())):
        lines.append(f"  status {s} ({BATCH_STATUS[s]}): {int(np.sum(res.status == s))}")
    its = res.iterations[res.converged]
    if its.size:
        counts = np.bincount(its)
        lines.append("  iterations of the converged samples: " + ", ".join(f"{k}: {c}" for k, c in enumerate(counts)
                                                                            if c) +
                     f" (median {np.median(its):.0f}, max {its.max()})")
    lines.append("  samples still iterating after each pass: " + " ".join(str(a) for a in res.active))
    return "\n".join(lines)
