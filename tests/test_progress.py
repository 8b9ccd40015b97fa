"""The run's progress as a user reads it, and the picture of a run too short to plot."""

from __future__ import annotations

import csv

from fgrl.run.plots import training_curves
from fgrl.run.progress import TrainingProgress

FIELDS = ["episode", "layout", "outcome", "steps", "decisions", "return", "wall_s", "total_steps", "total_decisions",
          "updates"]  # fmt: skip


def write_episodes(path, outcomes):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        for i, o in enumerate(outcomes):
            w.writerow({"episode": i, "layout": i, "outcome": o, "steps": 99, "decisions": 33, "return": 1.0,
                        "wall_s": 1, "total_steps": 99 * (i + 1), "total_decisions": 33 * (i + 1),
                        "updates": 0})  # fmt: skip


def test_the_progress_line_says_episodes_of_all_the_round_and_what_the_rate_is(tmp_path):
    write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * 3 + ["collision"] * 9)
    progress = TrainingProgress(tmp_path, ["agent0", "agent1"], 400, 10, live=False)
    line = progress.line()
    assert "agent0 12/400 episodes (round 2/40, 396 decisions), success 25% of the last 12" in line
    assert "agent1 0/400 episodes (round 1/40, 0 decisions), no episode yet" in line
    assert "elapsed" in line and "left" not in line  # no pace yet in this run: no estimate
    # Ten more episodes in this run: a pace, so an estimate of the time left.
    write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * 22 + ["aborted"])
    line = progress.line()
    assert "agent0 22/400 episodes (round 3/40, 726 decisions), success 100% of the last 20" in line and "left" in line


def test_a_budget_in_decisions_is_what_the_progress_counts(tmp_path):
    write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * 2)
    progress = TrainingProgress(tmp_path, ["agent0"], 1000, 10, live=False, decisions=1000)
    assert progress.line().startswith("agent0 66/1000 decisions (2 episodes), success 100% of the last 2")
    write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * 12)  # 330 more this launch: a pace
    assert "agent0 396/1000 decisions (12 episodes)" in progress.line() and "left" in progress.line()


def test_a_run_too_short_to_plot_gives_a_picture_that_says_so(tmp_path):
    write_episodes(tmp_path / "a" / "episodes.csv", ["success"] * 3)
    write_episodes(tmp_path / "b" / "episodes.csv", [])
    out = tmp_path / "training.png"
    training_curves({"a": tmp_path / "a" / "episodes.csv", "b": tmp_path / "b" / "episodes.csv"}, out)
    assert out.stat().st_size > 1000


def test_without_a_terminal_a_line_is_printed_per_round_and_at_the_end_not_per_call(tmp_path, capsys):
    """Redirected to a log file, the progress says what happened: a line when a round's episodes
    are in, and the last episodes at the end, however often the launcher asks."""
    progress = TrainingProgress(tmp_path, ["agent0"], 30, 10, live=False)
    progress.update()  # the start
    for done in (3, 7, 10, 12, 20, 25):
        write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * done)
        for _ in range(5):  # asked every second
            progress.update()
    progress.stop()
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(" episodes")[0] for line in lines] == ["agent0 0/30", "agent0 10/30", "agent0 20/30",
                                                                "agent0 25/30"]  # fmt: skip
