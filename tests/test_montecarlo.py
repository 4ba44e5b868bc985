"""Monte Carlo studies (issue 8, ``flightsim_jax.studies.montecarlo`` and ``.statistics``) on a small two-stage
deck with one dispersion of every kind: the dataset's rows, chunk sizes that give identical datasets (for the same
``lanes``: another lane width is other compiled code), a sample re-flown bit for bit, a study killed inside a chunk's
atomic write (SIGKILL) that resumes to the uninterrupted dataset, refusals of
another study's directory, sharding over two host devices and Dask workers (subprocesses), and the statistics
against published values (chi-square ellipses, success-run sample counts)."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
from scipy import stats

import flightsim_jax  # noqa: F401  (float64)
from flightsim_jax import InputError
from flightsim_jax.executive.trajectory import SUMMARY
from flightsim_jax.mission.deck import load_deck
from flightsim_jax.studies import montecarlo as M
from flightsim_jax.studies import statistics as S
from flightsim_jax.studies.dispersions import draw

from test_dispersions import SMALL_DECK

DISPERSIONS = """
[[dispersions]]
path = "events.E1.propulsion.thrust_vac"
distribution = "normal"
three_sigma = 0.02

[[dispersions]]
path = "events.E2.propulsion.isp_vac"
distribution = "truncated_normal"
sigma = 0.01
lower_sigma = -2.0
upper_sigma = 2.0

[[dispersions]]
path = "events.E1.mass.dry_masses"
distribution = "uniform"
low = -0.01
high = 0.01

[[dispersions]]
path = "tables.cd_launch.values"
distribution = "lognormal"
sigma = 0.05
shared = true

[[dispersions]]
path = "tables.density_factor.values"
distribution = "gauss_markov"
sigma = 0.05
correlation_length = 20.0e3

[[dispersions]]
paths = ["events.E1.guidance.pitch_deg", "events.E1.guidance.yaw_deg"]
distribution = "multivariate_normal"
mode = "offset"
sigmas = [0.2, 0.3]
correlation = [[1.0, 0.5], [0.5, 1.0]]
"""
N, B, LANES, SEED = 12, 4, 2, 3
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One persistent compilation cache for this module and its subprocesses (restored afterwards)."""
    from jax._src import compilation_cache

    path = tmp_path_factory.mktemp("jax-cache")
    before = jax.config.jax_compilation_cache_dir
    yield str(path)
    jax.config.update("jax_compilation_cache_dir", before)
    compilation_cache.reset_cache()


@pytest.fixture(scope="module")
def deck_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("deck") / "small.toml"
    p.write_text(SMALL_DECK + DISPERSIONS)
    return p


@pytest.fixture(scope="module")
def spec(deck_file):
    return load_deck(deck_file)


@pytest.fixture(scope="module")
def study(tmp_path_factory, spec, cache):
    out = tmp_path_factory.mktemp("mc") / "study"
    summary = M.run_study(spec, out, samples=N, chunk=B, seed=SEED, lanes=LANES, progress=False, cache=cache)
    print(f"study: {summary}; load {os.getloadavg()}")
    return out


def _env(cache, **extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT), FLIGHTSIM_JAX_CACHE=cache, **extra)
    return env


def _cli(*args):
    return [sys.executable, "-m", "flightsim_jax.cli", "montecarlo", *map(str, args)]


def _same(a, b, skip=("chunk",)):
    """Columns where two datasets differ (exactly; NaN equals NaN)."""
    assert list(a.columns) == list(b.columns)
    return [c for c in a.columns if c not in skip and not np.array_equal(a[c].to_numpy(), b[c].to_numpy(),
                                                                           equal_nan=a[c].dtype.kind == "f")]


