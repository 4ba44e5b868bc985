"""Benchmark: the bundled four-stage mission (E1-E10) under diffrax, batched with ``jax.vmap``, and in SciPy.

Usage (from the repository root)::

    python benchmarks/bench_mission.py [--batch 1000] [--scipy-runs 10] [--repeats 5] [--batch-repeats 1]

Sections of the printed report:

1. The bundled deck (``flightsim_jax/missions/four_stage.toml``, as shipped: Tsit5, rtol 1e-9, atol 1e-6,
   outputs on a 20 s grid): input processing (``load_deck`` + ``build_mission``, first call in the process
   and again warm), compile time of ``run_mission`` (``jax.jit(lambda p: run_mission(p)).lower(program)``,
   then ``.compile()``) against the issue's 10 s target, and the steady-state run time of one mission
   (median of ``--repeats`` calls, with ``block_until_ready``).
2. A batch of ``--batch`` dispersed missions: vacuum thrust of the stages set at E4 and later, and Isp of all
   stages, each scaled by a factor drawn uniformly in [0.98, 1.02] (fixed seed), exactly as
   ``tests/test_mission.py::_dispersed`` does; the dispersed ``Program`` is built inside the jitted function,
   ``jax.jit(jax.vmap(lambda kt, ki: run_mission(dispersed(program, kt, ki))))``. The output grid is switched
   off (``output.dt = 0``) so that the batch saves no time history. The first call after compiling is timed
   and reported on its own; the rate comes from the median of ``--batch-repeats`` further calls. Per-phase
   solver step counts show what the batch pays: under ``vmap`` every phase runs until its slowest sample
   is done.
3. The same mission in ``scipy.integrate.solve_ivp``. The right-hand side is the library's own vector field,
   ``evaluate(t, y, models)[0]``, ``jax.jit``-compiled for one state, with state and models passed as flat
   float vectors (``jax.flatten_util.ravel_pytree``) and the result returned as a NumPy vector. The ordered
   primaries E2..E10 are terminal SciPy events, one per criterion (an event fires on the first of its
   criteria to cross), evaluated with the library's ``quantity_value`` on the current models, also jitted
   (``since`` criteria measured from the reference event's t+ value, as the executive does). The roving
   primary R1 and the ordered secondary S1 are left out: they set no inputs, so they only split phases
   and the dynamics is the same; the built-in impact criterion is left out too (no sample hits it). At
   each event the executive's t0 update is applied in Python on NumPy arrays: acting attitude into the
   state, jettison through the mass model's ``jettison()``, delta_mass / delta_v (zero in this deck), then
   ``params = where(mask[k], table[k], params)`` with the ``from_event`` codes (1 event time, 2 acting
   attitude, 3 ``velocity_frame(r, v)``). Accuracy is matched on the nominal mission against a tight SciPy
   reference (DOP853, rtol 1e-12, atol 1e-9, same RHS and events): for RK45 and for DOP853, starting at
   the deck's tolerances (rtol 1e-9, atol 1e-6) and loosening both by half decades while the final-position
   error stays within the JAX run's; the cheapest such setting (best of two timed runs) is used, or the
   most accurate one if none is within. The first ``--scipy-runs`` dispersed samples of the batch are then
   run one after another; the rate is 1 / (median time per trajectory). Event times and the final
   semi-major axis are compared with the JAX runs. The output grid is off here too.
4. Trajectories per second for diffrax + vmap and for SciPy, their ratio (the issue's target: >= 20x).

Everything runs on the default JAX device (the CPU here); about 3-4 minutes on 2 cores (defaults). Timings are
wall-clock: run on an otherwise idle machine (the load average is printed at start and at the end).
"""

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

