"""Command line: ``flightsim run [DECK] [--out DIR]``, ``flightsim validate DECK [--resolve]``,
``flightsim checkcases``, ``flightsim montecarlo DECK --samples N [--chunk B] [--seed S] [--out DIR]``,
``flightsim montecarlo report DIR``,
``flightsim montecarlo rerun DIR --sample I``,
``flightsim lincov DECK [--of OUTPUT ...] [--out DIR]``,
``flightsim target DECK [--out DIR]``, ``flightsim optimize DECK [--out DIR]``,
``flightsim sensitivity DECK [--of Q@EVENT ...] [--out DIR]``.

With no deck, ``run`` flies the bundled four-stage mission (``flightsim_jax/missions/four_stage.toml``); ``run``
ignores a deck's ``[[dispersions]]``, which ``montecarlo`` flies. ``run`` and the study commands (``montecarlo``,
``lincov``, ``target``, ``optimize``, ``sensitivity``) keep their compiled programs in JAX's persistent compilation cache
(:mod:`flightsim_jax.studies.compilation_cache`: ``$FLIGHTSIM_JAX_CACHE``, ``off`` to disable), so that a second run
of a deck skips XLA's part of the compile.
"""

import argparse
import sys
import time
from importlib import resources

from ._checks import InputError

BUNDLED = "four_stage.toml"
CACHED = ("run", "lincov", "target", "optimize", "sensitivity", "montecarlo-rerun")
"""Commands whose programs are compiled under the persistent cache here (``montecarlo`` sets it up itself)."""


def _bundled_path():
    return resources.files("flightsim_jax").joinpath(f"missions/{BUNDLED}")


def _load(deck):
    from .mission.build import build_mission
    from .mission.deck import load_deck

    spec = load_deck(deck if deck else _bundled_path())
    return spec, build_mission(spec)


def cmd_validate(args) -> int:
    """Check a deck as ``run`` and every study command would, without compiling anything: the mission itself
    (``build_mission``, which checks ``[[tracking.stations]]`` too), then the sections only the studies read
    (:func:`check_study_sections`)."""
    spec, program = _load(args.deck)
    sections = check_study_sections(spec, program, resolve=args.resolve)
    print(f"{args.deck}: valid — mission {spec.name!r}, {len(spec.events)} events, "
          f"{len(program.layout.criterion_event)} criteria, switched slots: {list(program.layout.switched_slots)}")
    for line in sections:
        print(f"  {line}")
    return 0


def check_study_sections(spec, program, *, resolve=False) -> list:
    """Check the sections of a parsed deck that only the study commands read, with the parsers and checks those
    commands use, so that ``validate`` and the studies share one definition of a valid deck: ``[[dispersions]]``
    (``montecarlo``, ``lincov``), ``[targeting]`` (``target``), ``[optimization]`` (``optimize``). ``program`` is
    ``build_mission(spec)``. Raises :class:`InputError` naming the deck field; returns one line per section found.

    Without ``resolve`` nothing is built again: every dispersed or varied path must name a numeric value the deck
    gives (:func:`~flightsim_jax.studies.paths.deck_value`, the studies' first check of a path), and every other
    check the studies make of these sections, but resolving the paths, is made here. What only resolving shows (a
    path that feeds an integer field, feeds nothing, or feeds the program nonlinearly) needs the studies' own
    preparation, which rebuilds the mission once per dispersed element (~0.3 s each for the bundled deck):
    ``resolve`` runs it."""
    from .studies import dispersions as ds, optimization as op, targeting as tg

    lines = []
    if spec.dispersions:
        if resolve:
            ds.prepare(spec)
        else:
            ds.check(spec)
        lines.append(f"dispersions: {len(spec.dispersions)} ({_how(resolve)})")
    names = program.layout.event_names
    if spec.targeting is not None:
        problem = tg.problem_from_deck(spec.targeting)
        if resolve:
            tg.prepare(spec, problem)
        else:
            tg.check(spec, problem, names)
        lines.append(f"targeting: {len(problem.vary)} varies, {len(problem.achieve)} achieves ({_how(resolve)})")
    if spec.optimization is not None:
        problem = op.problem_from_deck(spec.optimization)
        if resolve:
            op.prepare(spec, problem)
        else:
            op.check(spec, problem, names)
        lines.append(f"optimization: {len(problem.vary)} varies, {len(problem.constraints)} constraints "
                     f"({_how(resolve)})")
    if spec.tracking:
        lines.append(f"tracking: {len(spec.tracking)} stations (built into the mission)")
    return lines


