"""Nothing the project reads runs code: a pickle that would create a file, given as every file
the tools load, is refused in the project's words and creates nothing."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from fgrl.files import FileRefused, load_torch_file
from fgrl.paths import REPO_ROOT
from fgrl.rl.policy import PolicyError, load_policy


class _CreatesAFile:
    """Unpickling this calls open(marker, "w"): the file's existence proves code ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _hostile(path: Path, marker: Path, *, protocol: int | None = None) -> Path:
    """A file that runs code when loaded unrestricted: torch's zip format, or a bare pickle of
    the given protocol."""
    payload = {"format": "fgrl-policy/1", "td3": {}, "config": _CreatesAFile(marker), "round": 1}
    if protocol:
        path.write_bytes(pickle.dumps(payload, protocol=protocol))
    else:
        torch.save(payload, path)
    return path


def _run(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=120, cwd=cwd)


def _refused(done: subprocess.CompletedProcess, marker: Path, tool: str) -> None:
    output = done.stdout + done.stderr
    assert done.returncode == 2, output
    assert not marker.exists(), f"{tool} ran the file's code"
    assert "weights_only" not in output and "Traceback" not in output, output
    assert f"{tool}: error:" in output and "could run code" in output, output


@pytest.mark.parametrize("protocol", [None, 2, 4], ids=["torch-zip", "pickle-2", "pickle-4"])
def test_the_loader_refuses_code_in_the_projects_words(tmp_path, recwarn, protocol):
    marker = tmp_path / "created"
    path = _hostile(tmp_path / "checkpoint.pt", marker, protocol=protocol)
    with pytest.raises(FileRefused) as refused:
        load_torch_file(path, "an agent's checkpoint")
    assert not marker.exists()
    said = str(refused.value)
    assert str(path) in said and "weights_only" not in said
    # torch's own reader stops at pickle 4's framing before it meets the object
    assert ("io.open" in said) if protocol != 4 else ("not an agent's checkpoint" in said)
    assert not [w for w in recwarn if "issue" in str(w.message)], "torch's advice was passed on"


def test_random_bytes_are_not_a_policy_and_no_torch_advice_is_passed_on(tmp_path):
    path = tmp_path / "policy.pt"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(PolicyError) as refused:
        load_policy(path)
    assert "not a policy file or an agent's checkpoint" in str(refused.value)
    assert "weights_only" not in str(refused.value)
    torch.save({"anything": 1}, path)  # torch's own file, but not a policy
    with pytest.raises(PolicyError, match="not a policy file"):
        load_policy(path)


@pytest.mark.parametrize("name", ["checkpoint.pt", "policy.pt", "aggregator.pt"])
def test_fgrl_eval_and_fgrl_drive_refuse_a_hostile_file(tmp_path, name):
    marker = tmp_path / "created"
    path = _hostile(tmp_path / name, marker)
    _refused(_run("fgrl.evaluation.cli", str(path), "--envs", "env1", "--episodes", "1", cwd=tmp_path),
             marker, "fgrl-eval")  # fmt: skip
    _refused(
        _run("fgrl_deploy.drive", "--robot", "tb3_0", "--goal", "1", "0", "--policy", str(path), cwd=tmp_path),
        marker,
        "fgrl-drive",
    )


def _recorded_run(run_dir: Path) -> None:
    """A run's record as fgrl-launch writes it, without starting anything."""
    code = (
        "from fgrl.run.launch import prepare; "
        f"prepare(['--agents', '2', '--rounds', '1', '--run-dir', {str(run_dir)!r}, '--role', 'all'])"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)
    assert json.loads((run_dir / "config.json").read_text())["agents"] == 2


@pytest.mark.parametrize("process", ["agent1", "aggregator"])
def test_fgrl_launch_resume_refuses_a_hostile_checkpoint_before_starting(tmp_path, process):
    run_dir, marker = tmp_path / "run", tmp_path / "created"
    _recorded_run(run_dir)
    (run_dir / process).mkdir(parents=True)
    _hostile(run_dir / process / ("aggregator.pt" if process == "aggregator" else "checkpoint.pt"), marker)
    done = _run("fgrl.run.launch", "--run-dir", str(run_dir), "--resume", cwd=tmp_path)
    _refused(done, marker, "fgrl-launch")
    assert not (run_dir / "sim.log").exists(), "processes were started"


def test_the_aggregator_refuses_a_hostile_checkpoint(tmp_path, lcm_bus):
    marker = tmp_path / "created"
    (tmp_path / "agg").mkdir()
    _hostile(tmp_path / "agg" / "aggregator.pt", marker)
    done = _run("fgrl.federated.aggregator", "--agents", "agent0", "--rounds", "1", "--run-dir",
                str(tmp_path / "agg"), "--lcm-url", lcm_bus, cwd=tmp_path)  # fmt: skip
    _refused(done, marker, "fgrl-aggregator")


def test_an_agent_refuses_a_hostile_checkpoint(tmp_path, lcm_bus):
    marker = tmp_path / "created"
    (tmp_path / "a").mkdir()
    _hostile(tmp_path / "a" / "checkpoint.pt", marker)
    done = _run("fgrl.agent.cli", "--robot", "agent0", "--env", "env1", "--episodes", "1", "--run-dir",
                str(tmp_path / "a"), "--resume", "--lcm-url", lcm_bus, cwd=tmp_path)  # fmt: skip
    _refused(done, marker, "fgrl-agent")


@pytest.mark.parametrize("name", ["fgrl.pt", "fl-td3.pt", "td3-env1.pt"])
def test_the_shipped_models_still_load(name):
    """Files written before the loader was restricted (today's models/) load as they did."""
    policy = load_policy(REPO_ROOT / "models" / name)
    assert policy.task.observation_size == 28
