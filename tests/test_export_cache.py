"""Traced programs kept across processes (:mod:`flightsim_jax._export_cache`), on the two-burn Hohmann deck's
recorded flight (:func:`~flightsim_jax.executive.trajectory.record_steps`, one of the programs targeting traces):

- a new process flies it from the exported program without tracing the executive (which is made to refuse), and gets
  the in-process results bit for bit; those equal the program traced and compiled as usual (no export);
- a structural change (a static solver setting) is a new key: that process traces, it does not reuse the entry;
- arguments known only by an object's address have no key; without a cache directory, or under ``vmap``, nothing is
  written.
"""

import dataclasses
import subprocess
import sys
import tomllib
from pathlib import Path

import diffrax
import jax
import numpy as np
import pytest

from flightsim_jax import _export_cache
from flightsim_jax.executive import trajectory
from flightsim_jax.mission.build import build_mission
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.studies.compilation_cache import cacheable

ROOT = Path(__file__).resolve().parents[1]
DECK = ROOT / "notebooks" / "hohmann_targeting.toml"


def _program(rtol=None):
    """The Hohmann deck; with ``rtol``, another static solver setting (the same shapes: only the key tells them
    apart)."""
    spec = parse_deck(tomllib.loads(DECK.read_text()))
    if rtol is not None:
        spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, rtol=rtol))
    return build_mission(spec)


def _flat(result, record):
    return np.concatenate([np.asarray(result.y_final.r), np.asarray(result.y_final.v), np.asarray(result.event_time),
                           np.ravel(np.asarray(record.sizes))])


CHILD = """
import sys, numpy as np, jax
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
sys.path.insert(0, {tests!r})
from test_export_cache import _flat, _program
from flightsim_jax.executive import trajectory
from flightsim_jax.studies.compilation_cache import cacheable

def refuse(*args, **kwargs):
    raise AssertionError("the executive was traced")

trajectory._phase_solve = refuse  # reached only by tracing the flight, which the entry holds already traced
with cacheable():
    np.save(sys.argv[2], _flat(*trajectory.record_steps(_program())))
    try:
        trajectory.record_steps(_program(rtol=1e-11))  # another structure: not in the cache
        print("REUSED")
    except AssertionError:
        print("TRACED")
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The recorded flight in this process through a fresh export directory, and the same program run as usual."""
    cache = tmp_path_factory.mktemp("compilation-cache")
    directory = cache / "exported"
    program = _program()
    with pytest.MonkeyPatch.context() as mp, cacheable():
        mp.setattr(_export_cache, "_directory", lambda: directory)
        mp.setattr(_export_cache, "_loaded", {})  # entries another test of this process loaded
        via_export = _flat(*trajectory.record_steps(program))
    result, sizes = trajectory._run(jax.lax.stop_gradient(program), None, diffrax.RecursiveCheckpointAdjoint(),
                                    "record")
    plain = _flat(result, trajectory.StepRecord(sizes))
    return cache, directory, via_export, plain


def test_the_exported_program_gives_the_traced_programs_numbers(exported):
    _, directory, via_export, plain = exported
    assert len(list(directory.glob("*.stablehlo"))) == 1 and len(list(directory.glob("*.out"))) == 1
    assert not list(directory.glob(".*"))  # no temporary file left behind
    np.testing.assert_array_equal(via_export, plain)


def test_a_new_process_reuses_it_without_tracing(exported, tmp_path):
    cache, _, via_export, _ = exported
    out = tmp_path / "child.npy"
    run = subprocess.run([sys.executable, "-c", CHILD.format(tests=str(ROOT / "tests")), str(cache), str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    np.testing.assert_array_equal(np.load(out), via_export)
    assert run.stdout.split()[-1] == "TRACED", run.stdout  # a changed static setting is not served the old entry
    assert "cannot be exported" in run.stderr  # the refusal surfaced as the export's warning, then as the error


def test_no_key_for_an_address_nothing_written_without_a_directory_or_under_vmap(tmp_path, monkeypatch):
    def closure(x):
        return x

    assert _export_cache.program_key("p", (jax.tree_util.Partial(closure), np.zeros(2))) is None
    assert _export_cache.program_key("p", (np.zeros(2),)) != _export_cache.program_key("p", (np.zeros(3),))
    assert _export_cache.program_key("p", (np.zeros(2), 1.0)) != _export_cache.program_key("p", (np.zeros(2), 2.0))
    monkeypatch.setattr(_export_cache, "_directory", lambda: None)
    calls = []
    wrapped = _export_cache.traced_once("p", lambda x: calls.append(1) or x + 1)
    with cacheable():
        assert float(wrapped(np.float64(1.0))) == 2.0
    assert calls == [1]
    # under a transformation (batched targeting vmaps the recorded flight) it is traced into the enclosing program
    monkeypatch.setattr(_export_cache, "_directory", lambda: tmp_path)
    with cacheable():
        np.testing.assert_array_equal(jax.vmap(wrapped)(np.arange(3.0)), np.arange(3.0) + 1)
    assert calls == [1, 1] and not list(tmp_path.iterdir())


def test_compiled_once_traces_once_across_processes_keyed_by_its_constants(tmp_path, monkeypatch):
    """The ahead-of-time variant (a Monte Carlo study's block program): compiled on a device without running, traced
    once per argument structure and value of what it closes over; a process that has not loaded the entry
    (``_loaded`` emptied) reads it from disk instead of tracing, and other constants are another program."""
    traces = []

    def scaled_by(factor):
        def scaled(x):
            traces.append(float(factor[0]))
            return {"y": x * factor, "n": 2}

        return scaled

    monkeypatch.setattr(_export_cache, "_directory", lambda: tmp_path)
    monkeypatch.setattr(_export_cache, "_loaded", {})
    x, two, device = np.arange(3.0), np.array([2.0]), jax.devices()[0]
    with cacheable():
        first = _export_cache.compiled_once("p", scaled_by(two), (x,), device, two)
        assert traces == [2.0] and len(list(tmp_path.glob("*.stablehlo"))) == 1
        monkeypatch.setattr(_export_cache, "_loaded", {})  # as a new process
        again = _export_cache.compiled_once("p", scaled_by(two), (x,), device, two)
        assert traces == [2.0]
        out = again(jax.device_put(x + 1.0, device))
        np.testing.assert_array_equal(out["y"], (x + 1.0) * 2.0)
        assert out["n"] == 2
        np.testing.assert_array_equal(first(jax.device_put(x, device))["y"], x * 2.0)
        three = np.array([3.0])
        np.testing.assert_array_equal(
            _export_cache.compiled_once("p", scaled_by(three), (x,), device, three)(x)["y"], x * 3.0)
    assert traces == [2.0, 3.0] and len(list(tmp_path.glob("*.stablehlo"))) == 2
