"""fgrl-agent: one TD3 agent learning to navigate one robot of a running simulator.

Logs every episode (return, outcome, steps, wall time) to episodes.csv in its
run directory and checkpoints after every episode, atomically: a killed agent
loses at most the episode in flight, and --resume goes on from there.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from fgrl.agent.config import AgentConfig
from fgrl.cli import DefaultsHelpFormatter
from fgrl.evaluation import EVAL_LAYOUT_SEED
from fgrl.federated.arithmetic import average_success_steps, soft_update, success_rate
from fgrl.federated.client import FederatedClient, global_update, read_metadata
from fgrl.files import CheckpointError, atomic_torch_save, atomic_write_text
from fgrl.rl.augment import mirror_some
from fgrl.rl.config import TD3Config
from fgrl.rl.policy import save_policy, task_from_dict
from fgrl.rl.replay import ReplayBuffer
from fgrl.rl.td3 import TD3
from fgrl.sim.client import SimulatorSilent
from fgrl.task.config import MAX_RAYS_PER_BEAM, TaskConfig
from fgrl.task.env import NavEnv, held_steps
from fgrl.task.outcomes import ABORTED
from fgrl.transport import channels

EPISODE_FIELDS = ["episode", "layout", "outcome", "steps", "return", "wall_s", "total_steps", "updates"]


class ResumeMismatch(ValueError):
    """A checkpoint that was trained on another task than the one asked to resume it."""


class Learner:
    """A TD3 agent and its replay buffer, episode by episode, with checkpoints."""

    def __init__(self, env: NavEnv, config: AgentConfig, run_dir: Path | None) -> None:
        # The checkpoint records the task the env really runs (its TaskConfig, not the default).
        self.env, self.config, self.run_dir = env, dataclasses.replace(config, task=env.task), run_dir
        torch.set_num_threads(config.threads)
        # numpy's BLAS too (the replay's augmentation draws): OpenBLAS would otherwise hand work to
        # a worker thread per core, beside the other agents' processes.
        threadpool_limits(config.threads, user_api="blas")
        obs_dim = env.observation_space.shape[0]
        self.td3 = TD3(obs_dim, 2, config.td3, device=config.device, seed=config.seed, init_seed=config.init_seed)
        self.buffer = ReplayBuffer(
            config.td3.buffer_size,
            obs_dim,
            2,
            directory=run_dir / "replay" if run_dir else None,
            seed=config.seed + 1,
        )
        self.rng = np.random.default_rng(config.seed + 2)
        self._last_noise = np.zeros(2)
        self.episode = 0  # episodes completed
        self.total_steps = 0
        self.rounds_done = 0  # federated rounds whose exchange finished
        self.global_round = 0  # the round of the last global model mixed in
        if run_dir:
            run_dir.mkdir(parents=True, exist_ok=True)

    # -- checkpoints ---------------------------------------------------------------------
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoint.pt"

    def save(self) -> None:
        if not self.run_dir:
            return
        self.buffer.flush()  # the transitions first: the checkpoint vouches for them
        atomic_torch_save(
            {
                "td3": self.td3.state_dict(),
                "buffer": self.buffer.state_dict(),
                "rng": self.rng.bit_generator.state,
                "episode": self.episode,
                "total_steps": self.total_steps,
                "rounds_done": self.rounds_done,
                "global_round": self.global_round,
                "config": dataclasses.asdict(self.config),
            },
            self.checkpoint_path,
        )

    def load(self) -> bool:
        if not (self.run_dir and self.checkpoint_path.exists()):
            return False
        state = torch.load(self.checkpoint_path, map_location=self.td3.device, weights_only=False)
        saved_task = task_from_dict(state["config"]["task"])
        for name, what in (("rays_per_beam", "the sensor"), ("history", "the input"), ("history_stride", "the input")):
            saved, asked = getattr(saved_task, name), getattr(self.env.task, name)
            if saved != asked:
                flag = "--" + name.replace("_", "-")
                raise ResumeMismatch(
                    f"{self.checkpoint_path} was trained with {flag} {saved}, not {asked}: "
                    f"resume it with {what} it learned"
                )
        saved_td3 = td3_from_dict(state["config"].get("td3", {}), self.config.td3)
        if saved_td3 != self.config.td3:
            # A resumed training ends as an uninterrupted one would: with its own settings (a
            # default that changed since, say), not this command's.
            changed = ", ".join(
                f"{f.name} {getattr(saved_td3, f.name)!r}"
                for f in dataclasses.fields(TD3Config)
                if getattr(saved_td3, f.name) != getattr(self.config.td3, f.name)
            )
            print(f"fgrl-agent: resuming with the checkpoint's TD3 settings: {changed}", file=sys.stderr)
            self.config = dataclasses.replace(self.config, td3=saved_td3)
            self.td3.config = saved_td3
        self.td3.load_state_dict(state["td3"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.episode, self.total_steps = int(state["episode"]), int(state["total_steps"])
        self.rounds_done = int(state.get("rounds_done", 0))
        self.global_round = int(state.get("global_round", self.rounds_done))
        return True

    def apply_global(self, update) -> None:
        """Mixes the global model into actor, critics and their targets (eq. 13), or replaces them."""
        self.global_round = max(self.global_round, update.round)
        if update.apply == "keep" or update.model is None:
            return

        for name in ("actor", "critic", "actor_target", "critic_target"):
            module = getattr(self.td3, name)
            local = module.state_dict()
            theirs = {k: update.model[f"{name}.{k}"].to(v.dtype) for k, v in local.items()}
            new = theirs if update.apply == "replace" else soft_update(local, theirs, lam=update.lam)
            module.load_state_dict(new)

    # -- acting and learning ---------------------------------------------------------------
    def _noise(self, std: float) -> np.ndarray:
        """The next sample of a stationary AR(1) Gaussian process of the given std."""
        # noise_correlation is per scan; one sample lasts a decision of decision_steps scans
        rho = self.config.td3.noise_correlation**self.env.task.decision_steps
        fresh = self.rng.normal(0.0, std, size=2)
        self._last_noise = rho * self._last_noise + np.sqrt(1.0 - rho * rho) * fresh
        return self._last_noise

    def action(self, obs: np.ndarray, explore: bool) -> np.ndarray:
        c = self.config.td3
        if explore and self.total_steps < c.warmup_steps:
            if c.noise_correlation > 0.0:  # a random walk of actions around the middle
                return np.clip(self._noise(0.6), -1.0, 1.0).astype(np.float32)
            return self.rng.uniform(-1.0, 1.0, size=2).astype(np.float32)
        a = self.td3.act(obs)
        if explore:
            a = a + self._noise(c.exploration_noise)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def _store(self, pending: list, next_obs: np.ndarray, *, terminal: bool, flush: bool) -> None:
        """Turns the oldest pending decisions into n-step transitions: when n are pending, or all at
        episode end. Each pending entry is (obs, action, its discounted scaled reward, gamma^its scans)."""
        n = self.config.td3.n_step
        while pending and (flush or len(pending) >= n):
            ret, discount = 0.0, 1.0
            for _, _, r, g in pending:
                ret += discount * r
                discount *= g
            if terminal:
                discount = 0.0
            obs, action, _, _ = pending.pop(0)
            self.buffer.add(obs, action, ret, next_obs, discount)
            if not flush:
                break

    def sample(self, batch: int, device) -> tuple:
        """A replay batch; some transitions mirrored, some observed velocities redrawn (see the config)."""
        obs, action, reward, next_obs, discount = self.buffer.sample(batch, device)
        beams = self.env.task.beams
        if self.config.td3.mirror_augmentation > 0.0:
            rows = torch.from_numpy(self.rng.random(batch) < self.config.td3.mirror_augmentation).to(obs.device)
            obs, action, next_obs = mirror_some(obs, action, next_obs, rows, beams)
        p = self.config.td3.velocity_augmentation
        if p > 0.0:
            n = int(round(p * batch))
            frames = self.env.task.history  # each frame's velocity: a past one predicts the action too
            draw = self.rng.uniform(0.0, 1.0, size=(n, frames))
            rows = torch.from_numpy(self.rng.choice(batch, size=n, replace=False))
            # In place, through a view of one row per frame: obs is this batch's own contiguous tensor
            # (a fresh gather from the buffer, or mirror_some's).
            per_frame = obs.view(batch, frames, self.env.task.frame_size)
            per_frame[rows, :, beams + 2 : beams + 3] = torch.from_numpy(
                draw.astype(np.float32).reshape(n, frames, 1)
            ).to(obs.device)
        return obs, action, reward, next_obs, discount

    def run_episode(self) -> dict:
        """One training episode on layout self.episode of the scenario's stream; returns its record.
        If the simulator falls silent the record's outcome is ABORTED and self.episode stays."""
        c = self.config.td3
        t0 = time.monotonic()
        layout = self.episode
        try:
            return self._episode(c, t0, layout)
        except SimulatorSilent:
            pass
        return {
            "episode": self.episode, "layout": layout, "outcome": ABORTED, "steps": self.env._steps,
            "return": "", "wall_s": round(time.monotonic() - t0, 3),
            "total_steps": self.total_steps, "updates": self.td3.updates,
        }  # fmt: skip

    def _episode(self, c, t0: float, layout: int) -> dict:
        obs, info = self.env.reset(options={"layout": layout})
        ret, outcome = 0.0, None
        device = self.td3.device
        pending: list = []  # the decisions not yet in the buffer (see _store)
        hold = self.env.task.decision_steps
        per_scan_gamma = 1.0 if c.discount_per_decision else c.gamma
        while outcome is None:
            a = self.action(obs, explore=True)
            reward, g = 0.0, 1.0  # this decision's discounted reward and gamma^scans
            # One command holds for the whole decision, and the previous decision's updates run
            # while the simulator computes its steps (fgrl-bench train: env_step_overhead).
            self.env.step_async(a, hold_steps=hold)
            if self.total_steps >= c.warmup_steps and self.buffer.size >= c.batch_size:
                for _ in range(c.updates_per_step):
                    self.td3.update(*self.sample(c.batch_size, device))
            for result in held_steps(self.env):
                _, r, _, _, step_info = result
                reward += g * r * c.reward_scale
                ret += r
                # by the simulator's count: 2 where an observation inside the hold was lost
                g *= per_scan_gamma ** step_info["stepped"]
                self.total_steps += step_info["stepped"]
            next_obs, _, terminated, truncated, _ = result  # the decision's last step
            if c.discount_per_decision:
                g = c.gamma
            pending.append((obs, a, reward, g))
            self._store(pending, next_obs, terminal=terminated, flush=terminated or truncated)
            obs = next_obs
            if terminated or truncated:
                outcome = step_info["outcome"]
        record = {
            "episode": self.episode, "layout": info["layout"], "outcome": outcome, "steps": step_info["steps"],
            "return": round(ret, 3), "wall_s": round(time.monotonic() - t0, 3),
            "total_steps": self.total_steps, "updates": self.td3.updates,
        }  # fmt: skip
        self.episode += 1
        return record

    def evaluate(self, episodes: int, *, layout_seed: int) -> dict:
        """Greedy episodes on layouts of another seed; success, collision and timeout rates."""
        env = self.env
        saved = (env.layouts, env.episode)
        env.layouts = type(env.layouts)(env.scenario, seed=layout_seed)
        counts = {"success": 0, "collision": 0, "timeout": 0}
        steps = []
        try:
            for i in range(episodes):
                obs, _ = env.reset(options={"layout": i})
                done = False
                while not done:
                    a = self.action(obs, explore=False)
                    env.step_async(a, hold_steps=env.task.decision_steps)
                    *_, (obs, _, terminated, truncated, info) = held_steps(env)  # the decision's last step
                    done = terminated or truncated
                counts[info["outcome"]] += 1
                if info["outcome"] == "success":
                    steps.append(info["steps"])
        finally:
            env.layouts, env.episode = saved
        n = max(episodes, 1)
        return {
            "episodes": episodes, "success_rate": counts["success"] / n, "collision_rate": counts["collision"] / n,
            "timeout_rate": counts["timeout"] / n, "avg_success_steps": float(np.mean(steps)) if steps else None,
        }  # fmt: skip

    def save_policy(self, path: Path, **meta) -> None:
        save_policy(path, self.td3.actor, self.env.task, self.config.td3.hidden, **meta)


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


