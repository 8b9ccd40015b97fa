"""A learner's training: its episodes, logged to episodes.csv row by row; every E of them the
federated round's exchange; at the end the policy file, the evaluation and summary.json."""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

from fgrl.agent.learner import EPISODE_FIELDS, Learner
from fgrl.federated.arithmetic import average_success_steps
from fgrl.federated.client import global_update
from fgrl.federated.exchange import read_metadata
from fgrl.federated.records import RoundMetrics
from fgrl.files import atomic_write_text
from fgrl.logs.tensorboard import Scalars
from fgrl.task.config import EVAL_LAYOUT_SEED
from fgrl.task.outcomes import ABORTED, success_rate
from fgrl.transport.auth import REFUSALS


class KeyRefused(RuntimeError):
    """What this process hears is refused for its key (another key, or none): a restart cannot cure it."""


class NoGlobalModel(RuntimeError):
    """A federated training ended without any global model reaching the agent."""


class EpisodeLog:
    """episodes.csv, appended row by row; on resume, rows past the checkpoint are dropped."""

    def __init__(self, path: Path, keep_below: int) -> None:
        self.path = path
        rows = []
        if path.exists():
            with path.open() as f:
                rows = [r for r in csv.DictReader(f) if int(r["episode"]) < keep_below]
        with path.open("w", newline="") as f:
            w = csv.DictWriter(f, EPISODE_FIELDS)
            w.writeheader()
            w.writerows(rows)

    def rows_from(self, episode: int) -> list[dict]:
        with self.path.open() as f:
            return [r for r in csv.DictReader(f) if int(r["episode"]) >= episode]

    def append(self, record: dict) -> None:
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, EPISODE_FIELDS).writerow({k: record[k] for k in EPISODE_FIELDS})
            f.flush()


def catch_up(learner: Learner, global_file: Path | None, *, episodes: int) -> bool:
    """Mixes in the aggregator's latest global model from its file when it is newer than the
    last one this agent applied (after a restart, or a round it missed), and takes the round
    configuration that came with it; True if it did. episodes: the run's E (for an older file)."""

    if global_file is None or not global_file.exists():
        return False
    try:
        payload = global_file.read_bytes()
        if int(read_metadata(payload).get("round", "0")) <= learner.global_round:
            return False
        update = global_update(payload, episodes=episodes)
    except Exception as exc:  # a damaged file: the LCM exchange goes on without it
        print(f"fgrl-agent: ignoring {global_file}: {exc}", file=sys.stderr)
        return False
    learner.apply_global(update)
    learner.round_episodes = update.next.episodes
    print(f"fgrl-agent: caught up with the global model of round {update.round} ({update.apply})", file=sys.stderr)
    return True


def round_scalars(records: list[dict], step_limit: int) -> tuple[float, float]:
    """zeta and phi of one round's episodes."""

    outcomes = [r["outcome"] for r in records]
    return success_rate(outcomes), average_success_steps(
        outcomes, [int(r["steps"]) for r in records], step_limit=step_limit
    )


def round_metrics(records: list[dict]) -> RoundMetrics:
    """What else the round's episodes (episodes.csv rows, as logged or as read back) measured."""

    def mean(name: str) -> float | None:
        values = [float(r[name]) for r in records if r.get(name, "") != ""]
        return round(sum(values) / len(values), 6) if values else None

    return RoundMetrics(
        episodes=len(records), successes=sum(r["outcome"] == "success" for r in records),
        mean_return=mean("return") or 0.0, critic_loss=mean("critic_loss"), actor_loss=mean("actor_loss"), q=mean("q"),
    )  # fmt: skip