def _how(resolve):
    return ("paths resolved through input processing" if resolve else
            "paths checked against the deck's values; --resolve also probes them through input processing")


def cmd_run(args) -> int:
    import jax

    from .executive.trajectory import run_mission
    from .io.report import format_event_table, write_all

    t0 = time.perf_counter()
    spec, program = _load(args.deck)
    print(f"mission {spec.name!r}: {len(spec.events)} events — validated in {time.perf_counter() - t0:.1f} s")
    # no live progress: the flight itself takes well under a second of the compile's tens, and a host callback
    # would keep the program out of the persistent cache (so a second run would compile it again)
    print("compiling and running …", flush=True)
    t1 = time.perf_counter()
    result = jax.block_until_ready(run_mission(program))
    print(f"done in {time.perf_counter() - t1:.1f} s (compile + run)\n")
    print(format_event_table(program, result))
    if args.out:
        files = write_all(args.out, program, result, figures=_figures(args))
        print("\nwrote " + ", ".join(str(f) for f in files))
    return 0 if int(result.status) == 0 else 3


def _figures(args) -> bool:
    """Whether ``run`` and ``montecarlo rerun`` write the figures: unless ``--no-figures``, wherever matplotlib (the
    ``plot`` extra) is installed; every figure is drawn whatever the deck logs (:func:`~flightsim_jax.io.report.
    write_figures`), so this is the one reason to go without them, and it is said."""
    from importlib.util import find_spec

    if args.no_figures:
        return False
    if find_spec("matplotlib") is None:
        print("no figures: matplotlib is not installed (pip install 'flightsim_jax[plot]')")
        return False
    return True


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
    """The report of a study directory; with ``--figures`` also its figures and ``figures/statistics.csv``: the
    report's statistics table, every column (the figures leave out the columns that do not vary)."""
    from pathlib import Path

    from .studies.statistics import describe, report

    table = describe(args.dir)
    print(report(args.dir, table=table))
    if args.figures:
        from .studies.plots import write_figures

        out = Path(args.dir) / "figures"
        files = write_figures(args.dir, out, event=args.event)
        table.to_csv(out / "statistics.csv", index_label="quantity")
        files.append(out / "statistics.csv")
        print("\nwrote " + ", ".join(str(f) for f in files))
    return 0


def cmd_montecarlo_rerun(args) -> int:
    from pathlib import Path

    from .io.report import format_event_table, write_all
    from .studies.montecarlo import equal_rows, library_digest, read_manifest, rerun_sample, stored_row

    if read_manifest(args.dir).get("library_digest") != library_digest():
        print("note: the library's sources changed since this study ran; its rows need not be reproduced")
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
    files = write_all(out, program, result, figures=_figures(args))
    print("\nwrote " + ", ".join(str(f) for f in files))
    return 0 if not differ else 1


def _final_elements(program, result):
    from ._math.orbits import orbital_elements

    e = orbital_elements(result.y_final.r, result.y_final.v, program.models.gravity.mu())
    return {f"final.{k}": v for k, v in e.items()}


def _study_deck(path, section):
    """``(deck path, spec)`` of a deck that must have a ``[section]`` (InputError naming it otherwise)."""
    from pathlib import Path

    from .mission.deck import load_deck

    deck = Path(path)
    spec = load_deck(deck)
    if getattr(spec, section) is None:
        raise InputError(f"{deck}: {section}: missing (the deck has no [{section}] section)")
    return deck, spec


def _iteration_printer(format_iteration, labels):
    """The solvers' per-iteration callback: one row of ``format_iteration`` each, the header before the first."""
    first = [True]

    def show(it):
        print(format_iteration(it, labels, header=first[0]), flush=True)
        first[0] = False

    return show


def _print_varies(res, start, heading):
    print(f"\n{'vary':<40}{'start':>22}{heading:>22}")
    for p, a, b in zip(res.paths, start, res.values):
        print(f"{p:<40}{float(a):>22.12g}{float(b):>22.12g}")


def _write_deck(out, deck, suffix, text, what):
    """Write the solved deck as ``OUT/DECK_suffix.toml``."""
    from pathlib import Path

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = out / f"{deck.stem}_{suffix}.toml"
    written.write_text(text)
    print(f"\nwrote {written} (the deck with the {what} values)")


def _mode(prep):
    return "forward mode" if prep.mode == "forward" else "reverse mode"