def td3_from_dict(saved: dict, base: TD3Config) -> TD3Config:
    """The TD3Config a checkpoint recorded over `base`: unknown keys dropped, fields newer than
    the checkpoint as in base, lists back to tuples."""
    known = {f.name for f in dataclasses.fields(TD3Config)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items() if k in known}
    return dataclasses.replace(base, **values)


def catch_up(learner: Learner, global_file: Path | None) -> bool:
    """Mixes in the aggregator's latest global model from its file when it is newer than the
    last one this agent applied (after a restart, or a round it missed); True if it did."""

    if global_file is None or not global_file.exists():
        return False
    try:
        payload = global_file.read_bytes()
        if int(read_metadata(payload).get("round", "0")) <= learner.global_round:
            return False
        update = global_update(payload)
    except Exception as exc:  # a damaged file: the LCM exchange goes on without it
        print(f"fgrl-agent: ignoring {global_file}: {exc}", file=sys.stderr)
        return False
    learner.apply_global(update)
    print(f"fgrl-agent: caught up with the global model of round {update.round} ({update.apply})", file=sys.stderr)
    return True


def round_scalars(records: list[dict], step_limit: int) -> tuple[float, float]:
    """zeta and phi of one round's episodes."""

    outcomes = [r["outcome"] for r in records]
    return success_rate(outcomes), average_success_steps(
        outcomes, [int(r["steps"]) for r in records], step_limit=step_limit
    )


