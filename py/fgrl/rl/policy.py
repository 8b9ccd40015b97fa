"""Loading a policy from whatever holds one: the project's policy file (.pt, torch), its ONNX export
(.onnx, onnxruntime: what a robot without torch runs), an agent's checkpoint, a Stable-Baselines3
model file, or a classical controller by name. Importing this module needs neither torch nor
onnxruntime: each is imported when a file needs it, so a robot's install (make robot) loads an
ONNX policy without torch.

Every policy decides through begin() at an episode's start and decide(percepts, states) at each
decision (fgrl.rl.torch_policy.Policy, fgrl.rl.onnx_policy.OnnxPolicy, fgrl.classical)."""

from __future__ import annotations

from pathlib import Path

from fgrl.classical import ClassicalError, is_classical, load_classical
from fgrl.navigator import ALONE, PLANNER_KEY, Navigator, wrapping
from fgrl.navigator.config import PlannerConfig
from fgrl.rl.onnx_policy import is_onnx_file, load_onnx_policy
from fgrl.rl.policy_format import FORMAT, PolicyError, task_from_dict

__all__ = ["FORMAT", "PolicyError", "load_policy", "task_from_dict"]


def load_policy(path: str | Path):
    """A policy file of ours (.pt or its .onnx export), an agent's checkpoint.pt, a
    Stable-Baselines3 TD3/DDPG/SAC model file (its zip, read without SB3; the task's defaults
    assumed, fgrl.rl.sb3), or a classical controller by name (classical:dwa,
    classical:tangent-bug; fgrl.classical); navigator:ONE_OF_THOSE, or a file whose metadata holds
    planner settings, is that policy sent along the navigator's way (fgrl.navigator), and alone:FILE
    the learned policy of such a file without it. PolicyError, naming the file, for anything else."""
    if wrapped := wrapping(path):
        prefix, inner = wrapped
        policy = load_policy(inner)
        if prefix == ALONE:
            if not isinstance(policy, Navigator):
                raise PolicyError(f"{path}: {inner} does not drive as the navigator; alone, it is {inner}")
            return policy.policy
        if isinstance(policy, Navigator):
            raise PolicyError(f"{path}: {inner} is a navigator already")
        return Navigator(policy)
    policy = _load_one(path)
    planner = getattr(policy, "meta", {}).get(PLANNER_KEY)
    if planner is None:
        return policy
    try:
        return Navigator(policy, PlannerConfig.from_dict(planner))
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"{path}: its planner settings are not this version's: {exc}") from None


def _load_one(path: str | Path):
    if is_classical(path):
        try:
            return load_classical(str(path))
        except ClassicalError as exc:
            raise PolicyError(str(exc)) from None
    if is_onnx_file(path):
        return load_onnx_policy(Path(path))
    try:
        from fgrl.rl.torch_policy import load_torch_policy
    except ImportError as exc:  # a robot's install: no torch
        raise PolicyError(
            f"{path}: a torch policy file needs torch, which this install lacks ({exc}); "
            "on a robot, run its ONNX export (fgrl-policy export MODEL --out MODEL.onnx, or models/*.onnx)"
        ) from None
    return load_torch_policy(Path(path))
