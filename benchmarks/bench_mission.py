"""Benchmark: the bundled four-stage mission (E1-E10) under diffrax + ``jax.vmap``, against an independent NumPy /
numba re-implementation flown by ``scipy.integrate.solve_ivp`` and by a numba Dormand-Prince 5(4).

Usage (from the repository root)::

    python benchmarks/bench_mission.py [--batch 1000] [--baseline-runs 10] [--dp5-runs 200] [--repeats 5]
                                       [--batch-repeats 1] [--dispersion population|thrust-isp]

Sections of the printed report (``benchmarks/README.md`` says exactly what each figure measures):

1. The bundled deck as shipped: input processing, compile time of ``run_mission`` against the 10 s target,
   steady-state run time of one mission.
2. ``--batch`` dispersed missions under ``jax.jit(jax.vmap(...))``, output grid off. Dispersions: by default
   the issue-7 population (``flightsim_jax.analysis.population_factors``, seed 2026, applied by
   ``disperse_population``: every stage's vacuum thrust +-2 % and Isp +-1 %, dry masses +-1 %, propellant loads
   +-0.5 %, the drag table +-10 %, the density +-10 %, all 3-sigma normal); ``--dispersion thrust-isp``: the older
   study (thrust from E4 on and Isp of all stages, +-2 % uniform, numpy seed 2026, ``disperse_rocket``). The same
   factors go to the baselines. Rate, solver steps per phase (median, max), and where the time goes: the
   vector field's cost per evaluation inside a compiled loop (one state, and per member of a vmapped batch of
   states) times the RHS evaluations the batch pays (steps x 6 Tsit5 stages, the batch paying each phase's
   slowest member) against the batch's cost per trajectory.
3. Baselines on ``benchmarks/_fourstage.py``: the deck's models re-implemented in plain Python (numba-compatible),
   its event sequence as a plain list of phases, t0 logic of its own. Checked against the library on the
   nominal mission with tight tolerances on both sides (model agreement: event times, final position, final
   semi-major axis). Then, each calibrated on the nominal mission to the loosest half-decade tolerance whose
   final-position error (vs the baseline's own tight reference) is within the JAX run's (vs the tight JAX
   reference):
   a. ``solve_ivp`` (RK45 / DOP853) with the RHS and event functions compiled by ``numba.njit``, per mission;
   b. the numba Dormand-Prince 5(4) of ``_dopri5.py`` (events root-found on its dense output), per mission,
      missions spread over ``numba.get_num_threads()`` Python threads (the integrator releases the GIL);
   c. ``solve_ivp`` with the same RHS interpreted (pure Python / NumPy), nominal mission only.
   Event times and final orbits are compared with the JAX batch sample by sample.
4. Summary: rates, ratios, accuracies, and a one-line JSON summary (``BENCH_SUMMARY {...}``).

Timings are wall-clock: run on an otherwise idle machine (the load average is printed at start and at the end).
"""

import argparse
import concurrent.futures
import dataclasses
import math
import statistics
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.analysis import disperse_population, disperse_rocket, population_factors  # noqa: E402
from flightsim_jax.dynamics import evaluate  # noqa: E402
from flightsim_jax.executive.trajectory import STATUS, run_mission  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402

import _fourstage  # noqa: E402
from _common import (compile_timed, finish, report_environment, row, row_compile, row_steps_per_phase,  # noqa: E402
                     steady_state, steps_per_phase)

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
COMPILE_TARGET_S = 10.0  # the target for compiling run_mission [s]
DISPERSION = 0.02  # --dispersion thrust-isp: +-2 % uniform on thrust (stages from E4 on) and Isp (all stages)
SEED = 2026  # the population's PRNG seed (population_factors), or numpy's (thrust-isp)
POPULATION_FIELDS = ("thrust", "isp", "dry_mass", "propellant", "cd", "density")
TIGHT_RTOL, TIGHT_ATOL = 1e-12, 1e-9  # tight references (JAX Dopri8 and the baseline's DP5 / DOP853)
SWEEP = 10.0 ** np.arange(-6.0, -12.5, -0.5)  # calibration: rtol, loose to tight; atol = rtol * deck atol / rtol
TSIT5_STAGES = 6  # new vector-field evaluations per Tsit5 step (7 stages, first same as last)
MU = _fourstage.MU


def semi_major_axis(r, v):
    """[m] of ECI ``r`` [m], ``v`` [m/s] about the deck's WGS-84 GM."""
    r, v = np.asarray(r), np.asarray(v)
    return -MU / (2.0 * (0.5 * np.dot(v, v) - MU / np.linalg.norm(r)))


