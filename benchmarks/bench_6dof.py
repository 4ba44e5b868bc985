"""Benchmark: the 6DOF ascent (``flightsim_jax/missions/four_stage_6dof.toml``: rigid body, gimballed engines, 50 Hz TVC
autopilot, 50 Hz strapdown navigation, design wind) against JSBSim's own J246 launch-vehicle script, per simulated
second of powered 6DOF flight.

Usage (from the repository root; ``jsbsim`` is in the ``bench`` extra)::

    python benchmarks/bench_6dof.py [--batch 64] [--repeats 3] [--jsbsim-runs 5]

1. One trajectory: input processing, compile (trace + lower, XLA), steady-state run time of the flight liftoff ->
   parking-orbit cut-off (E5), output grid off; its powered seconds (E5's time: every phase is powered).
2. ``--batch`` trajectories under ``jax.jit(jax.vmap(...))``: each member its own trajectory key (its own IMU noise
   realisation, a Monte Carlo of the navigation errors); compile and steady-state time.
3. JSBSim 1.x, the ``J2461.xml`` script of its distribution (the Jupiter-246 launch vehicle, ``aircraft/J246``: 6DOF,
   two stages, TVC actuators with the 60 1/s lag, 0.085 rad/s and +-0.17 rad limits the autopilot's defaults come
   from; fixed 120 Hz step, its own integrators as the script sets them), stepped from Python with
   ``FGFDMExec.run()``: the powered segment (first ignition to the last engine's cut-off, found in an untimed first
   run) timed in ``--jsbsim-runs`` further runs, median.
4. Rates: simulated powered seconds per wall second, one flight and the batch (member-seconds per wall second); their
   ratios to JSBSim's.

What the comparison is and is not: both are 6DOF launch vehicles through powered flight with flight control, but not
the same vehicle, guidance or tolerances (JSBSim: fixed 1/120 s steps; here Tsit5 at rtol 1e-9 between the 50 Hz
samples, with event root-finding). It says what a powered-flight second costs in each.
"""

import argparse
import contextlib
import os
import statistics
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing
sys.path.insert(0, str(Path(__file__).resolve().parent))  # the shared helpers beside this script

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax.executive.trajectory import STATUS, run_mission  # noqa: E402
from flightsim_jax.io.report import event_rows  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402

from _common import compile_timed, finish, report_environment, row, row_compile, steady_state  # noqa: E402

DECK = resources.files("flightsim_jax") / "missions" / "four_stage_6dof.toml"
JSBSIM_SCRIPT = "scripts/J2461.xml"


def _program():
    spec = load_deck(DECK)
    return build_mission(spec.without_output_grid())


def _with_keys(program, keys):
    return eqx.tree_at(lambda p: p.key, program, keys)


