"""fgrl-agent: one TD3 agent learning to navigate one robot of a running simulator.

Logs every episode (return, outcome, steps, wall time) to episodes.csv in its run directory
and checkpoints after every episode, atomically: a killed agent loses at most the episode in
flight, and --resume goes on from there. Its flags are AgentProcess's, AgentConfig's, TD3Config's
and the task's that a learner may set (LEARNER_TASK_FIELDS); --config reads the TD3 and task
settings of a run's config.json, flags beside it override. `--config RUN/config.json --agent-id K`
is agent K of that run, every setting from the run's record (fgrl.run.spec): what fgrl-launch
starts, and how to start one agent of a run by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import torch

from fgrl.agent.config import LEARNER_TASK_FIELDS, AgentConfig, AgentProcess, agent_of_run
from fgrl.agent.learner import Learner, ResumeMismatch
from fgrl.agent.training import KeyRefused, NoGlobalModel, train
from fgrl.cli import DefaultsHelpFormatter, add_fields, flag, from_args, given
from fgrl.federated.client import FederatedClient
from fgrl.files import CheckpointError, FileRefused, load_torch_file
from fgrl.rl.config import TD3Config
from fgrl.runconfig import read_learning, read_run, run_dir_of
from fgrl.sim.client import SimulatorConflict, SimulatorSilent
from fgrl.task.config import TaskConfig
from fgrl.task.env import NavEnv
from fgrl.task.observation import SensorMismatch


@dataclasses.dataclass(frozen=True)
class Fields:
    """The fields of each configuration that fgrl-agent's parser has flags for."""

    process: tuple[str, ...]
    agent: tuple[str, ...]
    td3: tuple[str, ...]
    task: tuple[str, ...]


def build_parser() -> tuple[argparse.ArgumentParser, Fields]:
    p = argparse.ArgumentParser(prog="fgrl-agent", description=__doc__, formatter_class=DefaultsHelpFormatter)
    process = add_fields(p, AgentProcess, given_only=True)
    agent = add_fields(p.add_argument_group("training"), AgentConfig, given_only=True)
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="a run's config.json: its td3 and task settings (default: none, the defaults below)",
    )
    p.add_argument(
        "--agent-id",
        type=int,
        default=None,
        metavar="K",
        help="with --config: be agent K of that run, every setting from its record, only --quiet beside it "
        "(default: none, the flags)",
    )
    learning = "learning (default: --config's, else these)"
    td3 = add_fields(p.add_argument_group(learning), TD3Config, given_only=True)
    task = add_fields(p.add_argument_group(learning), TaskConfig, only=LEARNER_TASK_FIELDS, given_only=True)
    return p, Fields(process, agent, td3, task)


RESUME_MAY_CHANGE = ("episodes", "device", "threads", "eval_episodes")
"""What a resumed agent may be given anew: how long it trains, where, and its evaluation at the end."""


def resume_conflicts(saved: dict, flags: dict[str, dict]) -> list[str]:
    """The flags given that differ from what a checkpoint's training recorded (saved: its
    AgentConfig as a dict; flags: the given flags of the agent's, td3's and task's fields)."""
    differ = []
    for part, values in flags.items():
        recorded = saved if part == "agent" else saved.get(part, {})
        for name, value in values.items():
            if part == "agent" and name in RESUME_MAY_CHANGE or name not in recorded:
                continue
            kept = tuple(recorded[name]) if isinstance(recorded[name], list) else recorded[name]
            if kept != value:
                differ.append(f"{flag(name)} {kept!r} (given {value!r})")
    return differ


def configs(argv: list[str] | None) -> tuple[AgentProcess, AgentConfig, dict[str, dict]]:
    """The process's and the learner's configuration from the command line, and the learning
    flags given (for a resume's check); ValueError (ConfigError) names what is wrong."""
    parser, fields = build_parser()
    args = parser.parse_args(argv)
    if args.agent_id is not None:
        return _of_the_run(args, fields)
    td3, task = read_learning(args.config) if args.config else (TD3Config(), TaskConfig())
    config = from_args(
        AgentConfig, args, fields.agent, base=AgentConfig(task=from_args(TaskConfig, args, fields.task, base=task),
                                                         td3=from_args(TD3Config, args, fields.td3, base=td3)),
    )  # fmt: skip
    if config.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("--device cuda, but torch sees no CUDA device")
    flags = {"agent": given(args, fields.agent), "td3": given(args, fields.td3), "task": given(args, fields.task)}
    return from_args(AgentProcess, args, fields.process), config, flags


