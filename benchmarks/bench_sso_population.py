"""Benchmark: the sun-synchronous two-stage deck's dispersed population, flown as its Monte Carlo study.

Usage (from the repository root)::

    python benchmarks/bench_sso_population.py [--samples 2000] [--chunk 200] [--seed 0]

The deck's own ``[[dispersions]]`` (``two_stage_sso.toml``: thrust 3 % and Isp 1 % of both stages, dry masses 2 %,
propellant 0.5 %, drag and density 15 %, 3-sigma; payload +-5 % uniform; the wind profile 30 % per breakpoint, 1
sigma) through :func:`flightsim_jax.studies.montecarlo.run_study` into a temporary study directory, read back with
``load_dataset``.

Reported: the fraction on target (both apsides within 5 km of 500 km at t⁺ of E5, and the plane within 0.05 deg),
every other sample with its reason (executive status; stage-2 burnout: the cut-off on propellant, mass at the
dispersed burnout mass; the freeze on F4's backup, UPFG's steering turned away from v_go, when the terminal phase
is not the FREEZE seconds a freeze on t_go leaves; or an orbit off target), the distributions of the apsides, the plane error and the
propellant left (percentiles), and the solver steps of each phase (median and max: the deck requires no phase's
largest count above 3x its median). The plane error combines the inclination error at E5 with the RAAN difference
from the nominal flight at the end of flight (half an orbit later; the nodal regression over it is the same for
every sample to 1e-4 deg), ``sqrt(di^2 + (sin i dRAAN)^2)``. Last line: ``BENCH_SUMMARY {...}``.
"""

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.executive.trajectory import STATUS, run_mission  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.studies.montecarlo import load_dataset, run_study  # noqa: E402

from _common import deck_path, finish, load, report_environment, row  # noqa: E402

TARGET = 500.0e3  # [m] apsis altitudes
WINDOW = 5.0e3  # [m]
PLANE_WINDOW = 0.05  # [deg]
INCLINATION = 97.40  # [deg]
FREEZE = 8.0  # [s] F4's t_go threshold: the terminal phase's length when F4 fires on it
PERCENTILES = (0, 0.15, 2.5, 50, 97.5, 99.85, 100)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=200, help="samples per compiled call (a multiple of 4)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    wall_start = time.perf_counter()
    env = report_environment()
    spec = load_deck(deck_path("two_stage_sso.toml"))
    nominal_program = build_mission(spec.without_output_grid())
    nominal = run_mission(nominal_program)
    k_end = int(np.asarray(nominal.log.end_of_flight()))
    raan_nominal = _raan(np.asarray(nominal.log.plus.r)[k_end], np.asarray(nominal.log.plus.v)[k_end])
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        summary = run_study(spec, out, samples=args.samples, chunk=args.chunk, seed=args.seed, progress=False)
        study_s = time.perf_counter() - start
        d = load_dataset(out)
    status = np.asarray(d["status"])
    ha, hp = np.asarray(d["E5.plus.apoapsis_altitude"]), np.asarray(d["E5.plus.periapsis_altitude"])
    inclination = np.rad2deg(np.asarray(d["E5.plus.inclination"]))
    d_raan = np.rad2deg(np.angle(np.exp(1j * (np.asarray(d["final.raan"]) - raan_nominal))))
    plane = np.hypot(inclination - INCLINATION, math.sin(math.radians(INCLINATION)) * d_raan)
    apsides_ok = (np.abs(ha - TARGET) < WINDOW) & (np.abs(hp - TARGET) < WINDOW)
    ok = (status == 0) & apsides_ok & (plane < PLANE_WINDOW)
    dry_stage_2 = np.asarray(d["events.E1.mass.dry_masses[1]"])
    burnout = dry_stage_2 + np.asarray(d["events.E1.mass.payload_mass"])
    left = np.asarray(d["E5.minus.mass"]) - burnout  # propellant at the cut-off [kg]
    terminal = np.asarray(d["E5.time"]) - np.asarray(d["F4.time"])  # FREEZE s after a freeze on t_go
    n = len(status)
    print(f"\nPopulation: two_stage_sso.toml, {n} samples in chunks of {args.chunk}, seed {args.seed}; study "
          f"{study_s:.0f} s wall ({summary.samples_per_s:.1f} samples/s after compile) at load {load()}")
    row(f"on target (apsides within {WINDOW / 1e3:.0f} km of {TARGET / 1e3:.0f} km at E5+, plane within "
        f"{PLANE_WINDOW} deg)", f"{ok.sum()} / {n} = {100 * ok.mean():.2f} %")
    reasons = {}
    for i in np.flatnonzero(~ok):
        if status[i] != 0:
            why = STATUS[int(status[i])]
        elif left[i] < 1.0:
            why = "stage-2 burnout before the cut-off"
        elif abs(terminal[i] - FREEZE) > 1.0:
            why = "frozen on F4's backup (UPFG turned from v_go)"
        else:
            why = "orbit off target"
        reasons.setdefault(why, []).append(int(i))
        row(f"  sample {i}: {why}", f"E5+ {hp[i] / 1e3:.1f} x {ha[i] / 1e3:.1f} km, plane {plane[i]:.3f} deg, "
            f"E3+ {np.asarray(d['E3.plus.altitude'])[i] / 1e3:.1f} km")
    row("percentiles", " ".join(f"{x:>9g}" for x in PERCENTILES))
    distributions = {}
    for label, v, unit in (("E5+ apoapsis altitude [km]", ha / 1e3, 1), ("E5+ periapsis altitude [km]", hp / 1e3, 1),
                           ("plane error [deg]", plane, 1), ("propellant left at the cut-off [kg]", left, 1)):
        pct = np.nanpercentile(v[status == 0], PERCENTILES)
        distributions[label] = pct.tolist()
        row(f"  {label}", " ".join(f"{x:9.4g}" for x in pct))
    steps = {}
    worst_ratio = 0.0
    for name in nominal_program.layout.event_names[1:]:
        s = np.asarray(d[f"{name}.steps"])
        s = s[np.isfinite(s)]
        med, mx = float(np.median(s)), float(np.max(s))
        steps[name] = dict(median=med, max=mx)
        worst_ratio = max(worst_ratio, mx / med)
        row(f"  solver steps of the phase ending at {name}: median / max", f"{med:.0f} / {mx:.0f} ({mx / med:.2f}x)")
    row("largest step count over its median, worst phase (required <= 3)", f"{worst_ratio:.2f}")
    row("total wall time of this script [s]", f"{time.perf_counter() - wall_start:.0f}")
    finish("bench_sso_population", env, dict(samples=n, chunk=args.chunk, seed=args.seed,
                                             on_target_fraction=float(ok.mean()), failures=reasons,
                                             distributions=distributions, steps_per_phase=steps,
                                             worst_step_ratio=worst_ratio, study_s=study_s))


def _raan(r, v):
    h = np.cross(r, v)
    return math.atan2(h[0], -h[1])


if __name__ == "__main__":
    main()