def with_solver(spec, **kw):
    """The deck with the output grid off and the given ``[solver]`` fields replaced."""
    return dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0),
                               solver=dataclasses.replace(spec.solver, **kw))


def dispersions(mode, n, n_stages):
    """The batch's dispersions: ``(args, disperse, twin_factors, description)``: ``args`` a pytree with a leading
    batch axis of ``n``, ``disperse(program, arg) -> program`` (one sample, traceable: vmapped over ``args``),
    ``twin_factors(i)`` the same sample's factors for ``_fourstage.Mission``.

    * ``population``: the issue-7 population, ``population_factors(SEED, n, n_stages)`` through
      ``disperse_population``;
    * ``thrust-isp``: thrust set at E4 and later and Isp of every stage scaled by factors uniform in
      [1 - 2 %, 1 + 2 %] (numpy seed ``SEED``) through ``disperse_rocket`` (as ``tests/test_mission.py``).
    """
    if mode == "population":
        factors = population_factors(SEED, n, n_stages)
        host = jax.device_get(factors)
        return (factors, disperse_population,
                lambda i: {k: np.asarray(getattr(host, k))[i] for k in POPULATION_FIELDS},
                "the issue-7 population: every stage's thrust +-2 %, Isp +-1 %, dry masses +-1 %, propellant "
                "+-0.5 %,\n   C_D table +-10 %, density +-10 % (3-sigma normal), PRNG seed "
                f"{SEED}, disperse_population")
    rng = np.random.default_rng(SEED)
    kt, ki = 1.0 + DISPERSION * rng.uniform(-1, 1, n), 1.0 + DISPERSION * rng.uniform(-1, 1, n)
    return ((jnp.asarray(kt), jnp.asarray(ki)),
            lambda p, a: disperse_rocket(p, a[0], a[1], thrust_from_event="E4"),
            lambda i: _fourstage.thrust_isp_factors(kt[i], ki[i], n_stages),
            f"thrust from E4 on and Isp of all stages +-{100 * DISPERSION:g} %,\n   uniform, numpy seed {SEED}, "
            "disperse_rocket")


def batch_size(args):
    return int(jax.tree.leaves(args)[0].shape[0])


def vector_field_cost_us(program, args, disperse, loops=200):
    """``(one evaluation for one state, per member of a vmapped batch of states)`` of the library's vector
    field inside a compiled ``fori_loop`` [us] (models of the first event, the batch's dispersed models; the
    fastest of three timed calls)."""
    def loop(models, y):
        def body(i, yy):
            dy, _ = evaluate(1.0 + 1e-3 * i, yy, models)
            return jax.tree.map(lambda a, d: a + 1e-20 * d, yy, dy)
        return jax.lax.fori_loop(0, loops, body, y)

    single = jax.jit(loop)
    batched = jax.jit(jax.vmap(loop))
    n_batch = batch_size(args)
    models_b = jax.jit(jax.vmap(lambda a: disperse(program, a).models))(args)
    y_b = jax.tree.map(lambda a: jnp.broadcast_to(a, (n_batch,) + jnp.shape(a)), program.y0)
    out = []
    for fn, args, n in ((single, (program.models, program.y0), 1), (batched, (models_b, y_b), n_batch)):
        jax.block_until_ready(fn(*args))
        best = math.inf
        for _ in range(3):  # the least disturbed of three
            start = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best = min(best, time.perf_counter() - start)
        out.append(1e6 * best / loops / n)
    return tuple(out)


def bench_single(repeats):
    """Section 1; returns ``(program, result, steady-state seconds)``."""
    start = time.perf_counter()
    spec = load_deck(DECK)
    program = build_mission(spec)
    cold_s = time.perf_counter() - start
    start = time.perf_counter()
    build_mission(load_deck(DECK))
    warm_s = time.perf_counter() - start
    compiled, trace_s, compile_s = compile_timed(lambda p: run_mission(p), program)
    result, run_s = steady_state(compiled, (program,), repeats)
    lay = program.layout
    fired = [lay.event_names[i] for i in np.asarray(result.log.index) if i >= 0]
    print(f"\n1. Four-stage mission, bundled deck ({len(lay.event_names)} events; {lay.solver}, rtol {lay.rtol:g}, "
          f"atol {lay.atol:g}; outputs every {spec.output.dt:g} s)")
    row("input processing, load_deck + build_mission: first / warm [s]", f"{cold_s:.2f} / {warm_s:.2f}")
    row_compile(trace_s, compile_s, COMPILE_TARGET_S)
    row(f"steady-state run, median of {repeats} [ms]", f"{1e3 * run_s:.1f}")
    row("status; solver steps (all phases)", f"{STATUS[int(result.status)]}; {int(np.sum(result.log.steps))}")
    row("events fired", " ".join(fired))
    row("final time [s]; final semi-major axis [km]",
        f"{float(result.t_final):.1f}; "
        f"{semi_major_axis(result.y_final.r, result.y_final.v) / 1e3:.3f}")
    row("trajectories per second (one at a time)", f"{1.0 / run_s:,.1f}")
    return program, result, run_s, trace_s + compile_s


