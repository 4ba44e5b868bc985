"""Monte Carlo studies (DESIGN 7): a deck, its dispersions, a root seed, N samples in chunks of B, streamed to a
Parquet dataset.

A chunk is flown in blocks of ``lanes`` samples, each block one call of one compiled, ``vmap``ped
:func:`~flightsim_jax.executive.trajectory.run_mission` over ``resolution.apply(program, values)`` (the deck's
values at the dispersed paths; :mod:`.dispersions`) with the sample's own trajectory key (``Program.key =
dispersions.sample_key(seed, i)``: each sample its own sensor noise, the same alone or in any chunk), the blocks
dispatched over the local devices (:class:`ChunkRunner`). The chunk is
written as ``chunks/chunk-NNNNN.parquet`` (temporary file, then ``os.replace``: a chunk file exists whole or not
at all), then ``manifest.json`` (deck hash, seed, N, B, versions, chunks done; written the same way). A rerun
skips the chunks whose files exist, so a killed study resumes to exactly the dataset of an uninterrupted one; a
directory of another deck, seed, N or B is refused. ``deck.json`` keeps the deck for :func:`rerun_sample` and the
Dask workers (:func:`load_spec`).

A study directory is data that may come from elsewhere (a shared cluster filesystem, a colleague), so it holds
nothing that runs code when read: JSON and Parquet. ``deck.json`` is the :class:`MissionSpec` flown (a deck file's
or one built in Python; :func:`spec_to_json`): its SHA-256 is in the manifest (``deck_sha256``) and is checked
before the file is parsed, and the deck parsed from it must have the manifest's ``deck_hash``. A directory without
it (``format`` 1, which kept the deck as a pickle, ``spec.pkl``) is refused, never read.

One row per sample (:func:`row_columns`): ``sample``, ``chunk``, ``status`` (``executive.trajectory.STATUS``),
``t_final`` [s]; every dispersed element (column = its deck path, ``[i]`` per array element; deck units); for
every event ``NAME``: ``NAME.time`` [s] (NaN where it did not fire), ``NAME.steps`` (solver steps of the phase it
ended), ``NAME.minus.Q`` and ``NAME.plus.Q`` for every ``Q`` of ``executive.trajectory.SUMMARY`` (SI units; the
first event has no t⁻ and the last ordered primary no t⁺: NaN); ``final.Q`` the end of flight
(``EventLog.end_of_flight``): every ``Q`` of ``SUMMARY`` there, and the two-body ``raan``, ``energy`` and
``angular_momentum`` (:func:`flightsim_jax._math.orbits.orbital_elements` about the gravity model's mu). The output
grid is off in a study (``output.dt = 0``): the time history of one sample comes from :func:`rerun_sample`.

Progress (tqdm: samples/s, ETA) is reported per chunk from outside the compiled program, and the program is
compiled with ``EQX_ON_ERROR=nan`` semantics, so that the persistent compilation cache (``jax_compilation_cache_
dir``, on for studies) can store it (DESIGN 7: JAX does not cache executables with host callbacks). Dask
distributed (``scheduler=``) runs the same chunk function on its workers; a chunk lost with its worker is rerun.
"""

import dataclasses
import hashlib
import json
import os
import platform
import time
from importlib import metadata
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import InputError
from .._export_cache import compiled_once
from .._math.orbits import orbital_elements
from ..executive.trajectory import SUMMARY, run_mission
from ..mission.build import build_mission
from ..mission.spec import CriterionSpec, EventSpec, MissionSpec, OutputSpec, SlotInput, SolverSpec
from .compilation_cache import cacheable, enable_compilation_cache
from .dispersions import DISTRIBUTIONS, DispersionSet, draw, draw_keys, prepare, sample_program