class RoundExchange:
    """The federated side of a training: the episodes of the round in flight, and the exchange
    once they are as many as the round's configuration says (or after a restart that interrupted
    one). The agent decides nothing about rounds: round 1 trains the run's E episodes
    (`per_round`), every later one what came with the global model before it."""

    def __init__(self, learner: Learner, federated, log, *, per_round: int, global_file, quiet: bool) -> None:
        self.learner, self.federated, self.per_round = learner, federated, per_round
        self.global_file, self.quiet = global_file, quiet
        if learner.round_started is None:  # a checkpoint from before rounds were configured: E each
            learner.round_started, learner.round_episodes = learner.rounds_done * per_round, per_round
        # The episodes since the last completed exchange: the round in flight, or one whose
        # exchange a restart interrupted.
        self.records = [r for r in log.rows_from(learner.round_started) if r["outcome"] != ABORTED] if log else []
        if catch_up(learner, global_file, episodes=per_round):
            learner.save()

    def say(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)

    def if_due(self) -> None:
        learner = self.learner
        if learner.episode - learner.round_started < learner.round_episodes:
            return
        m, records = learner.rounds_done + 1, self.records[-learner.round_episodes :]
        zeta, phi = round_scalars(records, learner.env.task.max_steps)
        update = self.federated.exchange_round(
            m, zeta, phi, learner.td3.model_tensors(), metrics=round_metrics(records), episodes=self.per_round
        )
        if update is None:
            if not catch_up(learner, self.global_file, episodes=self.per_round):
                self.say(f"round {m}: no global model before the deadline; keeping the local model")
        else:
            learner.apply_global(update)
            learner.round_episodes = update.next.episodes  # the next round's, as the strategy configured it
            how = f"soft, lambda {update.lam:g}" if update.apply == "soft" else update.apply
            self.say(f"round {m}: zeta {zeta:.2f} phi {phi:.0f}; global model applied ({how})")
        learner.rounds_done, learner.round_started = m, learner.episode
        learner.save()
        self.records.clear()


def _episode_line(record: dict, episodes: int, recent: list[str]) -> str:
    rate = sum(o == "success" for o in recent) / len(recent)
    return (
        f"episode {record['episode'] + 1}/{episodes}: {record['outcome']:9s} steps {record['steps']:4d} "
        f"return {record['return']:9.1f}  success(last {len(recent)}) {rate:.0%}  [{record['wall_s']:.1f} s]"
    )


def finish_training(learner: Learner, summary: dict, eval_episodes: int, quiet: bool) -> dict:
    """The trained policy, the evaluation if asked, summary.json."""
    run_dir = learner.run_dir
    if run_dir:
        learner.save_policy(
            run_dir / "policy.pt",
            keep_earlier="episodes",
            scenario=learner.env.scenario.name,
            seed=learner.config.seed,
            episodes=learner.episode,
            training_layouts={
                "stream": "train",
                "seeds": [learner.config.seed],
                "scenarios": [learner.env.scenario.name],
            },  # fmt: skip
        )
    if eval_episodes:  # on the eval stream: layouts no training draws
        summary["evaluation"] = learner.evaluate(eval_episodes, layout_seed=EVAL_LAYOUT_SEED + learner.config.seed)
        if not quiet:
            print(f"evaluation: {json.dumps(summary['evaluation'])}", flush=True)
    if run_dir:
        atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def train(
    learner: Learner,
    *,
    episodes: int,
    eval_episodes: int,
    quiet: bool = False,
    federated=None,
    episodes_per_round: int = 10,
    global_file: Path | None = None,
    simulator_wait_s: float = 120.0,
    total_decisions: int | None = None,
) -> dict:
    """Trains to `episodes` episodes (or, with total_decisions, until that many decisions are made,
    ending the episode it is in); with a FederatedClient, exchanges models every E episodes.
    global_file: the aggregator's latest global model, to catch up after a restart or a missed
    round; simulator_wait_s: how long to wait for a simulator that fell silent to come back."""
    log = EpisodeLog(learner.run_dir / "episodes.csv", learner.episode) if learner.run_dir else None
    scalars = Scalars(learner.run_dir, first_step=learner.episode) if learner.run_dir else None
    try:
        return _train(learner, log, scalars, episodes=episodes, eval_episodes=eval_episodes, quiet=quiet,
                      federated=federated, episodes_per_round=episodes_per_round, global_file=global_file,
                      simulator_wait_s=simulator_wait_s, total_decisions=total_decisions)  # fmt: skip
    finally:
        if scalars:
            scalars.close()


