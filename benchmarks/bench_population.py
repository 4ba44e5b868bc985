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
results fetched). The load average is printed with every timing: the machine is shared.
"""

import argparse
import dataclasses
import os
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.analysis import disperse_population, population_factors  # noqa: E402
from flightsim_jax.executive.trajectory import STATUS, run_mission  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402

PARKING = 185.0e3  # [m]
WINDOW = 5.0e3  # [m]


def load(deck):
    path = Path(deck) if Path(deck).exists() else resources.files("flightsim_jax").joinpath(f"missions/{deck}")
    spec = load_deck(path)
    spec = dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0))
    return build_mission(spec)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--deck", default="four_stage.toml")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    print(f"deck {args.deck}, {args.samples} samples in chunks of {args.chunk}, seed {args.seed}; "
          f"load {os.getloadavg()}", flush=True)
    program = load(args.deck)
    names = program.layout.event_names
    n_stages = int(np.asarray(program.models.mass.dry_masses).shape[0])
    run = jax.jit(jax.vmap(lambda f: run_mission(disperse_population(program, f))))
    chunks = [population_factors(args.seed, min(args.chunk, args.samples - s), n_stages, first=s)
              for s in range(0, args.samples, args.chunk)]
    start = time.perf_counter()
    compiled = run.lower(chunks[0]).compile()
    print(f"compile {time.perf_counter() - start:.1f} s, load {os.getloadavg()}", flush=True)
    if chunks[-1].cd.shape[0] != args.chunk:
        raise SystemExit("--samples must be a multiple of --chunk")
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
    print(f"\nsuccess (both apsides within {WINDOW / 1e3:.0f} km of {PARKING / 1e3:.0f} km at E5+): "
          f"{ok.sum()} / {n} = {100 * ok.mean():.2f} %")
    for code in sorted(set(status[~ok])):
        sel = (~ok) & (status == code)
        print(f"  not on target, status {code} ({STATUS[int(code)]}): {sel.sum()}, of which stage-3 burn-out before "
              f"cut-off {np.sum(sel & burnt)}, no E5 {np.sum(sel & ~has5)}")
    q = [0, 0.15, 2.5, 50, 97.5, 99.85, 100]
    fin = has5
    print("apsides at E5+ [km] percentiles " + " ".join(f"{x:g}" for x in q))
    for lab, v in (("apoapsis ", apo), ("periapsis", peri)):
        print(f"  {lab} " + " ".join(f"{x / 1e3:9.3f}" for x in np.percentile(v[fin], q)))
    print(f"  apoapsis - 185 km: mean {np.mean(apo[fin] - PARKING):.1f} m, std {np.std(apo[fin]):.1f} m; "
          f"periapsis: mean {np.mean(peri[fin] - PARKING):.1f} m, std {np.std(peri[fin]):.1f} m")
    steps = np.asarray(res.log.steps)
    print("steps per phase (phase ending at the event): median, max, max/median")
    for k, name in enumerate(names[1:], start=1):
        s = steps[index == k]
        if s.size:
            med = float(np.median(s))
            print(f"  {name:4s} fired in {s.size:5d}: median {med:7.1f}  max {s.max():6d}  "
                  f"ratio {s.max() / max(med, 1):5.2f}")
    print(f"  total steps per mission: median {np.median(steps.sum(1)):.0f}, max {steps.sum(1).max()}")
    print(f"\nrate: {n / wall:.1f} trajectories/s ({wall:.1f} s for {n}); "
          f"load {os.getloadavg()}; jax {jax.__version__}, {os.cpu_count()} cores, device {jax.devices()[0]}")


if __name__ == "__main__":
    main()
