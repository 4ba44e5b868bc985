"""Benchmark: a Monte Carlo study of the bundled four-stage deck (its ``[[dispersions]]``: issue 7's population)
through ``flightsim_jax.studies.montecarlo.run_study`` (streamed to Parquet, one compiled call per chunk), against
baselines outside JAX flying the same samples, its LinCov, and its memory use (issue 8, item 5).

Usage (from the repository root)::

    python benchmarks/bench_montecarlo.py [--samples 256] [--chunk 64] [--lanes 4 16] [--devices 1 2] [--seed 7]
        [--sections rates baselines lincov memory] [--baseline-samples 8] [--python-samples 2]
        [--memory-samples 100000] [--memory-chunk 1000] [--memory-four-stage-samples 1024]

Sections (``--sections``; all by default, in this order):

* ``rates``: for each ``--lanes`` value (the ``vmap`` width each device flies at a time) and each ``--devices``
  count (each in a subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count``), one study of
  ``--samples`` samples into a fresh directory: samples/s of the steady state (every chunk after the compiled
  program is ready: flying, fetching, writing Parquet), compile time, seconds per chunk, peak RSS after each
  chunk (``VmHWM``). The datasets of all runs are compared column by column (same device count and lanes: bit for bit).
* ``baselines``: the first ``--baseline-samples`` samples of the first study, their dispersed values read back
  from its dataset (``_fourstage.study_factors``), flown by ``benchmarks/_fourstage.py`` (the deck's models in
  plain Python / NumPy, the event sequence as a list of phases): (a) ``solve_ivp`` with the RHS interpreted
  (NumPy: the issue's baseline, target >= 100x; ``--python-samples`` of them), (b) ``solve_ivp`` with the RHS and
  event functions compiled by numba, (c) the numba Dormand-Prince 5(4) of ``_dopri5.py`` over
  ``numba.get_num_threads()`` threads. Matched accuracy, on a common reference: the twin's DP5 at rtol 1e-12
  flies the same samples; the accuracy of every method (the JAX study included) is the worst error of the
  insertion apsides (t+ of E5) and the final apsides against it. Each baseline takes the loosest rtol of a
  half-decade sweep whose error on the first sample is within the study's (worst over the samples). The
  study's error includes the two models' difference (``bench_mission.py``'s "model agreement": mm).
* ``lincov``: ``flightsim_jax.studies.lincov.deck_lincov`` of the same deck (prepare, resolve, compile, run
  timed), its sigmas against the first study's, and with common random numbers (``J S_x J^T`` with ``S_x`` the
  sample covariance of the dispersed values in the dataset; what remains is nonlinearity). The Monte Carlo
  needs ``N = 1 / (2 gap^2)`` samples for a sigma that accurate (standard error ``sigma / sqrt(2N)``); its time
  at the measured rate, with its compile, against LinCov's. The outputs and the reasons some are not expected
  to agree are ``bench_lincov.py``'s.
* ``memory``: peak RSS (``VmHWM``) and current RSS (``VmRSS``) after every chunk of (i) a
  ``--memory-samples`` study of the cheap deck ``tests/data/burn_to_apoapsis.toml`` (its ``[[dispersions]]``) in
  chunks of ``--memory-chunk`` and (ii) a ``--memory-four-stage-samples`` study of the four-stage deck in chunks
  of ``--chunk``; a straight line through the peak RSS of the second half of the chunks gives the growth per
  sample and the figure projected to 10^6 samples; Parquet bytes per sample likewise.

The load average is printed with every timing: the machine is shared. Last line: ``BENCH_SUMMARY {...}``.
"""

import argparse
import json
import os
import resource
import shutil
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


FOUR_STAGE = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
CHEAP_DECK = Path(__file__).resolve().parents[1] / "tests" / "data" / "burn_to_apoapsis.toml"
SECTIONS = ("rates", "baselines", "lincov", "memory")
TIGHT_RTOL, TIGHT_ATOL = 1e-12, 1e-9  # the common reference: the twin's DP5
SWEEP = 10.0 ** np.arange(-6.0, -12.5, -0.5)  # baseline calibration: rtol loose to tight, atol = 1e3 rtol
APSIDES = ("E5.plus.apoapsis_radius", "E5.plus.periapsis_radius", "final.apoapsis_radius", "final.periapsis_radius")
"""The accuracy measure: insertion (t+ of E5) and final apsis radii [m]."""


