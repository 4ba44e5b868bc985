"""Helpers shared by the benchmark scripts: timing, environment report, table rows, the JSON summary line.

``bench_case9.py``, ``bench_mission.py`` and ``bench_population.py`` put the checkout on ``sys.path`` and then
import this module (``benchmarks/`` is the script's own directory, so it is on ``sys.path`` too).
"""

import hashlib
import json
import os
import platform
import statistics
import subprocess
import time
from pathlib import Path

import jax
import numpy as np

SUMMARY_PREFIX = "BENCH_SUMMARY "
"""Prefix of the one-line JSON summary each benchmark prints last (``grep '^BENCH_SUMMARY '`` to collect runs)."""


def deck_path(name) -> Path:
    """``name`` as a path where it exists, else the bundled deck of that name (``flightsim_jax/missions/``)."""
    return Path(name) if Path(name).exists() else Path(__file__).resolve().parents[1] / "flightsim_jax" / "missions" / name


def compile_timed(fn, *args):
    """``(compiled, trace-and-lower seconds, XLA compile seconds)`` of ``jax.jit(fn)`` at ``args``."""
    start = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    traced = time.perf_counter()
    compiled = lowered.compile()
    return compiled, traced - start, time.perf_counter() - traced


def steady_state(compiled, args, repeats):
    """``(last result on the host, median seconds)`` over ``repeats`` calls after one warm-up call."""
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(max(repeats, 1)):
        start = time.perf_counter()
        result = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - start)
    return jax.device_get(result), statistics.median(times)


def timed(fn, *args, repeats=1, **kwargs):
    """``(last result, median seconds)`` of ``repeats`` plain Python calls of ``fn`` (no warm-up)."""
    times, result = [], None
    for _ in range(max(repeats, 1)):
        start = time.perf_counter()
        result = fn(*args, **kwargs)
        times.append(time.perf_counter() - start)
    return result, statistics.median(times)


def load():
    """The load average (1 / 5 / 15 min) as a string."""
    return " / ".join(f"{x:.2f}" for x in os.getloadavg())


def row(label, value="", width=72):
    """Print one table row."""
    print(f"  {label:<{width}}{value}", flush=True)


def row_compile(trace_s, compile_s, target=None, width=72):
    """Print the compile-time row: tracing and lowering, XLA compilation, their sum [s]."""
    total = trace_s + compile_s
    extra = "" if target is None else f"   (target < {target:g} s: {'met' if total < target else 'NOT met'})"
    row("compile: trace + lower, XLA compile = total [s]", f"{trace_s:.2f} + {compile_s:.2f} = {total:.2f}{extra}",
        width)


def steps_per_phase(event_names, index, steps):
    """Solver steps of each phase over a batch: ``{event name: dict(fired, median, max)}`` for the phases ending
    at each event that fired (``index``, ``steps``: the executive's ``log.index`` and ``log.steps``, ``(batch,
    slots)``; a phase is named by the event that ends it), in event order. Under ``vmap`` a phase slot costs its
    slowest member's steps."""
    index, steps = np.asarray(index), np.asarray(steps)
    out = {}
    for k, name in enumerate(event_names[1:], start=1):
        s = steps[index == k]
        if s.size:
            out[name] = dict(fired=int(s.size), median=float(np.median(s)), max=int(s.max()))
    return out


def row_steps_per_phase(table, width=72):
    """Print :func:`steps_per_phase`'s table, one row per phase."""
    row("solver steps per phase (phase ending at the event): fired in; median / max", "", width)
    for name, s in table.items():
        row(f"  {name}", f"{s['fired']:6d}; {s['median']:7.1f} / {s['max']:5d}", width)


def source_digest():
    """Short SHA-256 of the library's sources and bundled decks as they are on disk (shows whether the library
    changed while the benchmark ran), with the git commit if the checkout has one."""
    import flightsim_jax

    root = Path(flightsim_jax.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(list(root.rglob("*.py")) + list(root.rglob("*.toml")) + list(root.rglob("*.csv"))):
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


def versions():
    """``{package: version}`` of the packages the benchmarks use (numba only if installed)."""
    import diffrax
    import equinox
    import numpy
    import scipy

    out = {"jax": jax.__version__, "diffrax": diffrax.__version__, "equinox": equinox.__version__,
           "numpy": numpy.__version__, "scipy": scipy.__version__}
    try:
        import numba

        out["numba"] = numba.__version__
    except ImportError:
        pass
    return out


def numba_threads():
    """Threads numba's parallel loops use (``NUMBA_NUM_THREADS``), or None without numba."""
    try:
        import numba
    except ImportError:
        return None
    return numba.get_num_threads()


def report_environment(width=72):
    """Print versions, device, cores, numba threads, the library digest and the load; returns the environment
    as a dict (for the JSON summary)."""
    device = jax.devices()[0]
    ver = versions()
    digest = source_digest()
    env = dict(versions=ver, device=f"{device.platform} ({device.device_kind})", devices=jax.device_count(),
               cpu_count=os.cpu_count(), machine=platform.machine(), numba_threads=numba_threads(),
               library=digest, load_start=list(os.getloadavg()))
    print("Environment")
    row("versions", ", ".join(f"{k} {v}" for k, v in ver.items()), width)
    row("JAX device", f"{env['device']}, {env['devices']} device(s)", width)
    row("CPU cores (os.cpu_count); numba threads", f"{env['cpu_count']}  [{env['machine']}]; "
        f"{env['numba_threads']}", width)
    row("library", digest, width)
    row("load average at start (1 / 5 / 15 min)", load(), width)
    return env


def finish(name, env, figures, width=72):
    """Print the closing rows (library unchanged?, load at end) and the one-line JSON summary
    ``BENCH_SUMMARY {...}`` with ``figures`` (a JSON-serialisable dict of figures and ratios)."""
    end_digest = source_digest()
    changed = end_digest.split("sources sha256 ")[-1] != env["library"].split("sources sha256 ")[-1]
    row("library sources at end", "CHANGED during the run: " + end_digest if changed else "unchanged", width)
    row("load average at end (1 / 5 / 15 min)", load(), width)
    summary = dict(benchmark=name, **figures, environment=dict(env, load_end=list(os.getloadavg()),
                                                                library_changed=changed))
    print(SUMMARY_PREFIX + json.dumps(summary, sort_keys=False, default=_jsonable), flush=True)


def _jsonable(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)