def test_dataset_rows(spec, study):
    df = M.load_dataset(study)
    assert list(df.columns) == M.row_columns(spec)
    assert df["sample"].tolist() == list(range(N)) and df["chunk"].tolist() == [i // B for i in range(N)]
    assert (df["status"] == 0).all()
    runner = M.chunk_runner(spec, B, lanes=LANES)
    values = jax.device_get(draw(runner.dset, SEED, np.arange(N)))
    for path, v in zip(runner.dset.paths, values):  # the dispersed values are those the seed gives
        v = np.asarray(v).reshape(N, -1)
        cols = [path] if v.shape[1] == 1 else [f"{path}[{i}]" for i in range(v.shape[1])]
        np.testing.assert_array_equal(df[cols].to_numpy(), v)
    assert df["events.E1.propulsion.thrust_vac"].std() > 0
    for q in SUMMARY:  # the first event has no t-, the last no t+
        assert df[f"E1.minus.{q}"].isna().all() and df[f"E4.plus.{q}"].isna().all()
    times = df[[f"E{k}.time" for k in range(1, 5)]].to_numpy()
    assert np.all(np.diff(times, axis=1) > 0)
    np.testing.assert_array_equal(df["t_final"], df["E4.time"])
    # the final elements (two-body elements of the final state) against E4's t- summary, computed apart
    gap = np.max(np.abs(df["final.semi_major_axis"] / df["E4.minus.semi_major_axis"] - 1.0))
    print(f"final vs E4 t- semi-major axis: {gap:.2e}")
    assert gap < 3e-15
    manifest = json.loads((study / "manifest.json").read_text())
    assert manifest["chunks_done"] == [0, 1, 2] and manifest["deck_hash"] == M.deck_hash(spec)
    assert manifest["seed"] == SEED and manifest["samples"] == N and manifest["chunk"] == B
    assert manifest["versions"]["jax"] == jax.__version__


def test_chunk_sizes_give_identical_datasets(tmp_path, spec, study, cache):
    M.run_study(spec, tmp_path / "b6", samples=N, chunk=6, seed=SEED, lanes=LANES, progress=False, cache=cache)
    a, b = M.load_dataset(study), M.load_dataset(tmp_path / "b6")
    assert b["chunk"].tolist() == [i // 6 for i in range(N)]
    assert _same(a, b) == []


def test_rerun_one_sample_bit_for_bit(study):
    for sample in (6, 11):  # in the middle of its chunk; alone in the last lane block
        row, _, _ = M.rerun_sample(study, sample, history=False)
        stored = M.stored_row(study, sample)
        assert M.equal_rows(stored, row) == []
    assert M.equal_rows(M.stored_row(study, 5), row) != []  # another sample's row does differ


def test_killed_study_resumes_to_the_uninterrupted_dataset(tmp_path, deck_file, spec, study, cache):
    """The study process is killed (SIGKILL) inside the atomic write of its second chunk: the chunk's temporary file
    is written whole and synced, the rename not yet made (the process is held in ``os.replace``, so the kill lands
    there whatever the machine's load). The resume finds the temporary file, removes it, skips chunk 0 and flies
    the rest to exactly the uninterrupted dataset.

    That process flies the block program that this module's study exported (``compiled_once``) without tracing it:
    its executive refuses to be traced, and the first chunk is written all the same."""
    out = tmp_path / "killed"
    script = (
        "import os, time\n"
        "from flightsim_jax.executive import trajectory\n"
        "from flightsim_jax.mission.deck import load_deck\n"
        "from flightsim_jax.studies import montecarlo as M\n"
        "def refuse(*args, **kwargs):\n"
        "    raise AssertionError('the executive was traced')\n"
        "trajectory._phase_solve = refuse\n"
        "rename = os.replace\n"
        "def held(src, dst):\n"
        "    if os.path.basename(dst) == M.chunk_path('', 1).name:\n"
        "        time.sleep(600)\n"
        "    rename(src, dst)\n"
        "os.replace = held\n"
        f"M.run_study(load_deck({str(deck_file)!r}), {str(out)!r}, samples={N}, chunk={B}, seed={SEED}, "
        f"lanes={LANES}, progress=False, cache={cache!r})\n")
    proc = subprocess.Popen([sys.executable, "-c", script], env=_env(cache), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    pending = f".{M.chunk_path(out, 1).name}.tmp-{proc.pid}"  # _atomic_write_bytes's temporary name
    deadline = time.time() + 600
    while not (out / "chunks" / pending).exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(0.5)  # held in os.replace: the temporary file is synced, the rename not made
    proc.send_signal(signal.SIGKILL)
    log = proc.communicate()[0].decode()
    left = sorted(p.name for p in (out / "chunks").iterdir())
    print(f"killed with {left} in chunks/; load {os.getloadavg()}")
    assert left == [pending, M.chunk_path(out, 0).name], log
    assert M.chunks_done(out) == [0]
    summary = M.run_study(spec, out, samples=N, chunk=B, seed=SEED, lanes=LANES, progress=False, cache=cache)
    assert summary.chunks_skipped == (0,) and sorted(summary.chunks_run) == [1, 2]
    assert _same(M.load_dataset(study), M.load_dataset(out), skip=()) == []
    assert json.loads((out / "manifest.json").read_text())["chunks_done"] == [0, 1, 2]
    assert sorted(p.name for p in (out / "chunks").iterdir()) == [M.chunk_path(out, c).name for c in range(3)]


def test_another_study_directory_is_refused(tmp_path, spec, study):
    import dataclasses

    other = dataclasses.replace(spec, dispersions=spec.dispersions[:-1])
    with pytest.raises(M.StudyError, match="holds a study of another deck"):
        M.run_study(other, study, samples=N, chunk=B, seed=SEED, lanes=LANES, progress=False)
    with pytest.raises(M.StudyError, match="seed = 3 \\(asked for 4\\)"):
        M.run_study(spec, study, samples=N, chunk=B, seed=4, lanes=LANES, progress=False)
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "notes.txt").write_text("mine")
    with pytest.raises(M.StudyError, match="not a study directory"):
        M.run_study(spec, tmp_path / "stuff", samples=N, chunk=B, seed=SEED, lanes=LANES, progress=False)
    with pytest.raises(InputError, match="chunk: expected a positive multiple of lanes x devices"):
        M.run_study(spec, tmp_path / "new", samples=N, chunk=5, seed=SEED, lanes=LANES, progress=False)
    assert M.chunks_done(study) == [0, 1, 2]
    import shutil

    edited = tmp_path / "edited"  # a study begun by other library sources
    shutil.copytree(study, edited)
    manifest = json.loads((edited / "manifest.json").read_text())
    assert manifest["library_digest"] == M.library_digest()
    manifest["library_digest"] = "0" * 64
    (edited / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(M.StudyError, match="the library's sources changed since this study started"):
        M.run_study(spec, edited, samples=N, chunk=B, seed=SEED, lanes=LANES, progress=False)


def test_two_host_devices(tmp_path, deck_file, spec, study, cache):
    """The same study over two host devices (a subprocess with two forced CPU devices): bit for bit the dataset of one
    device. Here each device flies one block of each chunk (B = 2 lanes), one device two; every block is the same
    compiled program on either device (:class:`~flightsim_jax.studies.montecarlo.ChunkRunner`). (Until stop 19 the
    chunk was one sharded program, and this test allowed the orbital elements to differ in the last bits, as once
    measured here; at these settings that program now gave identical datasets too, but the bundled deck at lanes
    16 differed between 1 and 2 devices in 64 of 84 result leaves at B = 32.)"""
    out = tmp_path / "two"
    run = subprocess.run(_cli(deck_file, "--samples", N, "--chunk", B, "--lanes", LANES, "--seed", SEED,
                              "--out", out, "--no-progress", "--no-report"),
                         env=_env(cache, XLA_FLAGS="--xla_force_host_platform_device_count=2"),
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout + run.stderr
    assert json.loads((out / "manifest.json").read_text())["devices"] == 2
    assert _same(M.load_dataset(study), M.load_dataset(out)) == []


def test_a_chunk_of_one_block_flies_the_rows_of_a_longer_chunk(spec):
    """B = lanes (one block per chunk) and B = 2 lanes give the same rows bit for bit, as does a chunk of B = 2 lanes
    flying only its second block's samples: the block program is compiled once per lanes, whatever B (with the chunk
    one compiled program of its B, XLA compiled a chunk of a single block otherwise: on this deck at lanes 4, 61 of
    its 79 result leaves differed in the last bits)."""
    longer = M.ChunkRunner(spec, 8, lanes=4)
    first, last = M.ChunkRunner(spec, 4, lanes=4).run(SEED, np.arange(4)), longer.run(SEED, np.arange(4, 8))
    for a, b, c in zip(jax.tree.leaves(first), jax.tree.leaves(last), jax.tree.leaves(longer.run(SEED, np.arange(8)))):
        np.testing.assert_array_equal(np.concatenate([a, b]), c)


# --- statistics, from the dataset ---------------------------------------------------------------------------


def test_published_values():
    """Success-run sample counts (zero failures: n = ln(1 - C) / ln R; e.g. MIL-HDBK-338B / the success-run
    theorem tables) and the probability inside the 2-D "3 sigma" ellipse."""
    assert S.samples_for_reliability(0.9973, 0.90) == 852  # the figure
    assert S.samples_for_reliability(0.90, 0.90) == 22
    assert S.samples_for_reliability(0.95, 0.95) == 59
    assert S.samples_for_reliability(0.99, 0.95) == 299
    assert S.samples_for_reliability(0.90, 0.90, failures=1) == 38
    assert S.samples_for_reliability(0.90, 0.90, failures=2) == 52
    assert round(S.THREE_SIGMA_2D, 4) == 0.9889
    e = S.ellipse([0, 1, 0, 2], [1, 0, 2, 1], probability=0.9973)
    assert e["k"] == pytest.approx(3.4393, abs=5e-5)  # sqrt(-2 ln 0.0027)


def test_ellipse_holds_its_probability():
    rng = np.random.default_rng(8)
    n = 100_000
    cov = np.array([[4.0, 1.5], [1.5, 1.0]])
    xy = rng.multivariate_normal([10.0, -3.0], cov, size=n)
    for kw, p in ((dict(sigma=3.0), 1 - math.exp(-4.5)), (dict(probability=0.5), 0.5), (dict(sigma=1.0), 0.3935)):
        e = S.ellipse(xy[:, 0], xy[:, 1], **kw)
        se = math.sqrt(p * (1 - p) / n)
        print(f"{kw}: holds {e['inside']:.5f}, expected {p:.5f} (binomial sigma {se:.1e})")
        assert abs(e["probability"] - p) < 5e-5 and abs(e["inside"] - p) < 3.3 * se
    w = np.linalg.eigvalsh(cov)
    e = S.ellipse(xy[:, 0], xy[:, 1], sigma=3.0)
    np.testing.assert_allclose(e["semi_axes"], 3 * np.sqrt(w[::-1]), rtol=0.015)  # sampling error ~0.5 %


def test_describe_bootstrap_intervals():
    import pandas as pd

    rng = np.random.default_rng(2)
    n = 10_000
    x = rng.normal(5.0, 2.0, size=n)
    df = pd.DataFrame({"sample": np.arange(n), "status": np.zeros(n, int), "final.x": x})
    d = S.describe(df, ["final.x"], n_resamples=999).loc["final.x"]
    half = (d["mean_hi"] - d["mean_lo"]) / 2
    print(f"mean {d['mean']:.4f} [{d['mean_lo']:.4f}, {d['mean_hi']:.4f}]; 1.96 sigma/sqrt(n) = {1.96 * 2 / 100:.4f}")
    assert half == pytest.approx(1.96 * 2.0 / math.sqrt(n), rel=0.1)
    for q in S.PERCENTILES:  # the interval of each percentile holds the true one (5 at 95 %: a 1-in-4 false alarm
        lo, hi = d[f"p{q:g}_lo"], d[f"p{q:g}_hi"]  # would be common, so widen to ~99.9 % by half-width x 1.7)
        true = stats.norm(5.0, 2.0).ppf(q / 100)
        c = (lo + hi) / 2
        assert abs(true - c) < 1.7 * (hi - lo) / 2 + 1e-12, (q, lo, hi, true)
        assert d[f"p{q:g}"] == pytest.approx(np.percentile(x, q), rel=1e-14)


def test_statistics_read_the_dataset_and_exclude_failures(tmp_path, study):
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    out = tmp_path / "copy"
    shutil.copytree(study, out)
    t = pq.read_table(M.chunk_path(out, 1)).to_pandas()
    t.loc[t["sample"] == 5, "status"] = 3  # mark one sample failed, in the file
    pq.write_table(pa.Table.from_pandas(t, preserve_index=False), M.chunk_path(out, 1))
    status = S.status_table(out)
    assert status["counts"] == {"completed": 11, "solver failure": 1} and status["failed"] == [(5, "solver failure")]
    full, d = M.load_dataset(study), S.describe(out, ["E4.time", "final.semi_major_axis"], n_resamples=99)
    kept = full[full["sample"] != 5]
    assert d.loc["E4.time", "n"] == 11
    assert d.loc["E4.time", "mean"] == pytest.approx(kept["E4.time"].mean(), rel=1e-15)
    assert d.loc["final.semi_major_axis", "std"] == pytest.approx(kept["final.semi_major_axis"].std(), rel=1e-12)
    text = S.report(out)
    print(text)
    assert "excluded from the statistics (1 failed samples): 5 (solver failure)" in text
    assert "99.73 % success at 90 % confidence: 852" in text


def test_dask_local_cluster_reruns_the_chunk_of_a_killed_worker(tmp_path, spec, study, cache, monkeypatch):
    """The study on a Dask LocalCluster of two worker processes (``scheduler="local"``), one worker killed (SIGKILL)
    while it holds a chunk: the scheduler reruns that chunk on a live worker, and the study ends with every chunk
    done and exactly the uninterrupted dataset. (One cluster for both checks: its start and the workers' first
    trace are most of the test's time.)"""
    import threading

    distributed = pytest.importorskip("dask.distributed")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))  # workers
    killed = {}

    def kill_a_busy_worker():  # on the client run_study makes (the process's default client)
        deadline = time.time() + 600
        while time.time() < deadline and not killed:
            try:
                client = distributed.default_client()
                busy = [w for w, keys in client.processing().items() if any(str(k).startswith("chunk-") for k in keys)]
                if busy:
                    pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                    killed["chunks"] = M.chunks_done(out)
                    os.kill(pid, signal.SIGKILL)
                    killed["pid"] = pid
            # no client yet (ValueError), one not yet connected to its scheduler (AttributeError: its
            # ``scheduler`` is still None), or one closing
            except (ValueError, AttributeError, OSError, distributed.TimeoutError):
                pass
            time.sleep(0.05)

    out = tmp_path / "dask"
    thread = threading.Thread(target=kill_a_busy_worker, daemon=True)
    thread.start()
    try:
        summary = M.run_study(spec, out, samples=N, chunk=B, seed=SEED, lanes=LANES, progress=False, cache=cache,
                              scheduler="local")
    finally:
        killed.setdefault("stopped", True)
        thread.join(timeout=5)
    print(f"dask: {summary}; killed worker {killed.get('pid')} with chunks {killed.get('chunks')} written; "
          f"load {os.getloadavg()}")
    assert "pid" in killed and len(killed["chunks"]) < 3  # killed while it held a chunk not yet written
    assert _same(M.load_dataset(study), M.load_dataset(out), skip=()) == []
    assert json.loads((out / "manifest.json").read_text())["chunks_done"] == [0, 1, 2]


def test_each_sample_flies_its_own_sensor_noise(tmp_path, cache):
    """A study of a deck with a noisy IMU in a closed loop (tests/data/strapdown.toml: the strapdown navigator's
    gyro-measured body rate fed to a digital PI rate loop, so gyro noise turns the thrust): each sample's
    trajectory key is ``dispersions.sample_key(seed, i)``, so the two samples fly different noise realisations
    (different rows), and re-flying a sample alone reproduces its row exactly."""
    from dataclasses import replace

    from flightsim_jax.mission.spec import SlotInput
    from flightsim_jax.studies.dispersions import sample_key

    base = load_deck(ROOT / "tests" / "data" / "strapdown.toml")
    start, end = base.events
    sensors = start.inputs["sensors"]
    inputs = {**start.inputs, "sensors": SlotInput(sensors.model, {**sensors.params, "gyro_arw": [1e-3, 1e-3, 1e-3]}),
              "control": SlotInput("pi_rate_discrete", {"period": 1 / 32, "kp": 5e4, "ki": 0.0,
                                                        "rate_cmd": [0.0, 0.017453292519943295, 0.0]})}
    spec = replace(base, events=(replace(start, inputs=inputs),
                                 replace(end, criteria=(replace(end.criteria[0], target=1.0),))),
                   solver=replace(base.solver, t_max=1.5))
    out = tmp_path / "noise"
    M.run_study(spec, out, samples=2, chunk=2, seed=SEED, lanes=2, progress=False, cache=cache)
    df = M.load_dataset(out)
    assert (df["status"] == 0).all()
    a, b = (df[df["sample"] == i].iloc[0] for i in (0, 1))
    moved = [c for c in ("final.latitude", "final.longitude", "final.altitude", "final.inertial_speed")
             if a[c] != b[c]]
    print(f"sample 0 vs 1: latitude {a['final.latitude'] - b['final.latitude']:.3e} rad, altitude "
          f"{a['final.altitude'] - b['final.altitude']:.3e} m")
    assert moved == ["final.latitude", "final.longitude", "final.altitude", "final.inertial_speed"]
    assert abs(a["final.altitude"] - b["final.altitude"]) > 1e-4  # gyro noise of 1e-3 rad/sqrt(s) over 1 s
    for i in (0, 1):
        row, program, _ = M.rerun_sample(out, i, history=False)
        assert M.equal_rows(row, M.stored_row(out, i)) == []
    np.testing.assert_array_equal(np.asarray(M.chunk_runner(spec, 2, lanes=2).keys(SEED, [1])[0]),
                                  np.asarray(sample_key(SEED, 1)))
    assert not np.array_equal(np.asarray(sample_key(SEED, 0)), np.asarray(sample_key(SEED, 1)))


def test_compilation_cache_directory(tmp_path, monkeypatch):
    """Where the study commands' persistent cache goes: an explicit path, else ``$FLIGHTSIM_JAX_CACHE`` (``off``:
    none), else the directory JAX is already configured with, else the default under the home directory."""
    from flightsim_jax.studies.compilation_cache import DEFAULT_CACHE, enable_compilation_cache

    before = jax.config.jax_compilation_cache_dir
    try:
        monkeypatch.setenv("FLIGHTSIM_JAX_CACHE", "off")
        assert enable_compilation_cache() is None and jax.config.jax_compilation_cache_dir == before
        monkeypatch.delenv("FLIGHTSIM_JAX_CACHE")
        jax.config.update("jax_compilation_cache_dir", str(tmp_path / "configured"))
        assert enable_compilation_cache() == str(tmp_path / "configured")
        monkeypatch.setenv("FLIGHTSIM_JAX_CACHE", str(tmp_path / "env"))
        assert enable_compilation_cache() == str(tmp_path / "env") == jax.config.jax_compilation_cache_dir
        assert enable_compilation_cache(str(tmp_path / "given")) == jax.config.jax_compilation_cache_dir
        assert (tmp_path / "given").is_dir()
        monkeypatch.delenv("FLIGHTSIM_JAX_CACHE")
        jax.config.update("jax_compilation_cache_dir", None)
        monkeypatch.setattr("flightsim_jax.studies.compilation_cache.DEFAULT_CACHE", tmp_path / "home")
        assert enable_compilation_cache() == str(tmp_path / "home") != str(DEFAULT_CACHE)
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
