"""Command line: ``flightsim run [DECK] [--out DIR]``, ``flightsim validate DECK``, ``flightsim checkcases``,
``flightsim montecarlo DECK --samples N [--chunk B] [--seed S] [--out DIR]``, ``flightsim montecarlo report DIR``,
``flightsim montecarlo rerun DIR --sample I``.

With no deck, ``run`` flies the bundled four-stage mission (``flightsim_jax/missions/four_stage.toml``); ``run``
ignores a deck's ``[[dispersions]]``, which ``montecarlo`` flies.
"""

import argparse
import sys
import time
from importlib import resources

from ._checks import InputError

BUNDLED = "four_stage.toml"


def _bundled_path():
    return resources.files("flightsim_jax").joinpath(f"missions/{BUNDLED}")


def _load(deck):
    from .mission.build import build_mission
    from .mission.deck import load_deck

    spec = load_deck(deck if deck else _bundled_path())
    return spec, build_mission(spec)


def cmd_validate(args) -> int:
    spec, program = _load(args.deck)
    print(f"{args.deck}: valid — mission {spec.name!r}, {len(spec.events)} events, "
          f"{len(program.layout.criterion_event)} criteria, switched slots: {list(program.layout.switched_slots)}")
    return 0


def cmd_run(args) -> int:
    import jax

    from .executive.trajectory import run_mission
    from .io.report import format_event_table, write_all

    t0 = time.perf_counter()
    spec, program = _load(args.deck)
    print(f"mission {spec.name!r}: {len(spec.events)} events — validated in {time.perf_counter() - t0:.1f} s")
    print("compiling and running (events are reported as they fire) …", flush=True)

    def progress(name, t):
        print(f"  {name:<12} fired at t = {t:12.3f} s", flush=True)

    t1 = time.perf_counter()
    result = jax.block_until_ready(run_mission(program, progress=progress))
    print(f"done in {time.perf_counter() - t1:.1f} s (compile + run)\n")
    print(format_event_table(program, result))
    if args.out:
        files = write_all(args.out, program, result, figures=not args.no_figures)
        print("\nwrote " + ", ".join(str(f) for f in files))
    return 0 if int(result.status) == 0 else 3


def cmd_checkcases(args) -> int:
    from .verification.nesc import format_table, run_all

    rows = run_all()
    print("NASA NESC 6-DOF check cases (NASA/TM-2015-218675) vs sim_04, every 1 s over 0-30 s")
    print(format_table(rows))
    return 0 if all(r["ok"] or r["known_deviation"] for r in rows) else 1


def _deck_path(deck):
    from pathlib import Path

    if Path(deck).exists() or "/" in deck:
        return Path(deck)
    return resources.files("flightsim_jax").joinpath(f"missions/{deck}")  # the name of a bundled deck


def cmd_montecarlo(args) -> int:
    from pathlib import Path

    from .mission.deck import load_deck
    from .studies.montecarlo import run_study
    from .studies.statistics import report

    path = _deck_path(args.deck)
    spec = load_deck(path)
    out = Path(args.out or f"montecarlo-{Path(str(path)).stem}-seed{args.seed}")
    devices = None
    if args.devices is not None:
        import jax

        devices = jax.local_devices()[: args.devices]
    print(f"Monte Carlo: deck {spec.name!r}, {args.samples} samples in chunks of {args.chunk}, seed {args.seed}, "
          f"{len(spec.dispersions)} dispersions -> {out}", flush=True)
    summary = run_study(spec, out, samples=args.samples, chunk=args.chunk, seed=args.seed, lanes=args.lanes,
                        devices=devices, scheduler=args.scheduler, progress=not args.no_progress)
    rate = f", {summary.samples_per_s:.1f} samples/s after compile" if summary.samples_per_s else ""
    compiled = f" (compile {summary.compile_s:.1f} s)" if summary.compile_s else ""
    print(f"ran {len(summary.chunks_run)} chunks, {len(summary.chunks_skipped)} already done, in "
          f"{summary.wall_s:.1f} s{compiled}{rate}", flush=True)
    if not args.no_report:
        print("\n" + report(out))
    return 0