class RoundExchange:
    """The federated side of a training: the episodes of the round in flight, and the exchange
    once a round's E episodes are done (or after a restart that interrupted one)."""

    def __init__(self, learner: Learner, federated, log, *, per_round: int, global_file, quiet: bool) -> None:
        self.learner, self.federated, self.per_round = learner, federated, per_round
        self.global_file, self.quiet = global_file, quiet
        # The episodes since the last completed exchange: the round in flight, or one whose
        # exchange a restart interrupted.
        self.records = (
            [r for r in log.rows_from(learner.rounds_done * per_round) if r["outcome"] != ABORTED] if log else []
        )
        if catch_up(learner, global_file):
            learner.save()

    def say(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)

    def if_due(self) -> None:
        learner = self.learner
        due = learner.episode // self.per_round
        if due <= learner.rounds_done:
            return
        zeta, phi = round_scalars(self.records[-self.per_round :], learner.env.task.max_steps)
        update = self.federated.exchange_round(due, zeta, phi, learner.td3.model_tensors())
        if update is None:
            if not catch_up(learner, self.global_file):
                self.say(f"round {due}: no global model before the deadline; keeping the local model")
        else:
            learner.apply_global(update)
            how = f"soft, lambda {update.lam:g}" if update.apply == "soft" else update.apply
            self.say(f"round {due}: zeta {zeta:.2f} phi {phi:.0f}; global model applied ({how})")
        learner.rounds_done = due
        learner.save()
        self.records.clear()


