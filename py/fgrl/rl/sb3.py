"""A Stable-Baselines3 model file (TD3, DDPG or SAC, trained on fgrl/Navigation-v0) as a Policy.

SB3 saves a zip holding `data` (JSON: spaces, policy settings) and `policy.pth` (the policy's
state dict). Its actor maps one to one onto the project's (fgrl.rl.networks.Actor):
TD3's and DDPG's `actor.mu` is Linear-ReLU-...-Linear-Tanh, SAC's greedy action is
tanh(mu(latent_pi(obs))). Read from the zip with torch alone, so evaluating or deploying
an SB3 model does not need SB3. The file does not say which task settings its environment
had: the environment's defaults are assumed (the protocol's; pass `task` otherwise).
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import torch

from fgrl.rl.networks import Actor
from fgrl.task.config import TaskConfig


class SB3Error(ValueError):
    """A Stable-Baselines3 file this project cannot run."""


def is_sb3_model(path: str | Path) -> bool:
    """Whether the file is a Stable-Baselines3 model archive (not a torch file, which is a zip too)."""
    try:
        with zipfile.ZipFile(path) as z:
            return {"data", "policy.pth"} <= set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def _prefix(state: dict) -> tuple[str, list[str]]:
    """(the algorithm family, the names of the actor's linear layers in order)."""
    if "actor.mu.0.weight" in state:  # TD3 and DDPG: actor.mu is the whole network
        layers = sorted({k.rsplit(".", 1)[0] for k in state if k.startswith("actor.mu.")},
                        key=lambda name: int(name.rsplit(".", 1)[1]))  # fmt: skip
        return "TD3/DDPG", layers
    if "actor.latent_pi.0.weight" in state and "actor.mu.weight" in state:  # SAC
        hidden = sorted({k.rsplit(".", 1)[0] for k in state if k.startswith("actor.latent_pi.")},
                        key=lambda name: int(name.rsplit(".", 1)[1]))  # fmt: skip
        return "SAC", [*hidden, "actor.mu"]
    raise SB3Error("its policy has neither a TD3/DDPG actor (actor.mu) nor a SAC one (actor.latent_pi, actor.mu)")


def actor_from_sb3(path: str | Path, task: TaskConfig | None = None) -> tuple[Actor, TaskConfig, dict]:
    """(the actor, the task assumed, what the file says of itself) of an SB3 model file."""
    task = task or TaskConfig()
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
            state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, RuntimeError) as exc:
        raise SB3Error(f"{path}: not a readable Stable-Baselines3 model ({exc})") from None
    activation = str(data.get("policy_kwargs", {}).get("activation_fn", "ReLU"))
    if "ReLU" not in activation:
        raise SB3Error(f"{path}: its networks use {activation}; the project's actor is ReLU")
    try:
        family, layers = _prefix(state)
    except SB3Error as exc:
        raise SB3Error(f"{path}: {exc}") from None
    weights = [state[f"{name}.weight"] for name in layers]
    obs_size, act_size = weights[0].shape[1], weights[-1].shape[0]
    if obs_size != task.observation_size or act_size != 2:
        raise SB3Error(f"{path}: its actor takes {obs_size} numbers and gives {act_size}; the task's observation "
                       f"is {task.observation_size} numbers and its action 2 (history {task.history})")  # fmt: skip
    actor = Actor(obs_size, 2, tuple(w.shape[0] for w in weights[:-1]))
    linear = [m for m in actor.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for mine, name in zip(linear, layers, strict=True):
            mine.weight.copy_(state[f"{name}.weight"])
            mine.bias.copy_(state[f"{name}.bias"])
    return actor, task, {"source": "stable-baselines3", "algorithm": family, "file": str(path)}
