"""Benchmark: the bundled deck's Monte Carlo study on whatever device JAX sees, beside the host CPU, in float64.

Usage (from the repository root)::

    python benchmarks/bench_device.py [--samples 10000 100000] [--lanes 4096] [--cpu-samples 64] [--cpu-lanes 4]

Each ``--samples`` N flies the deck's ``[[dispersions]]`` study through
:func:`flightsim_jax.studies.montecarlo.run_study` on the default device (one chunk of ``min(N, --chunk)``
samples per compiled call, ``--lanes`` members per ``vmap``; on an accelerator, wide), into a scratch directory;
the same run flies ``--cpu-samples`` on the host CPU (``jax.devices("cpu")``, ``--cpu-lanes``) for the rate
beside it. Printed per run: compile [s], wall [s], samples/s, the fraction of samples reaching the parking orbit
(status 0) and the load. On a CPU-only machine both rows are the CPU: run it with a small ``--samples`` (e.g.
``--samples 64 --lanes 4``). The 2-core CPU's own figures (``benchmarks/README.md``, ``bench_montecarlo.py``) are
the reference the issue quotes. Last line: ``BENCH_SUMMARY``.
"""

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402
from _common import deck_path, finish, load, report_environment, row  # noqa: E402

from flightsim_jax import require_float64  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.studies import montecarlo as M  # noqa: E402


def fly(spec, samples, chunk, lanes, devices, seed):
    """One study: ``(compile s, wall s, samples/s, completed fraction)``."""
    out = Path(tempfile.mkdtemp(prefix="bench_device_"))
    try:
        summary = M.run_study(spec, out / "study", samples=samples, chunk=chunk, lanes=lanes, devices=devices,
                              seed=seed, progress=False)
        status = M.load_dataset(out / "study", columns=["status"])["status"].to_numpy()
        return summary.compile_s, summary.wall_s, summary.samples_per_s, float(np.mean(status == 0))
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deck", default="four_stage.toml")
    ap.add_argument("--samples", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--chunk", type=int, default=16_384, help="samples per compiled call (a multiple of --lanes)")
    ap.add_argument("--lanes", type=int, default=4096)
    ap.add_argument("--cpu-samples", type=int, default=64)
    ap.add_argument("--cpu-lanes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    require_float64()
    env = report_environment()
    spec = load_deck(deck_path(args.deck))
    device = jax.devices()[0]
    figures = {"device": f"{device.platform} ({device.device_kind})", "runs": []}
    cpu = jax.devices("cpu")[:1]
    rows_ = [("host CPU", args.cpu_samples, args.cpu_lanes, cpu)]
    rows_ += [(f"{device.platform} ({device.device_kind})", n, args.lanes, [device]) for n in args.samples]
    for label, n, lanes, devices in rows_:
        chunk = max(lanes, min(args.chunk, -(-n // lanes) * lanes) // lanes * lanes)
        compile_s, wall_s, rate, done = fly(spec, n, chunk, lanes, devices, args.seed)
        row(f"{label}: {n} samples, chunk {chunk}, lanes {lanes}: compile [s]; wall [s]; samples/s; completed",
            f"{compile_s:.1f}; {wall_s:.1f}; {rate:.1f}; {done:.4f}")
        row("  load average", load())
        figures["runs"].append(dict(where=label, samples=n, chunk=chunk, lanes=lanes, compile_s=compile_s,
                                    wall_s=wall_s, samples_per_s=rate, completed=done))
    cpu_rate = figures["runs"][0]["samples_per_s"]
    for run in figures["runs"][1:]:
        run["rate_over_host_cpu"] = run["samples_per_s"] / cpu_rate
        row(f"{run['where']} at {run['samples']} samples / host CPU", f"{run['rate_over_host_cpu']:.1f}x")
    finish("bench_device", env, figures)


if __name__ == "__main__":
    main()