def _of_the_run(args, fields: Fields) -> tuple[AgentProcess, AgentConfig, dict[str, dict]]:
    """Agent --agent-id of the run --config records: nothing but --quiet may be given beside."""
    if args.config is None:
        raise ValueError("--agent-id needs --config RUN/config.json")
    beside = [flag(n) for part in (fields.process, fields.agent, fields.td3, fields.task)
              for n in given(args, part) if n != "quiet"]  # fmt: skip
    if beside:
        raise ValueError(f"{', '.join(beside)}: agent {args.agent_id}'s settings are the run's record (--config)")
    run_dir = run_dir_of(args.config)
    quiet = bool(given(args, ("quiet",)).get("quiet", False))
    process, config = agent_of_run(read_run(run_dir), args.agent_id, run_dir, quiet=quiet)
    if config.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError("the run's device is cuda, but torch sees no CUDA device")
    return process, config, {"agent": {}, "td3": {}, "task": {}}


def _resume(learner: Learner, flags: dict[str, dict], *, quiet: bool) -> str | None:
    """Loads the learner's checkpoint; or why not (a flag given that differs from its training)."""
    try:
        saved = load_torch_file(learner.checkpoint_path, "an agent's checkpoint")
    except FileRefused as exc:
        return str(exc)
    if not isinstance(saved, dict) or not isinstance(saved.get("config"), dict):
        return f"{learner.checkpoint_path}: not an agent's checkpoint (no training configuration in it)"
    saved = saved["config"]
    differ = resume_conflicts(saved, flags)
    if differ:
        return f"{learner.checkpoint_path} was trained with {', '.join(differ)}: resume it with its own settings"
    try:
        learner.load()
    except ResumeMismatch as exc:
        return str(exc)
    if not quiet:
        print(f"resumed at episode {learner.episode} ({learner.total_steps} steps)", flush=True)
    return None


def _learner(process: AgentProcess, config: AgentConfig, flags: dict[str, dict]) -> tuple[Learner | None, int]:
    """The learner, resumed from its checkpoint where asked; or None and the exit status."""
    env = NavEnv(process.env, robot=process.robot, lcm_url=process.lcm_url, prefix=process.prefix,
                 layout_seed=config.seed, task=config.task, reward_scale=config.td3.reward_scale)  # fmt: skip
    learner = Learner(env, config, process.run_dir)
    problem = None
    if process.resume and not process.run_dir:
        problem = "--resume needs --run-dir"
    elif process.resume and learner.checkpoint_path.exists():
        problem = _resume(learner, flags, quiet=process.quiet)
    elif process.run_dir and learner.checkpoint_path.exists():
        problem = f"{process.run_dir} holds a checkpoint: pass --resume or another --run-dir"
    if problem:
        print(f"fgrl-agent: error: {problem}", file=sys.stderr)
        env.close()
        return None, 2
    return learner, 0


TRAINING_EXITS = (
    (SensorMismatch, 2),  # the simulator's LiDAR is not this agent's
    (KeyRefused, 6),
    (NoGlobalModel, 5),
    (SimulatorSilent, 3),
    (SimulatorConflict, 3),
    (CheckpointError, 4),
)
"""The exit status of each error a training cannot go on from (fgrl.run.processes says which a restart cures)."""


def main(argv: list[str] | None = None) -> int:
    try:
        process, config, flags = configs(argv)
        learner, code = _learner(process, config, flags)
    except Exception as exc:  # a bad value, an unknown scenario: before anything starts
        print(f"fgrl-agent: error: {exc}", file=sys.stderr)
        return 2
    if learner is None:
        return code
    try:
        federated = None
        if process.federated:
            federated = FederatedClient(
                process.robot, lcm_url=process.lcm_url, prefix=process.prefix, timeout_s=process.global_model_wait
            )
        train(
            learner, episodes=config.episodes, eval_episodes=config.eval_episodes, quiet=process.quiet,
            total_decisions=config.total_decisions,
            federated=federated, episodes_per_round=process.episodes_per_round, global_file=process.global_model,
            simulator_wait_s=process.simulator_wait,
        )  # fmt: skip
    except tuple(kind for kind, _ in TRAINING_EXITS) as exc:
        print(f"fgrl-agent: error: {exc}", file=sys.stderr)
        return next(code for kind, code in TRAINING_EXITS if isinstance(exc, kind))
    except KeyboardInterrupt:
        return 130
    finally:
        learner.env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