FORMAT = 2
"""The study directory's layout: 2 keeps the deck as ``deck.json`` (1: ``spec.pkl``, no longer read)."""
DECK_FILE = "deck.json"
ELEMENTS = ("raan", "energy", "angular_momentum")
"""Two-body elements at the end of flight beyond ``SUMMARY`` (``final.*``; SI units, radians)."""
FINAL = SUMMARY + ELEMENTS
"""``final.*`` columns: the end of flight (``EventLog.end_of_flight``)."""


class StudyError(InputError):
    """A study directory that does not belong to this study (another deck, seed, N or B), or no study at all."""


# --- identity of a study ----------------------------------------------------------------------------


def _canonical(x):
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        fields = {f.name: _canonical(getattr(x, f.name)) for f in dataclasses.fields(x)}
        return {"__class__": type(x).__name__, **fields}
    if isinstance(x, dict):
        return {str(k): _canonical(v) for k, v in sorted(x.items(), key=lambda kv: str(kv[0]))}
    if isinstance(x, (list, tuple)):
        return [_canonical(v) for v in x]
    if isinstance(x, (np.ndarray, jax.Array)):
        return _canonical(np.asarray(x).tolist())
    if isinstance(x, float):
        return repr(x)
    return x


def deck_hash(spec: MissionSpec) -> str:
    """SHA-256 of the deck as parsed (every field, its dispersions included; numbers by ``repr``)."""
    return hashlib.sha256(json.dumps(_canonical(spec), sort_keys=True).encode()).hexdigest()


_SPEC_CLASSES = {cls.__name__: cls for cls in (MissionSpec, EventSpec, CriterionSpec, SlotInput, OutputSpec,
                                                SolverSpec, *DISTRIBUTIONS.values())}
"""The classes a stored deck may hold, by name (``"__class__"`` in ``deck.json``)."""
_RESERVED = ("__class__", "__tuple__", "__array__", "__scalar__")


def _to_json(x, where):
    if x is None or type(x) in (bool, int, float, str):
        return x
    if isinstance(x, np.generic) and x.dtype.kind in "biuf":  # a NumPy scalar stays one (deck_hash tells them apart)
        return {"__scalar__": x.item(), "dtype": x.dtype.str}
    if type(x) in _SPEC_CLASSES.values():
        return {"__class__": type(x).__name__,
                **{f.name: _to_json(getattr(x, f.name), f"{where}.{f.name}") for f in dataclasses.fields(x)}}
    if isinstance(x, tuple):
        return {"__tuple__": [_to_json(v, f"{where}[{i}]") for i, v in enumerate(x)]}
    if isinstance(x, list):
        return [_to_json(v, f"{where}[{i}]") for i, v in enumerate(x)]
    if isinstance(x, dict) and all(type(k) is str and k not in _RESERVED for k in x):
        return {k: _to_json(v, f"{where}.{k}") for k, v in x.items()}
    if isinstance(x, (np.ndarray, jax.Array)) and np.asarray(x).dtype.kind in "biuf":
        a = np.asarray(x)
        return {"__array__": a.tolist(), "dtype": a.dtype.str}
    raise InputError(f"{where}: a {type(x).__module__}.{type(x).__qualname__} cannot be kept in a study directory "
                     "(deck.json holds numbers, strings, lists, tables, NumPy arrays and the deck's own classes)")


def _from_json(x):
    if x is None or type(x) in (bool, int, float, str):
        return x
    if type(x) is list:
        return [_from_json(v) for v in x]
    if type(x) is not dict:
        raise ValueError(f"unexpected {x!r:.60}")
    if "__class__" in x:
        cls = _SPEC_CLASSES.get(x["__class__"])
        if cls is None:
            raise ValueError(f"unknown class {x['__class__']!r:.60}")
        return cls(**{k: _from_json(v) for k, v in x.items() if k != "__class__"})
    if "__tuple__" in x:
        return tuple(_from_json(v) for v in x["__tuple__"])
    if "__array__" in x or "__scalar__" in x:
        dtype = np.dtype(x["dtype"]) if type(x["dtype"]) is str else None
        if dtype is None or dtype.kind not in "biuf":
            raise ValueError(f"unexpected array dtype {x['dtype']!r:.60}")
        return np.asarray(x["__array__"], dtype=dtype) if "__array__" in x else dtype.type(x["__scalar__"])
    return {k: _from_json(v) for k, v in x.items()}


