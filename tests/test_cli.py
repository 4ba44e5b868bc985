"""The README's main job: `flightsim run --out DIR` flies the bundled mission and writes its outputs; the README's
Monte Carlo commands as printed. (In the worker
of test_mission.py, conftest.SAME_PROCESS: the command's flight of the bundled deck is the one compiled there.)"""

import csv
import dataclasses
import json
import shlex
from importlib import resources
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flightsim_jax.cli import main


def test_run_bundled_mission_writes_outputs(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "E1" in text and "E10" in text and "status: completed" in text
    assert "compiling and running" in text and "done in" in text
    for name in ("events.csv", "history.csv", "summary.json", "time_history.png", "ground_track.png", "ascent.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "completed"
    assert [e["name"] for e in summary["events"]][:2] == ["E1", "E2"]
    rows = list(csv.DictReader((out / "events.csv").open()))
    sides = {(r["event"], r["side"]) for r in rows}
    assert ("E1", "t+") in sides and ("E3", "t-") in sides and ("E3", "t+") in sides and ("E10", "t-") in sides
    assert ("E10", "t+") not in sides  # the last event has no t⁰/t⁺
    e3 = {r["side"]: r for r in rows if r["event"] == "E3"}
    assert float(e3["t-"]["m"]) - float(e3["t+"]["m"]) > 7.0e4  # stage-1 jettison
    history = list(csv.DictReader((out / "history.csv").open()))
    assert len(history) > 100 and "altitude" in history[0]


def test_figures_are_written_whatever_the_deck_logs(tmp_path):
    """The figures of a flight whose history lacks what they draw: every figure is written (before the change:
    ValueError, 'figures need output quantities', and no figures), the quantities the event log holds drawn at the
    events (the ground track from each event's t⁻/t⁺ position), the others named as missing. The ascent is E1 to E5
    (the parking-orbit coast outlasts it). The flight is the one compiled for test_mission.py and the command above."""
    pytest.importorskip("matplotlib")
    from flightsim_jax.executive.trajectory import run_mission
    from flightsim_jax.io import report
    from flightsim_jax.mission.build import build_mission
    from flightsim_jax.mission.deck import load_deck

    program = build_mission(load_deck(resources.files("flightsim_jax").joinpath("missions/four_stage.toml")))
    result = jax.device_get(run_mission(program))
    bare = dataclasses.replace(result, history={"altitude": result.history["altitude"]})
    files = report.write_figures(tmp_path, program, bare)
    assert [f.name for f in files] == ["time_history.png", "ascent.png", "ground_track.png"]
    assert all(f.stat().st_size > 10_000 for f in files)
    rows = report.event_rows(program, result)
    e5 = next(r["time"] for r in rows if r["name"] == "E5")
    assert report.ascent_window(rows, float(result.t_final), float(result.y_final.m)) == (0.0, e5)
    flight = report._Flight(program, bare)
    assert set(flight.missing) == {n for n, _ in report.FIGURE_SOURCES} - {"altitude"}
    t, (lat, lon), on_grid = flight.series(("latitude", "longitude"))
    assert not on_grid and t.size == 2 * len(rows) - 1  # t⁺ of every event, t⁻ of all but the first
    _, (alt,), on_grid = flight.series(("altitude",), 0.0, e5)
    assert on_grid and alt.size == np.sum(np.asarray(result.grid) <= e5) + 2 * 5 + 1  # grid, E1+, E2..E5 t⁻/t⁺
    assert "'euler_ned'" in flight.why(("pitch",)) and "'q_eci_body'" in flight.why(("pitch",))


def test_pitch_from_the_attitude():
    """Without ``euler_ned`` among the outputs, the figures' pitch comes from the acting attitude ``q_eci_body``, as
    the vector field computes ``euler_ned``: the attitude built from known NED Euler angles at a time, latitude and
    longitude gives its pitch back (to rounding)."""
    from flightsim_jax._math.quaternion import quat_from_euler321, quat_multiply
    from flightsim_jax.environment.earth import EllipsoidalEarth, q_ecef_ned, q_eci_ecef
    from flightsim_jax.io.report import _pitch

    earth = EllipsoidalEarth()
    t, lat, lon = np.array([0.0, 100.0, 4000.0]), np.deg2rad([28.5, -10.0, 60.0]), np.deg2rad([-80.6, 150.0, 3.0])
    pitch = np.deg2rad([88.0, 12.5, -30.0])
    q = np.stack([quat_multiply(quat_multiply(q_eci_ecef(earth, ti), q_ecef_ned(la, lo)),
                                quat_from_euler321(jnp.asarray(0.3), jnp.asarray(p), jnp.asarray(1.2)))
                  for ti, la, lo, p in zip(t, lat, lon, pitch)])
    got = _pitch({"latitude": lat, "longitude": lon, "q_eci_body": q}, t, earth)
    np.testing.assert_allclose(got, pitch, rtol=0, atol=1e-12)


def test_checkcases_table(capsys):
    assert main(["checkcases"]) == 0
    text = capsys.readouterr().out
    assert "altitudeMsl_ft" in text and "FAIL" not in text


README = Path(__file__).resolve().parents[1] / "README.md"
README_SMALL = {"--samples": "4", "--chunk": "4", "--sample": "1"}
"""The README's Monte Carlo commands flown as printed but for their sizes: 4 samples, one chunk of one lane block
(lanes 4, the default), and sample 1 re-flown."""


def _readme_monte_carlo_commands():
    """The command lines of the README's Monte Carlo block (the first ``bash`` block after "## Monte Carlo
    studies"), comments dropped."""
    text = README.read_text()
    block = text[text.index("## Monte Carlo studies"):].split("```bash\n", 1)[1].split("```", 1)[0]
    return [shlex.split(line.split("#", 1)[0]) for line in block.splitlines() if line.strip()]


def test_readme_monte_carlo_commands_as_printed(tmp_path, monkeypatch, capsys):
    """Each command of the README's Monte Carlo block, run as printed (sizes from :data:`README_SMALL`, in a scratch
    directory): the study flies the bundled deck, the report states its E9 apsides fully correlated (E9 fires on the
    semi-major axis, so apoapsis + periapsis is constant: there the report died in ``math.sqrt`` of a negative
    eigenvalue) and writes its figures, and the re-flown sample matches its row bit for bit. The re-flight's time
    history is the bundled flight compiled in this worker (test_mission.py's)."""
    commands = _readme_monte_carlo_commands()
    assert [c[:2] for c in commands] == [["flightsim", "montecarlo"]] * 3 and len(commands) == 3
    monkeypatch.chdir(tmp_path)
    for argv in commands:
        argv = [README_SMALL.get(prev, a) for prev, a in zip([None, *argv], argv)]
        assert main(argv[1:]) == 0, argv
    out = capsys.readouterr().out
    assert "ran 1 chunks, 0 already done" in out
    assert "E9 t+ apoapsis/periapsis altitude: apoapsis and periapsis are fully correlated here" in out
    assert "a = const" in out and "identical to its dataset row, bit for bit" in out
    study = tmp_path / commands[0][commands[0].index("--out") + 1]
    for name in ("targets.png", "insertion.png", "correlations.png", "histograms.png", "statistics.csv"):
        assert (study / "figures" / name).stat().st_size > 0, name