import diffrax  # noqa: E402
import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from jax.flatten_util import ravel_pytree  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import flightsim_jax  # noqa: E402,F401  (turns on float64)
from flightsim_jax._math.orbits import orbital_elements  # noqa: E402
from flightsim_jax.analysis import disperse_rocket  # noqa: E402
from flightsim_jax.dynamics.vector_field import evaluate, flatten_outputs  # noqa: E402
from flightsim_jax.executive.trajectory import EVENT_TOLERANCE, STATUS, run_mission, velocity_frame  # noqa: E402
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.quantities import ANGULAR_RATE_EXTRA  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402
from flightsim_jax.mission.quantities import quantity_value  # noqa: E402

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")
COMPILE_TARGET_S = 10.0  # the target for compiling run_mission [s]
RATIO_TARGET = 20.0  # the target for vmap / scipy trajectories per second
DISPERSION = 0.02  # +-2 % uniform on thrust (stages from E4 on) and Isp (all stages)
SEED = 2026
REFERENCE_RTOL, REFERENCE_ATOL = 1e-12, 1e-9  # tight SciPy reference (DOP853)
SCIPY_LOOSEN = (1.0, 10**0.5, 10.0, 10**1.5, 100.0)  # calibration sweep: deck tolerances times these


# --- JAX -------------------------------------------------------------------------------------------


def no_grid(spec):
    """The deck with the output grid switched off (no time history saved)."""
    return dataclasses.replace(spec, output=dataclasses.replace(spec.output, dt=0.0))


def dispersed(program, thrust_factor, isp_factor):
    """``program`` with the vacuum thrust set at E4 and later scaled by ``thrust_factor`` and the Isp of every
    stage by ``isp_factor`` (as ``tests/test_mission.py::_dispersed``)."""
    return disperse_rocket(program, thrust_factor, isp_factor, thrust_from_event="E4")


def dispersions(n):
    """``(thrust factors, Isp factors)``, ``n`` each, uniform in [1 - 2 %, 1 + 2 %] (fixed seed)."""
    rng = np.random.default_rng(SEED)
    return 1.0 + DISPERSION * rng.uniform(-1, 1, n), 1.0 + DISPERSION * rng.uniform(-1, 1, n)


def compile_timed(fn, *args):
    """``(compiled, trace-and-lower seconds, XLA compile seconds)`` of ``jax.jit(fn)`` at ``args``."""
    start = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    traced = time.perf_counter()
    compiled = lowered.compile()
    return compiled, traced - start, time.perf_counter() - traced


def steady_state(compiled, args, repeats):
    """``(last result, median seconds)`` over ``repeats`` calls after one warm-up call."""
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - start)
    return jax.device_get(result), statistics.median(times)


def semi_major_axis(r, v, mu):
    return float(orbital_elements(jnp.asarray(r), jnp.asarray(v), mu)["semi_major_axis"])


# --- SciPy baseline on the library's vector field --------------------------------------------------