def cmd_target(args) -> int:
    """Target the deck's ``[targeting]`` section; print the iteration table; write the targeted deck."""
    import os

    from .studies import targeting as tg

    deck, spec = _study_deck(args.deck, "targeting")
    t0 = time.perf_counter()
    prep = tg.prepare(spec, tg.problem_from_deck(spec.targeting))
    print(f"mission {spec.name!r}: {len(prep.paths)} varies, {len(prep.labels)} achieves, "
          f"{prep.problem.method}, Jacobian by {_mode(prep)} — prepared in {time.perf_counter() - t0:.1f} s")
    print("compiling the residual and its Jacobian (the first row's time includes it) …", flush=True)
    res = tg.solve(prep, callback=_iteration_printer(tg.format_iteration, prep.labels))
    print(f"\nstatus: {res.message} after {len(res.iterations) - 1} iterations, {res.evaluations} mission "
          f"evaluations (each with its Jacobian); compile + first evaluation {res.compile_seconds:.1f} s; "
          f"load {os.getloadavg()[0]:.1f}")
    _print_varies(res, prep.compiled.start, "targeted")
    print(f"\n{'achieve':<32}{'desired':>20}{'achieved':>22}{'error':>14}{'tolerance':>12}")
    for a, v in zip(prep.problem.achieve, res.achieved):
        print(f"{a.label:<32}{a.desired:>20.12g}{float(v):>22.12g}{float(v) - a.desired:>14.3e}{a.tolerance:>12.3g}")
    if args.out:
        _write_deck(args.out, deck, "targeted", tg.targeted_deck_text(deck.read_text(), spec, res), "targeted")
    return 0 if res.converged else 4


def cmd_optimize(args) -> int:
    """Optimise the deck's ``[optimization]`` section (SLSQP); print the iteration table; write the optimised deck."""
    import os

    from .studies import optimization as op

    deck, spec = _study_deck(args.deck, "optimization")
    t0 = time.perf_counter()
    prep = op.prepare(spec, op.problem_from_deck(spec.optimization))
    obj = prep.problem.objective
    print(f"mission {spec.name!r}: {len(prep.paths)} varies, {obj.sense} {obj.label}, {len(prep.labels)} "
          f"constraints, SLSQP, Jacobian by {_mode(prep)} — prepared in {time.perf_counter() - t0:.1f} s")
    print("compiling the quantities and their Jacobian (the first row's time includes it) …", flush=True)
    res = op.solve(prep, callback=_iteration_printer(op.format_iteration, prep.labels))
    print(f"\nstatus: {res.status_message}: {res.message}; {len(res.iterations) - 1} iterations, {res.evaluations} "
          f"mission evaluations (each with its Jacobian); compile + first evaluation {res.compile_seconds:.1f} s; "
          f"load {os.getloadavg()[0]:.1f}")
    print(f"objective ({obj.sense} {obj.label}): {res.objective!r}; "
          f"{'feasible' if res.feasible else 'INFEASIBLE'} (worst violation {res.violation:.3g} tolerances)")
    _print_varies(res, prep.compiled.start, "optimised")
    if prep.problem.constraints:
        print(f"\n{'constraint':<32}{'bound':>24}{'achieved':>22}{'tolerance':>12}")
    for c, v in zip(prep.problem.constraints, res.achieved):
        bound = (f"= {c.equal:.12g}" if c.equal is not None else
                 f"{'' if c.lower is None else f'>= {c.lower:.6g} '}{'' if c.upper is None else f'<= {c.upper:.6g}'}")
        print(f"{c.label:<32}{bound:>24}{float(v):>22.12g}{c.tolerance:>12.3g}")
    if args.out:
        _write_deck(args.out, deck, "optimized", op.optimized_deck_text(deck.read_text(), spec, res),
                    "optimised" if res.converged else "best feasible")
    return 0 if res.converged else 4


def cmd_sensitivity(args) -> int:
    """Derivatives of final quantities w.r.t. the deck's numeric inputs: ranked table and CSV."""
    import os
    from pathlib import Path

    from .mission.deck import load_deck
    from .studies import sensitivity as sens

    spec = load_deck(args.deck)
    t0 = time.perf_counter()
    table = sens.sensitivities(spec, args.of or sens.DEFAULT_OUTPUTS, progress=lambda m: print(m, flush=True))
    print(f"done in {time.perf_counter() - t0:.1f} s (load {os.getloadavg()[0]:.1f})\n")
    print(sens.format_table(table, top=args.top))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        path = out / "sensitivity.csv"
        sens.write_csv(path, table)
        print(f"\nwrote {path}")
    return 0