def _train(learner: Learner, log, scalars, *, episodes: int, eval_episodes: int, quiet: bool, federated,
           episodes_per_round: int, global_file: Path | None, simulator_wait_s: float,
           total_decisions: int | None) -> dict:  # fmt: skip
    rounds = None
    if federated is not None:
        rounds = RoundExchange(
            learner, federated, log, per_round=episodes_per_round, global_file=global_file, quiet=quiet
        )
        rounds.if_due()  # a restart between an episode and its round's exchange
    started = time.monotonic()

    def exchange_if_due(record: dict) -> None:
        rounds.records.append(record)
        with learner.time.part("exchange"):
            rounds.if_due()

    play_episodes(learner, log, scalars, until=episodes, total=episodes, quiet=quiet, simulator_wait_s=simulator_wait_s,
                  after_each=exchange_if_due if rounds is not None else None,
                  total_decisions=total_decisions)  # fmt: skip
    if rounds is not None and learner.rounds_done and not learner.global_round:
        finish_training(learner, training_summary(learner, started), eval_episodes, quiet)  # what it trained is kept
        raise NoGlobalModel(
            f"{learner.rounds_done} round(s) ended without a global model reaching this agent (is the aggregator "
            f"running, on this LCM URL and prefix?)" + (f"; {REFUSALS.describe()}" if REFUSALS.counts else "")
        )
    return finish_training(learner, training_summary(learner, started), eval_episodes, quiet)


def play_episodes(learner: Learner, log, scalars, *, until: int, total: int, quiet: bool, simulator_wait_s: float,
                  after_each=None, total_decisions: int | None = None) -> list[dict]:  # fmt: skip
    """Training episodes until the learner has `until` (of `total`), or has made total_decisions
    decisions: each logged, checkpointed and shown; an episode the simulator's silence aborted is
    logged and played again once it is back. after_each(record) follows every episode that counts.
    Returns their records."""
    played, recent = [], []
    while learner.episode < until and (total_decisions is None or learner.total_decisions < total_decisions):
        record = learner.run_episode()
        if log:
            log.append(record)
        if record["outcome"] == ABORTED:
            if REFUSALS.counts:  # silence that a key explains: no restart or wait cures it
                raise KeyRefused(f"the simulator's answers did not reach this agent; {REFUSALS.describe()}")
            print(
                f"fgrl-agent: episode {record['episode'] + 1} aborted after {record['steps']} steps: the simulator "
                f"fell silent; waiting up to {simulator_wait_s:.0f} s for it",
                file=sys.stderr,
                flush=True,
            )
            learner.env.client.wait_for_simulator(simulator_wait_s)
            continue
        with learner.time.part("checkpoints"):
            learner.save()
        if scalars:
            scalars.episode(record)
        played.append(record)
        recent = (recent + [record["outcome"]])[-20:]
        if not quiet:
            print(_episode_line(record, total, recent), flush=True)
        if after_each is not None:
            after_each(record)
    return played


def training_summary(learner: Learner, started: float) -> dict:
    return {
        "episodes": learner.episode,
        "total_steps": learner.total_steps,
        "total_decisions": learner.total_decisions,
        "updates": learner.td3.updates,
        "train_wall_s": round(time.monotonic() - started, 1),
        # This run's (a resumed one's since its start): "other" is the simulator's round trips,
        # the environment's Python and the loop around the parts.
        "time_this_run": learner.time.summary(),
        "refused": REFUSALS.summary(),  # what this process's bus refused (fgrl.transport.auth)
    }
