"""Policies as ONNX files (fgrl.rl.onnx_policy): the shipped exports decide as their torch files do
on observations recorded in fgrl-sim, a file that is not one is refused by name, and a robot's
environment without torch (only the base dependencies of pyproject.toml) runs fgrl-drive with
models/navigator.onnx and models/fgrl.onnx against the simulator, while a training command there says what it lacks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
from robot_env import robot_python
from sim_trial import sim_trial

from fgrl.evaluation.runner import EVAL_PREFIX, Evaluator
from fgrl.paths import REPO_ROOT, SHIPPED_MODELS, sim_binary
from fgrl.rl.onnx_policy import METADATA_KEY, OnnxPolicy
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.rl.torch_policy import TOLERANCE, export_onnx
from fgrl.sim.process import start_sim

CARD = json.loads((SHIPPED_MODELS / "card.json").read_text())


class Recording:
    """A policy that decides as `inner` does and keeps every observation it was given."""

    def __init__(self, inner) -> None:
        self.inner, self.task, self.seen = inner, inner.task, []

    def begin(self):
        return self.inner.begin()

    def decide(self, percepts, states):
        self.seen += [p.obs for p in percepts]
        return self.inner.decide(percepts, states)


@pytest.fixture(scope="module")
def recorded_observations():
    """The observations the shipped FGRL model met in 6 episodes of env6 (obstacles near and far)."""
    from fgrl.transport.netns import private_network

    policy = Recording(load_policy(SHIPPED_MODELS / "fgrl.pt"))
    with private_network() as url:
        sim = start_sim(lcm_url=url, prefix=EVAL_PREFIX, stderr=subprocess.DEVNULL,
                        extra_args=["--rays-per-beam", str(policy.task.rays_per_beam)])  # fmt: skip
        try:
            evaluator = Evaluator(worlds=6, lcm_url=url)
            evaluator.run(policy, "env6", episodes=6, seed=0)
            evaluator.close()
        finally:
            sim.stop()
    return np.stack(policy.seen).astype(np.float32)


@pytest.mark.parametrize("entry", CARD["models"], ids=lambda m: m["onnx_file"])
def test_each_shipped_export_decides_as_its_torch_file(recorded_observations, entry):
    torch_policy = load_policy(SHIPPED_MODELS / entry["file"])
    exported = load_policy(SHIPPED_MODELS / entry["onnx_file"])
    assert isinstance(exported, OnnxPolicy)
    assert exported.task == torch_policy.task and exported.meta == torch_policy.meta
    assert len(recorded_observations) > 300
    difference = np.abs(exported.act(recorded_observations) - torch_policy.act(recorded_observations)).max()
    assert difference <= TOLERANCE, difference
    # one observation at a time, as a drive decides
    first = recorded_observations[0]
    assert np.abs(exported.act(first) - torch_policy.act(first)).max() <= TOLERANCE


def test_an_export_round_trips_and_bad_files_are_refused_by_name(tmp_path):
    policy = load_policy(SHIPPED_MODELS / "td3-env1.pt")
    out = tmp_path / "p.onnx"
    assert export_onnx(policy, out) <= TOLERANCE
    assert (out.stat().st_mode & 0o777) == 0o644
    assert load_policy(out).task == policy.task

    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"\x08\x01 not a protobuf" * 10)
    foreign = tmp_path / "foreign.onnx"
    model = onnx.load(out)
    del model.metadata_props[:]
    onnx.save(model, foreign)
    lying = tmp_path / "lying.onnx"
    model = onnx.load(out)
    header = json.loads(model.metadata_props[0].value)
    header["task"]["beams"] = 20  # the graph still takes 28 numbers
    model.metadata_props[0].value = json.dumps(header)
    onnx.save(model, lying)
    said = {
        tmp_path / "missing.onnx": "no such file",
        garbage: "not a readable ONNX model",
        foreign: f"no '{METADATA_KEY}' metadata",
        lying: "its graph maps 28 numbers",
    }
    for path, words in said.items():
        with pytest.raises(PolicyError, match=words) as caught:
            load_policy(path)
        assert str(path) in str(caught.value)


def test_fgrl_policy_export_refuses_a_name_that_is_not_onnx_and_show_prints_the_task(tmp_path):
    run = [sys.executable, "-m", "fgrl.rl.policy_cli"]
    bad = subprocess.run([*run, "export", str(SHIPPED_MODELS / "fgrl.pt"), "--out", str(tmp_path / "x.pt")],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "must end in .onnx" in bad.stderr and not (tmp_path / "x.pt").exists()
    shown = subprocess.run([*run, "show", str(SHIPPED_MODELS / "fgrl.onnx"), "--json"], capture_output=True, text=True)
    assert shown.returncode == 0, shown.stderr
    described = json.loads(shown.stdout.splitlines()[-1])
    assert described["kind"] == "OnnxPolicy" and described["task"]["rays_per_beam"] == 8


def test_a_robot_environment_without_torch_drives_with_the_onnx_model(lcm_bus, tmp_path):
    python = robot_python(tmp_path / "robot-venv")
    probe = subprocess.run([python, "-c", "import importlib.util as u; print(u.find_spec('torch'))"],
                           capture_output=True, text=True, check=True)  # fmt: skip
    assert probe.stdout.strip() == "None"  # really without torch

    # The two-robot trial in fgrl-sim: both drives are this environment's, their default the navigator's
    # export (its planner needs numpy and scipy alone, the base install's).
    out = tmp_path / "trial"
    summary = sim_trial(out, lcm_bus, "--trials", "1", python=python, cwd=tmp_path, env=robot_env_vars())
    assert summary["policy"] == str(SHIPPED_MODELS / "navigator.onnx")
    assert summary["robot_runs"] == 2 and summary["success_rate"] == 1.0, summary  # as navigator.pt: 40/40

    # The paper's FGRL alone, there too.
    summary = sim_trial(tmp_path / "alone", lcm_bus, "--trials", "1", "--policy", str(SHIPPED_MODELS / "fgrl.onnx"),
                        python=python, cwd=tmp_path, env=robot_env_vars())  # fmt: skip
    assert summary["robot_runs"] == 2 and summary["success_rate"] == 1.0, summary  # as fgrl.pt: 40/40

    for command in ("bridge", "drive", "policy"):
        helped = _entry(python, command, "--help")
        assert helped.returncode == 0 and "usage:" in helped.stdout, helped.stderr
    for command in ("evaluate", "launch", "agent", "scenario"):
        refused = _entry(python, command, "--help")
        assert refused.returncode == 2 and "needs the training install" in refused.stderr, refused.stderr
        assert "Traceback" not in refused.stderr


def robot_env_vars() -> dict:
    import os

    return {**os.environ, "FGRL_SIM": str(sim_binary()), "PYTHONPATH": ""}


def _entry(python: str, command: str, *args: str) -> subprocess.CompletedProcess:
    code = (f"import sys; sys.argv = ['fgrl-{command}', *sys.argv[1:]]; from fgrl.entry import {command}; "
            f"sys.exit({command}())")  # fmt: skip
    return subprocess.run([python, "-c", code, *args], capture_output=True, text=True, timeout=60,
                          env=robot_env_vars(), cwd=str(Path(REPO_ROOT)))  # fmt: skip
