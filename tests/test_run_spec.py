"""A run is its record: every child of fgrl-launch is `<command> --config RUN/config.json` and its
identity, and builds its whole configuration from the record (fgrl.run.spec)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from fgrl import runconfig
from fgrl.agent.config import agent_of_run
from fgrl.federated import GLOBAL_FILE, global_model_wait_s
from fgrl.federated.strategy import FGRL, FedAvg, strategy_of_run
from fgrl.run.config import LaunchConfig, fields_of
from fgrl.run.resume import RECORDED, resume_changes
from fgrl.run.spec import sim_flags


def _record(**over) -> dict:
    record = {n: getattr(LaunchConfig(), n) for n in RECORDED} | {
        "agents": 2, "envs": ["env1", "env2"], "episodes": 8, "rounds": 4, "episodes_per_round": 2, "seed": 5,
        "round_timeout": 30.0, "eval_episodes": 3, "lam": 0.5, "td3": {"batch_size": 32}, "task": {"max_steps": 90},
    }  # fmt: skip
    return record | over


def test_an_agent_of_the_run_is_made_from_the_record_alone(tmp_path):
    process, config = agent_of_run(_record(), 1, tmp_path)
    assert (process.robot, process.env, process.run_dir, process.resume) == (
        "agent1",
        "env2",
        tmp_path / "agent1",
        True,
    )
    assert process.federated and process.episodes_per_round == 2
    assert process.global_model_wait == global_model_wait_s(30.0)  # longer than the round's deadline
    assert process.global_model == tmp_path / "aggregator" / GLOBAL_FILE
    assert (config.episodes, config.seed, config.init_seed, config.eval_episodes) == (8, 1005, 5, 3)
    assert config.td3.batch_size == 32 and config.task.max_steps == 90
    alone, config = agent_of_run(_record(algo="td3"), 0, tmp_path)
    assert not alone.federated and alone.global_model is None and config.init_seed is None
    with pytest.raises(runconfig.RunConfigError, match="agents 0..1"):
        agent_of_run(_record(), 2, tmp_path)


def test_the_strategy_and_the_simulators_flags_come_from_the_record():
    fgrl = strategy_of_run(_record())
    assert isinstance(fgrl, FGRL) and (fgrl.lam, fgrl.psi, fgrl.omega) == (0.5, FGRL.psi, FGRL.omega)
    assert isinstance(strategy_of_run(_record(algo="fedavg")), FedAvg)
    flags = sim_flags(_record(task={"rays_per_beam": 4}), robots=["agent1"])
    assert flags[flags.index("--rays-per-beam") + 1] == "4" and flags[-2:] == ["--robots", "agent1"]
    assert flags[flags.index("--range-max") + 1] == "3.5"  # the sensor's one description: TaskConfig


def test_what_a_resume_may_change_is_field_metadata():
    assert "seed" in fields_of("run") and "rounds" in fields_of("resumable") and "log" in fields_of("invocation")
    assert set(RECORDED) == set(fields_of("run")) | set(fields_of("resumable"))  # invocations are never recorded
    record = _record()
    assert resume_changes(record, record | {"eval_episodes": 7, "seed": 6}) == {"eval_episodes": 7}
    old = {k: v for k, v in record.items() if k != "device"}  # a record from before the device was recorded
    assert resume_changes(old, record) == {"device": "cpu"}


def _write_run(tmp_path) -> str:
    (tmp_path / "run").mkdir()
    config = tmp_path / "run" / runconfig.FILE
    config.write_text(json.dumps(_record()))
    return str(config)


@pytest.mark.parametrize("extra", [["--seed", "3"], ["--robot", "x"], ["--batch-size", "64"]])
def test_an_agent_of_the_run_takes_no_setting_beside_the_record(tmp_path, extra):
    done = subprocess.run([sys.executable, "-m", "fgrl.agent.cli", "--config", _write_run(tmp_path), "--agent-id",
                           "0", *extra], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and f"{extra[0]}: agent 0's settings are the run's record" in done.stderr


def test_the_aggregator_of_the_run_takes_no_setting_beside_the_record(tmp_path):
    done = subprocess.run([sys.executable, "-m", "fgrl.federated.aggregator", "--config", _write_run(tmp_path),
                           "--rounds", "9"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and "--rounds: the run's aggregator takes its settings from its record" in done.stderr


def test_a_resume_records_a_changed_setting_where_the_runs_processes_read_it(lcm_bus, tmp_path):
    run_dir = tmp_path / "run"
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus]
    argv += ["--algo", "td3", "--agents", "1", "--envs", "env1", "--rounds", "1", "--episodes-per-round", "1"]
    argv += ["--max-steps", "20"]
    assert subprocess.run(argv, capture_output=True, timeout=300).returncode == 0
    done = subprocess.run([*argv, "--resume", "--rounds", "2", "--eval-episodes", "1"], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    record = runconfig.read_run(run_dir)
    assert (record["rounds"], record["episodes"], record["eval_episodes"]) == (2, 2, 1)
    summary = json.loads((run_dir / "agent0" / "summary.json").read_text())
    assert summary["episodes"] == 2 and summary["evaluation"]["episodes"] == 1  # the agent read the change


def test_a_budget_in_decisions_trains_to_it_and_the_records_count_decisions(lcm_bus, tmp_path):
    """--total-decisions N: the agent trains until it has made N decisions (SB3's total_timesteps),
    finishing the episode it is in; episodes.csv, the summaries and the progress count decisions."""
    run = tmp_path / "run"
    argv = [sys.executable, "-m", "fgrl.run.launch", "--algo", "td3", "--agents", "1", "--total-decisions", "150",
            "--max-steps", "60", "--eval-episodes", "0", "--run-dir", str(run), "--lcm-url", lcm_bus]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads((run / "config.json").read_text())["total_decisions"] == 150
    rows = list(__import__("csv").DictReader((run / "agent0" / "episodes.csv").open()))
    made = sum(int(r["decisions"]) for r in rows)
    assert made == int(rows[-1]["total_decisions"])
    assert 150 <= made < 150 + 60 // 3  # the episode that reached the budget was played to its end
    assert sum(int(r["decisions"]) for r in rows[:-1]) < 150
    summary = json.loads((run / "summary.json").read_text())["per_agent"]["agent0"]
    assert summary["total_decisions"] == made and summary["total_steps"] >= 3 * (made - len(rows))
    assert f"agent0 {made}/150 decisions ({len(rows)} episodes)" in done.stdout  # the last progress line
    refused = subprocess.run([*argv[:4], "fgrl", *argv[5:-4], "--run-dir", str(tmp_path / "x")],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert refused.returncode == 2 and "--total-decisions is a budget of an --algo td3 run" in refused.stderr
