"""Benchmark: linear covariance of the four-stage mission against its Monte Carlo (issue 8, item 4).

Usage (from the repository root)::

    python benchmarks/bench_lincov.py [--deck four_stage.toml] [--samples 2000] [--chunk 500] [--seed 7]

The population is issue 7's (``flightsim_jax.analysis.POPULATION_3SIGMA``, normal, 3σ): every stage's vacuum
thrust ±2 % and Isp ±1 %, dry masses ±1 %, propellant loads ±0.5 %, the drag coefficient table ±10 % (one factor
for the whole table), the atmosphere density ±10 %.

* Monte Carlo: ``population_factors`` / ``disperse_population`` (the hand-written dispersion of issue 7, not the
  deck-path resolver), flown under ``jax.jit(jax.vmap(...))``.
* LinCov: the same dispersions as deck paths (``events.E1.propulsion.thrust_vac``, ``events.E1.mass.dry_masses``,
  ``tables.cd_launch.values`` with a rank-one covariance, ``events.E1.atmosphere.density_scale`` …), resolved by
  ``flightsim_jax.studies.paths`` and propagated by ``flightsim_jax.studies.lincov`` in one ``jacfwd`` call.

Reported for the parking-orbit insertion (E5 t⁺), the final orbit and event times: the Monte Carlo σ (with its
standard error ≈ σ/√(2N)), the LinCov σ, their ratio, and LinCov with the covariance of the very factors drawn
(common random numbers: what remains is nonlinearity). Times: LinCov (compile + run) against the Monte Carlo's,
and the number of samples the Monte Carlo needs for its σ to have LinCov's measured accuracy. Last line:
``BENCH_SUMMARY {...}``.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from flightsim_jax.analysis import POPULATION_3SIGMA, disperse_population, population_factors  # noqa: E402
from flightsim_jax.executive.trajectory import run_mission  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from flightsim_jax.studies.lincov import (LinCov, input_names, mission_outputs, output_names,  # noqa: E402
                                         outputs_function)
from flightsim_jax.studies.paths import resolve  # noqa: E402

from _common import (compile_timed, deck_path, finish, load, report_environment, row, row_compile,  # noqa: E402
                     steady_state)

OUTPUTS = ("E5.plus.apoapsis_altitude", "E5.plus.periapsis_altitude", "E5.plus.inclination", "E5.time",
           "E5.plus.mass", "E9.time", "final.semi_major_axis", "final.eccentricity", "final.inclination",
           "final.apoapsis_altitude", "final.periapsis_altitude")
NONLINEAR = {
    "E5.plus.apoapsis_altitude": "the parking orbit is circular to ~1e-5: the apoapsis a(1 + |e|) has the kink of |e| "
                                 "inside the dispersion (the periapsis, a(1 - |e|), is on the smooth side)",
    "final.semi_major_axis": "E9 fires on it: its sigma is the cut-off root finding's, not the dispersions'",
}
ENGINE_EVENTS = ("E1", "E3", "E4", "E6")  # where each stage's engine is set (stage 0..3)


def deck_with_density_input(path):
    """The deck, output grid off, with ``density_scale = 1`` given at E1 (so that it has a deck path)."""
    spec = load_deck(path)
    spec = spec.without_output_grid()
    events = list(spec.events)
    e1 = events[0]
    atm = e1.inputs["atmosphere"]
    inputs = {**e1.inputs, "atmosphere": dataclasses.replace(atm, params={**atm.params, "density_scale": 1.0})}
    events[0] = dataclasses.replace(e1, inputs=inputs)
    return dataclasses.replace(spec, events=tuple(events))


def population_inputs(spec):
    """Deck paths and their covariance (deck units) equal to POPULATION_3SIGMA's normal factors."""
    from flightsim_jax.studies.paths import deck_value

    s = {k: v / 3.0 for k, v in POPULATION_3SIGMA.items()}
    paths, blocks = [], []
    for e in ENGINE_EVENTS:
        for field, key in (("thrust_vac", "thrust"), ("isp_vac", "isp")):
            path = f"events.{e}.propulsion.{field}"
            paths.append(path)
            blocks.append(np.atleast_2d((s[key] * deck_value(spec, path)) ** 2))
    for field, key in (("dry_masses", "dry_mass"), ("propellant_masses", "propellant")):
        path = f"events.E1.mass.{field}"
        paths.append(path)
        blocks.append(np.diag((s[key] * deck_value(spec, path)) ** 2))
    cd = deck_value(spec, "tables.cd_launch.values")
    paths.append("tables.cd_launch.values")
    blocks.append(s["cd"] ** 2 * np.outer(cd, cd))  # one factor for the whole table: rank one
    paths.append("events.E1.atmosphere.density_scale")
    blocks.append(np.atleast_2d(s["density"] ** 2))
    n = sum(b.shape[0] for b in blocks)
    cov, i = np.zeros((n, n)), 0
    for b in blocks:
        cov[i:i + b.shape[0], i:i + b.shape[0]] = b
        i += b.shape[0]
    return paths, cov


