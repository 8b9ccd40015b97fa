"""The ClientApp of a site in a run over Flower's deployment engine: the site's agents, each round.

A SuperNode is a site. Its node configuration names the run directory (`run-dir`, whose
config.json is the run), the agents it runs (`agents`, e.g. "0,1") and the LCM bus of the
site's own simulator (`lcm-url`, `prefix`). For every train message each of its agents, in
process, resumes from its checkpoint, mixes in the global model as the round's RoundConfig says,
trains the round's episodes against the site's simulator (logged, checkpointed after every
episode, as under LCM) and answers with its model and metrics. Nothing of an agent lives in the
ClientApp between rounds but its run directory, so a ClientApp or SuperNode that restarts loses
at most the episode in flight.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from flwr.app import ArrayRecord, Context, Message, MetricRecord, RecordDict
from flwr.clientapp import ClientApp

from fgrl.agent.config import agent_of_run
from fgrl.agent.learner import Learner
from fgrl.agent.training import (
    EpisodeLog,
    finish_training,
    play_episodes,
    round_metrics,
    round_scalars,
    training_summary,
)
from fgrl.federated.client import GlobalUpdate
from fgrl.federated.flower import CONFIG, GLOBAL, arrays_key, metric_record, metrics_key, round_config
from fgrl.logs.tensorboard import Scalars
from fgrl.runconfig import read_run
from fgrl.task.env import NavEnv
from fgrl.task.outcomes import ABORTED

app = ClientApp()


def _site(context: Context) -> tuple[Path, dict, list[int], str, str]:
    """This SuperNode's run directory, the run's record, its agents, and its simulator's bus and prefix."""
    node = context.node_config
    run_dir = Path(str(node["run-dir"]))
    agents = [int(x) for x in str(node["agents"]).split(",") if x.strip()]
    return run_dir, read_run(run_dir), agents, str(node["lcm-url"]), str(node["prefix"])


def _learner(record: dict, run_dir: Path, k: int, *, lcm_url: str, prefix: str):
    """Agent k of the run on the site's simulator, resumed from its checkpoint: (its process, the learner)."""
    process, agent_config = agent_of_run(record, k, run_dir, quiet=True)
    process = dataclasses.replace(process, lcm_url=lcm_url, prefix=prefix)
    env = NavEnv(process.env, robot=process.robot, lcm_url=lcm_url, prefix=prefix, layout_seed=agent_config.seed,
                 task=agent_config.task, reward_scale=agent_config.td3.reward_scale)  # fmt: skip
    learner = Learner(env, agent_config, process.run_dir)
    try:
        learner.load()
    except BaseException:
        env.close()
        raise
    return process, learner


@app.train()
def train(msg: Message, context: Context) -> Message:
    run_dir, record, agents, lcm_url, prefix = _site(context)
    config = round_config(msg.content.config_records[CONFIG])
    reply = RecordDict()
    for k in agents:
        name, model, zeta, phi, metrics = train_round(
            record, run_dir, k, config, msg.content.array_records[GLOBAL], lcm_url=lcm_url, prefix=prefix
        )
        reply[arrays_key(name)] = ArrayRecord(model)
        reply[metrics_key(name)] = metric_record(zeta, phi, metrics)
    return Message(reply, reply_to=msg)


@app.evaluate()
def finish(msg: Message, context: Context) -> Message:
    """After the last round: each agent mixes in the final global model, writes its policy and
    summary, and evaluates itself if the run asks (as an LCM agent does after its last exchange)."""
    run_dir, record, agents, lcm_url, prefix = _site(context)
    config = round_config(msg.content.config_records[CONFIG])
    model = msg.content.array_records[GLOBAL].to_torch_state_dict()
    reply = RecordDict()
    for k in agents:
        process, learner = _learner(record, run_dir, k, lcm_url=lcm_url, prefix=prefix)
        try:
            if learner.global_round < config.round - 1:
                learner.apply_global(GlobalUpdate(config.round - 1, config, model))
                learner.save()
            # Its training ran in one ClientApp per round: its wall time is the run's (summary.json above).
            done = training_summary(learner, time.monotonic()) | {"engine": "flower", "train_wall_s": None}
            summary = finish_training(learner, done, learner.config.eval_episodes, True)
        finally:
            learner.env.close()
        evaluation = summary.get("evaluation", {})
        reply[metrics_key(process.robot)] = MetricRecord(
            {k: float(v) for k, v in evaluation.items() if isinstance(v, int | float)}
        )
    return Message(reply, reply_to=msg)


def train_round(record: dict, run_dir: Path, k: int, config, arrays: ArrayRecord, *, lcm_url: str, prefix: str):
    """Agent k's round `config.round`: (its name, model, zeta, phi, RoundMetrics)."""
    process, learner = _learner(record, run_dir, k, lcm_url=lcm_url, prefix=prefix)
    agent_config = learner.config
    scalars = None
    try:
        per_round = int(record["episodes_per_round"])
        if learner.round_started is None:  # a fresh agent (or one from before rounds were configured)
            learner.round_started, learner.round_episodes = learner.rounds_done * per_round, per_round
        log = EpisodeLog(process.run_dir / "episodes.csv", learner.episode)
        if learner.rounds_done < config.round:
            if config.round > 1 and learner.global_round < config.round - 1:
                learner.apply_global(GlobalUpdate(config.round - 1, config, arrays.to_torch_state_dict()))
            learner.round_episodes = config.episodes
            scalars = Scalars(process.run_dir, first_step=learner.episode)
            until = min(learner.round_started + config.episodes, agent_config.episodes)
            play_episodes(learner, log, scalars, until=until, total=agent_config.episodes, quiet=True,
                          simulator_wait_s=process.simulator_wait)  # fmt: skip
        # This round's episodes (a message the site already answered, again: its last ones).
        first = learner.round_started if learner.rounds_done < config.round else learner.episode - config.episodes
        records = [r for r in log.rows_from(max(first, 0)) if r["outcome"] != ABORTED]
        zeta, phi = round_scalars(records, learner.env.task.max_steps)
        metrics = round_metrics(records)
        if learner.rounds_done < config.round:
            learner.rounds_done, learner.round_started = config.round, learner.episode
            learner.save()
        return process.robot, learner.td3.model_tensors(), zeta, phi, metrics
    finally:
        if scalars is not None:
            scalars.close()
        learner.env.close()