def _episode_line(record: dict, episodes: int, recent: list[str]) -> str:
    rate = sum(o == "success" for o in recent) / len(recent)
    return (
        f"episode {record['episode'] + 1}/{episodes}: {record['outcome']:9s} steps {record['steps']:4d} "
        f"return {record['return']:9.1f}  success(last {len(recent)}) {rate:.0%}  [{record['wall_s']:.1f} s]"
    )


def _finish(learner: Learner, summary: dict, eval_episodes: int, quiet: bool) -> dict:
    """The trained policy, the evaluation if asked, summary.json."""
    run_dir = learner.run_dir
    if run_dir:
        learner.save_policy(
            run_dir / "policy.pt",
            keep_earlier="episodes",
            scenario=learner.env.scenario.name,
            seed=learner.config.seed,
            episodes=learner.episode,
        )
    if eval_episodes:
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
) -> dict:
    """Trains to `episodes` episodes; with a FederatedClient, exchanges models every E episodes.
    global_file: the aggregator's latest global model, to catch up after a restart or a missed
    round; simulator_wait_s: how long to wait for a simulator that fell silent to come back."""
    log = EpisodeLog(learner.run_dir / "episodes.csv", learner.episode) if learner.run_dir else None
    rounds = None
    if federated is not None:
        rounds = RoundExchange(
            learner, federated, log, per_round=episodes_per_round, global_file=global_file, quiet=quiet
        )
        rounds.if_due()  # a restart between an episode and its round's exchange
    recent: list[str] = []
    started = time.monotonic()
    while learner.episode < episodes:
        record = learner.run_episode()
        if log:
            log.append(record)
        if record["outcome"] == ABORTED:
            print(
                f"fgrl-agent: episode {record['episode'] + 1} aborted after {record['steps']} steps: the simulator "
                f"fell silent; waiting up to {simulator_wait_s:.0f} s for it",
                file=sys.stderr,
                flush=True,
            )
            learner.env.client.wait_for_simulator(simulator_wait_s)
            continue
        learner.save()
        recent = (recent + [record["outcome"]])[-20:]
        if not quiet:
            print(_episode_line(record, episodes, recent), flush=True)
        if rounds is not None:
            rounds.records.append(record)
            rounds.if_due()
    summary = {
        "episodes": learner.episode,
        "total_steps": learner.total_steps,
        "updates": learner.td3.updates,
        "train_wall_s": round(time.monotonic() - started, 1),
    }
    return _finish(learner, summary, eval_episodes, quiet)


