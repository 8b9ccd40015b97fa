"""One robot's episode, the one place that turns what a robot sensed into what the policy sees,
the reward it earned and whether the episode is over.

The Gymnasium environment (fgrl.task.env), the evaluator (fgrl.evaluation.runner) and
fgrl-drive each feed an Episode their robot's observations; `play` is the decide-and-step
loop over the environment that the learner trains and evaluates with, on the same begin/decide
interface as theirs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from fgrl.task.config import RewardConfig, TaskConfig
from fgrl.task.memory import PointMemory
from fgrl.task.observation import DecisionHistory, check_scan, goal_polar, observation
from fgrl.task.reward import reward


def judge(
    *, distance: float, d_min: float, in_contact: bool, steps: int, task: TaskConfig
) -> tuple[bool, bool, str | None]:
    """(arrived, collided, outcome or None while the episode goes on) after a step (docs/contract.md)."""
    arrived = distance < task.arrival_distance
    collided = d_min <= task.collision_distance or in_contact
    if collided:
        return arrived, True, "collision"
    if arrived:
        return True, False, "success"
    return False, False, "timeout" if steps >= task.max_steps else None


@dataclass(frozen=True)
class Percept:
    """What a policy decides from: the same for a learned policy (which reads obs alone) and a
    controller with a memory carried by odometry (fgrl.classical)."""

    obs: np.ndarray
    """The policy's input (fgrl.task.observation)."""
    pose: tuple[float, float, float]
    """The robot's odometry at the decision: x, y [m], yaw [rad]."""


@dataclass
class Step:
    """What one observation of the robot meant."""

    obs: np.ndarray
    """The policy's input: a new decision's where a decision ends, else the one in flight's."""
    reward: float
    """Eq. 4-9 at the paper's scale (0 inside a decision with TaskConfig.reward_per_decision)."""
    outcome: str | None
    """success, collision or timeout; None while the episode goes on."""
    steps: int
    """Steps (scans) since the episode began."""
    distance: float
    """The goal's distance [m]."""
    d_min: float
    """The smallest LiDAR reading [m]."""

    @property
    def terminated(self) -> bool:
        return self.outcome in ("success", "collision")

    @property
    def truncated(self) -> bool:
        return self.outcome == "timeout"


class Episode:
    """The observation, reward and outcome of each step of one robot's way to one goal."""

    def __init__(self, goal: tuple[float, float], task: TaskConfig, reward_config: RewardConfig | None = None):
        self.goal, self.task = goal, task
        self.reward_config = reward_config or RewardConfig()
        self.history = DecisionHistory(task)  # the past decisions' frames, with history > 1
        self.memory = PointMemory(task) if task.memory_sectors else None  # the way so far
        self.steps = 0
        self.pose = (0.0, 0.0, 0.0)
        """The latest observation's odometry pose: x, y [m], yaw [rad]."""
        self.rewarded_distance = 0.0
        """The goal's distance at the last rewarded step (eq. 7's progress counts from it) [m]."""

    def _frame(self, o) -> np.ndarray:
        check_scan(o, self.task)  # every consumer of scans comes through here (SensorMismatch)
        self.pose = (o.x, o.y, o.yaw)
        return observation(o.ranges, o.x, o.y, o.yaw, o.v, o.w, self.goal, self.task)

    def begin(self, o) -> np.ndarray:
        """The policy's first input, from the robot's first observation (o: ranges, x, y, yaw, v, w)."""
        self.steps = 0
        self.rewarded_distance = goal_polar(o.x, o.y, o.yaw, self.goal)[0]
        self.history.clear()
        if self.memory:
            self.memory.clear()
        return self._with_memory(self.history.push(self._frame(o)), o, record=True)

    def _with_memory(self, frames: np.ndarray, o, *, record: bool) -> np.ndarray:
        """The frames, and the memory after them (TaskConfig.memory_sectors): a decision's scan recorded
        and the memory seen from its pose; a scan inside a decision, on which nothing decides, keeps
        the decision's memory (it costs 0.7 ms with 300 decisions kept)."""
        if not self.memory:
            return frames
        if record:
            self.memory.record(o.ranges, self.pose)
            self._memory_features = self.memory.features(self.pose)
        return np.concatenate([frames, self._memory_features])

    def percept(self, obs: np.ndarray) -> Percept:
        """What a policy decides from at this point of the episode (obs: the Step's)."""
        return Percept(obs, self.pose)

    def advance(self, o, velocity: tuple[float, float], *, stepped: int, decision_ends: bool) -> Step:
        """The robot's next observation, `stepped` steps after the last (1; 2 where one was lost)
        under the commanded `velocity` [m/s, rad/s]; decision_ends: the action's hold is over."""
        self.steps += stepped
        distance = goal_polar(o.x, o.y, o.yaw, self.goal)[0]
        d_min = float(np.min(o.ranges))
        arrived, collided, outcome = judge(
            distance=distance, d_min=d_min, in_contact=o.in_contact, steps=self.steps, task=self.task
        )
        r = 0.0
        # Once per decision_steps scans (TaskConfig.reward_per_decision), as the learner's decisions fall.
        if not self.task.reward_per_decision or outcome or self.steps % self.task.decision_steps == 0:
            v, w = velocity
            r = reward(
                d_min=d_min, previous_distance=self.rewarded_distance, distance=distance, v=v, w=w,
                arrived=arrived and not collided, in_contact=o.in_contact, task=self.task, config=self.reward_config,
            ).total  # fmt: skip
            self.rewarded_distance = distance
        frame = self._frame(o)
        decides = bool(decision_ends or outcome)
        obs = self.history.push(frame) if decides else self.history.peek(frame)
        return Step(self._with_memory(obs, o, record=decides), float(r), outcome, self.steps, distance, d_min)


@dataclass
class Decision:
    """One policy decision on the environment (a step of fgrl.task.env.NavEnv)."""

    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    reward: float
    """The environment's reward: eq. 4-9 over the decision's scans, times its reward_scale."""
    terminated: bool
    truncated: bool
    info: dict
    """The last scan's info (outcome, steps, distance, d_min) and `scans`: (reward at the paper's
    scale, steps) of each scan of the hold, in order (steps 2 where an observation was lost)."""
    state: object = None
    """The policy's state after this decision (its begin()'s, as decide() left it)."""

    @property
    def scans(self) -> list[tuple[float, int]]:
        return self.info["scans"]


def play(env, policy, *, layout: int, meanwhile: Callable[[], None] | None = None) -> Iterator[Decision]:
    """One episode of env (fgrl.task.env.NavEnv) on `layout`: each decision of `policy`, through the
    interface every loop that drives a robot decides with (begin() at the start, decide(percepts,
    states) at each decision: fgrl.rl.policy), so a policy with a state trains as it is evaluated.
    meanwhile() runs while the simulator steps (the learner's updates)."""
    obs, _ = env.reset(options={"layout": layout})
    state = policy.begin()
    while True:
        action = policy.decide([env.current.percept(obs)], [state])[0]
        env.step_async(action)
        if meanwhile is not None:
            meanwhile()
        # step_wait: next_obs, reward, terminated, truncated, info
        d = Decision(obs, action, *env.step_wait(), state=state)
        yield d
        if d.terminated or d.truncated:
            return
        obs = d.next_obs