class ScipyMission:
    """The ordered primaries of a :class:`Program` integrated by ``solve_ivp`` (see the module docstring)."""

    def __init__(self, program, jitted=None):
        """``jitted``: the ``(rhs, criteria, attitude)`` functions of a mission of the same structure, to reuse."""
        lay = program.layout
        self.program = program
        self.x0, self.unravel_state = ravel_pytree(program.y0)
        self.x0 = np.asarray(self.x0)
        _, self.unravel_models = ravel_pytree(program.models)
        self.mu = float(program.models.gravity.mu())
        self.t0, self.t_max = float(program.t0), float(program.t_max)
        self.ops = [k for k, c in enumerate(lay.event_classes) if c == "ordered_primary"]
        self.skipped = [lay.event_names[k] for k, c in enumerate(lay.event_classes) if c != "ordered_primary"]
        self.crit_event = np.asarray(lay.criterion_event)
        self.crit_since = np.asarray(lay.criterion_since)
        self.rising = np.asarray([d == "rising" for d in lay.criterion_direction])
        quantities = lay.criterion_quantity
        unravel_state, unravel_models = self.unravel_state, self.unravel_models

        def rhs_raw(t, x, p):
            dy, _ = evaluate(t, unravel_state(x), unravel_models(p))
            return ravel_pytree(dy)[0]

        rhs = jax.jit(rhs_raw)

        @jax.jit
        def criteria(t, x, p):
            """Raw value of every criterion's quantity (as the executive's ``_criterion_values``)."""
            y, models = unravel_state(x), unravel_models(p)
            _, out = evaluate(t, y, models)
            flat = flatten_outputs(out)
            cache = {}
            for name in quantities:
                if name not in cache:
                    cache[name] = (y.extras[ANGULAR_RATE_EXTRA] / (2 * jnp.pi) if name == "orbits" else
                                   jnp.asarray(quantity_value(name, t, y, out, flat, models), dtype=float))
            return jnp.stack([cache[name] for name in quantities])

        @jax.jit
        def acting_attitude(t, x, p):
            return evaluate(t, unravel_state(x), unravel_models(p))[1].q_eci_body

        @jax.jit
        def rhs_loop(x, p):
            """1000 RHS evaluations inside one XLA loop (state and models carried, so nothing is hoisted)."""
            def body(i, carry):
                acc, pp = carry
                d = rhs_raw(1.0 + 1e-3 * i, x + acc, pp)
                return acc + 1e-20 * d, pp + 1e-300 * d[0]
            return jax.lax.fori_loop(0, 1000, body, (jnp.zeros_like(x), p))

        self._rhs_loop = rhs_loop
        self._rhs, self._criteria, self._attitude = jitted or (rhs, criteria, acting_attitude)
        self.jitted = (self._rhs, self._criteria, self._attitude)
        # per-event inputs and jumps, as NumPy
        self.table, self.mask, self.from_event = jax.device_get((program.table, program.mask, program.from_event))
        self.jettison = np.asarray(program.jettison)
        self.delta_mass = np.asarray(program.delta_mass)
        self.delta_v = np.asarray(program.delta_v)
        self.delta_v_eci = np.asarray(program.delta_v_eci)
        self.target = np.asarray(program.criterion_target)
        self.scale = np.asarray(program.criterion_scale)
        self.models0 = jax.device_get(program.models)

    def compile(self):
        """Compile the three jitted functions once; returns seconds."""
        p = np.asarray(ravel_pytree(self.models0)[0])
        start = time.perf_counter()
        jax.block_until_ready((self._rhs(self.t0, self.x0, p), self._criteria(self.t0, self.x0, p),
                               self._attitude(self.t0, self.x0, p)))
        return time.perf_counter() - start

    def rhs_call_us(self, calls=2000):
        """``(one RHS call from Python, jit dispatch + conversion to NumPy; one RHS evaluation inside a compiled
        loop)`` mean wall times [us]."""
        p = np.asarray(ravel_pytree(self.models0)[0])
        start = time.perf_counter()
        for _ in range(calls):
            np.asarray(self._rhs(1.0, self.x0, p))
        call_us = 1e6 * (time.perf_counter() - start) / calls
        jax.block_until_ready(self._rhs_loop(self.x0, p))
        start = time.perf_counter()
        jax.block_until_ready(self._rhs_loop(self.x0, p))
        return call_us, 1e3 * (time.perf_counter() - start)

    def g(self, values, ref):
        """Normalised criteria (positive before, crossing zero at the event), shape (C,)."""
        v = values - ref
        return np.where(self.rising, self.target - v, v - self.target) / self.scale

    def _apply_event(self, k, t, x, models, p):
        """t0 of event ``k`` (as ``executive.trajectory._apply_event``), in NumPy."""
        y = jax.device_get(self.unravel_state(jnp.asarray(x)))
        q_att = np.asarray(self._attitude(t, x, p))
        dropped = float(models.mass.jettison()) if hasattr(models.mass, "jettison") else float(y.m)
        m = (dropped if self.jettison[k] else float(y.m)) - self.delta_mass[k]
        v = np.asarray(y.v)
        if self.delta_v_eci[k]:
            v = v + self.delta_v[k]
        elif np.any(self.delta_v[k]):
            vhat = v / np.linalg.norm(v)
            h = np.cross(y.r, v)
            nhat = h / np.linalg.norm(h)
            v = v + np.stack([vhat, nhat, np.cross(vhat, nhat)], axis=1) @ self.delta_v[k]
        y = dataclasses.replace(y, q=q_att, m=np.asarray(m), v=v)
        q_vel = np.asarray(velocity_frame(jnp.asarray(y.r), jnp.asarray(v)))

        def update(par, tab, msk, code):
            value = tab[k]
            if value.shape == (4,):
                value = np.where(code[k] == 2, q_att, np.where(code[k] == 3, q_vel, value))
            elif value.shape == ():
                value = np.where(code[k] == 1, t, value)
            return np.where(msk[k], value, par).astype(np.asarray(par).dtype)

        new = jax.tree.map(update, models, self.table, self.mask, self.from_event)
        return np.asarray(ravel_pytree(y)[0]), new

    def run(self, method, rtol, atol):
        """One mission; returns ``dict(event_time={index: t}, r, v, a, nfev, nsteps)``."""
        x, t, models = self.x0, self.t0, self.models0
        p = np.asarray(ravel_pytree(models)[0])
        ref = np.zeros(self.target.shape)
        first = self.ops[0]
        hit = self.crit_since == first
        ref[hit] = np.asarray(self._criteria(t, x, p))[hit]
        times = {first: t}
        nfev = nsteps = 0
        for k in self.ops[1:]:
            cache = {}

            def values(tt, xx, p=p, cache=cache):
                key = (tt, xx.tobytes())
                if key not in cache:
                    cache.clear()
                    cache[key] = np.asarray(self._criteria(tt, xx, p))
                return cache[key]

            own = np.flatnonzero(self.crit_event == k)
            g0 = self.g(values(t, x), ref)[own]
            if np.any(g0 <= EVENT_TOLERANCE):  # already at zero: a zero-length phase
                t_e, x_e = t, x
            else:
                events = []
                for c in own:
                    def event(tt, xx, c=c, ref=ref):
                        return self.g(values(tt, xx), ref)[c]

                    event.terminal, event.direction = True, -1
                    events.append(event)
                rhs = self._rhs

                def f(tt, xx, p=p):
                    return np.asarray(rhs(tt, xx, p))

                sol = solve_ivp(f, (t, self.t_max), x, method=method, rtol=rtol, atol=atol, events=events)
                nfev += sol.nfev
                nsteps += sol.t.size - 1
                if sol.status != 1:
                    raise RuntimeError(f"solve_ivp {method}: no event {self.program.layout.event_names[k]} "
                                       f"({sol.message})")
                j = min((j for j, te in enumerate(sol.t_events) if te.size), key=lambda j: sol.t_events[j][0])
                t_e, x_e = float(sol.t_events[j][0]), sol.y_events[j][0]
            x, models = self._apply_event(k, t_e, x_e, models, p)
            t = t_e
            p = np.asarray(ravel_pytree(models)[0])
            hit = self.crit_since == k
            if hit.any():
                ref[hit] = np.asarray(self._criteria(t, x, p))[hit]
            times[k] = t
        y = self.unravel_state(jnp.asarray(x))
        r, v = np.asarray(y.r), np.asarray(y.v)
        return dict(event_time=times, r=r, v=v, a=semi_major_axis(r, v, self.mu), nfev=nfev, nsteps=nsteps)