def factors_as_inputs(lc, fac, n_stages):
    """The deck-unit inputs of each Monte Carlo sample (in LinCov's input order) from its factors."""
    x = np.tile(lc.input_nominal, (fac.thrust.shape[0], 1))
    col = 0
    for stage in range(n_stages):
        x[:, col] *= fac.thrust[:, stage]
        x[:, col + 1] *= fac.isp[:, stage]
        col += 2
    x[:, col:col + n_stages] *= fac.dry_mass
    col += n_stages
    x[:, col:col + n_stages] *= fac.propellant
    col += n_stages
    n_cd = len([nm for nm in lc.input_names if nm.startswith("tables.cd_launch")])
    x[:, col:col + n_cd] *= fac.cd[:, None]
    col += n_cd
    x[:, col] *= fac.density
    return x


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--deck", default="four_stage.toml")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=500)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    env = report_environment()
    spec = deck_with_density_input(deck_path(args.deck))
    program = build_mission(spec)  # as bench_population's, with density_scale = 1 given (no numerical change)
    n_stages = int(np.asarray(program.models.mass.dry_masses).shape[0])

    t0 = time.perf_counter()
    paths, cov = population_inputs(spec)
    resolution = resolve(spec, paths)
    resolve_s = time.perf_counter() - t0
    x0 = jnp.concatenate([jnp.reshape(v, -1) for v in resolution.nominal_values()])
    jac_fn, trace_j, compile_j = compile_timed(jax.jacfwd(outputs_function(program, resolution), has_aux=True), x0)
    (jac, nominal), jac_run_s = steady_state(jac_fn, (x0,), repeats=2)
    lc = LinCov(resolution.paths, input_names(resolution), np.asarray(x0), cov,
                output_names(program.layout.event_names), np.asarray(nominal), np.asarray(jac))
    lincov_s = resolve_s + trace_j + compile_j + jac_run_s
    row(f"LinCov: {len(lc.input_names)} inputs, {len(lc.names)} outputs")
    row("  resolve the deck paths [s]", f"{resolve_s:.1f}")
    row_compile(trace_j, compile_j)
    row("  Jacobian run (steady state) [s]", f"{jac_run_s:.2f}")
    row("  load average", load())

    chunks = [population_factors(args.seed, args.chunk, n_stages, first=s) for s in range(0, args.samples, args.chunk)]
    fly = jax.vmap(lambda f: mission_outputs(program, run_mission(disperse_population(program, f))))
    compiled, trace_s, compile_s = compile_timed(fly, chunks[0])
    start = time.perf_counter()
    y = np.concatenate([np.asarray(compiled(c)) for c in chunks])
    mc_run_s = time.perf_counter() - start
    fac = jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *chunks)
    rate = args.samples / mc_run_s
    row(f"Monte Carlo: {args.samples} samples; compile [s]; run [s]; samples/s",
        f"{trace_s + compile_s:.1f}; {mc_run_s:.1f}; {rate:.1f}")
    row("  load average", load())

    ok = np.all(np.isfinite(y[:, [lc.index(n) for n in OUTPUTS]]), axis=1)
    print("\nNot expected to agree:\n" + "\n".join(f"  {k}: {v}" for k, v in NONLINEAR.items()))
    x = factors_as_inputs(lc, fac, n_stages)
    print(f"\n{'output':<28} {'MC sigma':>12} {'+-':>9} {'LinCov':>12} {'ratio':>7} {'CRN ratio':>9}")
    figures, crn_gaps = {}, []
    s_x = np.cov(x[ok].T)
    for name in OUTPUTS:
        i = lc.index(name)
        mc = float(np.std(y[ok, i], ddof=1))
        lin = lc.sigma(name)
        crn = float(np.sqrt(lc.jacobian[i] @ s_x @ lc.jacobian[i]))
        if name not in NONLINEAR:
            crn_gaps.append(abs(mc / crn - 1))
        figures[name] = dict(mc_sigma=mc, mc_se=mc / np.sqrt(2 * ok.sum()), lincov_sigma=lin, ratio=lin / mc,
                             crn_ratio=crn / mc)
        print(f"{name:<28} {mc:>12.5g} {mc / np.sqrt(2 * ok.sum()):>9.2g} {lin:>12.5g} {lin / mc:>7.3f} {crn / mc:>9.4f}")
    worst = max(crn_gaps)
    needed = int(np.ceil(0.5 / max(worst, 1e-6) ** 2))
    row("\nsamples used (finite outputs)", f"{ok.sum()} / {args.samples}")
    row("worst |MC / LinCov(CRN) - 1| (nonlinearity), outputs not listed above", f"{worst:.3g}")
    row("Monte Carlo samples for a sigma that accurate (1/sqrt(2N))", f"{needed}")
    row("  their time at the measured rate + the compile [s], against LinCov's",
        f"{needed / rate + trace_s + compile_s:.0f} vs {lincov_s:.0f}")
    finish("bench_lincov", env, dict(samples=args.samples, finite=int(ok.sum()), lincov_s=lincov_s,
                                     lincov_resolve_s=resolve_s, lincov_compile_s=trace_j + compile_j,
                                     lincov_run_s=jac_run_s,
                                     mc_compile_s=trace_s + compile_s, mc_run_s=mc_run_s, mc_rate=rate,
                                     outputs=figures, worst_crn_gap=worst, mc_samples_for_same_accuracy=needed))


if __name__ == "__main__":
    main()