def cmd_montecarlo_report(args) -> int:
    from .studies.statistics import report

    print(report(args.dir))
    return 0


def cmd_montecarlo_rerun(args) -> int:
    from pathlib import Path

    from .io.report import format_event_table, write_all
    from .studies.montecarlo import equal_rows, rerun_sample, stored_row

    row, program, result = rerun_sample(args.dir, args.sample)
    stored = stored_row(args.dir, args.sample)
    differ = equal_rows(stored, row)
    print(f"sample {args.sample} re-flown by the study's chunk program: "
          + ("identical to its dataset row, bit for bit" if not differ else
             f"{len(differ)} columns differ from the dataset row: {differ[:8]}"))
    finals = [c for c in row if c.startswith("final.")]
    print("with the output grid (unbatched): final elements relative to the row: " + ", ".join(
        f"{c[6:]} {abs(float(v) - float(row[c])) / max(abs(float(row[c])), 1e-300):.1e}"
        for c, v in _final_elements(program, result).items() if c in finals))
    print("\n" + format_event_table(program, result))
    out = Path(args.out or Path(args.dir) / f"sample-{args.sample}")
    files = write_all(out, program, result, figures=not args.no_figures)
    print("\nwrote " + ", ".join(str(f) for f in files))
    return 0 if not differ else 1


def _final_elements(program, result):
    from ._math.orbits import orbital_elements

    e = orbital_elements(result.y_final.r, result.y_final.v, program.models.gravity.mu())
    return {f"final.{k}": v for k, v in e.items()}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) >= 2 and argv[0] == "montecarlo" and argv[1] in ("report", "rerun"):
        argv = [f"montecarlo-{argv[1]}", *argv[2:]]
    parser = argparse.ArgumentParser(prog="flightsim", description="flightsim_jax: vehicle flight simulation")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a mission deck (default: the bundled four-stage mission)")
    run.add_argument("deck", nargs="?", help="TOML mission deck")
    run.add_argument("--out", help="directory for events.csv, history.csv, summary.json and figures")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.set_defaults(func=cmd_run)
    val = sub.add_parser("validate", help="check a deck without running it")
    val.add_argument("deck", help="TOML mission deck")
    val.set_defaults(func=cmd_validate)
    chk = sub.add_parser("checkcases", help="run the NASA check cases and print the comparison table")
    chk.set_defaults(func=cmd_checkcases)
    mc = sub.add_parser("montecarlo", help="Monte Carlo study of a deck's [[dispersions]] (also: montecarlo report "
                        "DIR, montecarlo rerun DIR --sample I)")
    mc.add_argument("deck", help="TOML mission deck (or the name of a bundled deck)")
    mc.add_argument("--samples", type=int, required=True, help="number of samples N")
    mc.add_argument("--chunk", type=int, default=64, help="samples per compiled call B (default 64)")
    mc.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    mc.add_argument("--lanes", type=int, default=4, help="vmap width per device (default 4; B must be a multiple "
                    "of lanes x devices)")
    mc.add_argument("--devices", type=int, help="number of local devices to shard over (default all)")
    mc.add_argument("--scheduler", help="Dask distributed: 'local' (a LocalCluster of 2 workers) or an address")
    mc.add_argument("--out", help="study directory (resumed when it holds this study)")
    mc.add_argument("--no-progress", action="store_true", help="no progress bar")
    mc.add_argument("--no-report", action="store_true", help="skip the report at the end")
    mc.set_defaults(func=cmd_montecarlo)
    mcr = sub.add_parser("montecarlo-report", help="statistics of a study directory (= montecarlo report DIR)")
    mcr.add_argument("dir", help="study directory")
    mcr.set_defaults(func=cmd_montecarlo_report)
    mcx = sub.add_parser("montecarlo-rerun", help="re-fly one sample of a study with its time history (= montecarlo "
                         "rerun DIR --sample I)")
    mcx.add_argument("dir", help="study directory")
    mcx.add_argument("--sample", type=int, required=True, help="sample index")
    mcx.add_argument("--out", help="directory for its events.csv, history.csv, summary.json, figures "
                     "(default DIR/sample-I)")
    mcx.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    mcx.set_defaults(func=cmd_montecarlo_rerun)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
