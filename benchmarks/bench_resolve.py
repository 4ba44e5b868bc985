"""Benchmark: resolving deck paths to Program leaves, the combined builds against one build per element.

Usage (from the repository root)::

    python benchmarks/bench_resolve.py [--deck four_stage.toml] [--repeats 3]

Two sets of paths of the deck, as the studies resolve them:

- **dispersions**: every path of the deck's ``[[dispersions]]`` (what ``flightsim montecarlo``, ``montecarlo rerun``
  and each Dask worker resolve), by :func:`flightsim_jax.studies.paths.resolve`;
- **numeric inputs**: every numeric value the deck gives (what ``flightsim sensitivity`` ranks), the refused ones
  (integer stage indices) sorted out, by :func:`~flightsim_jax.studies.paths.resolve_accepted`.

Each is timed by the resolver as it is (three builds with every element nudged, :mod:`~flightsim_jax.studies.paths`)
and by the baseline, one build per element plus one per path (the resolver's own route when the combined builds
cannot decide; for the numeric inputs, each path alone first, so that a refused one does not stop the rest, then the
accepted ones together). Both give the same resolution (checked here, entry for entry). Median of ``--repeats``
runs, after one warm-up build; the load average beside each: the machine is shared. Last line: ``BENCH_SUMMARY``.
"""

import argparse
import sys
from pathlib import Path
from unittest import mock

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import deck_path, finish, load, report_environment, row, timed  # noqa: E402

from flightsim_jax import InputError  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.studies import dispersions, paths as paths_module  # noqa: E402
from flightsim_jax.studies.sensitivity import numeric_paths  # noqa: E402


def element_by_element(spec, paths):
    """The baseline resolution of ``paths``: each element nudged alone."""
    with mock.patch.object(paths_module, "_probe_together", lambda *args: None):
        return paths_module.resolve(spec, paths)


def each_alone_then_together(spec, paths):
    """The baseline of the numeric inputs: each path alone (element by element), then the accepted ones together."""
    good, skipped = [], []
    for p in paths:
        try:
            element_by_element(spec, [p])
            good.append(p)
        except InputError as err:
            skipped.append((p, str(err)))
    return element_by_element(spec, good), skipped


def entries(res):
    return {(leaf, q, i, e): c for leaf, pos, i, elem, coef in res.linear for q, e, c in zip(pos, elem, coef)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deck", default="four_stage.toml")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    env = report_environment()
    spec = load_deck(deck_path(args.deck))
    _, build_s = timed(build_mission, spec, repeats=args.repeats + 1)
    row("one build of the mission (input processing) [s]", f"{build_s:.3f}")
    out = {"build_s": build_s}

    dispersed = [p for d in dispersions.check(spec)[0] for p in d.paths]
    together, t_s = timed(paths_module.resolve, spec, dispersed, repeats=args.repeats)
    row("  load average", load())
    alone, a_s = timed(element_by_element, spec, dispersed, repeats=args.repeats)
    same = entries(together) == entries(alone) and together.fed == alone.fed
    elements = sum(v.size for v in together.nominal_values())
    row(f"dispersions: {len(dispersed)} paths, {elements} elements; together [s]; element by element [s]",
        f"{t_s:.2f}; {a_s:.2f} ({a_s / t_s:.1f}x), same: {same}")
    row("  load average", load())
    out.update(dispersions_together_s=t_s, dispersions_alone_s=a_s, dispersions_same=same)

    numeric = numeric_paths(spec)
    (res, skipped), tn_s = timed(paths_module.resolve_accepted, spec, numeric, repeats=args.repeats)
    (res_b, skipped_b), an_s = timed(each_alone_then_together, spec, numeric, repeats=1)
    same_n = (entries(res) == entries(res_b) and res.fed == res_b.fed and res.paths == res_b.paths
              and skipped == skipped_b)
    row(f"numeric inputs: {len(numeric)} paths ({len(skipped)} refused); resolve_accepted [s]; each alone, then "
        "together [s]", f"{tn_s:.2f}; {an_s:.2f} ({an_s / tn_s:.1f}x), same: {same_n}")
    row("  load average", load())
    out.update(numeric_together_s=tn_s, numeric_alone_s=an_s, numeric_same=same_n, refused=len(skipped))
    finish("bench_resolve", env, out)


if __name__ == "__main__":
    main()
