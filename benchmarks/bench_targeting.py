"""Benchmark: exact-derivative targeting against a GMAT-style finite-difference differential corrector (issue 9).

Usage (from the repository root)::

    python benchmarks/bench_targeting.py [--deck four_stage.toml] [--starts 100] [--seed 3] [--spread 3.0]
                                         [--costs]

Problem: the deck's ``[targeting]`` section (the bundled deck: both circles, six varies, six achieves). Starting
points: the deck's values plus, per vary, a normal draw of ``spread`` x its ``scale`` (seed fixed), the same for
both solvers.

- **AD** (:func:`flightsim_jax.studies.targeting.solve`): Newton with the Jacobian by ``jacfwd``/``jacrev``, one
  compiled ``value_and_jacobian``, at most the section's ``max_iterations``.
- **FD** (what GMAT's DifferentialCorrector does): Newton-Raphson on a forward-difference Jacobian, each vary
  perturbed by 1e-4 in its own (deck) units, full steps (least-squares / minimum-norm where not square), at most
  25 iterations, 1 + n forward runs per iteration. The forward run is the same compiled JAX program
  (``jax.jit`` of the residual, no derivatives): a performance-minded user would not re-trace it.

Converged: every achieve within its tolerance. Reported for both: success rate, iterations and mission
evaluations (median, max), wall time. ``--costs`` adds the cost of one Jacobian against one forward run
(``jacfwd``: n tangents, target <= n + 1 forward runs; ``jacrev``: one reverse pass per achieve) and their
compile times. ``--new-process`` also times the first ``value_and_jacobian`` in two new processes one after the other,
with a persistent compilation cache (as ``flightsim target`` has) that is empty for the first and filled by it for the
second: XLA's part and the exported traced programs (:mod:`flightsim_jax._export_cache`). The load average is
printed with every timing: the machine is shared. Last line: ``BENCH_SUMMARY {...}`` (JSON).
"""

import argparse
import contextlib
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.studies import targeting as tg  # noqa: E402

from _common import finish, load, report_environment, row  # noqa: E402

FD_PERTURBATION = 1e-4  # [deck units of each vary], GMAT's default
FD_MAX_ITERATIONS = 25
NEW_PROCESS = """
import sys, time
sys.path.insert(0, {root!r})
import flightsim_jax
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.studies import targeting as tg
from flightsim_jax.studies.compilation_cache import cacheable, enable_compilation_cache
import numpy as np
enable_compilation_cache({cache!r})
t = time.perf_counter()
with cacheable():
    spec = load_deck({deck!r})
    prep = tg.prepare(spec, tg.problem_from_deck(spec.targeting))
    tg.value_and_jacobian(prep, np.zeros(len(prep.paths)))
print(time.perf_counter() - t)
"""


@eqx.filter_jit
def _residual_only(x, program, c):
    return tg._residual(x, program, c, None, None)  # the adaptive flight, as the peers' correctors see it


def residual(prep, x):
    r, (achieved, status, fired) = jax.device_get(_residual_only(jnp.asarray(x, dtype=float), prep.program,
                                                                 prep.compiled))
    return np.asarray(r), int(status) == 0 and bool(fired)


def fd_corrector(prep, x0):
    """GMAT-style: forward differences of 1e-4 deck units, full Newton steps. Returns (converged, iterations,
    evaluations)."""
    scale = np.asarray(prep.compiled.scale)
    h = FD_PERTURBATION / scale  # in the scaled variable
    x = np.asarray(x0, dtype=float)
    evaluations = 0
    for k in range(FD_MAX_ITERATIONS + 1):
        r, ok = residual(prep, x)
        evaluations += 1
        if not ok or not np.all(np.isfinite(r)):
            return False, k, evaluations
        if np.all(np.abs(r) <= 1.0):
            return True, k, evaluations
        if k == FD_MAX_ITERATIONS:
            break
        jac = np.empty((r.size, x.size))
        for j in range(x.size):
            e = np.zeros_like(x)
            e[j] = h[j]
            rj, okj = residual(prep, x + e)
            evaluations += 1
            if not okj:
                return False, k, evaluations
            jac[:, j] = (rj - r) / h[j]
        x = np.clip(x + np.linalg.lstsq(jac, -r, rcond=None)[0], prep.lower, prep.upper)
    return False, FD_MAX_ITERATIONS, evaluations


