"""One agent's settings: what it learns with (AgentConfig, recorded in its checkpoint) and how its
process runs (AgentProcess); fgrl-agent's flags are made from both (fgrl.cli)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from fgrl import runconfig
from fgrl.cli import check_bounds
from fgrl.federated import GLOBAL_FILE, ROUND_TIMEOUT_S, global_model_wait_s
from fgrl.rl.config import TD3Config
from fgrl.task.config import TaskConfig
from fgrl.transport.channels import DEFAULT_PREFIX

LEARNER_TASK_FIELDS = (
    "max_steps",
    "decision_steps",
    "reward_per_decision",
    "rays_per_beam",
    "history",
    "history_stride",
    "memory_sectors",
    "memory_decisions",
    "waypoints",
)
"""The TaskConfig fields an agent's command may set: how long an episode lasts, how often the
policy decides, what its sensor casts, what it sees of the past and
whether it trains along the navigator's way. The rest (the LiDAR's beams
and range, the robot's limits, the distances of collision and arrival) are the task's."""


@dataclass(frozen=True)
class AgentConfig:
    """One agent: how long it trains, with which seeds, task and TD3."""

    episodes: int = 400
    """Training episodes (paper: 400 per agent); with total_decisions, at most this many."""
    total_decisions: int | None = None
    """Train until this many decisions (the environment's steps, as other libraries budget) are
    made; the episode that reaches it is played to its end (default: none, episodes decide)."""
    seed: int = 0
    """Seeds torch, the exploration noise and the scenario's layouts."""
    init_seed: int | None = None
    """Seeds the networks' initial weights (default: seed). Federated agents share one, as federated
    learning's clients start from one global model: weights of networks that started apart cannot be
    averaged meaningfully."""
    device: str = "cpu"
    """torch device: cpu or cuda."""
    threads: int = 1
    """torch threads (one agent per core)."""
    eval_episodes: int = 0
    """Greedy evaluation episodes after training (0: none)."""
    task: TaskConfig = field(default_factory=TaskConfig)
    td3: TD3Config = field(default_factory=TD3Config)

    def __post_init__(self) -> None:
        check_bounds(self, {"episodes": (0, None), "eval_episodes": (0, None), "threads": (1, None),
                            "total_decisions": (1, None)})  # fmt: skip


@dataclass(frozen=True)
class AgentProcess:
    """Where an agent's process runs, what it writes and whom it talks to."""

    robot: str = "r0"
    """Robot name in the simulator (its channels)."""
    env: str = "env1"
    """Scenario: env1..env6 or a scenario file."""
    run_dir: Path | None = None
    """episodes.csv, checkpoint.pt and policy.pt go here (default: nowhere)."""
    resume: bool = False
    """Go on from the run directory's checkpoint."""
    lcm_url: str | None = None
    """LCM provider URL (default: LCM's)."""
    prefix: str = DEFAULT_PREFIX
    """Channel prefix of the run."""
    federated: bool = False
    """Exchange models with fgrl-aggregator every round."""
    episodes_per_round: int = 10
    """E: episodes between exchanges."""
    global_model_wait: float = 600.0
    """Seconds to wait for a round's global model after sending the local one (fgrl-launch gives it
    more than the aggregator's --round-timeout, the round's deadline: fgrl.federated.global_model_wait_s)."""
    global_model: Path | None = None
    """The aggregator's global.safetensors: catch up from it after a restart or a missed round (default:
    none; over LCM only)."""
    simulator_wait: float = 120.0
    """Seconds to wait for a silent simulator to come back."""
    quiet: bool = False
    """No line per episode."""

    def __post_init__(self) -> None:
        check_bounds(
            self, {"episodes_per_round": (1, None), "global_model_wait": (0.0, None), "simulator_wait": (0.0, None)}
        )


def agent_of_run(record: dict, k: int, run_dir: Path, *, quiet: bool = False) -> tuple[AgentProcess, AgentConfig]:
    """Agent k of the run a record describes (fgrl.runconfig.read_run: config.json and its history),
    every setting from the record: `fgrl-agent --config RUN/config.json --agent-id K`, what fgrl-launch
    starts. A record from before a setting was recorded ran with its default."""
    if not 0 <= k < int(record["agents"]):
        raise runconfig.RunConfigError(f"--agent-id {k}: the run has agents 0..{int(record['agents']) - 1}")
    td3, task = runconfig.learning(record)
    federated, seed, name = record["algo"] != "td3", int(record["seed"]), runconfig.agent_name(k)
    process = AgentProcess(
        robot=name, env=record["envs"][k], run_dir=run_dir / name, resume=True, quiet=quiet,
        lcm_url=record.get("lcm_url"), prefix=record.get("prefix", DEFAULT_PREFIX), federated=federated,
        episodes_per_round=int(record["episodes_per_round"]),
        global_model_wait=global_model_wait_s(float(record.get("round_timeout", ROUND_TIMEOUT_S))),
        global_model=run_dir / "aggregator" / GLOBAL_FILE if federated else None,
    )  # fmt: skip
    config = AgentConfig(
        episodes=int(record["episodes"]), total_decisions=record.get("total_decisions"),
        seed=runconfig.agent_seed(record, k),
        init_seed=seed if federated else None,  # one initial model for all, as in federated learning
        device=record.get("device", AgentConfig.device),
        eval_episodes=int(record.get("eval_episodes", AgentConfig.eval_episodes)), task=task, td3=td3,
    )  # fmt: skip
    return process, config
