"""A run's processes, each made from the run's record alone (config.json and its history).

fgrl-launch writes the record once and starts every child as `<command> --config RUN/config.json`
plus its identity (`fgrl-agent --agent-id K`; the aggregator has one); the child builds its
whole configuration here, from the record, so no setting travels as a string and none is copied
by hand into an argv. fgrl-sim, a C++ program with flags of its own, gets them generated here
from the same record.
"""

from __future__ import annotations

from pathlib import Path

from fgrl import runconfig
from fgrl.agent.config import AgentConfig, AgentProcess
from fgrl.federated import GLOBAL_FILE, global_model_wait_s
from fgrl.federated.strategy import FGRL, FedAvg
from fgrl.run.config import LaunchConfig
from fgrl.sim.process import sensor_args


def run_dir_of(config: Path) -> Path:
    """The run directory of a run's config.json."""
    return Path(config).resolve().parent


def agent_name(k: int) -> str:
    return f"agent{k}"


def _get(record: dict, name: str):
    """A LaunchConfig field of the record; a record from before the field was recorded ran with its default."""
    return record.get(name, getattr(LaunchConfig(), name))


def agent_of(record: dict, k: int, run_dir: Path, *, quiet: bool = False) -> tuple[AgentProcess, AgentConfig]:
    """Agent k of the run: its process and its learner, from the record."""
    if not 0 <= k < int(record["agents"]):
        raise runconfig.RunConfigError(f"--agent-id {k}: the run has agents 0..{int(record['agents']) - 1}")
    td3, task = runconfig.learning(record)
    federated = record["algo"] != "td3"
    seed = int(record["seed"])
    process = AgentProcess(
        robot=agent_name(k), env=record["envs"][k], run_dir=run_dir / agent_name(k), resume=True, quiet=quiet,
        lcm_url=_get(record, "lcm_url"), prefix=_get(record, "prefix"), federated=federated,
        episodes_per_round=int(record["episodes_per_round"]),
        global_model_wait=global_model_wait_s(float(_get(record, "round_timeout"))),
        global_model=run_dir / "aggregator" / GLOBAL_FILE if federated else None,
    )  # fmt: skip
    config = AgentConfig(
        episodes=int(record["episodes"]), seed=seed + 1000 * k,
        init_seed=seed if federated else None,  # one initial model for all, as in federated learning
        device=_get(record, "device"), eval_episodes=int(_get(record, "eval_episodes")), task=task, td3=td3,
    )  # fmt: skip
    return process, config


def roster(record: dict) -> list[str]:
    return [agent_name(k) for k in range(int(record["agents"]))]


def strategy_of(record: dict):
    """The run's aggregation strategy, its options from the record (the paper's defaults otherwise)."""
    if record["algo"] == "fgrl":
        return FGRL(lam=float(_get(record, "lam")), psi=float(_get(record, "psi")), omega=float(_get(record, "omega")))
    if record["algo"] == "fedavg":
        return FedAvg()
    raise runconfig.RunConfigError(f"--algo {record['algo']} has no aggregator")


def sim_flags(record: dict, *, robots: list[str] | None = None, no_auth: bool = False) -> list[str]:
    """fgrl-sim's flags for the run: the agents' LiDAR, the robots this host serves (None: all)."""
    _, task = runconfig.learning(record)
    return [
        *sensor_args(task),
        *(["--robots", ",".join(robots)] if robots else []),
        *(["--no-auth"] if no_auth else []),
    ]