def new_processes(deck, cache):
    """Seconds to the first ``value_and_jacobian`` (deck read and input processing included) in a new process with
    the persistent cache at ``cache``: once with it empty, once more with it filled by the first."""
    script = NEW_PROCESS.format(root=str(Path(__file__).resolve().parents[1]), cache=cache, deck=deck)
    return [float(subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                                 check=True).stdout.split()[-1]) for _ in range(2)]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--deck", default=str(resources.files("flightsim_jax").joinpath("missions/four_stage.toml")))
    ap.add_argument("--starts", type=int, default=100)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--spread", type=float, default=3.0, help="start spread, in units of each vary's scale")
    ap.add_argument("--costs", action="store_true", help="also time one Jacobian (both modes) vs one forward run")
    ap.add_argument("--new-process", action="store_true",
                    help="also: the first Jacobian in a process with an empty cache, then in one that finds it filled")
    ap.add_argument("--cache", help="with --new-process: this (empty) cache directory instead of a temporary one")
    args = ap.parse_args()

    env = report_environment()
    spec = load_deck(args.deck)
    prep = tg.prepare(spec, tg.problem_from_deck(spec.targeting))
    n, m = len(prep.paths), len(prep.labels)
    print(f"deck {args.deck}: {n} varies, {m} achieves, Jacobian by {prep.mode} mode; load {load()}")
    rng = np.random.default_rng(args.seed)
    starts = rng.normal(0.0, args.spread, size=(args.starts, n))
    starts = np.clip(starts, prep.lower, prep.upper)

    t = time.perf_counter()
    tg.value_and_jacobian(prep, np.zeros(n))
    row("AD: compile + first value_and_jacobian [s]", f"{time.perf_counter() - t:.1f}   (load {load()})")
    t = time.perf_counter()
    residual(prep, np.zeros(n))
    row("FD: compile + first forward run [s]", f"{time.perf_counter() - t:.1f}   (load {load()})")
    new_process_s = None
    if args.new_process:  # the processes one after another, as a user runs `flightsim target` twice
        with contextlib.ExitStack() as stack:
            cache = args.cache or stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-targeting-"))
            new_process_s = new_processes(args.deck, cache)
        row("AD: the same in a new process, cache empty [s]", f"{new_process_s[0]:.1f}   (load {load()}; deck read and "
            "input processing included)")
        row("AD: the same in the next process, cache filled [s]", f"{new_process_s[1]:.1f}   (load {load()})")

    results = {}
    for name, run in (("AD", lambda x0: tg.solve(prep, x0=x0)), ("FD", lambda x0: fd_corrector(prep, x0))):
        ok, its, evals = [], [], []
        t = time.perf_counter()
        for x0 in starts:
            out = run(x0)
            if name == "AD":
                ok.append(out.converged), its.append(len(out.iterations) - 1), evals.append(out.evaluations)
            else:
                ok.append(out[0]), its.append(out[1]), evals.append(out[2])
        wall = time.perf_counter() - t
        ok = np.asarray(ok)
        good = np.asarray(its)[ok] if ok.any() else np.asarray([np.nan])
        ev = np.asarray(evals)
        results[name] = dict(success=float(ok.mean()), iterations_median=float(np.median(good)),
                             iterations_max=float(np.max(good)), evaluations_median=float(np.median(ev)),
                             evaluations_total=int(ev.sum()), wall_s=wall)
        print(f"\n{name}: {ok.sum()}/{len(ok)} converged; iterations (converged) median {np.median(good):.0f}, max "
              f"{np.max(good):.0f}; evaluations median {np.median(ev):.0f} (total {ev.sum()}); wall {wall:.1f} s "
              f"(load {load()})")
    print("  (an AD evaluation is one run with its Jacobian; an FD evaluation one forward run)")

    costs = {}
    if args.costs:
        x = jnp.zeros(n)
        jacs = {}
        for mode in ("forward", "reverse"):
            prep_m = tg.Prepared(prep.spec, prep.program, prep.problem, prep.compiled, prep.lower, prep.upper, mode)
            t = time.perf_counter()
            jacs[mode] = tg.value_and_jacobian(prep_m, x)[1]
            c = time.perf_counter() - t
            times = []
            for _ in range(3):
                t = time.perf_counter()
                tg.value_and_jacobian(prep_m, x)
                times.append(time.perf_counter() - t)
            costs[mode] = dict(compile_s=c, run_s=statistics.median(times))
        times = []
        for _ in range(5):
            t = time.perf_counter()
            residual(prep, x)
            times.append(time.perf_counter() - t)
        fwd = statistics.median(times)
        costs["forward_run_s"] = fwd
        jf, jr = jacs["forward"], jacs["reverse"]
        nz = jr != 0.0
        gap = np.abs(jf - jr)[nz] / np.abs(jr)[nz]
        costs["jacfwd_vs_jacrev_max_relative"] = float(gap.max())
        print(f"jacfwd vs jacrev at the deck's values, relative per nonzero entry: max {gap.max():.3g}, median "
              f"{np.median(gap):.3g}; structural zeros equal: {bool(np.array_equal(jf == 0, jr == 0))}")
        print(f"\none forward run {fwd * 1e3:.0f} ms; jacfwd ({n} tangents) {costs['forward']['run_s'] * 1e3:.0f} ms = "
              f"{costs['forward']['run_s'] / fwd:.1f} forward runs (target <= {n + 1}), compile "
              f"{costs['forward']['compile_s']:.0f} s; jacrev ({m} rows) {costs['reverse']['run_s'] * 1e3:.0f} ms = "
              f"{costs['reverse']['run_s'] / fwd:.1f} forward runs, compile {costs['reverse']['compile_s']:.0f} s "
              f"(load {load()})")
    finish("bench_targeting", env, dict(deck=args.deck, starts=args.starts, spread=args.spread, seed=args.seed,
                                        results=results, costs=costs, new_process_s=new_process_s))


if __name__ == "__main__":
    main()