def spec_to_json(spec: MissionSpec) -> bytes:
    """``spec`` as ``deck.json``: JSON of its dataclasses' fields (``"__class__"``: the class's name), lists and
    string-keyed tables as themselves, tuples as ``{"__tuple__": [...]}``, NumPy arrays as ``{"__array__": nested
    lists, "dtype": ...}`` and their scalars as ``{"__scalar__": value, "dtype": ...}`` (bool, integer and float
    dtypes); :class:`InputError` for anything else. Read back by :func:`spec_from_json`, to a spec of the same
    :func:`deck_hash`."""
    return json.dumps(_to_json(spec, "deck"), indent=1).encode()


def spec_from_json(data: bytes) -> MissionSpec:
    """The spec that :func:`spec_to_json` wrote as ``data``; only the deck's own classes are built (by their
    constructors, which check their fields): ValueError (TypeError, InputError) for anything else."""
    spec = _from_json(json.loads(data))
    if type(spec) is not MissionSpec:
        raise ValueError("not a mission")
    return spec


def library_digest() -> str:
    """SHA-256 of the library's sources and data files as they are on disk: a study resumed or re-flown by
    changed code would not reproduce its rows (the versions alone do not show an edited checkout)."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(list(root.rglob("*.py")) + list(root.rglob("*.csv"))):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("flightsim_jax", "jax", "jaxlib", "diffrax", "equinox", "numpy", "pyarrow"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


# --- the compiled chunk ----------------------------------------------------------------------------


class ChunkRunner:
    """The compiled chunk of a study: B samples' dispersed values -> their results.

    A chunk is flown ``lanes`` samples at a time: every block of ``lanes`` samples is one call of the same compiled
    ``vmap`` of width ``lanes`` (compiled once per device), the blocks dispatched round-robin over ``devices``
    before any result is read, so that the devices fly theirs at the same time (JAX's dispatch is asynchronous).
    Every sample is therefore computed by the same compiled code whatever B and the device count: XLA's code for
    a batch axis of another width can differ in the last bit (measured on the vector field: batch 12 against 1),
    and adaptive step control amplifies that to ~1e-6 relative (batch 4 against 6: 23 % more steps in a phase
    with table kinks). So chunk sizes that are multiples of ``lanes``, on any device count, give identical
    datasets, and a sample re-flown in a block of copies of itself reproduces its row bit for bit. A chunk flies
    only the blocks that hold its samples (the last block padded with copies of its last sample).

    Until stop 19 a chunk was one compiled program of its B, sharded over the devices (``shard_map`` over a
    ``Mesh``, ``lax.map`` over each device's blocks), and XLA compiled the same block differently in different
    surroundings, most of all where a device had a single block (B = lanes x devices): the small test deck at
    lanes 4, B = 4 against 8, differed in 61 of 79 result leaves, by up to 1e-6 relative; the bundled deck at lanes
    16 differed between 1 and 2 devices in 64 of 84 result leaves at B = 32, and in 2 of 84 at B = 64 (two blocks
    per device). Padding a single block's buffers to two and passing the loop's trip count as an argument made the
    1-device cases agree but not the 2-device ones.

    The block program is traced once per deck, dispersions and lanes across processes while the compilation cache
    is on (:func:`~flightsim_jax._export_cache.compiled_once`, keyed by the Program's and the dispersions' values,
    which it holds as constants): a resumed study, a re-flown sample and every Dask worker only compile it, and the
    compilation cache answers that too.
    """

    def __init__(self, spec: MissionSpec, chunk: int, devices=None, lanes: int = 4, dispersions=None):
        self.spec = spec
        flown = spec.without_output_grid()
        self.program = build_mission(flown)
        self.dset: DispersionSet = prepare(flown, dispersions, self.program)
        self.devices = list(devices if devices is not None else jax.local_devices())
        nd = len(self.devices)
        if not isinstance(lanes, (int, np.integer)) or lanes < 1:
            raise InputError(f"lanes: expected a positive integer, got {lanes!r}")
        if chunk < 1 or chunk % (nd * lanes):
            raise InputError(f"chunk: expected a positive multiple of lanes x devices ({lanes} x {nd}), got {chunk}")
        self.chunk, self.lanes = int(chunk), int(lanes)
        program, resolution = self.program, self.dset.resolution
        mu = program.models.gravity.mu()

        def one(values, key):  # each sample its own trajectory key (its sensors' noise): dispersions.sample_key
            result = run_mission(sample_program(resolution, program, values, key))
            end, _, _ = result.log.at(-1, "plus")
            return result, orbital_elements(end.r, end.v, mu)

        self._block = jax.vmap(one)  # `lanes` samples
        self._compiled = None
        self.compile_s = None

    def values(self, seed, indices):
        return jax.device_get(draw(self.dset, seed, indices))

    def keys(self, seed, indices):
        """The trajectory keys (``Program.key``) of samples ``indices``: :func:`~.dispersions.sample_key` each."""
        return jax.device_get(draw_keys(seed, indices))

    def compile(self):
        """The block program compiled for each device (a list, in ``devices`` order)."""
        if self._compiled is None:
            t = time.perf_counter()
            zeros = np.zeros(self.chunk, np.int64)  # the chunk's draws compiled too, as part of its program
            example = jax.tree.map(lambda a: a[:self.lanes], (self.values(0, zeros), self.keys(0, zeros)))
            with cacheable():
                self._compiled = [compiled_once("montecarlo.block", self._block, example, d,
                                                (self.program, self.dset.resolution)) for d in self.devices]
            self.compile_s = time.perf_counter() - t
        return self._compiled

    def run(self, seed, indices):
        """Fly samples ``indices`` (at most B; padded with copies of the last and dropped): ``(values, result,
        elements)`` as host arrays, one leading row per index."""
        indices = np.asarray(indices, dtype=np.int64)
        n = indices.size
        if not 0 < n <= self.chunk:
            raise ValueError(f"a chunk flies 1 ... {self.chunk} samples, got {n}")
        padded = np.concatenate([indices, np.full(self.chunk - n, indices[-1])])
        values = self.values(seed, padded)
        keys = self.keys(seed, padded)
        compiled = self.compile()
        flown = []  # every block dispatched before any is read: the devices fly theirs at the same time
        for j, start in enumerate(range(0, n, self.lanes)):  # the blocks that hold a sample of indices
            d = j % len(self.devices)
            block = jax.tree.map(lambda a: a[start:start + self.lanes], (values, keys))
            flown.append(compiled[d](*jax.device_put(block, self.devices[d])))
        out = jax.tree.map(lambda *blocks: np.concatenate(blocks), *jax.device_get(flown))
        return jax.tree.map(lambda a: np.asarray(a)[:n], (values, *out))


_RUNNERS = {}


def chunk_runner(spec: MissionSpec, chunk: int, devices=None, lanes: int = 4) -> ChunkRunner:
    """A :class:`ChunkRunner`, shared within the process by deck, B, devices and lanes (one compile)."""
    devices = tuple(devices if devices is not None else jax.local_devices())
    key = (deck_hash(spec), chunk, lanes, tuple(str(d) for d in devices))
    if key not in _RUNNERS:
        _RUNNERS[key] = ChunkRunner(spec, chunk, devices, lanes)
    return _RUNNERS[key]


# --- rows ------------------------------------------------------------------------------------------


def rows(runner: ChunkRunner, indices, chunk_index, values, result, elements) -> dict:
    """The dataset columns (name -> 1-D NumPy array) of a flown chunk (see the module docstring)."""
    prog = runner.program
    names = prog.layout.event_names
    n = len(indices)
    cols = {"sample": np.asarray(indices, np.int64), "chunk": np.full(n, chunk_index, np.int64),
            "status": np.asarray(result.status, np.int64), "t_final": np.asarray(result.t_final, float)}
    for path, v in zip(runner.dset.paths, values):
        v = np.asarray(v, float).reshape(n, -1)
        if v.shape[1] == 1 and np.ndim(runner.dset.nominal[runner.dset.paths.index(path)]) == 0:
            cols[path] = v[:, 0]
        else:
            for i in range(v.shape[1]):
                cols[f"{path}[{i}]"] = v[:, i]
    last_op = int(np.asarray(prog.structure.last_op))
    for k, name in enumerate(names):
        slot, fired = (np.asarray(x) for x in result.log.slot_of(k))  # per sample
        take = lambda a: np.where(fired, np.asarray(a)[np.arange(n), slot], np.nan)  # noqa: E731
        cols[f"{name}.time"] = take(result.log.time)
        cols[f"{name}.steps"] = np.where(fired, np.asarray(result.log.steps)[np.arange(n), slot], -1).astype(np.int64)
        for q in SUMMARY:
            cols[f"{name}.minus.{q}"] = take(result.log.summary_minus[q]) if k > 0 else np.full(n, np.nan)
            cols[f"{name}.plus.{q}"] = take(result.log.summary_plus[q]) if k != last_op else np.full(n, np.nan)
    end = np.asarray(result.log.end_of_flight())
    for q in SUMMARY:
        cols[f"final.{q}"] = np.asarray(result.log.summary_plus[q], float)[np.arange(n), end]
    for q in ELEMENTS:
        cols[f"final.{q}"] = np.asarray(elements[q], float)
    return cols


def row_columns(spec: MissionSpec) -> list:
    """The column names of a study's dataset, in order (without flying anything)."""
    names = [e.name for e in spec.events]
    dset = prepare(spec)
    cols = ["sample", "chunk", "status", "t_final"] + dset.columns()
    for name in names:
        cols += [f"{name}.time", f"{name}.steps"]
        for q in SUMMARY:
            cols += [f"{name}.minus.{q}", f"{name}.plus.{q}"]
    return cols + [f"final.{q}" for q in FINAL]


# --- files -----------------------------------------------------------------------------------------


def _atomic_write_bytes(path: Path, data: bytes):
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _write_chunk(directory: Path, c: int, cols: dict):
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(cols), sink)
    _atomic_write_bytes(chunk_path(directory, c), sink.getvalue().to_pybytes())


def chunk_path(directory, c) -> Path:
    return Path(directory) / "chunks" / f"chunk-{c:05d}.parquet"


def chunks_done(directory) -> list:
    """Indices of the chunks whose files exist (each complete: written atomically)."""
    d = Path(directory) / "chunks"
    return sorted(int(p.stem.split("-")[1]) for p in d.glob("chunk-*.parquet")) if d.exists() else []


def read_manifest(directory) -> dict:
    p = Path(directory) / "manifest.json"
    if not p.exists():
        raise StudyError(f"{directory}: not a Monte Carlo study directory (no manifest.json)")
    return json.loads(p.read_text())


def _check_format(directory: Path, manifest: dict):
    """StudyError unless the directory keeps its deck as this version does (``deck.json``; module docstring)."""
    fmt = manifest.get("format")
    if fmt == FORMAT:
        if not (directory / DECK_FILE).exists():
            raise StudyError(f"{directory}: no {DECK_FILE} (the study's deck): not a complete study directory")
        return
    if type(fmt) is int and fmt > FORMAT:
        raise StudyError(f"{directory}: written by a newer version of flightsim_jax (study format {fmt}, this "
                         f"version reads {FORMAT}): read it with that version")
    pickled = " (its deck is a pickle, spec.pkl, which is not read: loading it could run code)" if (
        directory / "spec.pkl").exists() else ""
    raise StudyError(f"{directory}: written by an older version of flightsim_jax (study format {fmt}, this version "
                     f"reads {FORMAT}){pickled}; re-run the study into another --out directory")


def load_spec(directory) -> MissionSpec:
    """The deck a study directory was run with: ``deck.json``, its bytes checked against the manifest's
    ``deck_sha256`` before they are parsed, the deck parsed checked against its ``deck_hash``."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    _check_format(directory, manifest)
    data = (directory / DECK_FILE).read_bytes()
    if hashlib.sha256(data).hexdigest() != manifest.get("deck_sha256"):
        raise StudyError(f"{directory}: {DECK_FILE} does not match the manifest's deck_sha256 (edited or damaged): "
                         "not read")
    try:
        spec = spec_from_json(data)
    except (ValueError, TypeError, KeyError, RecursionError, InputError) as err:
        raise StudyError(f"{directory}: {DECK_FILE}: not a deck this version reads ({err})") from None
    if deck_hash(spec) != manifest["deck_hash"]:
        raise StudyError(f"{directory}: {DECK_FILE} does not match the manifest's deck hash")
    return spec


def _open(directory: Path, spec, seed, samples, chunk, lanes, n_devices, runner_columns) -> dict:
    """Create the study directory, or check that it holds this study; returns the manifest."""
    want = dict(deck_hash=deck_hash(spec), seed=int(seed), samples=int(samples), chunk=int(chunk), lanes=int(lanes))
    mpath = directory / "manifest.json"
    if mpath.exists():
        have = json.loads(mpath.read_text())
        _check_format(directory, have)
        if have.get("deck_hash") != want["deck_hash"]:
            raise StudyError(f"{directory} holds a study of another deck ({have.get('deck_name')!r}, hash "
                             f"{str(have.get('deck_hash'))[:12]}…; this deck {spec.name!r} has hash "
                             f"{want['deck_hash'][:12]}…): choose another --out directory, or delete it")
        for key in ("seed", "samples", "chunk", "lanes"):
            if have.get(key) != want[key]:
                raise StudyError(f"{directory} holds a study with {key} = {have.get(key)} (asked for {want[key]}): "
                                 "resume it with the same settings, or choose another --out directory")
        if have.get("library_digest") != library_digest():
            raise StudyError(f"{directory}: the library's sources changed since this study started (digest "
                             f"{str(have.get('library_digest'))[:12]}…, now {library_digest()[:12]}…); its chunks "
                             "would mix two programs: run the study into another --out directory")
        return have
    if directory.exists() and any(directory.iterdir()):
        raise StudyError(f"{directory} exists and is not a study directory: choose another --out directory")
    deck = spec_to_json(spec)
    if deck_hash(spec_from_json(deck)) != want["deck_hash"]:
        raise InputError(f"deck {spec.name!r}: its JSON form ({DECK_FILE}) does not give back the same deck")
    (directory / "chunks").mkdir(parents=True, exist_ok=True)
    _atomic_write_bytes(directory / DECK_FILE, deck)
    manifest = dict(format=FORMAT, deck_name=spec.name, **want, deck_sha256=hashlib.sha256(deck).hexdigest(),
                    n_chunks=-(-samples // chunk),
                    devices=n_devices, dispersed=runner_columns, versions=versions(), library_digest=library_digest(),
                    created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), chunks_done=[])
    _atomic_write_bytes(mpath, json.dumps(manifest, indent=1).encode())
    return manifest


def _update_manifest(directory: Path, manifest: dict):
    manifest["chunks_done"] = chunks_done(directory)
    manifest["updated"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    _atomic_write_bytes(directory / "manifest.json", json.dumps(manifest, indent=1).encode())


# --- the study -------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class StudySummary:
    """What :func:`run_study` did: the directory, chunks run now and before, wall time, compile time."""

    directory: Path
    chunks_run: tuple
    chunks_skipped: tuple
    wall_s: float
    compile_s: float | None
    samples_per_s: float | None


def chunk_indices(samples, chunk, c) -> np.ndarray:
    return np.arange(c * chunk, min((c + 1) * chunk, samples), dtype=np.int64)


def run_study(spec: MissionSpec, out, *, samples: int, chunk: int = 64, seed: int = 0, lanes: int = 4,
              devices=None, scheduler=None, progress: bool = True, cache=None,
              stop_after: int | None = None, on_chunk=None) -> StudySummary:
    """Run (or resume) the Monte Carlo study of ``spec`` (its ``[[dispersions]]``) into directory ``out``.

    ``samples`` N, ``chunk`` B (a multiple of lanes x devices), root ``seed``; ``lanes``: the ``vmap`` width each
    device flies at a time (:class:`ChunkRunner`; the dataset is the same for every B that it divides, and
    depends on it in the last bits); ``devices``: the local devices to
    shard each chunk over (default all); ``scheduler``: None (this process), ``"local"`` (a Dask ``LocalCluster``
    of two worker processes) or a Dask scheduler address; ``cache``: the persistent compilation cache directory
    (:func:`enable_compilation_cache`); ``stop_after``: run at most this many chunks now (the rest on a rerun);
    ``on_chunk``: called as ``on_chunk(chunk index, seconds)`` after each chunk is written (this process only).
    Bad dispersions, a bad chunk size or a directory of another study raise :class:`InputError` before anything
    is compiled.
    """
    if not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError(f"samples: expected a positive integer, got {samples!r}")
    if not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise InputError(f"chunk: expected a positive integer, got {chunk!r}")
    directory = Path(out)
    enable_compilation_cache(cache)
    t_start = time.perf_counter()
    n_chunks = -(-samples // chunk)
    if scheduler is not None:
        columns = prepare(spec).columns()  # checks the dispersions here, before any worker compiles
        manifest = _open(directory, spec, seed, samples, chunk, lanes, None, columns)
        return _run_dask(spec, directory, manifest, samples, chunk, seed, scheduler, progress, t_start, stop_after)
    runner = chunk_runner(spec, chunk, devices, lanes)
    manifest = _open(directory, spec, seed, samples, chunk, lanes, len(runner.devices), runner.dset.columns())
    for stale in (directory / "chunks").glob(".*.tmp-*"):  # a chunk being written when the study was killed
        stale.unlink()
    done = set(chunks_done(directory))
    todo = [c for c in range(n_chunks) if c not in done]
    if stop_after is not None:
        todo = todo[:stop_after]
    bar = _bar(progress, samples, sum(len(chunk_indices(samples, chunk, c)) for c in done))
    t_run = None
    for c in todo:
        indices = chunk_indices(samples, chunk, c)
        runner.compile()
        t_run = t_run or time.perf_counter()
        t_chunk = time.perf_counter()
        values, result, elements = runner.run(seed, indices)
        _write_chunk(directory, c, rows(runner, indices, c, values, result, elements))
        _update_manifest(directory, manifest)
        if on_chunk is not None:
            on_chunk(c, time.perf_counter() - t_chunk)
        if bar is not None:
            bar.update(len(indices))
    if bar is not None:
        bar.close()
    flown = sum(len(chunk_indices(samples, chunk, c)) for c in todo)
    rate = flown / (time.perf_counter() - t_run) if t_run else None
    _update_manifest(directory, manifest)
    return StudySummary(directory, tuple(todo), tuple(sorted(done)), time.perf_counter() - t_start,
                        runner.compile_s, rate)


def _bar(progress, total, initial):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="sample", desc="Monte Carlo", smoothing=0.3)


# --- Dask distributed ------------------------------------------------------------------------------


def _dask_chunk(directory: str, c: int, cache) -> int:
    """One chunk on a Dask worker: the study's deck from ``directory``, flown and written there."""
    enable_compilation_cache(cache)
    manifest = read_manifest(directory)
    spec = load_spec(directory)
    runner = chunk_runner(spec, manifest["chunk"], lanes=manifest["lanes"])
    indices = chunk_indices(manifest["samples"], manifest["chunk"], c)
    values, result, elements = runner.run(manifest["seed"], indices)
    _write_chunk(Path(directory), c, rows(runner, indices, c, values, result, elements))
    return c


def _run_dask(spec, directory, manifest, samples, chunk, seed, scheduler, progress, t_start, stop_after):
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler == "local":
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        for stale in (directory / "chunks").glob(".*.tmp-*"):
            stale.unlink()
        done = set(chunks_done(directory))
        todo = [c for c in range(-(-samples // chunk)) if c not in done]
        if stop_after is not None:
            todo = todo[:stop_after]
        cache = jax.config.jax_compilation_cache_dir
        futures = [client.submit(_dask_chunk, str(directory), c, cache, key=f"chunk-{deck_hash(spec)[:8]}-{c}",
                                 retries=3, pure=False) for c in todo]
        bar = _bar(progress, samples, sum(len(chunk_indices(samples, chunk, c)) for c in done))
        for fut in as_completed(futures):
            c = fut.result()
            _update_manifest(directory, manifest)
            if bar is not None:
                bar.update(len(chunk_indices(samples, chunk, c)))
        if bar is not None:
            bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    _update_manifest(directory, manifest)
    return StudySummary(directory, tuple(todo), tuple(sorted(done)), time.perf_counter() - t_start, None, None)


# --- reading back, re-flying one sample -----------------------------------------------------------


def load_dataset(directory, columns=None):
    """The study's dataset as a pandas DataFrame, one row per sample, sorted by ``sample`` (from the files)."""
    import pyarrow.parquet as pq

    files = [chunk_path(directory, c) for c in chunks_done(directory)]
    if not files:
        raise StudyError(f"{directory}: no finished chunks")
    import pyarrow as pa

    if columns is not None and "sample" not in columns:
        columns = ["sample", *columns]
    table = pa.concat_tables([pq.read_table(f, columns=columns) for f in files])
    return table.to_pandas().sort_values("sample", kind="stable").reset_index(drop=True)


def rerun_sample(directory, sample: int, *, history: bool = True):
    """Re-fly sample ``sample`` of a study: ``(row, program, result)``.

    ``row``: its dataset row recomputed by the study's own compiled chunk program (the sample in a batch of
    copies), so it matches the stored row bit for bit on the same device count. ``program``/``result``: the
    dispersed Program with the deck's output grid and its unbatched run with the time history (``history=True``;
    a different compiled program, so its values agree with the row to the solver tolerance, not bit for bit).
    """
    manifest = read_manifest(directory)
    spec = load_spec(directory)
    if not 0 <= sample < manifest["samples"]:
        raise InputError(f"--sample: expected 0 ... {manifest['samples'] - 1}, got {sample}")
    runner = chunk_runner(spec, manifest["chunk"], lanes=manifest["lanes"])
    values, result, elements = runner.run(manifest["seed"], np.array([sample]))
    row = {k: v[0] for k, v in rows(runner, [sample], sample // manifest["chunk"], values, result, elements).items()}
    program, flown = None, None
    if history:
        program = sample_program(runner.dset.resolution, build_mission(spec), [jnp.asarray(v[0]) for v in values],
                                 runner.keys(manifest["seed"], [sample])[0])
        flown = jax.block_until_ready(run_mission(program))
    return row, program, flown


def stored_row(directory, sample: int) -> dict:
    """Sample ``sample``'s row as stored in the dataset."""
    import pyarrow.parquet as pq

    manifest = read_manifest(directory)
    table = pq.read_table(chunk_path(directory, sample // manifest["chunk"])).to_pandas()
    (row,) = table[table["sample"] == sample].to_dict("records")
    return row


def equal_rows(a: dict, b: dict) -> list:
    """Columns where rows ``a`` and ``b`` differ (NaN equals NaN; exact comparison)."""
    bad = []
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b.get(k, np.nan))
        if not (np.array_equal(x, y) or (x.dtype.kind == "f" and np.isnan(x) and np.isnan(y))):
            bad.append(k)
    return bad