# --- report ---------------------------------------------------------------------------------------


def row(label, value):
    """Print one table row."""
    print(f"  {label:<72}{value}", flush=True)


def row_compile(trace_s, compile_s, target=None):
    """Print the compile-time row: tracing and lowering, XLA compilation, their sum [s]."""
    total = trace_s + compile_s
    extra = "" if target is None else f"   (target < {target:g} s: {'met' if total < target else 'NOT met'})"
    row("compile: trace + lower, XLA compile = total [s]", f"{trace_s:.2f} + {compile_s:.2f} = {total:.2f}{extra}")


def source_digest():
    """Short SHA-256 of the library's sources and bundled decks as they are on disk (shows whether the
    library changed while the benchmark ran), with the git commit if the checkout has one."""
    import hashlib
    import subprocess

    root = Path(flightsim_jax.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(list(root.rglob("*.py")) + list(root.rglob("*.toml"))):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "."], capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        head, dirty = "", ""
    commit = f"git {head}{' + uncommitted changes' if dirty else ''}; " if head else ""
    return f"{commit}sources sha256 {digest.hexdigest()[:12]}"


def load():
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def report_environment():
    """Library versions, device, cores and load."""
    device = jax.devices()[0]
    print("Environment")
    row("jax / diffrax / equinox / scipy",
        f"{jax.__version__} / {diffrax.__version__} / {eqx.__version__} / {scipy.__version__}")
    row("JAX device", f"{device.platform} ({device.device_kind}), {jax.device_count()} device(s)")
    row("CPU cores (os.cpu_count)", f"{os.cpu_count()}  [{platform.machine()}]")
    digest = source_digest()
    row("library", digest)
    row("load average at start (1 / 5 / 15 min)", load())
    return digest


