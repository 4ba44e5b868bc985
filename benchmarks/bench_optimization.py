"""Benchmark: the bundled mission optimised (issue 9): maximum mass delivered to the 20 000 km circle.

Usage (from the repository root)::

    python benchmarks/bench_optimization.py [--deck four_stage.toml] [--max-iterations 40] [--jacobian forward]

Problem (built in Python from the deck's ``[targeting]`` section, so the bundled deck needs no new section):

- varies: the six targeting varies (stage-3 target radius and assumed thrust, E5 cut-off, first-burn cut-off
  apoapsis E7, second-burn ignition flight-path angle E8, second-burn cut-off semi-major axis E9) plus the pitch
  of both stage-4 burns from the velocity at ignition (``events.E6.guidance.pitch_deg``,
  ``events.E8.guidance.pitch_deg``, bounded to +-10 deg): two degrees of freedom beyond targeting;
- constraints: the six targeting achieves as equalities (parking orbit 185 km and final orbit 20 000 km circular
  at insertion, their tolerances);
- objective: maximise the mass at t⁺ of E9 (insertion into the final orbit). The mass before the stage-4 burns is
  set by the parking-orbit constraints, so this is the minimum stage-4 propellant for the transfer: each kilogram
  saved is a kilogram of payload the fixed propellant load could carry further (to first order).

SLSQP (``flightsim_jax.studies.optimization``) from the deck's values; then, on the same compiled program, the
pitch varies held at 0 by their bounds (the targeted, fixed-attitude transfer) for comparison. The deck is
read with ``pitch_deg = 0.0`` written at E6 and E8 (the default, so it flies the same). The load average is printed with every timing: the
machine is shared. Last line: ``BENCH_SUMMARY {...}`` (JSON).
"""

import argparse
import dataclasses
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script


import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.studies import optimization as op  # noqa: E402
from flightsim_jax.studies import targeting as tg  # noqa: E402
from flightsim_jax.studies import vary_achieve as va  # noqa: E402

from _common import finish, load, report_environment, row  # noqa: E402


def problem(spec, max_iterations, jacobian):
    t = tg.problem_from_deck(spec.targeting)
    pitch = tuple(va.Vary(f"events.{e}.guidance.pitch_deg", 1.0, -10.0, 10.0) for e in ("E6", "E8"))
    constraints = tuple(op.Constraint(a.quantity, a.tolerance, a.event, a.side, equal=a.desired) for a in t.achieve)
    return op.OptimizationProblem(t.vary + pitch, op.Objective((op.Term("mass", "E9", "plus"),), "maximize", 1.0),
                                  constraints, max_iterations=max_iterations, ftol=1e-6, jacobian=jacobian)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--deck", default=str(resources.files("flightsim_jax").joinpath("missions/four_stage.toml")))
    ap.add_argument("--max-iterations", type=int, default=40)
    ap.add_argument("--jacobian", default="forward", choices=("auto", "forward", "reverse"))
    args = ap.parse_args()
    env = report_environment()
    spec = load_deck(deck_with_pitch(args.deck))
    prep = op.prepare(spec, problem(spec, args.max_iterations, args.jacobian))
    print(f"{len(prep.paths)} varies, maximise mass@E9+, {len(prep.labels)} equality constraints, Jacobian by "
          f"{prep.mode} mode; load {load()}", flush=True)
    first = [True]

    def show(it):
        print(op.format_iteration(it, prep.labels, header=first[0]) + f"   (load {load()})", flush=True)
        first[0] = False

    t = time.perf_counter()
    res = op.solve(prep, callback=show)
    wall = time.perf_counter() - t
    print(f"\n{res.status_message}: {res.message}; {len(res.iterations) - 1} iterations, {res.evaluations} evaluations, "
          f"wall {wall:.0f} s (compile + first {res.compile_seconds:.0f} s); load {load()}", flush=True)
    # the targeted transfer: the same constraints, the pitch varies held at 0 (bounds [0, 0]), same compiled program
    upper = prep.upper.copy()
    upper[-2:] = 0.0
    lower = prep.lower.copy()
    lower[-2:] = 0.0
    first[0] = True
    print("\nthe same constraints with both burns along the velocity at ignition (pitch held at 0):")
    t = time.perf_counter()
    tres = op.solve(dataclasses.replace(prep, lower=lower, upper=upper), callback=show)
    twall = time.perf_counter() - t
    print(f"{tres.status_message}: {tres.message}; wall {twall:.0f} s; load {load()}")
    row("mass at E9+ [kg], deck's values (infeasible)", f"{res.iterations[0].objective:.4f}")
    row("mass at E9+ [kg], pitch 0 (targeted)", f"{tres.objective:.4f}   ({'feasible' if tres.feasible else 'INFEASIBLE'})")
    row("mass at E9+ [kg], optimised", f"{res.objective:.4f}   ({'feasible' if res.feasible else 'INFEASIBLE'}, "
        f"worst violation {res.violation:.3g} tolerances)")
    row("gain over the targeted transfer [kg]", f"{res.objective - tres.objective:.4f}")
    for p, v in zip(res.paths, res.values):
        row(f"  {p}", f"{v:.10g}")
    for c, a in zip(prep.problem.constraints, res.achieved):
        row(f"  {c.label} - desired", f"{a - c.equal:.3e}  (tolerance {c.tolerance:g})")
    finish("bench_optimization", env, dict(status=res.status, message=res.message, iterations=len(res.iterations) - 1,
                                           evaluations=res.evaluations, wall_s=wall, compile_s=res.compile_seconds,
                                           mass_optimised=res.objective, mass_pitch0=tres.objective,
                                           status_pitch0=tres.status, values=dict(zip(res.paths, map(float, res.values)))))


def deck_with_pitch(path):
    """The deck's text with ``pitch_deg = 0.0`` given at E6 and E8 (the stage-4 burns' guidance), so the pitch is a
    deck input the optimiser can vary (a study varies values the deck gives); as flown, identical (0 is the
    default). Written beside a temporary copy."""
    import re
    import tempfile

    text = Path(path).read_text()
    for name in ("E6", "E8"):
        at = text.index(f'name = "{name}"')
        m = re.compile(r'\[events\.inputs\.guidance\]\nmodel = "constant_attitude"\nq_eci_ref = "event_velocity"\n').search(
            text, at)
        text = text[:m.end()] + "pitch_deg = 0.0\n" + text[m.end():]
    out = Path(tempfile.mkdtemp(prefix="bench_opt_")) / Path(path).name
    out.write_text(text)
    return out


if __name__ == "__main__":
    main()
