"""A Gymnasium environment that drives one robot of fgrl-sim (or a bridged real robot) over LCM.

reset() draws the next layout of a scenario and sends it as the simulator's reset;
step(action) sends the velocity command and waits for that robot's next scan and
odometry. A silent simulator raises SimulatorSilent instead of hanging. With
TaskConfig.history > 1 an observation is the stack of the current decision's frame and past
decisions' (DecisionHistory); a decision ends where its hold does.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np

from fgrl.scenarios import LayoutGenerator, Scenario, resolve
from fgrl.sim.client import SimClient
from fgrl.task.config import RewardConfig, TaskConfig
from fgrl.task.episode import Episode
from fgrl.task.observation import action_to_velocity
from fgrl.transport import channels


class NavEnv(gym.Env):
    """Mapless navigation to a goal among obstacles, from a 2D LiDAR alone."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str | Scenario = "env1",
        *,
        robot: str = "r0",
        lcm_url: str | None = None,
        prefix: str = channels.DEFAULT_PREFIX,
        layout_seed: int = 0,
        first_episode: int = 0,
        episode_id_base: int | None = None,
        task: TaskConfig | None = None,
        reward_config: RewardConfig | None = None,
        timeout_s: float = 0.5,
        retries: int = 6,
    ) -> None:
        self.task = task or TaskConfig()
        self.reward_config = reward_config or RewardConfig()
        self.scenario = scenario if isinstance(scenario, Scenario) else resolve(scenario)
        self.layouts = LayoutGenerator(self.scenario, seed=layout_seed)
        self.episode = first_episode  # index of the next layout
        # Episode ids must be unique on the bus, across restarts too: a restarted agent
        # that re-sent an old id with the same layout would get the old world back.
        nonce = int.from_bytes(os.urandom(4), "big") >> 1
        self._id_base = episode_id_base if episode_id_base is not None else nonce << 32
        self.client = SimClient(robot, lcm_url=lcm_url, prefix=prefix, timeout_s=timeout_s, retries=retries)
        n = self.task.frame_size
        low = np.full(n, -1.0, dtype=np.float32)
        high = np.full(n, 1.0, dtype=np.float32)
        low[: self.task.beams] = 0.0
        low[self.task.beams] = 0.0
        high[self.task.beams] = 100.0  # distance / scale: up to a kilometre with the default scale
        history = self.task.history
        self.observation_space = gym.spaces.Box(np.tile(low, history), np.tile(high, history), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.layout = None
        self.current: Episode | None = None  # the episode in flight
        self._resets = 0
        self._seq = 0  # the simulator's seq of the last observation
        self._velocity = (0.0, 0.0)  # the action in flight between step_async and step_wait [m/s, rad/s]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:  # a seed picks a layout stream; episodes then follow it
            self.layouts = LayoutGenerator(self.scenario, seed=seed)
            self.episode = 0
        index = (options or {}).get("layout", self.episode)
        self.layout = self.layouts.layout(index)
        self.episode = index + 1
        self._resets += 1  # every reset is a new episode, even of a layout played before
        o = self.client.reset(self.layout.reset(robot=self.client.robot, episode_id=self._id_base + self._resets))
        self._seq = o.seq
        self.current = Episode(self.layout.goal, self.task, self.reward_config)
        obs = self.current.begin(o)
        info = {"layout": index, "goal": self.layout.goal, "scenario": self.scenario.name}
        return obs, info | {"distance": self.current.rewarded_distance}

    def step(self, action):
        self.step_async(action)
        return self.step_wait()

    def step_async(self, action, hold_steps: int = 1) -> None:
        """Sends the action and returns at once; step_wait() completes the step. Between the
        two the simulator steps while the caller computes (the learner's TD3 update). With
        hold_steps n the action holds for n steps (a decision): one command, then n step_wait()s."""
        if self.layout is None:
            raise RuntimeError("reset() first")
        self._velocity = action_to_velocity(action, self.task)
        self.client.step_async(*self._velocity, hold_steps=hold_steps)

    @property
    def holding(self) -> bool:
        """Whether the action in flight holds for steps still to come (step_wait them). Fewer
        step_wait()s than hold_steps complete a hold when an observation inside it was lost."""
        return self.client.holding

    @property
    def steps(self) -> int:
        """Steps of the episode in flight so far."""
        return self.current.steps if self.current else 0

    def step_wait(self):
        o = self.client.step_wait()
        stepped = o.seq - self._seq  # 1, or 2 where an observation inside a hold was lost
        self._seq = o.seq
        step = self.current.advance(o, self._velocity, stepped=stepped, decision_ends=not self.holding)
        info = {"outcome": step.outcome, "steps": step.steps, "stepped": stepped, "distance": step.distance,
                "d_min": step.d_min}  # fmt: skip
        return step.obs, step.reward, step.terminated, step.truncated, info

    def close(self) -> None:
        self.client.close()