def event_summary(names, ops, times):
    return ", ".join(f"{names[k]} {times[k]:.1f}" for k in ops)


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
        f"{semi_major_axis(result.y_final.r, result.y_final.v, float(program.models.gravity.mu())) / 1e3:.3f}")
    row("trajectories per second (one at a time)", f"{1.0 / run_s:,.1f}")
    return program, result, run_s, trace_s + compile_s


def bench_batch(program, kt, ki, repeats):
    """Section 2; returns ``(batched result, trajectories per second)``."""
    fn = jax.vmap(lambda a, b: run_mission(dispersed(program, a, b)))
    args = (jnp.asarray(kt), jnp.asarray(ki))
    compiled, trace_s, compile_s = compile_timed(fn, *args)
    start = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    first_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - start)
    result, run_s = jax.device_get(result), statistics.median(times)
    status = np.asarray(result.status)
    rate = kt.size / run_s
    lay = program.layout
    s1 = lay.event_names.index("S1")
    steps = np.asarray(result.log.steps)  # (batch, slot): steps of the phase that ended in each slot
    slot = int(np.argmax(steps.max(axis=0)))
    phase = np.asarray(result.log.index)[:, slot]
    ended = lay.event_names[int(np.bincount(phase[phase >= 0]).argmax())] if np.any(phase >= 0) else "?"
    worst = steps[:, slot]
    print(f"\n2. {kt.size} dispersed missions under jax.jit(jax.vmap(...)) (thrust from E4 on and Isp of all stages "
          f"+-{100 * DISPERSION:g} %,\n   uniform, seed {SEED}; output grid off: output.dt = 0)")
    row_compile(trace_s, compile_s)
    row("first call after compile [s]", f"{first_s:.2f}")
    row(f"steady-state run, median of {repeats} [s]", f"{run_s:.2f}")
    row("fraction with status 0 (completed)", f"{np.mean(status == 0):.3f}  ({np.sum(status == 0)} / {status.size})")
    for code in sorted(set(status.tolist()) - {0}):
        row(f"  status {code} ({STATUS[code]})", f"{np.sum(status == code)}")
    row("samples where S1 fired (event path differs)", f"{int(np.sum(np.asarray(result.fired)[:, s1]))}")
    row("solver steps per mission: median / max", f"{int(np.median(steps.sum(axis=1)))} / {steps.sum(axis=1).max()}")
    row("steps the batch pays (sum over slots of the batch maximum)", f"{steps.max(axis=0).sum()}")
    row(f"costliest phase (slot {slot}, ending at {ended}): steps median / max", f"{int(np.median(worst))} / "
        f"{worst.max()} (max_steps {lay.max_steps})")
    slow = worst > 1000
    row("  samples with > 1000 steps in that phase", f"{np.sum(slow)}")
    if slow.any() and not slow.all():
        row("steps the batch would pay without those samples", f"{steps[~slow].max(axis=0).sum()}")
    row("trajectories per second", f"{rate:,.1f}")
    return result, rate


