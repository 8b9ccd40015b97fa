"""`tensorboard --logdir RUN` shows each agent's episodes and TD3's losses and each round's
growth weights: the event files a federated run writes, read back with TensorBoard's own reader."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator


def _scalars(directory) -> dict[str, list[tuple[int, float]]]:
    events = EventAccumulator(str(directory))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]}


def test_a_federated_run_writes_what_tensorboard_shows(lcm_bus, tmp_path):
    run_dir = tmp_path / "run"
    done = subprocess.run(
        [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, "--algo", "fgrl",
         "--agents", "2", "--envs", "env1", "--rounds", "3", "--episodes-per-round", "2", "--max-steps", "150",
         "--warmup-steps", "100", "--batch-size", "32", "--eval-episodes", "0"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    for agent in ("agent0", "agent1"):
        rows = list(csv.DictReader((run_dir / agent / "episodes.csv").open()))
        seen = _scalars(run_dir / agent)
        assert [s for s, _ in seen["episode/return"]] == [int(r["episode"]) for r in rows]
        assert [v for _, v in seen["episode/return"]] == pytest.approx([float(r["return"]) for r in rows], rel=1e-6)
        assert [v for _, v in seen["episode/success"]] == [float(r["outcome"] == "success") for r in rows]
        measured = [r for r in rows if r["critic_loss"]]
        assert measured, "no episode measured TD3's losses"  # ~250 updates: two samples of LOSS_EVERY
        for name in ("critic_loss", "actor_loss", "q"):
            assert [s for s, _ in seen[f"td3/{name}"]] == [int(r["episode"]) for r in rows if r[name]]
    rounds = list(csv.DictReader((run_dir / "aggregator" / "rounds.csv").open()))
    seen = _scalars(run_dir / "aggregator")
    for agent in ("agent0", "agent1"):
        mine = [r for r in rounds if r["agent"] == agent]
        assert [s for s, _ in seen[f"round/eta/{agent}"]] == [int(r["round"]) for r in mine] == [1, 2, 3]
        assert [s for s, _ in seen[f"round/zeta/{agent}"]] == [1, 2, 3]