def vm_status_mb(field):
    """``VmRSS`` (current resident set) or ``VmHWM`` (its peak) of /proc/self/status [MB]; None where there is none.
    Not ``getrusage(RUSAGE_SELF).ru_maxrss``: Linux carries it over fork and exec, so a child reports its parent's
    peak when that is higher (measured: every study child showed the parent's 2383 MB after the LinCov compile)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


def one_study(samples, chunk, lanes, seed, out, cache, deck=None):
    """Run one study in this process; returns its figures (a dict)."""
    import jax

    from flightsim_jax.mission.deck import load_deck
    from flightsim_jax.studies import montecarlo as M

    spec = load_deck(deck or FOUR_STAGE)
    per_chunk = []

    def on_chunk(c, seconds):
        peak = vm_status_mb("VmHWM") or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        per_chunk.append(dict(chunk=c, seconds=seconds, max_rss_mb=peak, rss_mb=vm_status_mb("VmRSS"), load=load()))

    t0 = time.perf_counter()
    summary = M.run_study(spec, out, samples=samples, chunk=chunk, seed=seed, lanes=lanes, progress=False,
                          cache=cache, on_chunk=on_chunk)
    wall = time.perf_counter() - t0
    flying = sum(p["seconds"] for p in per_chunk[1:]) if len(per_chunk) > 1 else per_chunk[0]["seconds"]
    steady_n = samples - (chunk if len(per_chunk) > 1 else 0)
    df = M.load_dataset(out, columns=["status"])
    disk = sum(f.stat().st_size for f in (Path(out) / "chunks").glob("chunk-*.parquet"))
    return dict(devices=len(jax.local_devices()), lanes=lanes, samples=samples, chunk=chunk, wall_s=wall,
                compile_s=summary.compile_s, first_chunk_s=per_chunk[0]["seconds"],
                samples_per_s=steady_n / flying, completed=int((df["status"] == 0).sum()), per_chunk=per_chunk,
                parquet_bytes=disk, out=str(out))


def child(devices, args, lanes, out, cache, samples=None, chunk=None, deck=None):
    """:func:`one_study` in a subprocess with ``devices`` host devices; its figures."""
    shutil.rmtree(out, ignore_errors=True)  # a fresh study (the compilation cache is kept)
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
               PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    cmd = [sys.executable, __file__, "--samples", str(samples or args.samples), "--chunk", str(chunk or args.chunk),
           "--seed", str(args.seed), "--child", json.dumps([lanes, str(out), cache, deck and str(deck)])]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("CHILD ")), None)
    if line is None:
        print(proc.stdout[-3000:], proc.stderr[-3000:])
        raise SystemExit(f"study with {devices} devices, lanes {lanes} failed")
    return json.loads(line[6:])


def section_rates(args, base, cache):
    runs = []
    print(f"\nMonte Carlo study of four_stage.toml: {args.samples} samples, chunks of {args.chunk}, seed {args.seed}; "
          f"studies under {base}")
    for devices in args.devices:
        for lanes in args.lanes:
            r = child(devices, args, lanes, base / f"d{devices}-l{lanes}", cache)
            runs.append(r)
            row(f"{devices} device(s), lanes {lanes}: samples/s (steady state); compile [s]",
                f"{r['samples_per_s']:.1f}; {r['compile_s']:.1f}")
            row("  completed; seconds per chunk", f"{r['completed']}/{r['samples']}; "
                + " ".join(f"{p['seconds']:.1f}" for p in r["per_chunk"]))
            row("  peak RSS after each chunk [MB]", " ".join(f"{p['max_rss_mb']:.0f}" for p in r["per_chunk"]))
            row("  load average after the run", r["per_chunk"][-1]["load"])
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
    by_lanes = {}
    for r in runs:
        by_lanes.setdefault(r["lanes"], {})[r["devices"]] = r["samples_per_s"]
    for lanes, rates in by_lanes.items():
        if 1 in rates and 2 in rates:
            row(f"speed-up of 2 host devices over 1, lanes {lanes} (load {load()})", f"{rates[2] / rates[1]:.2f}x")
    return runs


# --- baselines outside JAX ------------------------------------------------------------------------


def apsides(x):
    """Apoapsis and periapsis radii [m] of the two-body orbit (the deck's GM) of the twin's state ``x``."""
    import _fourstage

    r, v = np.asarray(x[:3]), np.asarray(x[3:6])
    energy = 0.5 * v @ v - _fourstage.MU / np.linalg.norm(r)
    a = -_fourstage.MU / (2.0 * energy)
    e_vec = ((v @ v - _fourstage.MU / np.linalg.norm(r)) * r - (r @ v) * v) / _fourstage.MU
    e = np.linalg.norm(e_vec)
    return a * (1.0 + e), a * (1.0 - e)


def twin_apsides(run):
    """:data:`APSIDES` of a twin run, in that order [m]."""
    return np.array([*apsides(run["event_state"]["E5"]), *apsides(run["x"])])


def section_baselines(args, study):
    import concurrent.futures

    import numba

    import _fourstage
    from flightsim_jax.studies import montecarlo as M

    df = M.load_dataset(study["out"])
    manifest = M.read_manifest(study["out"])
    ok = df[df["status"] == 0].head(args.baseline_samples)
    n = len(ok)
    factors = [_fourstage.study_factors(FOUR_STAGE, {c: r[c] for c in manifest["dispersed"]})
               for _, r in ok.iterrows()]
    jax_apsides = ok[list(APSIDES)].to_numpy()
    print(f"\nBaselines: benchmarks/_fourstage.py on the first {n} completed samples of the study "
          f"({study['devices']} device(s), lanes {study['lanes']}), dispersed values from its dataset")
    t = time.perf_counter()
    _fourstage.Mission(FOUR_STAGE).run_dp5(1e-6, 1e-3)
    _fourstage.Mission(FOUR_STAGE).run_scipy("RK45", 1e-6, 1e-3)
    row("numba compile (excluded from the rates) [s]", f"{time.perf_counter() - t:.1f}")
    t = time.perf_counter()
    ref = [twin_apsides(_fourstage.Mission(FOUR_STAGE, f).run_dp5(TIGHT_RTOL, TIGHT_ATOL)) for f in factors]
    ref = np.array(ref)
    row(f"reference: twin DP5 rtol {TIGHT_RTOL:g} atol {TIGHT_ATOL:g} on the {n} samples [s]",
        f"{time.perf_counter() - t:.1f}")
    jax_err = np.abs(jax_apsides - ref).max(axis=1)  # per sample, worst of the four apsides [m]
    target = float(jax_err.max())
    row("study (JAX, the deck's tolerances) vs reference: worst apsis error, median / max over samples [m]",
        f"{np.median(jax_err):.3e} / {target:.3e}")
    fig = dict(samples=n, reference=dict(rtol=TIGHT_RTOL, atol=TIGHT_ATOL), jax_error_m=dict(
        median=float(np.median(jax_err)), max=target))

    def calibrate(fly):
        """Loosest rtol of SWEEP whose first-sample apsis error is within ``target``; (rtol, error)."""
        last = None
        for rtol in SWEEP:
            try:
                err = float(np.abs(twin_apsides(fly(factors[0], float(rtol), float(1e3 * rtol))) - ref[0]).max())
            except RuntimeError:
                continue
            last = (float(rtol), err)
            if err <= target:
                break
        return last

    def scipy_fly(method, jit=True):
        return lambda f, rtol, atol: _fourstage.Mission(FOUR_STAGE, f, jit=jit).run_scipy(method, rtol, atol)

    def timed_runs(fly, rtol, count):
        errors, times = [], []
        for i in range(count):
            m = _fourstage.Mission(FOUR_STAGE, factors[i], jit=fly["jit"])
            t = time.perf_counter()
            run = m.run_scipy(fly["method"], rtol, 1e3 * rtol)
            times.append(time.perf_counter() - t)
            errors.append(float(np.abs(twin_apsides(run) - ref[i]).max()))
        return errors, times

    best = None
    for method in ("RK45", "DOP853"):
        rtol, err = calibrate(scipy_fly(method))
        t = time.perf_counter()
        scipy_fly(method)(factors[0], rtol, 1e3 * rtol)
        secs = time.perf_counter() - t
        row(f"solve_ivp {method} + numba RHS calibrated: rtol; first-sample error [m]; seconds", f"{rtol:.2g}; "
            f"{err:.3e}; {secs:.2f}")
        key = (0, secs) if err <= target else (1, err)
        if best is None or key < best[0]:
            best = (key, method, rtol)
    _, method, rtol = best
    for label, jit, count in (("a. solve_ivp, NumPy RHS (interpreted)", False, min(args.python_samples, n)),
                              ("b. solve_ivp + numba RHS", True, n)):
        errors, times = timed_runs(dict(method=method, jit=jit), rtol, count)
        rate = count / sum(times)
        row(f"{label}, {method} rtol {rtol:.2g}, {count} samples: traj/s; worst apsis error [m]",
            f"{rate:.3f}; {max(errors):.3e}   (load {load()})")
        fig["scipy_python" if not jit else "scipy_numba"] = dict(method=method, rtol=rtol, samples=count, rate=rate,
                                                                 max_error_m=max(errors))
    rtol_c, err_c = calibrate(lambda f, rt, at: _fourstage.Mission(FOUR_STAGE, f).run_dp5(rt, at))
    threads = numba.get_num_threads()
    missions = [_fourstage.Mission(FOUR_STAGE, f) for f in factors]
    t = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        runs = list(pool.map(lambda m: m.run_dp5(rtol_c, 1e3 * rtol_c), missions))
    wall = time.perf_counter() - t
    err = float(max(np.abs(twin_apsides(r) - ref[i]).max() for i, r in enumerate(runs)))
    row(f"c. numba DP5 rtol {rtol_c:.2g}, {threads} thread(s), {n} samples: traj/s; worst apsis error [m]",
        f"{n / wall:.2f}; {err:.3e}   (load {load()})")
    fig["numba_dp5"] = dict(rtol=rtol_c, threads=threads, samples=n, rate=n / wall, max_error_m=err)
    return fig


# --- LinCov against the study -------------------------------------------------------------------------


def section_lincov(args, study):
    from bench_lincov import NONLINEAR, OUTPUTS

    from flightsim_jax.mission.deck import load_deck
    from flightsim_jax.studies import montecarlo as M
    from flightsim_jax.studies.lincov import deck_lincov

    spec = load_deck(FOUR_STAGE).without_output_grid()
    t = time.perf_counter()
    lc, _ = deck_lincov(spec)
    lincov_s = time.perf_counter() - t
    row("\nLinCov of the deck's dispersions (deck_lincov: prepare, resolve, compile, run) [s]",
        f"{lincov_s:.1f}   (load {load()})")
    df = M.load_dataset(study["out"])
    df = df[df["status"] == 0]
    x = df[list(lc.input_names)].to_numpy()
    s_x = np.cov(x.T)
    names = list(OUTPUTS)  # final.*: the end of flight, one definition in both (EventLog.end_of_flight)
    print(f"  {'output':<30} {'MC sigma':>12} {'+-':>9} {'LinCov':>12} {'ratio':>7} {'CRN ratio':>9}")
    outputs, gaps = {}, []
    for name, listed in zip(names, OUTPUTS):
        i = lc.index(name)
        y = df[name].to_numpy()
        mc = float(np.std(y, ddof=1))
        lin = lc.sigma(name)
        crn = float(np.sqrt(lc.jacobian[i] @ s_x @ lc.jacobian[i]))
        if listed not in NONLINEAR:
            gaps.append(abs(mc / crn - 1.0))
        outputs[name] = dict(mc_sigma=mc, lincov_sigma=lin, ratio=lin / mc, crn_ratio=crn / mc)
        print(f"  {name:<30} {mc:>12.5g} {mc / np.sqrt(2 * len(df)):>9.2g} {lin:>12.5g} {lin / mc:>7.3f} "
              f"{crn / mc:>9.4f}{'   (not expected: see bench_lincov)' if listed in NONLINEAR else ''}")
    gap = max(gaps)
    needed = int(np.ceil(0.5 / max(gap, 1e-6) ** 2))
    mc_s = needed / study["samples_per_s"] + study["compile_s"]
    row("worst |MC / LinCov(CRN) - 1| over the outputs expected to agree", f"{gap:.3g}")
    row("Monte Carlo samples for a sigma that accurate (1/sqrt(2N)); their time with compile [s]",
        f"{needed}; {mc_s:.0f}  (at {study['samples_per_s']:.1f} samples/s, compile {study['compile_s']:.0f} s)")
    row("LinCov time / Monte Carlo time at the same sigma accuracy", f"{lincov_s / mc_s:.2f}")
    return dict(lincov_s=lincov_s, samples=len(df), worst_crn_gap=gap, mc_samples_for_same_accuracy=needed,
                mc_s_for_same_accuracy=mc_s, outputs=outputs)


# --- memory ---------------------------------------------------------------------------------------


def rss_trend(r, project_to=1_000_000):
    """Growth per sample of the peak RSS and of the current RSS (lines through the second half of the chunks) and
    both projected to ``project_to`` samples [MB]; Parquet bytes per sample and projected [GB]. The peak is set by
    the compile (XLA's working memory) before the first chunk, so a flat peak alone would hide a slow leak: the
    current RSS after each chunk shows one."""
    peak = np.array([p["max_rss_mb"] for p in r["per_chunk"]])
    cur = np.array([p["rss_mb"] for p in r["per_chunk"]], float)
    done = r["chunk"] * (np.arange(peak.size) + 1.0)
    h = peak.size // 2

    def slope(y):
        return float(np.polyfit(done[h:], y[h:], 1)[0]) if peak.size - h >= 2 else float("nan")

    s_peak, s_cur = slope(peak), slope(cur)
    return dict(peak_first_mb=float(peak[0]), peak_half_mb=float(peak[h]), peak_last_mb=float(peak[-1]),
                rss_first_mb=float(cur[0]), rss_half_mb=float(cur[h]), rss_last_mb=float(cur[-1]),
                rss_mb=cur.tolist(), slope_mb_per_sample=s_peak, rss_slope_mb_per_sample=s_cur,
                projected_peak_mb=float(peak[-1] + s_peak * (project_to - done[-1])),
                projected_rss_mb=float(cur[-1] + s_cur * (project_to - done[-1])),
                parquet_bytes_per_sample=r["parquet_bytes"] / r["samples"],
                projected_parquet_gb=r["parquet_bytes"] / r["samples"] * project_to / 1e9)


def section_memory(args, base, cache):
    out = {}
    print("\nMemory: peak (VmHWM) and current (VmRSS) RSS after each chunk; lines through the second half -> 10^6")
    for name, deck, samples, chunk in (("burn_to_apoapsis", CHEAP_DECK, args.memory_samples, args.memory_chunk),
                                       ("four_stage", None, args.memory_four_stage_samples, args.chunk)):
        r = child(1, args, args.lanes[0], base / f"mem-{name}", cache, samples=samples, chunk=chunk, deck=deck)
        tr = rss_trend(r)
        peaks = [p["max_rss_mb"] for p in r["per_chunk"]]
        every = max(1, len(peaks) // 10)
        row(f"{name}: {samples} samples in chunks of {chunk}: samples/s; compile [s]",
            f"{r['samples_per_s']:.1f}; {r['compile_s']:.1f}   (load {r['per_chunk'][-1]['load']})")
        row(f"  peak RSS every {every} chunk(s) [MB]", " ".join(f"{x:.0f}" for x in peaks[::every]) + f" {peaks[-1]:.0f}")
        row(f"  current RSS every {every} chunk(s) [MB]", " ".join(f"{x:.0f}" for x in tr["rss_mb"][::every])
            + f" {tr['rss_mb'][-1]:.0f}")
        row("  peak RSS first chunk / half-way / last [MB]", f"{tr['peak_first_mb']:.0f} / {tr['peak_half_mb']:.0f} / "
            f"{tr['peak_last_mb']:.0f}")
        row("  current RSS first chunk / half-way / last [MB]", f"{tr['rss_first_mb']:.0f} / {tr['rss_half_mb']:.0f} / "
            f"{tr['rss_last_mb']:.0f}")
        row("  growth over the second half, peak; current [MB per 1000 samples]",
            f"{1e3 * tr['slope_mb_per_sample']:.4f}; {1e3 * tr['rss_slope_mb_per_sample']:.4f}")
        row("  projected to 10^6 samples: peak; current RSS [MB]",
            f"{tr['projected_peak_mb']:.0f}; {tr['projected_rss_mb']:.0f}")
        row("  Parquet [bytes per sample]; projected at 10^6 samples [GB]",
            f"{tr['parquet_bytes_per_sample']:.0f}; {tr['projected_parquet_gb']:.2f}")
        out[name] = dict(samples=samples, chunk=chunk, samples_per_s=r["samples_per_s"], compile_s=r["compile_s"],
                         peaks_mb=peaks, **tr)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--chunk", type=int, default=64)
    ap.add_argument("--lanes", type=int, nargs="+", default=[4, 16])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    ap.add_argument("--baseline-samples", type=int, default=8, help="samples of the first study the baselines fly")
    ap.add_argument("--python-samples", type=int, default=2, help="of those, flown with the interpreted RHS")
    ap.add_argument("--memory-samples", type=int, default=100_000, help="the cheap deck's memory study")
    ap.add_argument("--memory-chunk", type=int, default=1000)
    ap.add_argument("--memory-four-stage-samples", type=int, default=1024)
    ap.add_argument("--out", help="directory for the studies (default: a temporary one)")
    ap.add_argument("--child", help=argparse.SUPPRESS)  # internal: run one study, print its JSON
    args = ap.parse_args()
    if args.child:
        lanes, out, cache, deck = json.loads(args.child)
        print("CHILD " + json.dumps(one_study(args.samples, args.chunk, lanes, args.seed, out, cache, deck)))
        return
    env = report_environment()
    base = Path(args.out or tempfile.mkdtemp(prefix="bench_mc_"))
    cache = str(base / "jax-cache")
    figures = dict(samples=args.samples, chunk=args.chunk, seed=args.seed, sections=args.sections)
    need_study = {"rates", "baselines", "lincov"} & set(args.sections)
    if need_study:
        runs = (section_rates(args, base, cache) if "rates" in args.sections
                else [child(1, args, args.lanes[0], base / f"d1-l{args.lanes[0]}", cache)])
        figures["runs"] = runs
        study = runs[0]
        rate1 = {r["devices"]: r["samples_per_s"] for r in runs if r["lanes"] == study["lanes"]}
    if "baselines" in args.sections:
        b = section_baselines(args, study)
        figures["baselines"] = b
        print("\nSummary (trajectories per second; baselines at the study's apsis accuracy or better)")
        for devices, rate in sorted(rate1.items()):
            row(f"study, {devices} host device(s), lanes {study['lanes']}", f"{rate:,.1f}")
        ratios = {}
        for key, label in (("scipy_python", "a. solve_ivp, NumPy RHS"), ("scipy_numba", "b. solve_ivp + numba RHS"),
                           ("numba_dp5", "c. numba DP5")):
            ratios[key] = {str(d): rate / b[key]["rate"] for d, rate in rate1.items()}
            row(label, f"{b[key]['rate']:,.2f}   study / this: "
                + ", ".join(f"{d} device(s) {x:,.1f}x" for d, x in ratios[key].items()))
        figures["ratios"] = ratios
    if "lincov" in args.sections:
        figures["lincov"] = section_lincov(args, study)
    if "memory" in args.sections:
        figures["memory"] = section_memory(args, base, cache)
    finish("bench_montecarlo", env, figures)


if __name__ == "__main__":
    main()