def cmd_lincov(args) -> int:
    """Linear covariance of the deck's [[dispersions]]: event times and final orbit (1σ), CSV of every output."""
    import csv
    import os
    from pathlib import Path

    import numpy as np

    from .mission.deck import load_deck
    from .studies.lincov import deck_lincov, default_report_names

    spec = load_deck(_deck_path(args.deck))
    t0 = time.perf_counter()
    print(f"LinCov: deck {spec.name!r}, {len(spec.dispersions)} dispersions; resolving, compiling the Jacobian …",
          flush=True)
    lc, mean = deck_lincov(spec)
    print(f"{len(lc.input_names)} inputs, {len(lc.names)} outputs in {time.perf_counter() - t0:.1f} s "
          f"(load {os.getloadavg()[0]:.1f})\n")
    names = args.of or [n for n in default_report_names([e.name for e in spec.events]) if n in lc.names]
    print(lc.table(names))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        with np.errstate(invalid="ignore"):  # NaN rows: outputs not differentiable at the nominal
            shifted = lc.nominal + lc.jacobian @ (mean - lc.input_nominal)
        variance = np.diag(lc.cov)
        with open(out / "lincov.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["output", "nominal", "mean_first_order", "sigma"])
            for i, name in enumerate(lc.names):
                w.writerow([name, repr(float(lc.nominal[i])), repr(float(shifted[i])),
                            repr(float(np.sqrt(variance[i])))])
        print(f"\nwrote {out / 'lincov.csv'}")
    return 0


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
    val.add_argument("--resolve", action="store_true", help="also resolve the study paths ([[dispersions]], "
                     "[targeting], [optimization]) as the study commands do: a build per dispersed element, slower")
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
    mcr.add_argument("--figures", action="store_true", help="also write DIR/figures/*.png (targets, insertion "
                     "apsides, input correlations, impact points, histograms, scatter matrix, the ellipses where the "
                     "covariance is not degenerate; the plot extra) and DIR/figures/statistics.csv")
    mcr.add_argument("--event", help="insertion event without a [targeting] section, and the ellipses' (default: "
                     "the last with both apsides logged)")
    mcr.set_defaults(func=cmd_montecarlo_report)
    mcx = sub.add_parser("montecarlo-rerun", help="re-fly one sample of a study with its time history (= montecarlo "
                         "rerun DIR --sample I)")
    mcx.add_argument("dir", help="study directory")
    mcx.add_argument("--sample", type=int, required=True, help="sample index")
    mcx.add_argument("--out", help="directory for its events.csv, history.csv, summary.json, figures "
                     "(default DIR/sample-I)")
    mcx.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    mcx.set_defaults(func=cmd_montecarlo_rerun)
    lcv = sub.add_parser("lincov", help="linear covariance of the deck's [[dispersions]] (Jacobian through the events)")
    lcv.add_argument("deck", help="TOML mission deck (or the name of a bundled deck)")
    lcv.add_argument("--of", action="append", metavar="OUTPUT",
                     help="an output to print, e.g. E5.plus.periapsis_altitude (repeatable; default: event times "
                          "and final elements)")
    lcv.add_argument("--out", help="directory for lincov.csv (every output: nominal, first-order mean, 1 sigma)")
    lcv.set_defaults(func=cmd_lincov)
    tgt = sub.add_parser("target", help="solve the deck's [targeting] section (vary / achieve)")
    tgt.add_argument("deck", help="TOML mission deck with a [targeting] section")
    tgt.add_argument("--out", help="directory for the targeted deck (DECK_targeted.toml)")
    tgt.set_defaults(func=cmd_target)
    opt = sub.add_parser("optimize", help="solve the deck's [optimization] section (vary / minimise subject to)")
    opt.add_argument("deck", help="TOML mission deck with an [optimization] section")
    opt.add_argument("--out", help="directory for the optimised deck (DECK_optimized.toml)")
    opt.set_defaults(func=cmd_optimize)
    sen = sub.add_parser("sensitivity", help="derivatives of final quantities w.r.t. every numeric deck input")
    sen.add_argument("deck", help="TOML mission deck")
    sen.add_argument("--of", action="append", metavar="QUANTITY@EVENT",
                     help="a logged quantity at an event's t+ (E9), t- (E9-) or the end (end); repeatable "
                          "(default: apoapsis_altitude@end, periapsis_altitude@end)")
    sen.add_argument("--top", type=int, default=25, help="rows of the ranked table to print (default 25)")
    sen.add_argument("--out", help="directory for sensitivity.csv (every row)")
    sen.set_defaults(func=cmd_sensitivity)
    args = parser.parse_args(argv)
    try:
        if args.command not in CACHED:
            return args.func(args)
        from .studies.compilation_cache import cacheable, enable_compilation_cache

        enable_compilation_cache()
        with cacheable():
            return args.func(args)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
