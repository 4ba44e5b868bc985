"""Benchmark: the bundled four-stage mission flown by a dispersed population (issue 7), under ``jax.vmap``.

Usage (from the repository root)::

    python benchmarks/bench_population.py [--deck four_stage.toml] [--samples 2000] [--chunk 1000] [--seed 7]

Dispersions (normal, 3-sigma; ``flightsim_jax.analysis.POPULATION_3SIGMA``) on every stage: vacuum thrust
±2 %, Isp ±1 %, dry masses ±1 %, propellant loads ±0.5 %; the launch-stack drag coefficient table ±10 %; the
atmosphere density ±10 %. Sample ``i`` draws from ``fold_in(PRNGKey(seed), i)``
(:func:`flightsim_jax.analysis.population_factors`), applied by :func:`~flightsim_jax.analysis.disperse_population`
inside ``jax.jit(jax.vmap(...))`` (no recompile per sample). The output grid is off (``output.dt = 0``).

Reported: the fraction of samples that reach a parking orbit with both apsides within 5 km of 185 km
(altitudes above the equatorial radius, at t⁺ of E5), the apsis distribution (percentiles), every other
sample's reason (executive status, or stage-3 burnout before the guidance cut-off, or an orbit off target),
solver steps per phase (median and max over the population; under ``vmap`` each phase costs its slowest
member), and trajectories per second (steady state: every chunk run once with the program compiled beforehand,
results fetched). The load average is printed with every timing: the machine is shared. Last line:
``BENCH_SUMMARY {...}`` (JSON, as the other benchmarks; ``benchmarks/_common.py``).
"""

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import jax  # noqa: E402
import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.analysis import POPULATION_3SIGMA, disperse_population, population_factors  # noqa: E402
from flightsim_jax.executive.trajectory import STATUS, run_mission  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402

from _common import (compile_timed, finish, load, report_environment, row, row_compile,  # noqa: E402
                     row_steps_per_phase, steps_per_phase)

PARKING = 185.0e3  # [m]
WINDOW = 5.0e3  # [m]
PERCENTILES = (0, 0.15, 2.5, 50, 97.5, 99.85, 100)


