"""A record's steps (fgrl.experiment.steps, for fgrl-experiment realism and navigator): each runs
once, a step another process has claimed is left to it, a failed one is reported and runs again next
time, and provenance.json keeps the entries of every process that writes to it."""

from __future__ import annotations

import fcntl
import json
import sys

from fgrl.experiment.steps import IGNORED, Provenance, Steps


def stamp(argv):
    return {"command": " ".join(argv[1:])}


def writer(path):
    return [sys.executable, "-c", f"open({str(path)!r}, 'w').write('done')"]


def test_a_step_runs_once_and_records_its_provenance(tmp_path):
    steps, result = Steps("test", tmp_path, stamp), tmp_path / "a.json"
    assert (tmp_path / ".gitignore").read_text() == IGNORED
    assert steps.run(writer(result), tmp_path / "a.txt", "a", "step a", result=result) == []
    assert result.read_text() == "done" and "a" in steps.provenance.steps
    assert not (tmp_path / "a.claim").exists()
    result.write_text("kept")  # there: not run again
    assert steps.run(writer(result), tmp_path / "a.txt", "a", "step a", result=result) == []
    assert result.read_text() == "kept"


def test_a_step_claimed_by_another_process_is_left_to_it(tmp_path, capsys):
    steps, result = Steps("test", tmp_path, stamp), tmp_path / "b.json"
    with (tmp_path / "b.claim").open("w") as other:  # flock: another open file, as another process has
        fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert steps.run(writer(result), tmp_path / "b.txt", "b", "step b", result=result) == []
    assert not result.exists() and "b" not in steps.provenance.steps
    assert "step b: another process runs it" in capsys.readouterr().out


def test_a_failed_step_is_reported_unrecorded_and_runs_again(tmp_path):
    steps, result = Steps("test", tmp_path, stamp), tmp_path / "c.done"
    failing = [sys.executable, "-c", "raise SystemExit(3)"]
    problem = steps.run(failing, tmp_path / "c.txt", "c", "step c", result=result, mark=True)
    assert problem == [f"step c (see {tmp_path / 'c.txt'})"]
    assert not result.exists() and "c" not in steps.provenance.steps and not (tmp_path / "c.claim").exists()
    succeeding = [sys.executable, "-c", "pass"]
    assert steps.run(succeeding, tmp_path / "c.txt", "c", "step c", result=result, mark=True) == []
    assert result.exists() and steps.provenance.steps["c"] == {"command": "-c pass"}


def test_two_writers_of_one_provenance_keep_each_others_entries(tmp_path):
    first, second = Provenance(tmp_path / "p.json"), Provenance(tmp_path / "p.json")
    first.record("seed-0/eval", {"command": "x"})
    second.record("seed-1/eval", {"command": "y"})
    first.record("seed-2/eval", {"command": "z"})
    assert set(json.loads((tmp_path / "p.json").read_text())) == {"seed-0/eval", "seed-1/eval", "seed-2/eval"}