# TD3Config fields that fgrl-agent sets by a flag of the same name: (field, type, help).
TD3_FLAGS = (
    ("warmup_steps", int, "random actions first"),
    ("exploration_noise", float, "action noise std"),
    ("reward_scale", float, "learner's reward scale"),
    ("noise_correlation", float, "AR(1) noise correlation"),
    ("velocity_augmentation", float, "fraction of replayed observations whose observed v is redrawn (0: none)"),
    ("mirror_augmentation", float, "fraction of replayed transitions mirrored left for right (0: none)"),
    ("n_step", int, "n-step returns (1: plain TD3)"),
    ("updates_per_step", int, "TD3 updates per policy decision"),
    ("discount_per_decision", bool, "apply gamma once per decision instead of once per scan"),
    ("preactivation_penalty", float, "weight of the actor's squared pre-tanh output in its loss (0: off)"),
)


# TaskConfig's decision history, set by fgrl-agent's flags and passed on by fgrl-launch --agent-args.
HISTORY_FLAGS = {
    "--history": "decisions the policy sees: the current one's observation and history - 1 before it (1: the paper's)",
    "--history-stride": "decisions between two observations of the history",
}


def _dest(flag: str) -> str:
    """The field a flag sets: --history-stride -> history_stride."""
    return flag[2:].replace("-", "_")


def build_parser() -> argparse.ArgumentParser:
    d, t = AgentConfig(), TD3Config()
    p = argparse.ArgumentParser(prog="fgrl-agent", description=__doc__, formatter_class=DefaultsHelpFormatter)
    p.add_argument("--robot", default="r0", help="robot name in the simulator (its channels)")
    p.add_argument("--env", default="env1", help="scenario: env1..env6 or a scenario file")
    p.add_argument("--episodes", type=int, default=d.episodes, help="training episodes")
    p.add_argument("--seed", type=int, default=d.seed, help="seeds torch, exploration and layouts")
    p.add_argument("--init-seed", type=int, default=None, help="seeds the initial weights (default: --seed)")
    p.add_argument(
        "--run-dir", type=Path, default=None, help="episodes.csv, checkpoint.pt, policy.pt go here (default: nowhere)"
    )
    p.add_argument("--resume", action="store_true", help="go on from the run directory's checkpoint")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="greedy episodes after training")
    p.add_argument("--device", default=d.device, help="torch device (cpu, cuda)")
    p.add_argument("--threads", type=int, default=d.threads, help="torch threads")
    for name, kind, text in TD3_FLAGS:
        flag = "--" + name.replace("_", "-")
        if kind is bool:
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=getattr(t, name), help=text)
        else:
            p.add_argument(flag, type=kind, default=getattr(t, name), help=text)
    p.add_argument("--lcm-url", default=None, help="LCM provider URL (default: LCM's)")
    p.add_argument("--prefix", default=channels.DEFAULT_PREFIX, help="channel prefix of the run")
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the task's 1000)")
    p.add_argument(
        "--reward-per-decision",
        action=argparse.BooleanOptionalAction,
        default=TaskConfig().reward_per_decision,
        help="evaluate the reward once per decision (at its last scan) instead of every scan",
    )
    p.add_argument(
        "--decision-steps",
        type=int,
        default=TaskConfig().decision_steps,
        help="scans per policy decision (the action holds in between)",
    )
    p.add_argument(
        "--rays-per-beam",
        type=int,
        default=TaskConfig().rays_per_beam,
        help="the simulator's --rays-per-beam (recorded in the policy; fgrl-launch and fgrl-eval pass it on)",
    )
    for flag, text in HISTORY_FLAGS.items():
        p.add_argument(flag, type=int, default=getattr(TaskConfig(), _dest(flag)), help=text)
    p.add_argument("--federated", action="store_true", help="exchange models with fgrl-aggregator every round")
    p.add_argument("--episodes-per-round", type=int, default=10, help="E: episodes between exchanges")
    p.add_argument("--round-timeout", type=float, default=600.0, help="seconds to wait for the global model")
    p.add_argument(
        "--global-model",
        type=Path,
        default=None,
        help="the aggregator's global.safetensors: catch up from it after a restart or a missed round "
        "(default: none; over LCM only)",
    )
    p.add_argument(
        "--simulator-wait", type=float, default=120.0, help="seconds to wait for a silent simulator to come back"
    )
    p.add_argument("--quiet", action="store_true", help="no line per episode")
    return p


