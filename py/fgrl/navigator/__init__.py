"""The navigator: a learned policy sent along the way a planner finds over what the robot has seen.
Beyond the paper, for the concave traps its memoryless policy cannot leave.

A hybrid, as GDAE (Cimurs et al., RA-L 2022) is: the planner (fgrl.navigator.planner, hand-designed,
no learning) keeps a grid of the LiDAR returns seen so far in the odometry frame and plans the
shortest way to the goal over it at every decision; the learned policy (any policy file: FGRL's,
FL-TD3's, a TD3 agent's) drives, from its own scan, towards a waypoint on that way instead of towards
the goal. Only the goal part of the policy's observation changes: its heading is the waypoint's, its
distance the way's length (capped at the longest the policy trained with). Two hand-designed
overrides of its action: a turn on the spot towards a waypoint behind, and a brake on its speed
near what the scan sees (docs/navigator.md). The inputs are the
robot's own (scans, odometry, the goal relative to the start): mapless as the robot is, no prior
map.

`navigator:MODEL` names the combination wherever a policy file is taken (fgrl.rl.policy.load_policy:
fgrl-eval, fgrl-drive, fgrl-field-trial), so the learned policy alone (MODEL) and the combination are
always measured apart; a policy file whose metadata holds `planner` settings (models/navigator.pt,
a model trained along the way) is the combination too, and `alone:FILE` is its learned policy
without the planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fgrl.navigator.config import PlannerConfig
from fgrl.navigator.grid import SeenGrid
from fgrl.navigator.planner import Plan, WayPlanner
from fgrl.task.config import wrap_angle
from fgrl.task.episode import Percept
from fgrl.task.observation import frame_parts

PREFIX = "navigator:"
ALONE = "alone:"
"""alone:FILE: the learned policy of a file that drives as the navigator, without the planner."""
PLANNER_KEY = "planner"
"""The policy file's metadata entry holding PlannerConfig's settings."""
NEARLY_BEHIND = 150.0
"""[deg] (Navigator._turn)"""
STILL_SPEED = 0.05
"""[m/s] (PlannerConfig.stall_turn)"""
REACH_BEYOND_GOAL = 6.0
"""How far beyond the goal's distance the grid reaches from the start [m]."""


@dataclass
class NavigatorState:
    """What the navigator carries through one episode."""

    inner: object = None
    """The learned policy's own state (its begin())."""
    grid: SeenGrid | None = None
    """What has been seen; made at the first decision, around where the robot is then."""
    planner: WayPlanner | None = None
    goal: tuple[float, float] | None = None
    """The goal in the odometry frame [m], from the first decision's pose and goal observation."""
    plan: Plan | None = None
    """The last decision's plan (None: none found, the policy was sent to the goal)."""
    turning: int = 0
    """+1 turning left on the spot, -1 right, 0 the policy drives."""
    still: int = 0
    """Decisions in a row at which the robot stood, not turning on the spot (PlannerConfig.stall_turn)."""
    shown: np.ndarray | None = None
    """The observation the policy was given at the last decision (its goal the waypoint's)."""
    pose: tuple[float, float, float] | None = None
    """The robot's odometry pose at the last decision: x, y [m], yaw [rad]."""

    @property
    def aim(self) -> tuple[float, float] | None:
        """Where the last decision sent the policy, in the odometry frame [m]: the waypoint, or the
        goal where there was no way."""
        return self.plan.waypoint if self.plan is not None else self.goal


