"""The learner: a TD3 agent and its replay buffer on one robot, episode by episode, with
checkpoints (written atomically after every episode: a killed agent loses at most the episode
in flight) and the federated global model mixed in (eq. 13)."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from fgrl.agent.config import AgentConfig
from fgrl.agent.timing import TimeSpent
from fgrl.cli import from_dict
from fgrl.federated.arithmetic import soft_update
from fgrl.files import atomic_torch_save, load_torch_file
from fgrl.navigator import Navigator, waypoint_progress
from fgrl.rl.augment import augment_batch
from fgrl.rl.config import TD3Config
from fgrl.rl.exploration import Exploration
from fgrl.rl.nstep import NStepReturns
from fgrl.rl.policy_format import task_from_dict
from fgrl.rl.replay import ReplayBuffer
from fgrl.rl.td3 import TD3
from fgrl.rl.torch_policy import save_policy
from fgrl.sim.client import SimulatorSilent
from fgrl.task.env import NavEnv
from fgrl.task.episode import play
from fgrl.task.observation import goal_distance
from fgrl.task.outcomes import ABORTED, outcome_rates

LOSS_FIELDS = ("critic_loss", "actor_loss", "q")
"""What TD3's updates measured during an episode, each the mean of its samples (fgrl.rl.td3.LOSS_EVERY;
blank before the first update)."""
EPISODE_FIELDS = ["episode", "layout", "outcome", "steps", "decisions", "return", "wall_s", "total_steps",
                  "total_decisions", "updates", *LOSS_FIELDS]  # fmt: skip
"""episodes.csv's columns: steps count scans (three per decision), decisions the policy's steps."""


class ResumeMismatch(ValueError):
    """A checkpoint that was trained on another task than the one asked to resume it."""


class Learner:
    """A TD3 agent and its replay buffer, episode by episode, with checkpoints."""

    def __init__(self, env: NavEnv, config: AgentConfig, run_dir: Path | None) -> None:
        # The checkpoint records the task the env really runs (its TaskConfig, not the default).
        self.env, self.config, self.run_dir = env, dataclasses.replace(config, task=env.task), run_dir
        if env.reward_scale != config.td3.reward_scale:
            raise ValueError(f"the environment scales rewards by {env.reward_scale}, the TD3 settings by "
                             f"{config.td3.reward_scale}: make it with reward_scale=td3.reward_scale")  # fmt: skip
        if env.task.waypoints and not config.td3.discount_per_decision:
            raise ValueError("training along the navigator's way (waypoints) rewards progress per decision: it needs "
                             "td3.discount_per_decision")  # fmt: skip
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
        # One generator for exploration and the replay's augmentations: their draws interleave.
        self.rng = np.random.default_rng(config.seed + 2)
        self.exploration = Exploration(config.td3, env.task.decision_steps, self.rng)
        self.episode = 0  # episodes completed
        self.total_steps = 0  # scans
        self.total_decisions = 0  # the environment's steps, as other libraries budget
        self.rounds_done = 0  # federated rounds whose exchange finished
        self.round_started: int | None = None  # the episode count at that exchange (None: not yet known)
        self.round_episodes: int | None = None  # the episodes of the round in flight, as configured
        self.global_round = 0  # the round of the last global model mixed in
        self.time = TimeSpent()  # where this process's training time goes (summary.json)
        self._measured: list[dict[str, float]] = []  # the losses the updates of this episode reported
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
                "noise": self.exploration.state(),  # the AR(1) exploration noise goes on across episodes
                "episode": self.episode,
                "total_steps": self.total_steps,
                "total_decisions": self.total_decisions,
                "rounds_done": self.rounds_done,
                "round_started": self.round_started,
                "round_episodes": self.round_episodes,
                "global_round": self.global_round,
                "config": dataclasses.asdict(self.config),
            },
            self.checkpoint_path,
        )

    def load(self) -> bool:
        if not (self.run_dir and self.checkpoint_path.exists()):
            return False
        state = load_torch_file(self.checkpoint_path, "an agent's checkpoint", map_location=self.td3.device)
        saved_task = task_from_dict(state["config"]["task"])
        inputs = ("history", "history_stride", "memory_sectors", "memory_decisions", "waypoints")
        for name, what in (("rays_per_beam", "the sensor"), *((n, "the input") for n in inputs)):
            saved, asked = getattr(saved_task, name), getattr(self.env.task, name)
            if saved != asked:
                flag = "--" + name.replace("_", "-")
                raise ResumeMismatch(
                    f"{self.checkpoint_path} was trained with {flag} {saved}, not {asked}: "
                    f"resume it with {what} it learned"
                )
        saved_td3 = from_dict(TD3Config, state["config"].get("td3", {}), base=self.config.td3)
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
            self.env.reward_scale = saved_td3.reward_scale  # the rewards it learned from, as recorded
        self.td3.load_state_dict(state["td3"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.exploration.restore(state.get("noise", [0.0, 0.0]))
        self.episode, self.total_steps = int(state["episode"]), int(state["total_steps"])
        # A checkpoint from before decisions were counted: as many as its scans held.
        decisions = state.get("total_decisions", self.total_steps // self.env.task.decision_steps)
        self.total_decisions = int(decisions)
        self.rounds_done = int(state.get("rounds_done", 0))
        self.round_started, self.round_episodes = state.get("round_started"), state.get("round_episodes")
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
    def acting(self, *, explore: bool) -> _Acting:
        """The learner's actor as a policy of the decision loop (fgrl.task.episode.play)."""
        return _Acting(self, explore)

    def policy(self, *, explore: bool) -> _Acting | Navigator:
        """What the learner's episodes decide with: its actor, sent along the navigator's way where
        the task trains along it (TaskConfig.waypoints)."""
        acting = self.acting(explore=explore)
        return Navigator(acting) if self.env.task.waypoints else acting

    def action(self, obs: np.ndarray, explore: bool) -> np.ndarray:
        if explore and self.exploration.warming_up(self.total_steps):
            return self.exploration.warmup_action()
        with self.time.part("acting"):
            a = self.td3.act(obs)
        return self.exploration.around(a) if explore else np.clip(a, -1.0, 1.0).astype(np.float32)

    def sample(self, batch: int, device) -> tuple:
        """A replay batch with the augmentations of the config (fgrl.rl.augment.augment_batch)."""
        return augment_batch(self.buffer.sample(batch, device), self.env.task, self.config.td3, self.rng)

    def run_episode(self) -> dict:
        """One training episode on layout self.episode of the scenario's stream; returns its record.
        If the simulator falls silent the record's outcome is ABORTED and self.episode stays."""
        t0 = time.monotonic()
        record = {"episode": self.episode, "layout": self.episode, "outcome": ABORTED, "steps": 0, "decisions": 0,
                  "return": ""}  # fmt: skip
        self._measured.clear()
        try:
            record |= self._episode()
            self.episode += 1
        except SimulatorSilent:
            record["steps"] = self.env.steps
        counts = {"total_steps": self.total_steps, "total_decisions": self.total_decisions, "updates": self.td3.updates}
        return record | {"wall_s": round(time.monotonic() - t0, 3)} | counts | self._losses()

    def _losses(self) -> dict:
        """The mean of each of LOSS_FIELDS over the episode's samples ("" where there were none)."""
        out = {}
        for name in LOSS_FIELDS:
            values = [m[name] for m in self._measured if name in m]
            out[name] = round(sum(values) / len(values), 6) if values else ""
        return out

    def _learn(self) -> None:
        """The updates of one decision, once the warm-up is over (they run while the simulator steps)."""
        c = self.config.td3
        if self.total_steps >= c.warmup_steps and self.buffer.size >= c.batch_size:
            with self.time.part("updates"):  # the batch draw included
                for _ in range(c.updates_per_step):
                    measured = self.td3.update(*self.sample(c.batch_size, self.td3.device))
                    if measured:
                        self._measured.append(measured)

    def _episode(self) -> dict:
        c = self.config.td3
        ret, decisions = 0.0, 0
        returns = NStepReturns(c.n_step)  # the decisions not yet in the buffer
        policy = self.policy(explore=True)
        along_way = isinstance(policy, Navigator)
        for d in play(self.env, policy, layout=self.episode, meanwhile=self._learn):
            if c.discount_per_decision:  # the environment's reward, discounted once per decision
                reward, g = d.reward, c.gamma
            else:  # gamma per scan: within the decision too
                reward, g = 0.0, 1.0
                for r, stepped in d.scans:
                    reward += g * r * self.env.reward_scale
                    g *= c.gamma**stepped  # by the simulator's count: 2 where an observation was lost
            for r, stepped in d.scans:
                ret += r
                self.total_steps += stepped
            decisions += 1
            self.total_decisions += 1
            ended = d.terminated or d.truncated
            obs, next_obs = d.obs, d.next_obs
            if along_way:  # what the policy was shown, rewarded for what it was asked (TaskConfig.waypoints)
                obs, reward = d.state.shown, reward + self._towards_waypoint(d)
                if decisions > 1:  # the last decision's next observation is this one as shown: it waited for it
                    with self.time.part("storage"):
                        returns.store(self.buffer, obs, terminal=False, flush=False)
                if ended:  # the last next observation, as the navigator would have shown it
                    next_obs = policy.steer(self.env.current.percept(d.next_obs), d.state)
            returns.add(obs, d.action, reward, g)
            if ended or not along_way:
                with self.time.part("storage"):
                    returns.store(self.buffer, next_obs, terminal=d.terminated, flush=ended)
        return {"outcome": d.info["outcome"], "steps": d.info["steps"], "decisions": decisions, "return": round(ret, 3)}

    def _towards_waypoint(self, d) -> float:
        """What eq. 7 gives for the decision's progress towards its waypoint rather than the goal, less
        what it gave for progress towards the goal (scaled as the environment's reward). The distance
        terms of a decision's scans add up to mu times the goal's distance before less after, whether
        eq. 4-9 counts once per decision or every scan, so the swap is exact."""
        task = self.env.task
        to_goal = goal_distance(d.obs, task) - goal_distance(d.next_obs, task)
        to_waypoint = waypoint_progress(d.state, self.env.current.pose)
        return self.env.reward_scale * self.env.reward_config.mu * (to_waypoint - to_goal)

    def evaluate(self, episodes: int, *, layout_seed: int) -> dict:
        """Greedy episodes on layouts of the evaluation stream; success, collision and timeout rates."""
        env = self.env
        saved = (env.layouts, env.episode)
        env.layouts = type(env.layouts)(env.scenario, seed=layout_seed, stream="eval")
        outcomes, steps = [], []
        try:
            for i in range(episodes):
                *_, last = play(env, self.policy(explore=False), layout=i)
                outcomes.append(last.info["outcome"])
                steps.append(last.info["steps"])
        finally:
            env.layouts, env.episode = saved
        return outcome_rates(outcomes, steps)

    def save_policy(self, path: Path, **meta) -> None:
        save_policy(path, self.td3.actor, self.env.task, self.config.td3.hidden, **meta)


class _Acting:
    """A learner's actor with the interface of a policy (begin, decide), exploring or greedy: the
    TD3 actor is memoryless, so its state is None."""

    def __init__(self, learner: Learner, explore: bool) -> None:
        self.learner, self.explore, self.task = learner, explore, learner.env.task

    def begin(self) -> None:
        return None

    def decide(self, percepts, states) -> np.ndarray:
        return np.stack([self.learner.action(p.obs, self.explore) for p in percepts])
