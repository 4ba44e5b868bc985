"""Benchmark: a Monte Carlo study of the bundled four-stage deck (its ``[[dispersions]]``: issue 7's population)
through ``flightsim_jax.studies.montecarlo.run_study``: streamed to Parquet, one compiled call per chunk.

Usage (from the repository root)::

    python benchmarks/bench_montecarlo.py [--samples 256] [--chunk 64] [--lanes 4 16] [--devices 1 2] [--seed 7]

For each ``--lanes`` value (the ``vmap`` width each device flies at a time) and each ``--devices`` count (a count
above the host's runs this script again in a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count``),
one study of ``--samples`` samples into a fresh directory: samples/s of the steady state (every chunk after the
compiled program is ready: flying, fetching, writing Parquet), compile time, seconds per chunk, and the peak
resident memory after each chunk (``ru_maxrss``: flat across chunks means memory independent of N). The
datasets of all runs are compared column by column (same device count and lanes: bit for bit). The load
average is printed with every timing: the machine is shared. Last line: ``BENCH_SUMMARY {...}``.

Not here: baselines outside JAX for this deck (``bench_mission.py`` measures them at matched accuracy on the same
population: scipy ``solve_ivp`` + numba RHS and a numba DP5 integrator).
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from _common import finish, load, report_environment, row  # noqa: E402


def one_study(samples, chunk, lanes, seed, out, cache):
    """Run one study in this process; returns its figures (a dict)."""
    import jax

    from flightsim_jax.mission.deck import load_deck
    from flightsim_jax.studies import montecarlo as M

    spec = load_deck(resources.files("flightsim_jax").joinpath("missions/four_stage.toml"))
    per_chunk = []

    def on_chunk(c, seconds):
        per_chunk.append(dict(chunk=c, seconds=seconds, max_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
                              / 1024.0, load=load()))

    t0 = time.perf_counter()
    summary = M.run_study(spec, out, samples=samples, chunk=chunk, seed=seed, lanes=lanes, progress=False,
                          cache=cache, on_chunk=on_chunk)
    wall = time.perf_counter() - t0
    flying = sum(p["seconds"] for p in per_chunk[1:]) if len(per_chunk) > 1 else per_chunk[0]["seconds"]
    steady_n = samples - (chunk if len(per_chunk) > 1 else 0)
    df = M.load_dataset(out, columns=["status"])
    return dict(devices=len(jax.local_devices()), lanes=lanes, samples=samples, chunk=chunk, wall_s=wall,
                compile_s=summary.compile_s, first_chunk_s=per_chunk[0]["seconds"],
                samples_per_s=steady_n / flying, completed=int((df["status"] == 0).sum()), per_chunk=per_chunk,
                out=str(out))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--chunk", type=int, default=64)
    ap.add_argument("--lanes", type=int, nargs="+", default=[4, 16])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", help="directory for the studies (default: a temporary one)")
    ap.add_argument("--child", help=argparse.SUPPRESS)  # internal: run one study, print its JSON
    args = ap.parse_args()
    if args.child:
        lanes, out, cache = json.loads(args.child)
        print("CHILD " + json.dumps(one_study(args.samples, args.chunk, lanes, args.seed, out, cache)))
        return
    env = report_environment()
    base = Path(args.out or tempfile.mkdtemp(prefix="bench_mc_"))
    cache = str(base / "jax-cache")
    runs = []
    print(f"\nMonte Carlo study of four_stage.toml: {args.samples} samples, chunks of {args.chunk}, seed {args.seed}; "
          f"studies under {base}")
    for devices in args.devices:
        for lanes in args.lanes:
            out = base / f"d{devices}-l{lanes}"
            child_env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
                             PYTHONPATH=str(Path(__file__).resolve().parents[1]))
            proc = subprocess.run([sys.executable, __file__, "--samples", str(args.samples), "--chunk", str(args.chunk),
                                   "--seed", str(args.seed), "--child", json.dumps([lanes, str(out), cache])],
                                  env=child_env, capture_output=True, text=True)
            line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("CHILD ")), None)
            if line is None:
                print(proc.stdout[-3000:], proc.stderr[-3000:])
                raise SystemExit(f"study with {devices} devices, lanes {lanes} failed")
            r = json.loads(line[6:])
            runs.append(r)
            row(f"{devices} device(s), lanes {lanes}: samples/s (steady state); compile [s]",
                f"{r['samples_per_s']:.1f}; {r['compile_s']:.1f}")
            row("  completed; seconds per chunk", f"{r['completed']}/{r['samples']}; "
                + " ".join(f"{p['seconds']:.1f}" for p in r["per_chunk"]))
            row("  peak RSS after each chunk [MB]", " ".join(f"{p['max_rss_mb']:.0f}" for p in r["per_chunk"]))
            row("  load average after the run", " ".join(f"{x:.1f}" for x in r["per_chunk"][-1]["load"]))
    from flightsim_jax.studies import montecarlo as M

    ref = M.load_dataset(runs[0]["out"])
    for r in runs[1:]:
        other = M.load_dataset(r["out"])
        cols = [c for c in ref.columns if c != "chunk"]
        differ = [c for c in cols if not np.array_equal(ref[c].to_numpy(), other[c].to_numpy(), equal_nan=True)]
        worst = max((float(np.nanmax(np.abs(ref[c] - other[c]) / np.maximum(np.abs(ref[c]), 1e-300))) for c in differ),
                    default=0.0)
        r["columns_differing_from_first"] = len(differ)
        r["worst_relative_difference"] = worst
        row(f"dataset of {r['devices']} device(s), lanes {r['lanes']} vs the first: columns differing; worst rel.",
            f"{len(differ)}; {worst:.1e}")
    for r in runs:
        rss = [p["max_rss_mb"] for p in r["per_chunk"]]
        r["rss_growth_mb_after_first_chunk"] = rss[-1] - rss[0]
    finish("bench_montecarlo", env, dict(samples=args.samples, chunk=args.chunk, seed=args.seed, runs=runs))


if __name__ == "__main__":
    main()
