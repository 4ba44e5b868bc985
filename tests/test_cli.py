"""The README's main job: `flightsim run --out DIR` flies the bundled mission and writes its outputs. (In the worker
of test_mission.py, conftest.SAME_PROCESS: the command's flight of the bundled deck is the one compiled there.)"""

import csv
import json

from flightsim_jax.cli import main


def test_run_bundled_mission_writes_outputs(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "E1" in text and "E10" in text and "status: completed" in text
    assert "compiling and running" in text and "done in" in text
    for name in ("events.csv", "history.csv", "summary.json", "time_history.png", "ground_track.png"):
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


def test_checkcases_table(capsys):
    assert main(["checkcases"]) == 0
    text = capsys.readouterr().out
    assert "altitudeMsl_ft" in text and "FAIL" not in text
