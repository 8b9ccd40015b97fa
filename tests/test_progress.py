"""The run's progress as a user reads it, and the picture of a run too short to plot."""

from __future__ import annotations

import csv

from fgrl.run.plots import training_curves
from fgrl.run.progress import TrainingProgress

FIELDS = ["episode", "layout", "outcome", "steps", "return", "wall_s", "total_steps", "updates"]


def write_episodes(path, outcomes):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        for i, o in enumerate(outcomes):
            w.writerow({"episode": i, "layout": i, "outcome": o, "steps": 100, "return": 1.0, "wall_s": 1,
                        "total_steps": 100 * i, "updates": 0})  # fmt: skip


def test_the_progress_line_says_episodes_of_all_the_round_and_what_the_rate_is(tmp_path):
    write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * 3 + ["collision"] * 9)
    progress = TrainingProgress(tmp_path, ["agent0", "agent1"], 400, 10, live=False)
    line = progress.line()
    assert "agent0 12/400 episodes (round 2/40), success 25% of the last 12" in line
    assert "agent1 0/400 episodes (round 1/40), no episode yet" in line
    assert "elapsed" in line and "left" not in line  # no pace yet in this run: no estimate
    # Ten more episodes in this run: a pace, so an estimate of the time left.
    write_episodes(tmp_path / "agent0" / "episodes.csv", ["success"] * 22 + ["aborted"])
    line = progress.line()
    assert "agent0 22/400 episodes (round 3/40), success 100% of the last 20" in line and "left" in line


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