def arguments_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with parsed fgrl-agent arguments (values argparse's types let through), or None."""
    at_least_one = {
        "--threads": args.threads, "--decision-steps": args.decision_steps, "--n-step": args.n_step,
        "--updates-per-step": args.updates_per_step, "--history": args.history,
        "--history-stride": args.history_stride,
    }  # fmt: skip
    if args.episodes < 0 or args.eval_episodes < 0 or min(at_least_one.values()) < 1:
        return f"--episodes, --eval-episodes must be >= 0, {', '.join(at_least_one)} >= 1"
    if not 1 <= args.rays_per_beam <= MAX_RAYS_PER_BEAM:
        return f"--rays-per-beam must be in [1, {MAX_RAYS_PER_BEAM}], not {args.rays_per_beam}"
    fractions = {"--mirror-augmentation": args.mirror_augmentation}
    fractions["--velocity-augmentation"] = args.velocity_augmentation
    for flag, value in fractions.items():
        if not 0.0 <= value <= 1.0:
            return f"{flag} is a fraction in [0, 1], not {value}"
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        return "--device cuda, but torch sees no CUDA device"
    return None


def learner_flags(parser: argparse.ArgumentParser) -> set[str]:
    """The flags of fgrl-agent's parser that set how an agent learns (TD3Config: those of
    TD3_FLAGS, --no-... included) and what its policy sees of the past (HISTORY_FLAGS), which
    fgrl-launch --agent-args passes on."""
    learning = {name for name, _, _ in TD3_FLAGS} | {_dest(flag) for flag in HISTORY_FLAGS}
    return {flag for action in parser._actions if action.dest in learning for flag in action.option_strings}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    problem = arguments_problem(args)
    if problem:
        print(f"fgrl-agent: error: {problem}", file=sys.stderr)
        return 2
    config = AgentConfig(
        episodes=args.episodes,
        seed=args.seed,
        init_seed=args.init_seed,
        device=args.device,
        threads=args.threads,
        eval_episodes=args.eval_episodes,
        td3=dataclasses.replace(TD3Config(), **{name: getattr(args, name) for name, _, _ in TD3_FLAGS}),
    )
    try:
        task = dataclasses.replace(
            TaskConfig(),
            decision_steps=args.decision_steps,
            reward_per_decision=args.reward_per_decision,
            rays_per_beam=args.rays_per_beam,
            history=args.history,
            history_stride=args.history_stride,
        )
        if args.max_steps is not None:
            task = dataclasses.replace(task, max_steps=args.max_steps)
        env = NavEnv(
            args.env, robot=args.robot, lcm_url=args.lcm_url, prefix=args.prefix, layout_seed=args.seed, task=task
        )
    except Exception as exc:
        print(f"fgrl-agent: error: {exc}", file=sys.stderr)
        return 2
    learner = Learner(env, config, args.run_dir)
    if args.resume:
        if not args.run_dir:
            print("fgrl-agent: error: --resume needs --run-dir", file=sys.stderr)
            return 2
        try:
            resumed = learner.load()
        except ResumeMismatch as exc:
            print(f"fgrl-agent: error: {exc}", file=sys.stderr)
            env.close()
            return 2
        if resumed and not args.quiet:
            print(f"resumed at episode {learner.episode} ({learner.total_steps} steps)", flush=True)
    elif args.run_dir and learner.checkpoint_path.exists():
        print(
            f"fgrl-agent: error: {args.run_dir} holds a checkpoint: pass --resume or another --run-dir",
            file=sys.stderr,
        )
        return 2
    try:
        federated = None
        if args.federated:
            federated = FederatedClient(
                args.robot, lcm_url=args.lcm_url, prefix=args.prefix, timeout_s=args.round_timeout
            )
        train(
            learner,
            episodes=args.episodes,
            eval_episodes=args.eval_episodes,
            quiet=args.quiet,
            federated=federated,
            episodes_per_round=args.episodes_per_round,
            global_file=args.global_model,
            simulator_wait_s=args.simulator_wait,
        )
    except SimulatorSilent as exc:
        print(f"fgrl-agent: error: {exc}", file=sys.stderr)
        return 3
    except CheckpointError as exc:
        print(f"fgrl-agent: error: {exc}", file=sys.stderr)
        return 4
    except KeyboardInterrupt:
        return 130
    finally:
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
