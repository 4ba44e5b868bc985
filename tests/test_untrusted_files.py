"""Files that may come from someone else are read without running code (issue 24): a Monte Carlo study directory
(shared on a cluster filesystem, or by a colleague) and the exported programs of the compilation cache directory.

- a study directory of the old layout, whose deck is a pickle (``spec.pkl``) crafted to create a file when loaded,
  is refused by ``load_spec``, ``rerun_sample``, a resumed ``run_study``, a Dask worker's chunk and ``flightsim
  montecarlo-rerun``, and the file is not created (``montecarlo report`` reads no deck at all);
- the deck kept as ``deck.json`` is checked against the manifest's SHA-256 before it is parsed, and parsed into the
  deck's own classes only;
- a cache entry whose output structure (``.out``) is such a pickle is not loaded (the program is exported again),
  nor is an entry that another user could have written.

No mission is compiled here: the study directory is opened with ``stop_after=0``, and the cached program is a sum.
"""

import hashlib
import json
import os
import pathlib
import pickle

import numpy as np
import pytest

import flightsim_jax  # noqa: F401  (float64)
from flightsim_jax import _export_cache
from flightsim_jax.cli import main
from flightsim_jax.mission.deck import parse_deck
from flightsim_jax.studies import montecarlo as M
from flightsim_jax.studies.compilation_cache import cacheable

from test_dispersions import SMALL_DECK

DISPERSION = """
[[dispersions]]
path = "events.E1.propulsion.thrust_vac"
distribution = "normal"
three_sigma = 0.02
"""


class _Touch:
    """Unpickled, it creates ``marker`` (what a crafted file could do instead: anything)."""

    def __init__(self, marker):
        self.marker = pathlib.Path(marker)

    def __reduce__(self):
        return pathlib.Path.touch, (self.marker,)


@pytest.fixture(scope="module")
def spec():
    import tomllib

    return parse_deck(tomllib.loads(SMALL_DECK + DISPERSION), source="small")


def _old_study(directory, marker, spec):
    """A study directory of ``spec`` in the old layout: a manifest and a crafted ``spec.pkl``."""
    directory.mkdir()
    (directory / "chunks").mkdir()
    manifest = dict(format=1, deck_name="small", deck_hash=M.deck_hash(spec), seed=0,
                    samples=4, chunk=4, lanes=4, n_chunks=1, chunks_done=[], library_digest=M.library_digest())
    (directory / "manifest.json").write_text(json.dumps(manifest))
    (directory / "spec.pkl").write_bytes(pickle.dumps(_Touch(marker)))
    assert not marker.exists()
    return directory


def test_a_pickled_deck_is_refused_unread(tmp_path, spec, monkeypatch, capsys):
    marker = tmp_path / "ran"
    study = _old_study(tmp_path / "old", marker, spec)
    older = "written by an older version of flightsim_jax .*spec.pkl.*re-run the study"
    with pytest.raises(M.StudyError, match=older):
        M.load_spec(study)
    with pytest.raises(M.StudyError, match=older):
        M.rerun_sample(study, 0, history=False)
    monkeypatch.setattr(M, "enable_compilation_cache", lambda cache: None)
    with pytest.raises(M.StudyError, match=older):
        M._dask_chunk(str(study), 0, None)  # a Dask worker's chunk
    with pytest.raises(M.StudyError, match=older):  # a resume: refused before the deck is compared
        M.run_study(spec, study, samples=4, chunk=4, seed=0, lanes=4, progress=False, stop_after=0)
    assert main(["montecarlo-rerun", str(study), "--sample", "0"]) == 2
    assert "older version" in capsys.readouterr().err
    assert main(["montecarlo-report", str(study)]) == 2  # it reads the manifest and the Parquet chunks only
    assert "no finished chunks" in capsys.readouterr().err
    assert not marker.exists()


@pytest.fixture
def study(tmp_path, spec):
    """A study directory of this layout (opened, no chunk flown)."""
    out = tmp_path / "study"
    M.run_study(spec, out, samples=4, chunk=4, seed=0, lanes=4, progress=False, stop_after=0)
    return out


def test_the_deck_is_kept_as_json_and_read_back(study, spec):
    manifest = M.read_manifest(study)
    data = (study / "deck.json").read_bytes()
    assert manifest["format"] == M.FORMAT and manifest["deck_sha256"] == hashlib.sha256(data).hexdigest()
    assert not (study / "spec.pkl").exists()
    back = M.load_spec(study)
    assert M.deck_hash(back) == manifest["deck_hash"] == M.deck_hash(spec)
    assert back == spec