@contextlib.contextmanager
def _quiet_stdout():
    """File descriptor 1 to /dev/null: the J246 script's notify events print from C++ every 10 s of flight."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def _jsbsim_powered(jsbsim, timed):
    """One J2461 run: ``(t_on, t_off, wall seconds of the steps between them)``. Untimed (``timed=None``), it finds the
    powered segment (total thrust of all engines > 0, read each step); timed (``timed=(t_on, t_off)``), it steps to
    ``t_on`` and times the steps to ``t_off``, reading only the clock."""
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.load_script(JSBSIM_SCRIPT)
    fdm.run_ic()
    if timed is None:
        n = fdm.get_propulsion().get_num_engines()
        t_on = t_off = None
        while fdm.run():
            thrust = sum(fdm[f"propulsion/engine[{i}]/thrust-lbs"] for i in range(n))
            if thrust > 0:
                t_on = fdm.get_sim_time() if t_on is None else t_on
                t_off = fdm.get_sim_time()
        return t_on, t_off, None
    t_on, t_off = timed
    while fdm.get_sim_time() < t_on:
        fdm.run()
    start = time.perf_counter()
    while fdm.get_sim_time() < t_off:
        fdm.run()
    return t_on, t_off, time.perf_counter() - start


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--jsbsim-runs", type=int, default=5)
    args = ap.parse_args(argv)
    env = report_environment()

    print("\n1. One 6DOF ascent (four_stage_6dof.toml, liftoff to E5), output grid off")
    start = time.perf_counter()
    program = _program()
    row("input processing [s]", f"{time.perf_counter() - start:.2f}")
    single, trace_s, compile_s = compile_timed(run_mission, program)
    row_compile(trace_s, compile_s)
    res, run_s = steady_state(single, (program,), args.repeats)
    assert int(res.status) == 0, STATUS[int(res.status)]
    powered = float({r["name"]: r for r in event_rows(program, res)}["E5"]["time"])
    row("status; powered flight simulated [s]", f"{STATUS[int(res.status)]}; {powered:.2f}")
    row("run time, steady state (median) [s]", f"{run_s:.3f}")
    rate_one = powered / run_s
    row("powered seconds per wall second, one flight", f"{rate_one:.1f}")

    print(f"\n2. A vmapped batch of {args.batch} (each its own trajectory key: IMU noise)")
    keys = jax.random.key_data(jax.random.split(jax.random.PRNGKey(2026), args.batch)).astype(np.uint32)
    batched = jax.vmap(lambda k: run_mission(_with_keys(program, k)))
    batch_fn, trace_b, compile_b = compile_timed(batched, keys)
    row_compile(trace_b, compile_b)
    res_b, batch_s = steady_state(batch_fn, (keys,), args.repeats)
    ok = np.asarray(res_b.status) == 0
    row("completed members", f"{int(ok.sum())} / {args.batch}")
    t_e5 = np.asarray(res_b.event_time)[:, list(program.layout.event_names).index("E5")]
    row("batch run time, steady state (median) [s]", f"{batch_s:.3f}")
    rate_batch = float(np.nansum(t_e5[ok])) / batch_s
    row("powered member-seconds per wall second, batch", f"{rate_batch:.1f}")

    print(f"\n3. JSBSim: {JSBSIM_SCRIPT} (J246), powered segment, {args.jsbsim_runs} timed runs")
    import jsbsim

    with _quiet_stdout():
        t_on, t_off, _ = _jsbsim_powered(jsbsim, None)
        walls = [_jsbsim_powered(jsbsim, (t_on, t_off))[2] for _ in range(max(args.jsbsim_runs, 1))]
    jsb_s = statistics.median(walls)
    jsb_powered = t_off - t_on
    row("jsbsim version; root", f"{jsbsim.__version__}; {jsbsim.get_default_root_dir()}")
    row("powered segment [s of simulated time]", f"{t_on:.3f} -> {t_off:.3f} ({jsb_powered:.2f} s)")
    row("wall time of the powered segment (median) [s]", f"{jsb_s:.3f}")
    rate_jsb = jsb_powered / jsb_s
    row("powered seconds per wall second, JSBSim", f"{rate_jsb:.1f}")

    print("\n4. Per simulated second of powered 6DOF flight")
    row("one flight : JSBSim", f"{rate_one:.1f} : {rate_jsb:.1f} = {rate_one / rate_jsb:.3g}x")
    row(f"batch of {args.batch} : JSBSim", f"{rate_batch:.1f} : {rate_jsb:.1f} = {rate_batch / rate_jsb:.3g}x"
        f"   (issue 10's target: >= 10x)")
    finish("bench_6dof", env, dict(
        batch=args.batch, powered_s=powered, run_s=run_s, batch_s=batch_s, compile_s=trace_s + compile_s,
        compile_batch_s=trace_b + compile_b, completed=int(ok.sum()), rate_one=rate_one, rate_batch=rate_batch,
        jsbsim=dict(version=jsbsim.__version__, script=JSBSIM_SCRIPT, powered_s=jsb_powered, wall_s=jsb_s,
                    rate=rate_jsb), ratio_one=rate_one / rate_jsb, ratio_batch=rate_batch / rate_jsb))


if __name__ == "__main__":
    main()
