"""The shipped models (models/): every file the card lists loads and still drives, on the record's
own first evaluation episodes in env1, at or above the floor the card writes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from sim_trial import sim_trial

from fgrl.evaluation.runner import EVAL_PREFIX, Evaluator, summarize
from fgrl.experiment.ship import file_name
from fgrl.navigator import Navigator
from fgrl.paths import SHIPPED_MODELS, shipped_model
from fgrl.rl.policy import load_policy
from fgrl.sim.process import start_sim

CARD = json.loads((SHIPPED_MODELS / "card.json").read_text())
SHIPPED = ("fgrl.pt", "fl-td3.pt", "td3-env1.pt", "td3-env2.pt", "td3-env3.pt", "td3-env4.pt")


def test_the_card_lists_the_models_the_tools_and_readme_name():
    assert sorted(m["file"] for m in CARD["models"]) == sorted(SHIPPED)
    assert all(file_name(m["model"]) == m["file"] for m in CARD["models"])
    # fgrl-drive's and fgrl-field-trial's default: FL-TD3 sent along the navigator's way
    assert shipped_model() == SHIPPED_MODELS / "navigator.pt"
    assert isinstance(load_policy(shipped_model()), Navigator)


@pytest.mark.parametrize("entry", CARD["models"], ids=lambda m: m["file"])
def test_a_shipped_model_drives_at_or_above_its_floor(lcm_bus, entry):
    policy = load_policy(SHIPPED_MODELS / entry["file"])
    assert policy.task.rays_per_beam == entry["lidar"]["rays_per_beam"]
    assert policy.task.decision_steps * policy.task.step_s == pytest.approx(entry["decision_period_s"])
    check = entry["check"]
    rays = ["--rays-per-beam", str(policy.task.rays_per_beam)]
    sim = start_sim(lcm_url=lcm_bus, prefix=EVAL_PREFIX, stderr=subprocess.DEVNULL, extra_args=rays)
    try:
        evaluator = Evaluator(worlds=10, lcm_url=lcm_bus)
        episodes = evaluator.run(
            policy,
            check["env"],
            episodes=check["episodes"],
            seed=check["layout_seed"],
            stream=check.get("layout_stream", "train"),
        )  # a card from before streams: train
        evaluator.close()
    finally:
        sim.stop()
    summary = summarize(episodes)
    print(f"{entry['file']}: {summary['outcomes']} (record {check['record_success_rate']:.0%})", file=sys.stderr)
    assert summary["success_rate"] >= check["floor"] - 1e-9, summary["outcomes"]


def test_the_field_trial_in_the_simulator_takes_the_shipped_navigator_by_default(lcm_bus, tmp_path):
    out = tmp_path / "trial"
    summary = sim_trial(out, lcm_bus, "--trials", "2")
    assert summary["policy"] == str(shipped_model()) and summary["robot_runs"] == 4
    assert summary["success_rate"] >= 0.5  # it drives: ways of 4.5 m side by side, four obstacles on them
    # both clocks: the simulator's seconds are the policy's, a Burger's 1/k times them
    assert summary["speed_scale_k"] == 0.22 and summary["mean_time_to_goal_policy_s"] > 0
    assert summary["mean_time_to_goal_robot_s"] == pytest.approx(summary["mean_time_to_goal_policy_s"] / 0.22, rel=1e-3)
    assert "odometry" in summary["success_judged_by"] and summary["layout"]["name"] == "paper"