def bench_scipy(program, nominal, kt, ki, batch, n):
    """Section 3; returns ``(method, rtol, atol, trajectories per second)``."""
    lay = program.layout
    names = lay.event_names
    base = ScipyMission(program)
    compile_s = base.compile()
    call_us, loop_us = base.rhs_call_us()
    mu = base.mu
    jax_times = np.asarray(nominal.event_time)
    r_jax, v_jax = np.asarray(nominal.y_final.r), np.asarray(nominal.y_final.v)
    a_jax = semi_major_axis(r_jax, v_jax, mu)

    def dt_max(run, times):
        return max(abs(run["event_time"][k] - float(times[k])) for k in base.ops)

    start = time.perf_counter()
    reference = base.run("DOP853", REFERENCE_RTOL, REFERENCE_ATOL)  # also warms up the eager NumPy/JAX ops
    ref_s = time.perf_counter() - start
    ref_times = np.full(len(names), np.nan)
    for k, tk in reference["event_time"].items():
        ref_times[k] = tk

    def error(run):
        return float(np.linalg.norm(run["r"] - reference["r"]))

    jax_error = error(dict(r=r_jax))
    # calibration on the nominal mission: per method, from the deck's tolerances loosening by half decades
    # (atol / rtol kept at the deck's ratio) while the final-position error stays within the JAX run's;
    # time = best of two runs
    sweep = []  # (method, rtol, atol, seconds, run, within)
    for method in ("RK45", "DOP853"):
        for loosen in SCIPY_LOOSEN:
            rtol, atol = lay.rtol * loosen, lay.atol * loosen
            secs = []
            for _ in range(2):
                start = time.perf_counter()
                run = base.run(method, rtol, atol)
                secs.append(time.perf_counter() - start)
            within = error(run) <= jax_error
            sweep.append((method, rtol, atol, min(secs), run, within))
            if not within:
                break
    ok = [c for c in sweep if c[5]]
    method, rtol, atol, _, run_nominal, _ = (min(ok, key=lambda c: c[3]) if ok else
                                              min(sweep, key=lambda c: error(c[4])))

    print(f"\n3. scipy solve_ivp loop on the library's vector field (jitted RHS for one state; ordered primaries "
          f"E1..E10\n   as terminal events; {', '.join(base.skipped)} and the impact check left out; output grid off)")
    row("jit compile of RHS + criteria + attitude functions [s]", f"{compile_s:.2f}")
    row("one RHS call from Python (jit dispatch + to NumPy) [us]", f"{call_us:.1f}")
    row("  for comparison: one RHS evaluation inside a compiled XLA loop [us]", f"{loop_us:.1f}")
    row(f"tight reference DOP853 rtol {REFERENCE_RTOL:g} atol {REFERENCE_ATOL:g}, first run: [s] / nfev",
        f"{ref_s:.2f} / {reference['nfev']}")
    row("nominal: final-position error vs the tight reference [m] (max |dt_event|)", "")
    print("  (scipy calibration sweep: per method, the deck's tolerances loosened by half decades while within the "
          "JAX\n  error; time = best of 2 runs)")
    row(f"  JAX {lay.solver} rtol {lay.rtol:g} atol {lay.atol:g}",
        f"{jax_error:.3e}   ({dt_max(reference, jax_times):.2e} s)")
    for m, rt, at, secs, run, _ in sweep:
        row(f"  scipy {m:<6} rtol {rt:.2g} atol {at:.2g}: {secs:.2f} s, nfev {run['nfev']}, {run['nsteps']} steps",
            f"{error(run):.3e}   ({dt_max(run, ref_times):.2e} s)")
    row("timed: the cheapest within the JAX error (else the most accurate)",
        f"{method} rtol {rtol:.2g} atol {atol:.2g}")
    row("nominal: scipy vs JAX run, max |dt_event| E1..E10 [s]", f"{dt_max(run_nominal, jax_times):.3e}")
    row("nominal: scipy vs JAX run, final semi-major axis |da| [m]", f"{abs(run_nominal['a'] - a_jax):.3e}")
    row("nominal: scipy event times [s]", event_summary(names, base.ops, run_nominal["event_time"]))

    times, nfev, worst_dt, worst_da = [], [], 0.0, 0.0
    for i in range(n):
        mission = ScipyMission(dispersed(program, jnp.asarray(kt[i]), jnp.asarray(ki[i])), base.jitted)
        start = time.perf_counter()
        run = mission.run(method, rtol, atol)
        times.append(time.perf_counter() - start)
        nfev.append(run["nfev"])
        worst_dt = max(worst_dt, dt_max(run, np.asarray(batch.event_time[i])))
        a_b = semi_major_axis(batch.y_final.r[i], batch.y_final.v[i], mu)
        worst_da = max(worst_da, abs(run["a"] - a_b))
    rate = 1.0 / statistics.median(times)
    row(f"{n} dispersed samples vs the vmap batch: max |dt_event| E1..E10 [s]", f"{worst_dt:.3e}")
    row(f"{n} dispersed samples vs the vmap batch: max |da_final| [m]", f"{worst_da:.3e}")
    row(f"run time per trajectory over {n} dispersed: median / min / max [s]",
        f"{statistics.median(times):.3f} / {min(times):.3f} / {max(times):.3f}")
    row("  function evaluations: median / max", f"{int(statistics.median(nfev))} / {max(nfev)}")
    slow = int(np.argmax(times))
    jax_steps = np.asarray(batch.log.steps[slow])
    row(f"  slowest: sample {slow} (thrust x{kt[slow]:.4f}, Isp x{ki[slow]:.4f})",
        f"{times[slow]:.2f} s, nfev {nfev[slow]}")
    row("    its JAX batch steps: costliest phase / all phases", f"{jax_steps.max()} / {jax_steps.sum()}")
    row("trajectories per second (1 / median)", f"{rate:,.2f}")
    row("trajectories per second (n / total, slow samples included)", f"{n / sum(times):,.2f}")
    return method, rtol, atol, rate, n / sum(times)