def bench_batch(program, args, disperse, description, repeats):
    """Section 2; returns ``(batched result, trajectories per second, median seconds, steps the batch pays,
    compile seconds, steps per phase)``."""
    fn = jax.vmap(lambda a: run_mission(disperse(program, a)))
    n = batch_size(args)
    compiled, trace_s, compile_s = compile_timed(fn, args)
    start = time.perf_counter()
    result = jax.block_until_ready(compiled(args))
    first_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = jax.block_until_ready(compiled(args))
        times.append(time.perf_counter() - start)
    result, run_s = jax.device_get(result), statistics.median(times) if times else first_s
    status = np.asarray(result.status)
    rate = n / run_s
    lay = program.layout
    s1 = lay.event_names.index("S1")
    steps = np.asarray(result.log.steps)  # (batch, slot): steps of the phase that ended in each slot
    index = np.asarray(result.log.index)  # (batch, slot): the event that ended the phase in each slot (-1: none)
    table = steps_per_phase(lay.event_names, index, steps)
    ended = max(table, key=lambda name: table[name]["max"])  # phases by the event ending them, not by slot
    worst = np.where(index == lay.event_names.index(ended), steps, 0).max(axis=1)  # 0 where it did not fire
    print(f"\n2. {n} dispersed missions under jax.jit(jax.vmap(...)): {description}; output grid off: "
          "output.dt = 0")
    row_compile(trace_s, compile_s)
    row("first call after compile [s]", f"{first_s:.2f}")
    row(f"steady-state run, median of {repeats} [s]", f"{run_s:.2f}")
    row("fraction with status 0 (completed)", f"{np.mean(status == 0):.3f}  ({np.sum(status == 0)} / {status.size})")
    for code in sorted(set(status.tolist()) - {0}):
        row(f"  status {code} ({STATUS[code]})", f"{np.sum(status == code)}")
    row("samples where S1 fired (event path differs)", f"{int(np.sum(np.asarray(result.fired)[:, s1]))}")
    if "F5" in lay.event_names:
        row("samples where F5 fired (stage-3 terminal freeze)",
            f"{int(np.sum(np.asarray(result.fired)[:, lay.event_names.index('F5')]))}")
    row("solver steps per mission: median / max", f"{int(np.median(steps.sum(axis=1)))} / {steps.sum(axis=1).max()}")
    row("steps the batch pays (sum over slots of the batch maximum)", f"{steps.max(axis=0).sum()}")
    row(f"costliest phase (ending at {ended}): steps median / max", f"{table[ended]['median']:.0f} / "
        f"{worst.max()} (max_steps {lay.max_steps})")
    slow = worst > 1000
    row("  samples with > 1000 steps in that phase", f"{np.sum(slow)}")
    if slow.any() and not slow.all():
        row("steps the batch would pay without those samples", f"{steps[~slow].max(axis=0).sum()}")
    row_steps_per_phase(table)
    row("trajectories per second", f"{rate:,.1f}")
    return result, rate, run_s, int(steps.max(axis=0).sum()), trace_s + compile_s, table


def event_dt(times, jax_times, names):
    """max |t_twin - t_JAX| [s] over the events both fired (E1..E10, and R1 / S1 where recorded)."""
    out = 0.0
    for k, name in enumerate(names):
        tj = float(jax_times[k])
        if name in times and np.isfinite(tj):
            out = max(out, abs(times[name] - tj))
    return out


