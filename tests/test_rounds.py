"""Rounds in Flower's shape: the strategy configures each round (RoundConfig, with the global
model), agents obey it and report typed metrics beside their parameters (RoundMetrics)."""

from __future__ import annotations

import csv
import subprocess
import sys
import time

import pytest
import torch

from fgrl.federated.client import global_update
from fgrl.federated.exchange import pack_model, read_metadata
from fgrl.federated.records import RoundConfig, RoundMetrics, from_metadata, to_metadata
from fgrl.federated.strategy import FGRL, FedAvg, LocalResult
from fgrl.process import Child


def test_records_travel_as_typed_json_and_what_is_not_one_is_refused():
    config = RoundConfig(round=3, episodes=5, apply="soft", lam=0.9, deadline_s=60.0)
    metrics = RoundMetrics(episodes=5, successes=2, mean_return=12.5, critic_loss=0.3)
    payload = pack_model({"w": torch.zeros(2)}, to_metadata(config) | to_metadata(metrics))
    meta = read_metadata(payload)
    assert from_metadata(RoundConfig, meta) == config and from_metadata(RoundMetrics, meta) == metrics
    assert from_metadata(RoundConfig, {}) is None  # none sent
    for bad in ('{"round": 0, "episodes": 5, "apply": "soft", "lam": 0.9, "deadline_s": 1}',  # round 0
                '{"round": 2, "episodes": 5, "apply": "mix", "lam": 0.9, "deadline_s": 1}',  # unknown apply
                '{"round": 2, "episodes": "5", "apply": "soft", "lam": 0.9, "deadline_s": 1}',  # a string
                '{"round": 2, "episodes": 5, "apply": "soft", "lam": 0.9, "deadline_s": 1, "x": 1}',  # unknown
                "[1, 2]", "not json"):  # fmt: skip
        with pytest.raises(ValueError, match="fgrl.round_config"):
            from_metadata(RoundConfig, {"fgrl.round_config": bad})
    with pytest.raises(ValueError, match="fgrl.round_metrics"):
        from_metadata(RoundMetrics, {"fgrl.round_metrics": '{"episodes": 2, "successes": 3, "mean_return": 0}'})


def test_the_strategy_configures_the_next_round_from_its_outcome():
    model = {"w": torch.ones(2)}
    for strategy, apply in ((FGRL(episodes=7, lam=0.5), "soft"), (FedAvg(episodes=4), "replace")):
        outcome = strategy.aggregate_round(1, [LocalResult("a", 1, 0.5, 100.0, model)])
        config = strategy.configure_round(2, outcome, deadline_s=30.0)
        assert (config.round, config.episodes, config.apply, config.deadline_s) == (2, strategy.episodes, apply, 30.0)
        assert config.lam == outcome.lam


def test_a_global_file_written_before_round_configurations_still_reads():
    """global.safetensors of an older run: the way to apply the model as loose strings."""
    old = pack_model({"w": torch.ones(2)}, {"apply": "soft", "lambda": "0.5", "round": "4", "has_model": "1"})
    update = global_update(old, episodes=6)
    assert (update.round, update.apply, update.lam, update.next.episodes) == (4, "soft", 0.5, 6)
    assert torch.equal(update.model["w"], torch.ones(2))


def test_agents_train_the_episodes_the_strategy_configures(sim, lcm_bus, tmp_path):
    """The agent's own E is round 1's; from then on it trains what the aggregator's RoundConfig says."""
    agg = Child([sys.executable, "-m", "fgrl.federated.aggregator", "--agents", "agent0", "--rounds", "3",
                 "--episodes-per-round", "3", "--round-timeout", "60", "--run-dir", str(tmp_path / "agg"),
                 "--lcm-url", lcm_bus, "--quiet"], stderr=(tmp_path / "agg.err").open("w"))  # fmt: skip
    try:
        time.sleep(1.0)
        done = subprocess.run(
            [sys.executable, "-m", "fgrl.agent.cli", "--robot", "agent0", "--env", "env1", "--episodes", "8",
             "--episodes-per-round", "2", "--federated", "--max-steps", "30", "--run-dir", str(tmp_path / "a"),
             "--lcm-url", lcm_bus, "--quiet"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
    finally:
        agg.stop()
    rows = list(csv.DictReader((tmp_path / "agg" / "rounds.csv").open()))
    assert [(r["round"], r["episodes"]) for r in rows] == [("1", "2"), ("2", "3"), ("3", "3")]
    assert all(r["mean_return"] != "" and int(r["successes"]) <= int(r["episodes"]) for r in rows)
