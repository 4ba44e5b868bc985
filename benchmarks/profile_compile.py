"""Compile-time profile of the bundled mission's three programs (issue 6 / 9): the forward run, the forward-mode
Jacobian (``jacfwd`` with ``diffrax.ForwardMode``) and the reverse gradient (``value_and_grad`` of |r_final| with
respect to an Isp scale). For each: trace + lower [s], XLA compile [s], StableHLO text size [chars], and the
steady-state run time [ms]; the load average with every figure.

Run: ``PYTHONPATH=$PWD python benchmarks/profile_compile.py [fwd|fwdng|grad|jac ...]`` (``fwdng``: the forward run
without the output grid). CPU seconds are printed beside wall seconds: on a shared machine they are the steadier
figure.
"""

import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import diffrax  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from _common import load, steady_state  # noqa: E402
from flightsim_jax.executive.trajectory import _run  # noqa: E402
from flightsim_jax.mission.build import build_mission  # noqa: E402
from flightsim_jax.mission.deck import load_deck  # noqa: E402

DECK = resources.files("flightsim_jax").joinpath("missions/four_stage.toml")


def _program(grid=True):
    spec = load_deck(DECK)
    if not grid:
        spec = spec.without_output_grid()
    return build_mission(spec)


def _isp_scaled(program, s):
    """The rocket engine's vacuum Isp [s] scaled by ``s`` [-], in the models and in every event's table row."""
    prop, tab = program.models.propulsion, program.table.propulsion
    cands = [i for i, c in enumerate(prop.candidates) if hasattr(c, "isp_vac")]
    (i,) = cands
    return eqx.tree_at(lambda p: (p.models.propulsion.candidates[i].isp_vac, p.table.propulsion.candidates[i].isp_vac),
                       program, (prop.candidates[i].isp_vac * s, tab.candidates[i].isp_vac * s))


def profile(name, fn, *args, repeats=3):
    c0, t0 = time.process_time(), time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    c1, t1 = time.process_time(), time.perf_counter()
    text = lowered.as_text()
    c2, t2 = time.process_time(), time.perf_counter()
    compiled = lowered.compile()
    c3, t3 = time.process_time(), time.perf_counter()
    _, run_s = steady_state(compiled, args, repeats)
    print(f"{name:>5}: trace+lower {t1 - t0:6.2f} s (cpu {c1 - c0:6.2f})  compile {t3 - t2:6.2f} s (cpu {c3 - c2:6.2f})  "
          f"run {1e3 * run_s:8.1f} ms  hlo {len(text) / 1e6:6.2f} Mchar  load {load()}", flush=True)
    return compiled


def main(which):
    adj_rev = diffrax.RecursiveCheckpointAdjoint()
    if "fwd" in which:
        program = _program(grid=True)
        profile("fwd", lambda p: _run(p, None, adj_rev), program)
    if "fwdng" in which:
        program = _program(grid=False)
        profile("fwdng", lambda p: _run(p, None, adj_rev), program)
    if "grad" in which:
        program = _program(grid=False)

        def f(s):
            res = _run(_isp_scaled(program, s), None, adj_rev)[0]
            return jnp.linalg.norm(res.y_final.r)

        profile("grad", jax.value_and_grad(f), jnp.asarray(1.0))
    if "jac" in which:
        program = _program(grid=False)
        fwd = diffrax.ForwardMode()

        def g(s):
            res = _run(_isp_scaled(program, s), None, fwd)[0]
            return res.y_final.r

        profile("jac", jax.jacfwd(g), jnp.asarray(1.0))


if __name__ == "__main__":
    main(sys.argv[1:] or ["fwd", "grad", "jac"])