def calibrate(fly, target, reference):
    """Loosest rtol of :data:`SWEEP` (atol = 1e3 rtol, the deck's ratio) whose nominal final-position error vs
    ``reference`` (8,) is within ``target`` [m]; ``fly(rtol, atol) -> run``. Returns ``(rtol, atol, error, run,
    tried)`` with ``tried`` = [(rtol, error or None when the run failed)]."""
    tried, last = [], None
    for rtol in SWEEP:
        atol = 1e3 * rtol
        try:
            run = fly(float(rtol), float(atol))
        except RuntimeError:
            tried.append((float(rtol), None))
            continue
        error = float(np.linalg.norm(run["x"][:3] - reference[:3]))
        tried.append((float(rtol), error))
        last = (float(rtol), float(atol), error, run, tried)
        if error <= target:
            return last
    return last


def bench_baselines(program, spec, nominal, batch, twin_factors, n_loop, n_dp5):
    """Section 3; returns a dict of figures."""
    names = list(program.layout.event_names)
    jax_times = np.asarray(nominal.event_time)
    fig = {}
    # the tight JAX reference of the nominal mission
    tight_program = build_mission(with_solver(spec, solver="dopri8", rtol=TIGHT_RTOL, atol=TIGHT_ATOL))
    tight = jax.device_get(jax.jit(lambda p: run_mission(p))(tight_program))
    r_tight = np.asarray(tight.y_final.r)
    jax_error = float(np.linalg.norm(np.asarray(nominal.y_final.r) - r_tight))

    print("\n3. Baselines: benchmarks/_fourstage.py (the deck's models in plain Python, numba-compiled or interpreted;"
          "\n   the event sequence as a plain list of phases; R1 and S1 recorded by solve_ivp, not by DP5)")
    start = time.perf_counter()
    twin = _fourstage.Mission(DECK)
    twin.run_dp5(1e-6, 1e-3)
    compile_dp5 = time.perf_counter() - start
    start = time.perf_counter()
    twin.run_scipy("RK45", 1e-6, 1e-3)
    compile_scipy = time.perf_counter() - start
    row("numba compile, first DP5 mission / first solve_ivp mission (excluded) [s]",
        f"{compile_dp5:.1f} / {compile_scipy:.1f}")
    ref = twin.run_dp5(TIGHT_RTOL, TIGHT_ATOL)
    ref_scipy = twin.run_scipy("DOP853", TIGHT_RTOL, TIGHT_ATOL)
    x_ref = ref["x"]
    agree_r = float(np.linalg.norm(x_ref[:3] - r_tight))
    agree_dt = event_dt(ref["event_time"], np.asarray(tight.event_time), names)
    agree_a = abs(semi_major_axis(x_ref[:3], x_ref[3:6]) - semi_major_axis(tight.y_final.r, tight.y_final.v))
    row(f"model agreement, nominal, both tight (JAX Dopri8 vs numba DP5, rtol {TIGHT_RTOL:g} atol {TIGHT_ATOL:g}):", "")
    row("  max |dt_event| [s]; |dr_final| [m]; |da_final| [m]", f"{agree_dt:.2e}; {agree_r:.3e}; {agree_a:.3e}")
    row("  baseline DP5 vs DOP853 tight, |dr_final| [m] (integrator check)",
        f"{np.linalg.norm(x_ref[:3] - ref_scipy['x'][:3]):.3e}")
    row(f"target: JAX {program.layout.solver} rtol {program.layout.rtol:g} vs tight JAX, |dr_final| [m]",
        f"{jax_error:.3e}")
    fig.update(model_agreement=dict(max_dt_event_s=agree_dt, dr_final_m=agree_r, da_final_m=agree_a),
               jax_final_position_error_m=jax_error, numba_compile_s=compile_dp5 + compile_scipy)

    # a. solve_ivp with numba RHS
    best = None
    for method in ("RK45", "DOP853"):
        cal = calibrate(lambda rt, at, method=method: twin.run_scipy(method, rt, at), jax_error, x_ref)
        rtol, atol, err, run, tried = cal
        start = time.perf_counter()
        twin.run_scipy(method, rtol, atol)
        secs = time.perf_counter() - start
        row(f"a. solve_ivp {method} + numba RHS: chosen rtol {rtol:.2g} atol {atol:.2g}: |dr| [m]; nfev; s",
            f"{err:.3e}; {run['nfev']}; {secs:.2f}")
        # the faster of those within the target; the more accurate when neither is
        key = (0, secs) if err <= jax_error else (1, err)
        if best is None or key < best[0]:
            best = (key, method, rtol, err, atol, run)
    _, method, rtol, err, atol, run = best
    row("   nominal at the timed setting: max |dt_event| vs JAX run [s]",
        f"{event_dt(run['event_time'], jax_times, names):.2e}")
    times, worst_dt, worst_da, paths_differ = [], 0.0, 0.0, 0
    for i in range(n_loop):
        m = _fourstage.Mission(DECK, twin_factors(i))
        start = time.perf_counter()
        r = m.run_scipy(method, rtol, atol)
        times.append(time.perf_counter() - start)
        jax_fired = {name for k, name in enumerate(names) if np.isfinite(batch.event_time[i][k])}
        paths_differ += set(r["event_time"]) != jax_fired
        worst_dt = max(worst_dt, event_dt(r["event_time"], np.asarray(batch.event_time[i]), names))
        worst_da = max(worst_da, abs(semi_major_axis(r["x"][:3], r["x"][3:6])
                                     - semi_major_axis(batch.y_final.r[i], batch.y_final.v[i])))
    loop_rate, loop_total_rate = 1.0 / statistics.median(times), n_loop / sum(times)
    row(f"   timed {method} rtol {rtol:.2g}, {n_loop} dispersed: median / max [s]",
        f"{statistics.median(times):.3f} / {max(times):.3f}")
    row("   vs the JAX batch: max |dt_event| [s]; max |da_final| [m]", f"{worst_dt:.2e}; {worst_da:.3e}")
    row("   samples whose fired events (incl. R1, S1) differ from the JAX batch's", f"{paths_differ} / {n_loop}")
    row("   trajectories per second: 1 / median; n / total", f"{loop_rate:,.2f}; {loop_total_rate:,.2f}")
    fig["scipy_numba"] = dict(method=method, rtol=rtol, atol=atol, nominal_error_m=err, rate_median=loop_rate,
                              rate_total=loop_total_rate, max_dt_event_s=worst_dt, max_da_m=worst_da, runs=n_loop,
                              event_paths_differ=paths_differ)

    # b. numba DP5
    rtol_b, atol_b, err_b, run_b, _ = calibrate(lambda rt, at: twin.run_dp5(rt, at), jax_error, x_ref)
    row(f"b. numba DP5: chosen rtol {rtol_b:.2g} atol {atol_b:.2g}: |dr| [m]; steps; nfev",
        f"{err_b:.3e}; {run_b['steps']}; {run_b['nfev']}")
    row("   nominal: max |dt_event| vs JAX run [s]", f"{event_dt(run_b['event_time'], jax_times, names):.2e}")
    threads = numba.get_num_threads()
    missions = [_fourstage.Mission(DECK, twin_factors(i)) for i in range(n_dp5)]
    start = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        runs = list(pool.map(lambda m: m.run_dp5(rtol_b, atol_b), missions))
    wall = time.perf_counter() - start
    dp5_dt = max(event_dt(r["event_time"], np.asarray(batch.event_time[i]), names) for i, r in enumerate(runs))
    dp5_da = max(abs(semi_major_axis(r["x"][:3], r["x"][3:6]) - semi_major_axis(batch.y_final.r[i], batch.y_final.v[i]))
                 for i, r in enumerate(runs))
    steps = np.array([r["steps"] for r in runs])
    dp5_rate = n_dp5 / wall
    row(f"   {n_dp5} dispersed over {threads} thread(s): wall [s]; steps median / max", f"{wall:.2f}; "
        f"{int(np.median(steps))} / {steps.max()}")
    row("   vs the JAX batch: max |dt_event| [s]; max |da_final| [m]", f"{dp5_dt:.2e}; {dp5_da:.3e}")
    row("   trajectories per second", f"{dp5_rate:,.1f}")
    fig["numba_dp5"] = dict(rtol=rtol_b, atol=atol_b, nominal_error_m=err_b, rate=dp5_rate, threads=threads,
                            max_dt_event_s=dp5_dt, max_da_m=dp5_da, runs=n_dp5)

    # c. interpreted RHS
    interp = _fourstage.Mission(DECK, jit=False)
    start = time.perf_counter()
    r = interp.run_scipy(method, rtol, atol)
    py_s = time.perf_counter() - start
    row(f"c. solve_ivp {method} rtol {rtol:.2g}, interpreted RHS, nominal: [s]; nfev; |dr| vs a. [m]",
        f"{py_s:.2f}; {r['nfev']}; {np.linalg.norm(r['x'][:3] - run['x'][:3]):.1e}")
    fig["scipy_python"] = dict(rate=1.0 / py_s, seconds=py_s)
    return fig