def load_program(deck):
    """The deck (a path, or the name of a bundled deck) compiled with the output grid off."""
    path = Path(deck) if Path(deck).exists() else resources.files("flightsim_jax").joinpath(f"missions/{deck}")
    spec = load_deck(path)
    spec = spec.without_output_grid()
    return build_mission(spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--deck", default="four_stage.toml", help="a deck file, or the name of a bundled deck")
    ap.add_argument("--samples", type=int, default=2000, help="population size (a multiple of --chunk)")
    ap.add_argument("--chunk", type=int, default=1000, help="samples per compiled, vmapped call")
    ap.add_argument("--seed", type=int, default=7, help="root PRNG seed of population_factors")
    args = ap.parse_args()
    if args.samples % args.chunk:
        raise SystemExit("--samples must be a multiple of --chunk")
    wall_start = time.perf_counter()
    env = report_environment()
    program = load_program(args.deck)
    names = program.layout.event_names
    n_stages = int(np.asarray(program.models.mass.dry_masses).shape[0])
    print(f"\nPopulation: deck {args.deck}, {args.samples} samples in chunks of {args.chunk}, seed {args.seed}; "
          "3-sigma " + ", ".join(f"{k} {100 * v:g} %" for k, v in POPULATION_3SIGMA.items()))
    chunks = [population_factors(args.seed, args.chunk, n_stages, first=s) for s in range(0, args.samples, args.chunk)]
    compiled, trace_s, compile_s = compile_timed(jax.vmap(lambda f: run_mission(disperse_population(program, f))),
                                                 chunks[0])
    row_compile(trace_s, compile_s)
    row("  load average after compile", load())
    start = time.perf_counter()
    results = [jax.device_get(compiled(c)) for c in chunks]  # compiled already: steady state
    wall = time.perf_counter() - start
    res = jax.tree.map(lambda *xs: np.concatenate(xs), *results)
    fac = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *chunks)
    n = args.samples
    index = np.asarray(res.log.index)  # (n, slots)
    k5 = names.index("E5")
    slot5 = np.argmax(index == k5, axis=1)
    has5 = np.any(index == k5, axis=1)
    rows = np.arange(n)
    apo = np.asarray(res.log.summary_plus["apoapsis_altitude"])[rows, slot5]
    peri = np.asarray(res.log.summary_plus["periapsis_altitude"])[rows, slot5]
    status = np.asarray(res.status)
    ok = has5 & (status == 0) & (np.abs(apo - PARKING) < WINDOW) & (np.abs(peri - PARKING) < WINDOW)
    # stage-3 burn-out before cut-off: mass at E5 t- at the dispersed burn-out mass of stage 3
    dry = np.asarray(program.models.mass.dry_masses) * fac.dry_mass
    prop = np.asarray(program.models.mass.propellant_masses) * fac.propellant
    burnout3 = float(program.models.mass.payload_mass) + dry[:, 2:].sum(1) + prop[:, 3:].sum(1)
    m5 = np.asarray(res.log.minus.m)[rows, slot5]
    burnt = has5 & (m5 - burnout3 < 1.0)
    row(f"success (both apsides within {WINDOW / 1e3:.0f} km of {PARKING / 1e3:.0f} km at E5+)",
        f"{ok.sum()} / {n} = {100 * ok.mean():.2f} %")
    failures = {}
    for code in sorted(set(status[~ok].tolist())):
        sel = (~ok) & (status == code)
        failures[STATUS[int(code)]] = dict(count=int(sel.sum()), stage3_burnout=int(np.sum(sel & burnt)),
                                          no_e5=int(np.sum(sel & ~has5)))
        row(f"  not on target, status {code} ({STATUS[int(code)]}): count; stage-3 burn-out before cut-off; no E5",
            f"{sel.sum()}; {np.sum(sel & burnt)}; {np.sum(sel & ~has5)}")
    row("apsides at E5+ [km], percentiles", " ".join(f"{x:>9g}" for x in PERCENTILES))
    apsides = {}
    for label, v in (("apoapsis", apo), ("periapsis", peri)):
        pct = np.percentile(v[has5], PERCENTILES) if has5.any() else np.full(len(PERCENTILES), np.nan)
        apsides[label] = dict(percentiles_m=pct.tolist(), mean_minus_185km_m=float(np.mean(v[has5] - PARKING)),
                              std_m=float(np.std(v[has5])))
        row(f"  {label}", " ".join(f"{x / 1e3:9.3f}" for x in pct))
        row(f"  {label} - 185 km: mean; std [m]", f"{apsides[label]['mean_minus_185km_m']:.1f}; "
            f"{apsides[label]['std_m']:.1f}")
    steps = np.asarray(res.log.steps)
    table = steps_per_phase(names, index, steps)
    row_steps_per_phase(table)
    row("solver steps per mission: median / max", f"{np.median(steps.sum(1)):.0f} / {steps.sum(1).max()}")
    row("steps a chunk pays (sum over slots of its maximum), costliest chunk",
        f"{max(int(np.asarray(r.log.steps).max(axis=0).sum()) for r in results)}")
    rate = n / wall
    row(f"trajectories per second (steady state, {len(chunks)} chunk(s), {wall:.1f} s)", f"{rate:,.1f}")
    row("  load average after the run", load())
    row("total wall time of this script [s]", f"{time.perf_counter() - wall_start:.0f}")
    finish("bench_population", env, dict(
        deck=args.deck, samples=n, chunk=args.chunk, seed=args.seed, three_sigma=POPULATION_3SIGMA,
        success_fraction=float(ok.mean()), failures=failures, apsides_e5_plus=apsides, steps_per_phase=table,
        steps_per_mission=dict(median=float(np.median(steps.sum(1))), max=int(steps.sum(1).max())),
        rate=rate, compile_s=trace_s + compile_s))


if __name__ == "__main__":
    main()
