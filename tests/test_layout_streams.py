"""Evaluation layouts are never training layouts unless asked: the layout streams by purpose
(fgrl.scenarios.generator.STREAMS), fgrl-eval's default, and the overlap a model's file lets it see."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fgrl.rl.policy import load_policy
from fgrl.scenarios import LayoutGenerator, resolve


def fingerprint(layout) -> tuple:
    """What makes two layouts the same world."""
    return (layout.start, layout.goal, tuple((o.kind, o.x, o.y, o.yaw, o.length, o.width) for o in layout.obstacles))


def test_no_seed_of_the_eval_stream_draws_a_layout_of_the_train_stream():
    env1 = resolve("env1")
    train = {fingerprint(LayoutGenerator(env1, seed=s).layout(i)) for s in range(6) for i in range(40)}
    evaluation = {
        fingerprint(LayoutGenerator(env1, seed=s, stream="eval").layout(i)) for s in range(6) for i in range(40)
    }
    assert len(train) == len(evaluation) == 240 and not train & evaluation
    assert LayoutGenerator(env1, seed=3, stream="eval").layout(5).stream == "eval"
    with pytest.raises(ValueError, match="train, eval"):
        LayoutGenerator(env1, seed=0, stream="test")


def test_a_training_and_an_evaluation_with_the_defaults_share_no_layout(lcm_bus, tmp_path):
    run = tmp_path / "run"
    launch = [sys.executable, "-m", "fgrl.run.launch", "--algo", "td3", "--agents", "1", "--rounds", "1"]
    trained = subprocess.run([*launch, "--episodes-per-round", "6", "--max-steps", "40", "--eval-episodes", "0",
                              "--run-dir", str(run), "--lcm-url", lcm_bus], capture_output=True, text=True,
                             timeout=300)  # fmt: skip
    assert trained.returncode == 0, trained.stderr[-3000:]
    policy = load_policy(run / "agent0" / "policy.pt")
    layouts = policy.meta["training_layouts"]
    assert layouts["stream"] == "train" and layouts["scenarios"] == ["env1"]
    out = tmp_path / "eval.json"
    evaluate = [sys.executable, "-m", "fgrl.evaluation.cli", str(run), "--envs", "env1", "--episodes", "6", "--quiet"]
    done = subprocess.run([*evaluate, "--json", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())["agent0/policy"]["env1"]
    assert (result["layout_stream"], result["layout_seed"]) == ("eval", 0)
    env1 = resolve("env1")
    played = {fingerprint(LayoutGenerator(env1, seed=s, stream="train").layout(i)) for s in layouts["seeds"]
              for i in range(6)}  # fmt: skip
    scored = {fingerprint(LayoutGenerator(env1, seed=0, stream="eval").layout(i)) for i in range(6)}
    assert not played & scored
    # Asked for the training stream at the training's seed, fgrl-eval sees the overlap and refuses it
    refused = subprocess.run([*evaluate, "--stream", "train", "--seed", str(layouts["seeds"][0])], capture_output=True,
                             text=True, timeout=120)  # fmt: skip
    assert refused.returncode == 2 and "trained on env1 layouts of the train stream's seed 0" in refused.stderr
    asked = subprocess.run([*evaluate, "--stream", "train", "--seed", "0", "--on-training-layouts"],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert asked.returncode == 0, asked.stderr
