"""Test configuration: float64 everywhere, before any test module builds an array; a persistent compilation cache
shared by the test processes; the costliest files scheduled first.

**Compilation cache.** Several files compile the same programs (the bundled mission in ``test_mission.py``,
``test_guided_ascent.py``, the Monte Carlo command line's subprocesses, ...), and under ``pytest -n 2 --dist
loadfile`` they run in different processes, which share nothing in memory. JAX's persistent cache shares the executables through a
directory (``.pytest_cache/jax``, or ``$FLIGHTSIM_TEST_JAX_CACHE``; set it to an empty string to turn the cache
off). JAX writes no entry for a program that holds a host callback, and equinox's runtime checks (``error_if``,
inside diffrax: the sign of ``dt0``, the save times lying in ``[t0, t1]``) are host callbacks on CPU unless
``EQX_ON_ERROR=nan`` (DESIGN 7), so the tests run with it (set before equinox is imported, which reads it then;
until stop 17 it was set after, and only the subprocesses had it): a failed check then returns NaN instead of
raising.
No test expects such a runtime error (bad input is refused by :class:`~flightsim_jax.InputError` before any
compile, and the executive runs its solves with ``throw=False`` and reports a status); a check that did fire
would surface as NaN in the results, which the tests' assertions do not pass. Both are exported to the
environment, so that subprocesses (the command-line and Dask tests') use them too. The notebooks run in the test
process instead (``tests/notebook_kernel.py``), each in the test file whose compiled programs it reuses.

**XLA flags.** The tests, like every user of the package, compile with
:data:`flightsim_jax._config.FAST_CPU_COMPILE_FLAGS` (XLA's older fusion emitter), which importing the package
adds to ``XLA_FLAGS`` before any computation (subprocesses inherit it): compiles are most of the suite's time.

**Order.** ``--dist loadfile`` hands whole files to the workers in collection order; the files that take longest
(measured, see the list) go first so that the two workers end together.

**Groups.** Files that compile the same programs run in one worker process (:data:`SAME_PROCESS`, through xdist's
scheduler hook): the persistent cache shares only XLA's part of a compile between processes, not the tracing,
which is most of a derivative program's cost (the Hohmann deck's reverse-mode flight: 85 CPU s of tracing, 42 s of
XLA). Targeting, optimisation and the mission-gradient tests differentiate the same missions through the same
compiled derivative programs (:mod:`flightsim_jax.executive.derivatives`), which are also exported traced into the
cache directory (:mod:`flightsim_jax._export_cache`): the command-line subprocesses of those tests load them.
"""

import os
from pathlib import Path

# before equinox is imported (by the package, next): equinox reads it once, at import
os.environ.setdefault("EQX_ON_ERROR", "nan")

import flightsim_jax._config  # noqa: E402,F401  (float64, and XLA's flags before any computation: see XLA flags)

_CACHE = os.environ.setdefault("FLIGHTSIM_TEST_JAX_CACHE", str(Path(__file__).resolve().parents[1] / ".pytest_cache"
                                                                / "jax"))
if _CACHE:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _CACHE)
os.environ.setdefault("FLIGHTSIM_JAX_CACHE", _CACHE or "off")  # the study commands' cache: the tests' one, or none

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
if _CACHE:
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])

SLOWEST_FIRST = (
    "test_targeting.py",  # with test_mission_gradients.py and test_optimization.py: one work unit (SAME_PROCESS)
    "test_mission_gradients.py",
    "test_mission.py",  # with test_six_dof.py and test_cli.py (SAME_PROCESS); before test_montecarlo.py, so that
    # the bundled flight (output grid) is in the persistent cache when test_targeting.py's `flightsim run` needs it
    "test_montecarlo.py",
    "test_sampled.py",
    "test_executive.py",
    "test_models.py",
    "test_gradients.py",
    "test_lincov.py",
    "test_dispersions.py",
    "test_guidance.py",
    "test_guided_ascent.py",
    "test_navigation.py",
    "test_nesc.py",
    "test_ascent_guidance.py",
    "test_radar.py",
    "test_deck_fuzz.py",
    "test_analytic.py",
    "test_imu.py",
    "test_tvc.py",
    "test_paths.py",
    "test_executive_loose_ends.py",
    "test_six_dof.py",
    "test_cli.py",
    "test_optimization.py",
)
"""Test files by decreasing time (``pytest --durations``, summed per file or group, 2 workers, cold cache: the
derivatives group ~480 s, the mission group ~180 s, Monte Carlo ~150 s, sampled ~150 s, ... tvc 23 s), the rest after
them in name order; the mission group goes before Monte Carlo for the persistent cache (see its entry)."""


SAME_PROCESS = {"test_targeting.py": "derivatives", "test_mission_gradients.py": "derivatives",
                "test_optimization.py": "derivatives", "test_mission.py": "mission", "test_six_dof.py": "mission",
                "test_cli.py": "mission"}
"""Test file -> group: the files of a group are one work unit of ``--dist loadfile`` (see Groups above)."""


def pytest_xdist_make_scheduler(config, log):
    if config.getoption("dist") != "loadfile":
        return None  # another --dist mode asked for: xdist's own scheduler
    from xdist.scheduler import LoadFileScheduling

    class GroupedFiles(LoadFileScheduling):
        def _split_scope(self, nodeid):
            path = super()._split_scope(nodeid)
            return SAME_PROCESS.get(Path(path).name, path)

    return GroupedFiles(config, log)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: keeps the order inside a file


@pytest.fixture
def nothing_compiles(monkeypatch):
    """Fails the test if the trajectory executive is reached: for bad-input tests of the studies, whose errors must
    come before any compile (the executive's ``_run``, targeting's own reference to ``run_mission``, and the export
    cache, whose programs run without tracing the executive)."""
    from flightsim_jax import _export_cache
    from flightsim_jax.executive import trajectory
    from flightsim_jax.studies import targeting

    def refuse(*args, **kwargs):
        raise AssertionError("the executive was reached: input errors must come before any compile")

    monkeypatch.setattr(trajectory, "_run", refuse)
    monkeypatch.setattr(targeting, "run_mission", refuse)
    monkeypatch.setattr(_export_cache, "_entry", refuse)  # a program loaded from the export cache runs untraced
