"""Benchmark: what the bundled deck's flight and its shared derivative programs cost, against a base checkout.

Usage (from the repository root)::

    git worktree add /tmp/base <commit>          # the base: the commit a change starts from
    python benchmarks/bench_costs.py [--base /tmp/base] [--repeats 3]

For each checkout (this one, and ``--base`` if given), in a fresh subprocess with the compilation cache off, on the
bundled deck without its output grid (the structure every study of it compiles):

- **compile** of the forward flight, of the forward-mode program (:func:`~flightsim_jax.executive.derivatives.
  flight_jvp`'s, :data:`~flightsim_jax.executive.derivatives.DIRECTIONS` tangents) and of the reverse-mode program
  (``flight_vjp``'s, as many cotangents): trace + lower and XLA compile, CPU seconds of the process (steadier than
  wall time on a shared machine);
- **run**: the forward flight, the recording flight (``record_steps``), and the two derivative programs, each the
  fastest of ``--repeats`` calls after the first;
- **Jacobian cost in forward flights**: a forward-mode Jacobian of ``DIRECTIONS`` columns (one ``flight_jvp`` call
  and the recording flight) against ``DIRECTIONS + 1`` forward flights, its finite-difference price; a reverse-mode
  pass (one ``flight_vjp`` call and the recording flight) against 5 forward flights.

The figures of both checkouts are printed side by side with their ratios; last line ``BENCH_SUMMARY``.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from _common import finish, load, report_environment, row  # noqa: E402

PROBE = "BENCH_COSTS "
FIGURES = (("forward flight: trace + lower [CPU s]", "fwd_trace"), ("forward flight: XLA [CPU s]", "fwd_xla"),
           ("flight_jvp: trace + lower [CPU s]", "jvp_trace"), ("flight_jvp: XLA [CPU s]", "jvp_xla"),
           ("flight_vjp: trace + lower [CPU s]", "vjp_trace"), ("flight_vjp: XLA [CPU s]", "vjp_xla"),
           ("forward flight [ms]", "fwd_ms"), ("recording flight [ms]", "record_ms"),
           ("flight_jvp, all directions [ms]", "jvp_ms"), ("flight_vjp, all cotangents [ms]", "vjp_ms"))


def probe(checkout: str, repeats: int) -> dict:
    """The figures of one checkout (run in a subprocess whose ``sys.path`` starts with ``checkout``)."""
    import dataclasses
    import resource
    import time

    sys.path.insert(0, checkout)
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_compilation_cache_dir", None)
    import diffrax
    import equinox as eqx
    import jax.numpy as jnp

    from flightsim_jax.executive import derivatives, trajectory
    from flightsim_jax.mission.build import build_mission
    from flightsim_jax.mission.deck import load_deck

    def cpu():
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    def fastest(fn, *args):
        jax.block_until_ready(fn(*args))
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best = min(best, time.perf_counter() - start)
        return 1e3 * best

    def compiled(fn, *args):
        c0 = cpu()
        lowered = fn.lower(*args)
        c1 = cpu()
        program = lowered.compile()
        return program, c1 - c0, cpu() - c1

    spec = load_deck(os.path.join(checkout, "flightsim_jax", "missions", "four_stage.toml"))
    # MissionSpec.without_output_grid, written out: a base checkout may predate it
    spec = dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0))
    program = build_mission(spec)
    out = {"checkout": checkout}
    forward = jax.jit(lambda p: trajectory._run(p, None, diffrax.RecursiveCheckpointAdjoint())[0])
    fwd, out["fwd_trace"], out["fwd_xla"] = compiled(forward, program)
    out["fwd_ms"] = fastest(fwd, program)
    _, record = trajectory.record_steps(program)
    out["record_ms"] = fastest(lambda p: trajectory.record_steps(p)[1].sizes, program)
    diff, rest = eqx.partition(program, eqx.is_inexact_array)
    n = derivatives.DIRECTIONS
    tangents = jax.tree.map(lambda a: jnp.zeros((n,) + a.shape, a.dtype), diff)
    tangents = eqx.tree_at(lambda d: d.y0.v, tangents, tangents.y0.v.at[:, 0].set(1.0))
    jvp, out["jvp_trace"], out["jvp_xla"] = compiled(derivatives._jvp, diff, rest, record, tangents)
    out["jvp_ms"] = fastest(jvp, diff, rest, record, tangents)
    replayed = derivatives._hold(derivatives.replay(program, record))[0]
    cotangents = jax.tree.map(lambda a: jnp.zeros((n,) + jnp.shape(a), jnp.result_type(a)), replayed)
    cotangents = eqx.tree_at(lambda d: d.y_final.r, cotangents, cotangents.y_final.r.at[:, 0].set(1.0))
    vjp, out["vjp_trace"], out["vjp_xla"] = compiled(derivatives._vjp, diff, rest, record, cotangents)
    out["vjp_ms"] = fastest(vjp, diff, rest, record, cotangents)
    out["directions"] = n
    out["load_end"] = list(os.getloadavg())
    return out


def run_probe(checkout: str, repeats: int) -> dict:
    env = dict(os.environ, PYTHONPATH=checkout)
    proc = subprocess.run([sys.executable, __file__, "--probe", checkout, "--repeats", str(repeats)], env=env,
                          capture_output=True, text=True, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(PROBE)]
    if proc.returncode or not lines:
        raise RuntimeError(f"the probe of {checkout} failed:\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len(PROBE):])


def ratios(f: dict) -> dict:
    """A checkout's Jacobian costs in forward flights."""
    n = f["directions"]
    return {"forward_jacobian_in_flights": (f["jvp_ms"] + f["record_ms"]) / f["fwd_ms"],
            "forward_jacobian_fd_price": n + 1,
            "reverse_pass_in_flights": (f["vjp_ms"] + f["record_ms"]) / f["fwd_ms"],
            "reverse_pass_target": 5,
            "derivative_compile_cpu_s": f["jvp_trace"] + f["jvp_xla"] + f["vjp_trace"] + f["vjp_xla"],
            "forward_compile_cpu_s": f["fwd_trace"] + f["fwd_xla"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--base", help="a checkout of the base commit (git worktree) to measure beside this one")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls behind each run figure (fastest)")
    parser.add_argument("--probe", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.probe:
        print(PROBE + json.dumps(probe(args.probe, args.repeats)), flush=True)
        return
    env = report_environment()
    here = str(HERE.parent)
    checkouts = [here] + ([str(Path(args.base).resolve())] if args.base else [])
    figures = {}
    for c in checkouts:
        print(f"\nprobing {c} (load {load()})", flush=True)
        figures[c] = run_probe(c, args.repeats)
    width = 52
    print("\n" + f"  {'':<{width}}" + "".join(f"{('this' if c == here else 'base'):>14}" for c in checkouts)
          + ("   this / base" if args.base else ""))
    for label, key in FIGURES:
        values = [figures[c][key] for c in checkouts]
        ratio = f"   {values[0] / values[1]:.2f}" if args.base and values[1] else ""
        row(label, "".join(f"{v:>14.1f}" for v in values) + ratio, width)
    derived = {c: ratios(figures[c]) for c in checkouts}
    for key in ("forward_jacobian_in_flights", "reverse_pass_in_flights", "forward_compile_cpu_s",
                "derivative_compile_cpu_s"):
        values = [derived[c][key] for c in checkouts]
        ratio = f"   {values[0] / values[1]:.2f}" if args.base else ""
        row(key.replace("_", " "), "".join(f"{v:>14.1f}" for v in values) + ratio, width)
    d = derived[here]
    row(f"forward Jacobian, {figures[here]['directions']} columns, <= {d['forward_jacobian_fd_price']} flights",
        "met" if d["forward_jacobian_in_flights"] <= d["forward_jacobian_fd_price"] else "NOT met", width)
    row("reverse pass <= 5 flights", "met" if d["reverse_pass_in_flights"] <= 5 else "NOT met", width)
    finish("bench_costs", env, dict(figures=figures, derived=derived))


if __name__ == "__main__":
    main()