def test_a_tampered_deck_is_refused_before_it_is_parsed(study, monkeypatch):
    deck = study / "deck.json"
    deck.write_bytes(deck.read_bytes().replace(b'"thrust_vac"', b'"isp_vac"', 1))

    def parse(data):
        raise AssertionError("the tampered deck was parsed")

    with monkeypatch.context() as mp:
        mp.setattr(M, "spec_from_json", parse)
        with pytest.raises(M.StudyError, match="deck.json does not match the manifest's deck_sha256"):
            M.load_spec(study)
    # with the manifest's SHA-256 made to agree, the edit is caught by the deck's own hash
    manifest = M.read_manifest(study)
    manifest["deck_sha256"] = hashlib.sha256(deck.read_bytes()).hexdigest()
    (study / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(M.StudyError, match="deck.json does not match the manifest's deck hash"):
        M.load_spec(study)


def test_deck_json_builds_only_the_decks_classes(study, tmp_path):
    marker = tmp_path / "ran"
    crafted = {"__class__": "MissionSpec", "name": "x", "initial": {}, "events": {"__tuple__": []},
               "tables": {"t": {"__class__": "PosixPath", "args": [str(marker)]}}}
    data = json.dumps(crafted).encode()
    (study / "deck.json").write_bytes(data)
    manifest = M.read_manifest(study)
    manifest["deck_sha256"] = hashlib.sha256(data).hexdigest()
    (study / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(M.StudyError, match="not a deck this version reads.*unknown class 'PosixPath'"):
        M.load_spec(study)
    assert not marker.exists()
    with pytest.raises(M.InputError, match="cannot be kept in a study directory"):
        M.spec_to_json(M.MissionSpec(name="x", initial={"f": print}, events=()))


# --- the exported programs -------------------------------------------------------------------------------------


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty export directory, and a program exported there: ``(directory, wrapped program, traces)``."""
    directory = tmp_path / "exported"
    monkeypatch.setattr(_export_cache, "_directory", lambda: directory)
    monkeypatch.setattr(_export_cache, "_loaded", {})
    traces = []

    def program(x):
        traces.append(1)
        return {"sum": x + 1.0, "n": 2, "name": ("a", None)}

    wrapped = _export_cache.traced_once("untrusted.sum", program)
    with cacheable():
        np.testing.assert_array_equal(wrapped(np.arange(3.0))["sum"], np.arange(3.0) + 1.0)
    assert traces == [1] and len(list(directory.glob("*.out"))) == 1
    return directory, wrapped, traces


def _call_as_a_new_process(wrapped, monkeypatch):
    monkeypatch.setattr(_export_cache, "_loaded", {})
    with cacheable():
        out = wrapped(np.arange(3.0))
    np.testing.assert_array_equal(out["sum"], np.arange(3.0) + 1.0)
    assert out["n"] == 2 and out["name"] == ("a", None)


def test_an_entry_is_read_back_without_tracing(cache, monkeypatch):
    directory, wrapped, traces = cache
    (skeleton,) = directory.glob("*.out")
    json.loads(skeleton.read_bytes())  # JSON, not a pickle
    _call_as_a_new_process(wrapped, monkeypatch)
    assert traces == [1]


def test_a_pickled_output_structure_is_not_loaded(cache, monkeypatch, tmp_path):
    directory, wrapped, traces = cache
    marker = tmp_path / "ran"
    (skeleton,) = directory.glob("*.out")
    skeleton.write_bytes(pickle.dumps(_Touch(marker)))
    _call_as_a_new_process(wrapped, monkeypatch)
    assert not marker.exists()
    assert traces == [1, 1]  # not loaded: traced and written again
    json.loads(skeleton.read_bytes())


def test_a_structure_naming_another_class_is_not_loaded(cache, monkeypatch):
    directory, wrapped, traces = cache
    (skeleton,) = directory.glob("*.out")
    skeleton.write_text(json.dumps({"object": "subprocess:Popen", "fields": [["args", "true"]]}))
    key = skeleton.name[:-len(".out")]
    assert _export_cache._load(directory, key) is None
    _call_as_a_new_process(wrapped, monkeypatch)
    assert traces == [1, 1]
    json.loads(skeleton.read_bytes())  # written again, as JSON


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
def test_an_entry_others_can_write_is_not_loaded(cache):
    directory, _, _ = cache
    (skeleton,) = directory.glob("*.out")
    key = skeleton.name[:-len(".out")]
    assert _export_cache._load(directory, key) is not None
    skeleton.chmod(0o620)  # group-writable: someone else may have written it
    assert _export_cache._load(directory, key) is None
    skeleton.chmod(0o600)
    (directory / f"{key}.stablehlo").chmod(0o602)
    assert _export_cache._load(directory, key) is None
