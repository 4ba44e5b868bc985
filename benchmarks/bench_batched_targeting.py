"""Benchmark: batched targeting (issue 9): dispersed samples of a deck, each retargeted, under one vmap.

Usage (from the repository root)::

    python benchmarks/bench_batched_targeting.py [--deck four_stage.toml] [--samples 256] [--seed 0]

The deck's ``[targeting]`` section (the bundled deck: parking orbit 185 km and final orbit 20 000 km circular at
insertion, six varies, six achieves) solved for every sample of its ``[[dispersions]]`` (the Monte Carlo study's
draws, ``studies.dispersions.draw``) from the deck's values, by
:func:`flightsim_jax.studies.batched_targeting.solve_batched`: one compiled, vmapped ``value_and_jacobian``, batched
Gauss-Newton steps, per-sample freezing. Reported: the converged fraction (the issue asks >= 99 %), the statuses
of the rest, the distribution of accepted iterations, the samples still iterating after each batched pass (every
pass costs the whole batch), compile and wall time, load average. Last line: ``BENCH_SUMMARY {...}`` (JSON).
"""

import argparse
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.studies import batched_targeting as bt  # noqa: E402
from flightsim_jax.studies import targeting as tg  # noqa: E402

from _common import finish, load, report_environment, row  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--deck", default=str(resources.files("flightsim_jax").joinpath("missions/four_stage.toml")))
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chunk", type=int, default=32, help="samples per vmapped solve (one compile for all chunks)")
    args = ap.parse_args()
    env = report_environment()
    spec = load_deck(args.deck)
    prep, dset = bt.prepare_batched(spec, tg.problem_from_deck(spec.targeting))
    print(f"{args.samples} samples, {len(dset.paths)} dispersed paths; {len(prep.paths)} varies, {len(prep.labels)} "
          f"achieves, Jacobian by {prep.mode} mode; load {load()}", flush=True)
    t = time.perf_counter()
    parts = []
    for c0 in range(0, args.samples, args.chunk):
        idx = np.arange(c0, min(c0 + args.chunk, args.samples))
        idx = np.concatenate([idx, np.full(args.chunk - idx.size, idx[-1])])  # pad the last chunk (one shape)
        part = bt.solve_batched(prep, dset, seed=args.seed, indices=idx,
                                callback=lambda k, a, m: print(f"  pass {k}: {a} samples iterating, max |r| {m:.3e} "
                                                               f"({time.perf_counter() - t:.0f} s, load {load()})",
                                                               flush=True))
        keep = min(args.chunk, args.samples - c0)
        parts.append((part, keep))
        print(f"chunk {c0 // args.chunk}: {int(part.converged[:keep].sum())}/{keep} converged, {part.passes} passes, "
              f"{time.perf_counter() - t:.0f} s (load {load()})", flush=True)
    res = merge(parts)
    wall = time.perf_counter() - t
    print("\n" + bt.format_batched(res))
    row("compile + first batched pass [s]", f"{res.compile_seconds:.0f}")
    row("wall, all passes [s]", f"{wall:.0f}   (load {load()})")
    row("per batched pass, after the compile [s]", f"{(wall - res.compile_seconds) / max(res.passes - 1, 1):.1f}"
        f"   ({args.chunk} samples per pass)")
    worst = np.max(np.abs(res.residual[res.converged]), axis=0) if res.converged.any() else np.full(len(prep.labels), np.nan)
    for label, w, a in zip(prep.labels, worst, prep.problem.achieve):
        row(f"  worst |achieved - desired| of the converged, {label}", f"{w * a.tolerance:.3e}")
    bad = np.flatnonzero(~res.converged)
    for i in bad[:20]:
        print(f"  sample {res.indices[i]}: {bt.BATCH_STATUS[int(res.status[i])]}, max |r| "
              f"{np.max(np.abs(res.residual[i])):.3g}")
    its = res.iterations[res.converged]
    finish("bench_batched_targeting", env, dict(
        samples=args.samples, seed=args.seed, converged_fraction=float(res.converged.mean()),
        statuses={int(s): int(np.sum(res.status == s)) for s in set(res.status.tolist())},
        iterations=dict(zip(*[a.tolist() for a in np.unique(its, return_counts=True)])) if its.size else {},
        passes=res.passes, active=res.active, compile_s=res.compile_seconds, wall_s=wall))


def merge(parts):
    """One result from the chunks' (padding dropped); ``passes`` summed, ``active`` concatenated per chunk,
    ``compile_seconds`` the first chunk's (compile + first pass)."""
    import dataclasses

    first = parts[0][0]
    cat = lambda name: np.concatenate([getattr(p, name)[:k] for p, k in parts])
    return dataclasses.replace(
        first, status=cat("status"), iterations=cat("iterations"), values=cat("values"), achieved=cat("achieved"),
        residual=cat("residual"), condition=cat("condition"), indices=cat("indices"),
        dispersed=tuple(np.concatenate([np.asarray(p.dispersed[j])[:k] for p, k in parts]) for j in
                        range(len(first.dispersed))),
        passes=sum(p.passes for p, _ in parts), active=[a for p, _ in parts for a in p.active])


if __name__ == "__main__":
    main()