class Navigator:
    """A policy (fgrl.rl.policy's interface: begin, decide) that sends `policy` along the planner's way."""

    def __init__(self, policy, config: PlannerConfig | None = None) -> None:
        self.policy, self.task = policy, policy.task
        self.config = config or PlannerConfig()
        self.meta = {**getattr(policy, "meta", {}), PLANNER_KEY: self.config.to_dict()}
        self._angles = self.task.angle_min + self.task.angle_increment * np.arange(self.task.beams)

    def begin(self) -> NavigatorState:
        return NavigatorState(inner=self.policy.begin())

    def decide(self, percepts, states) -> np.ndarray:
        steered = [Percept(self.steer(p, s), p.pose) for p, s in zip(percepts, states, strict=True)]
        actions = np.array(self.policy.decide(steered, [s.inner for s in states]), dtype=np.float32)
        for k, state in enumerate(states):
            if state.turning:  # on the spot: no speed, the full turn rate
                actions[k] = (-1.0, float(state.turning))
            elif self.config.brake_from > 0:
                actions[k, 0] = min(actions[k, 0], self._speed_cap(percepts[k].obs))
        return actions

    def _speed_cap(self, obs: np.ndarray) -> float:
        """The largest speed action [-1, 1] the brake lets through (PlannerConfig.brake_from)."""
        c, task = self.config, self.task
        nearest = float(frame_parts(obs, task)[0].min())
        span = max(c.brake_from - task.collision_distance, 1e-9)
        fraction = c.brake_floor + (1 - c.brake_floor) * np.clip((nearest - task.collision_distance) / span, 0, 1)
        return 2 * fraction - 1

    def _turn(self, state: NavigatorState, heading: float, speed: float) -> None:
        """Whether to turn on the spot towards a waypoint `heading` [rad] off the robot's heading: on
        its side, but for one nearly straight behind, where the side chosen is kept (a waypoint
        wavering about the line behind would turn the robot back and forth)."""
        off = math.degrees(abs(heading))
        side = 1 if heading >= 0 else -1
        state.still = state.still + 1 if abs(speed) < STILL_SPEED and not state.turning else 0
        stalled = self.config.stall_turn > 0 and state.still * self.task.decision_period_s >= self.config.stall_turn
        if state.turning:
            if off <= self.config.turn_until:
                state.turning = 0
            elif off < NEARLY_BEHIND:
                state.turning = side
        elif off > self.config.turn_from or (stalled and off > self.config.turn_until):
            state.turning = side

    def steer(self, percept: Percept, state: NavigatorState) -> np.ndarray:
        """The policy's observation with the waypoint for the goal; records the scan and plans."""
        task, f = self.task, self.task.frame
        ranges, distance, heading, speed, _ = frame_parts(percept.obs, task)
        x, y, yaw = percept.pose
        if state.grid is None:
            a = yaw + heading
            state.goal = (x + distance * math.cos(a), y + distance * math.sin(a))
            state.grid = SeenGrid((x, y), distance + REACH_BEYOND_GOAL, self.config.cell)
            state.planner = WayPlanner(state.grid, state.goal, self.config)
        state.grid.record(ranges, self._angles, percept.pose, task.range_max * self.config.range_factor)
        state.plan = state.planner.plan((x, y)) if self.config.planning else None
        obs = np.array(percept.obs, dtype=np.float32, copy=True)
        if state.plan is None:
            towards, length = heading, distance
        else:
            wx, wy = state.plan.waypoint
            towards, length = wrap_angle(math.atan2(wy - y, wx - x) - yaw), state.plan.length
            obs[f.heading] = towards / math.pi
        obs[f.distance] = min(length, self.config.longest_goal) / task.distance_scale
        self._turn(state, towards, speed)
        state.shown, state.pose = obs, percept.pose
        return obs


def waypoint_progress(state: NavigatorState, pose: tuple[float, float, float]) -> float:
    """How much nearer the robot came, from the last decision's pose to `pose`, to where that decision
    sent it (NavigatorState.aim) [m]: eq. 7's progress for a policy trained along the way
    (TaskConfig.waypoints), which must be rewarded for what its observation asked of it; towards the
    goal itself a way round a U would be punished at every step of its first half."""
    (ax, ay), (x0, y0, _), (x1, y1, _) = state.aim, state.pose, pose
    return math.hypot(ax - x0, ay - y0) - math.hypot(ax - x1, ay - y1)


def wrapping(name) -> tuple[str, str] | None:
    """(the prefix, the model) of navigator:MODEL or alone:MODEL; None for a plain name."""
    for prefix in (PREFIX, ALONE):
        if str(name).startswith(prefix):
            return prefix, str(name).removeprefix(prefix)
    return None
