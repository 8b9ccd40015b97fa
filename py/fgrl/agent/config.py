"""One agent process's settings: how long it trains, where, and with what task and TD3."""

from __future__ import annotations

from dataclasses import dataclass, field

from fgrl.rl.config import TD3Config
from fgrl.task.config import RewardConfig, TaskConfig


@dataclass(frozen=True)
class AgentConfig:
    """One agent process: how long it trains and where it writes."""

    episodes: int = 400
    """Training episodes (paper: 400 per agent)."""
    seed: int = 0
    """Seeds torch, the exploration noise and the scenario's layouts."""
    init_seed: int | None = None
    """Seeds the networks' initial weights (default: seed). Federated agents share one, as
    federated learning's clients start from one global model: weights of networks that
    started apart cannot be averaged meaningfully."""
    device: str = "cpu"
    """torch device: cpu or cuda."""
    threads: int = 1
    """torch threads (one agent per core)."""
    eval_episodes: int = 0
    """Greedy evaluation episodes after training (0: none)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    td3: TD3Config = field(default_factory=TD3Config)