def main():
    """Run the four sections and print the report."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=1000, help="dispersed missions in the vmap batch")
    parser.add_argument("--scipy-runs", type=int, default=10, help="dispersed missions run with solve_ivp")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls behind the single-mission median")
    parser.add_argument("--batch-repeats", type=int, default=1,
                        help="timed batch calls (after one untimed-for-the-median first call)")
    args = parser.parse_args()
    n_scipy = min(args.scipy_runs, args.batch)
    wall = time.perf_counter()

    start_digest = report_environment()
    program, nominal, run_s, compile_total = bench_single(args.repeats)
    program_off = build_mission(no_grid(load_deck(DECK)))
    kt, ki = dispersions(args.batch)
    batch, vmap_rate = bench_batch(program_off, kt, ki, args.batch_repeats)
    method, rtol, atol, scipy_rate, scipy_mean_rate = bench_scipy(program_off, nominal, kt, ki, batch, n_scipy)

    ratio, mean_ratio = vmap_rate / scipy_rate, vmap_rate / scipy_mean_rate

    def verdict(x):
        return f"(target >= {RATIO_TARGET:g}x: {'met' if x >= RATIO_TARGET else 'NOT met'})"

    print("\n4. Summary")
    row("diffrax + vmap trajectories per second (whole batch)", f"{vmap_rate:,.1f}")
    row(f"scipy solve_ivp loop trajectories per second ({method}, rtol {rtol:.2g})", "")
    row("  1 / median time (a typical sample)", f"{scipy_rate:,.2f}")
    row(f"  {n_scipy} / total time (the {n_scipy} samples, slow ones included)", f"{scipy_mean_rate:,.2f}")
    row("ratio vmap / scipy, against the scipy median", f"{ratio:,.1f}x   {verdict(ratio)}")
    row("ratio vmap / scipy, against the scipy total", f"{mean_ratio:,.1f}x   {verdict(mean_ratio)}")
    row("ratio single jitted mission (nominal) / scipy median", f"{1.0 / run_s / scipy_rate:,.1f}x")
    row("compile time of run_mission (bundled deck)", f"{compile_total:.1f} s   (target < {COMPILE_TARGET_S:g} s: "
        f"{'met' if compile_total < COMPILE_TARGET_S else 'NOT met'})")
    row("jax version; CPU cores", f"{jax.__version__}; {os.cpu_count()}")
    end_digest = source_digest()
    row("library at end", f"{'unchanged' if end_digest == start_digest else 'CHANGED during the run: ' + end_digest}")
    row("load average at end (1 / 5 / 15 min)", load())
    row("total wall time of this script [s]", f"{time.perf_counter() - wall:.0f}")


if __name__ == "__main__":
    main()
