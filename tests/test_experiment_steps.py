"""A record's steps (fgrl.experiment.steps, for fgrl-experiment realism and navigator): each runs
once, a step another process has claimed is left to it, a failed one is reported and runs again next
time, and provenance.json keeps the entries of every process that writes to it."""

from __future__ import annotations

import fcntl
import json
import sys
from pathlib import Path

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


class Recorder:
    """Steps that only note what they were asked to run."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self.argv: dict[str, list[str]] = {}

    def run(self, argv, log, key, what, *, result, mark=False) -> list[str]:
        self.keys.append(key)
        self.argv[key] = argv
        return []


def test_the_navigator_record_asks_for_each_of_its_steps_once(tmp_path):
    """fgrl-experiment navigator on an empty record: every seed's evaluation, seed 0's turn-and-brake
    variant and lds01 evaluation, and both field trials, each asked for once (the turn-alone files
    written from seed 0's models)."""
    import shutil

    from fgrl.experiment.navigator import ALONG_WAY, MODELS, TURN_ONLY, evaluate
    from fgrl.navigator import Navigator
    from fgrl.paths import SHIPPED_MODELS
    from fgrl.rl.policy import load_policy

    source = tmp_path / "models-from"
    for seed in (0, 1):
        (source / f"seed-{seed}" / "models").mkdir(parents=True)
        for m in MODELS:
            shutil.copy(SHIPPED_MODELS / "fgrl.pt", source / f"seed-{seed}" / "models" / f"{m}.pt")
    trained = tmp_path / "trained-along-the-way"  # seed 0's trainings finished, seed 1's not yet
    (trained / "seed-0" / "models").mkdir(parents=True)
    for m in MODELS:
        shutil.copy(SHIPPED_MODELS / "fgrl.pt", trained / "seed-0" / "models" / f"{m}.pt")
    steps, out = Recorder(), tmp_path / "record"
    assert evaluate(out, source, trained, [0, 1], 2, 1, steps) == []
    assert steps.keys == ["seed-0/eval", "seed-1/eval", "seed-0/eval-waypoints", "seed-0/eval-waypoints-alone",
                          "seed-0/eval-turn-only", "seed-0/eval-lds01", "trial-navigator-FGRL-ideal",
                          "trial-navigator-FGRL-lds01"]  # fmt: skip
    along = [str(out / "seed-0" / "models" / f"{m}{ALONG_WAY}.pt") for m in MODELS]  # named after their labels
    assert all(Path(p).is_file() for p in along)
    assert [a for a in steps.argv["seed-0/eval-waypoints"] if a.endswith(".pt")] == along
    assert [a for a in steps.argv["seed-0/eval-waypoints-alone"] if a.endswith(".pt")] == ["alone:" + p for p in along]
    turn = load_policy(out / "seed-0" / "turn-only" / f"{MODELS[0]}{TURN_ONLY}.pt")
    assert isinstance(turn, Navigator) and not turn.config.planning


def test_a_later_evaluation_of_a_seed_joins_its_eval_json_and_keeps_what_was_there(tmp_path):
    from fgrl.experiment.navigator import merge_into_eval

    seed = tmp_path / "seed-0"
    seed.mkdir()
    (seed / "eval.json").write_text(json.dumps({"FGRL": {"env1": {"outcomes": "ss"}}}))
    later = seed / "eval-waypoints.json"
    merge_into_eval(tmp_path, 0, later)  # not there yet: nothing happens
    assert set(json.loads((seed / "eval.json").read_text())) == {"FGRL"}
    later.write_text(json.dumps({"FGRL-waypoints": {"env1": {"outcomes": "sc"}}}))
    merge_into_eval(tmp_path, 0, later)
    merged = json.loads((seed / "eval.json").read_text())
    assert merged == {"FGRL": {"env1": {"outcomes": "ss"}}, "FGRL-waypoints": {"env1": {"outcomes": "sc"}}}


def test_the_goal_table_meets_the_goals_only_on_three_seeds(tmp_path):
    """A model evaluated on fewer seeds than the goals ask is not said to meet them."""
    from fgrl.experiment.navigator import CONCAVE, ENVS, goal_lines
    from fgrl.experiment.results import load_evaluations
    from fgrl.scenarios.detour import METHOD
    from fgrl.task.config import EVAL_LAYOUT_SEED

    for seed in range(3):
        (tmp_path / f"seed-{seed}").mkdir()
        models = {"every-seed": "s" * 10}
        if seed == 0:
            models["one-seed"] = "s" * 10
        evaluation = {m: {env: {"success_rate": 1.0, "outcomes": o} for env in ENVS} for m, o in models.items()}
        (tmp_path / f"seed-{seed}" / "eval.json").write_text(json.dumps(evaluation))
        ratios = {env: [1.6] * 5 + [1.3] * 5 for env in CONCAVE}
        kept = {"layout_seed": EVAL_LAYOUT_SEED + seed, "method": METHOD, "ratios": ratios}  # nothing to compute
        (tmp_path / f"seed-{seed}" / "detours.json").write_text(json.dumps(kept))
    rows = {line.split(" | ")[0].strip("| "): line for line in goal_lines(tmp_path, load_evaluations(tmp_path))[2:]}
    assert rows["every-seed"].endswith("| yes |") and "| 3 |" in rows["every-seed"]
    assert rows["one-seed"].endswith("| on 1 of 3 seeds so far |")


def test_failed_episodes_are_pictured_for_each_navigator_of_seed_0(tmp_path):
    from fgrl.experiment.navigator import CONCAVE, render_failures

    (tmp_path / "seed-0").mkdir()
    evaluation = {"navigator:FGRL": {env: {"outcomes": "ssc"} for env in CONCAVE},
                  "navigator:FL-TD3": {env: {"outcomes": "sss"} for env in CONCAVE},
                  "FL-TD3-waypoints": {env: {"outcomes": "tss"} for env in CONCAVE}}  # fmt: skip
    (tmp_path / "seed-0" / "eval.json").write_text(json.dumps(evaluation))
    steps = Recorder()
    assert render_failures(tmp_path, tmp_path / "models-from", steps) == []
    assert steps.keys == [f"failures/{m}-{env}" for m in ("FGRL", "FL-TD3-waypoints") for env in CONCAVE]