def main():
    """Run the four sections and print the report."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=1000, help="dispersed missions in the vmap batch")
    parser.add_argument("--baseline-runs", "--scipy-runs", type=int, default=10, help="dispersed missions flown by solve_ivp")
    parser.add_argument("--dp5-runs", type=int, default=200, help="dispersed missions flown by the numba DP5")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls behind the single-mission median")
    parser.add_argument("--batch-repeats", type=int, default=1,
                        help="timed batch calls (after one untimed-for-the-median first call)")
    parser.add_argument("--dispersion", choices=("population", "thrust-isp"), default="population",
                        help="the issue-7 population on every stage (default), or the older thrust/Isp-only study")
    args = parser.parse_args()
    n_loop, n_dp5 = min(args.baseline_runs, args.batch), min(args.dp5_runs, args.batch)
    wall = time.perf_counter()

    env = report_environment()
    program, nominal, run_s, compile_total = bench_single(args.repeats)
    spec = load_deck(DECK)
    program_off = build_mission(with_solver(spec))
    n_stages = int(np.asarray(program_off.models.mass.dry_masses).shape[0])
    disp_args, disperse, twin_factors, description = dispersions(args.dispersion, args.batch, n_stages)
    batch, vmap_rate, batch_s, steps_paid, _, phase_steps = bench_batch(program_off, disp_args, disperse,
                                                                         description, args.batch_repeats)
    cost_1, cost_b = vector_field_cost_us(program_off, disp_args, disperse)
    evals = TSIT5_STAGES * steps_paid
    per_traj_us = 1e6 * batch_s / args.batch
    physics = evals * cost_b / per_traj_us
    row("vector field, compiled loop: one state / per vmapped member [us]",
        f"{cost_1:.2f} / {cost_b:.2f}")
    row(f"RHS evaluations paid per member (steps paid x {TSIT5_STAGES} stages)", f"{evals}")
    row("batch cost per trajectory [us]; vector field (evals x member cost)",
        f"{per_traj_us:,.0f}; {evals * cost_b:,.0f} = {100 * physics:.0f} %")

    fig = bench_baselines(program_off, spec, nominal, batch, twin_factors, n_loop, n_dp5)
    a, b = fig["scipy_numba"], fig["numba_dp5"]
    print("\n4. Summary (trajectories per second; baselines at the JAX run's nominal final-position accuracy)")
    row("diffrax + vmap (whole batch)", f"{vmap_rate:,.1f}")
    row(f"a. solve_ivp {a['method']} + numba RHS: 1 / median; n / total",
        f"{a['rate_median']:,.2f}; {a['rate_total']:,.2f}   vmap / this = {vmap_rate / a['rate_median']:,.1f}x; "
        f"{vmap_rate / a['rate_total']:,.1f}x")
    row(f"b. numba DP5, {b['threads']} thread(s)", f"{b['rate']:,.1f}   vmap / this = {vmap_rate / b['rate']:,.2f}x")
    row("c. solve_ivp, interpreted RHS (nominal)", f"{fig['scipy_python']['rate']:,.3f}   vmap / this = "
        f"{vmap_rate / fig['scipy_python']['rate']:,.0f}x")
    row("single jitted mission (nominal, output grid on)", f"{1.0 / run_s:,.1f}")
    row("compile time of run_mission (bundled deck)", f"{compile_total:.1f} s   (target < {COMPILE_TARGET_S:g} s: "
        f"{'met' if compile_total < COMPILE_TARGET_S else 'NOT met'})")
    row("vector-field share of the batch's time", f"{100 * physics:.0f} %")
    row("total wall time of this script [s]", f"{time.perf_counter() - wall:.0f}")
    finish("bench_mission", env, dict(
        batch=args.batch, dispersion=args.dispersion, steps_per_phase=phase_steps,
        rates=dict(vmap=vmap_rate, scipy_numba_median=a["rate_median"], scipy_numba_total=a["rate_total"],
                   numba_dp5=b["rate"], scipy_python=fig["scipy_python"]["rate"], single_jit=1.0 / run_s),
        ratios=dict(vmap_over_scipy_numba=vmap_rate / a["rate_median"], vmap_over_numba_dp5=vmap_rate / b["rate"],
                    vmap_over_scipy_python=vmap_rate / fig["scipy_python"]["rate"]),
        compile_s=compile_total,
        vector_field=dict(us_per_eval_single=cost_1, us_per_eval_batch_member=cost_b, evals_paid=evals,
                          batch_us_per_trajectory=per_traj_us, physics_fraction=physics),
        baselines=fig))


if __name__ == "__main__":
    main()
