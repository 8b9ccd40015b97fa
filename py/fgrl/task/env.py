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
from fgrl.sim.client import Observation, SimClient
from fgrl.task.config import RewardConfig, TaskConfig
from fgrl.task.observation import DecisionHistory, action_to_velocity, goal_polar, observation
from fgrl.task.reward import reward
from fgrl.transport import channels


def judge(
    *, distance: float, d_min: float, in_contact: bool, steps: int, task: TaskConfig
) -> tuple[bool, bool, str | None]:
    """(arrived, collided, outcome or None while the episode goes on) after a step (spec: termination)."""
    arrived = distance < task.arrival_distance
    collided = d_min <= task.collision_distance or in_contact
    if collided:
        return arrived, True, "collision"
    if arrived:
        return True, False, "success"
    return False, False, "timeout" if steps >= task.max_steps else None


def held_steps(env):
    """env.step_wait() for each step of the action in flight (env.step_async(action,
    hold_steps=n)), until its hold is spent or the episode ends: the step results, in order."""
    while True:
        result = env.step_wait()
        yield result
        terminated, truncated = result[2], result[3]
        if terminated or truncated or not env.holding:
            return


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
        self.history = DecisionHistory(self.task)  # the past decisions' frames, with history > 1
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.layout = None
        self._resets = 0
        self._distance = 0.0
        self._steps = 0
        self._seq = 0  # the simulator's seq of the last observation
        self._velocity = (0.0, 0.0)  # the action in flight between step_async and step_wait [m/s, rad/s]

    def _frame(self, o: Observation) -> np.ndarray:
        return observation(o.ranges, o.x, o.y, o.yaw, o.v, o.w, self.layout.goal, self.task)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:  # a seed picks a layout stream; episodes then follow it
            self.layouts = LayoutGenerator(self.scenario, seed=seed)
            self.episode = 0
        index = (options or {}).get("layout", self.episode)
        self.layout = self.layouts.layout(index)
        self.episode = index + 1
        self._resets += 1  # every reset is a new episode, even of a layout played before
        self._steps = 0
        o = self.client.reset(self.layout.reset(robot=self.client.robot, episode_id=self._id_base + self._resets))
        self._distance = goal_polar(o.x, o.y, o.yaw, self.layout.goal)[0]
        self._seq = o.seq
        info = {"layout": index, "goal": self.layout.goal, "scenario": self.scenario.name}
        self.history.clear()
        return self.history.push(self._frame(o)), info | {"x": o.x, "y": o.y, "distance": self._distance}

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

    def step_wait(self):
        v, w = self._velocity
        o = self.client.step_wait()
        stepped = o.seq - self._seq  # 1, or 2 where an observation inside a hold was lost
        self._steps += stepped
        self._seq = o.seq
        distance = goal_polar(o.x, o.y, o.yaw, self.layout.goal)[0]
        d_min = float(np.min(o.ranges))
        arrived, collided, outcome = judge(
            distance=distance, d_min=d_min, in_contact=o.in_contact, steps=self._steps, task=self.task
        )
        terminated = collided or arrived
        truncated = outcome == "timeout"
        r = 0.0
        if not self.task.reward_per_decision or outcome or self._steps % self.task.decision_steps == 0:
            r = reward(
                d_min=d_min, previous_distance=self._distance, distance=distance, v=v, w=w,
                arrived=arrived and not collided, in_contact=o.in_contact, task=self.task, config=self.reward_config,
            ).total  # fmt: skip
            self._distance = distance  # progress counts from the last scan that was rewarded
        info = {"outcome": outcome, "steps": self._steps, "stepped": stepped, "distance": distance, "d_min": d_min}
        info |= {"x": o.x, "y": o.y}  # the simulator's pose [m]: for the learner's geodesic progress
        # A decision ends with its hold (or the episode): the policy's next input counts its frame.
        frame = self._frame(o)
        obs = self.history.peek(frame) if self.holding and not (terminated or truncated) else self.history.push(frame)
        return obs, float(r), terminated, truncated, info

    def close(self) -> None:
        self.client.close()
