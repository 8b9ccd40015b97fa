"""The policy's observation and action conventions, shared by simulation and real robots.

S = [s1, s2, s3] (paper 3.1.2), 28 numbers:
  s1: the 24 LiDAR ranges over the front 180 degrees, beam 0 on the right, / d_s, in [0, 1];
  s2: the distance to the goal / distance_scale, and the heading offset to the goal / pi
      (positive: the goal is to the left), in [-1, 1];
  s3: the current v / v_max and w / w_max.
With TaskConfig.history k > 1 the policy's input is k such frames (DecisionHistory), the current
decision's first, so every index above still points into the current one.
Actions are in [-1, 1]^2: v = (a0 + 1) / 2 * v_max (so v in [0, v_max]), w = a1 * w_max.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from fgrl.task.config import TaskConfig, wrap_angle


class SensorMismatch(ValueError):
    """A scan whose geometry (beam count, angles, range) is not the one the policy was trained
    on: its readings would mean something else to it (a 5 m return scaled by a 3.5 m range_max
    is an input above 1 that training never produced)."""


ANGLE_TOLERANCE = 1e-4
"""[rad]; scans carry their angles as float32."""


def check_scan(o, task: TaskConfig) -> None:
    """Raises SensorMismatch unless the scan o (ranges, angle_min, angle_increment, range_max)
    has task's beams over the front FIELD_OF_VIEW and reads up to task.range_max."""
    n = len(o.ranges)
    same = (
        n == task.beams
        and abs(o.angle_min - task.angle_min) <= ANGLE_TOLERANCE
        and (n == 1 or abs(o.angle_increment - task.angle_increment) <= ANGLE_TOLERANCE)
        and abs(o.range_max - task.range_max) <= 1e-4 * max(1.0, task.range_max)
    )
    if same:
        return

    def arc(beams: int, angle_min: float, increment: float) -> str:
        last = angle_min + (beams - 1) * increment
        return f"{beams} beams from {math.degrees(angle_min):+.1f} to {math.degrees(last):+.1f} deg"

    raise SensorMismatch(
        f"the scan has {arc(n, o.angle_min, o.angle_increment)} reading up to {o.range_max:g} m; the policy was "
        f"trained on {arc(task.beams, task.angle_min, task.angle_increment)} up to {task.range_max:g} m: run fgrl-sim "
        f"with --beams {task.beams} --range-max {task.range_max:g} --fov 180 (fgrl-bridge publishes 24 beams over "
        "180 deg up to 3.5 m), or use a policy trained for this sensor"
    )


def goal_polar(x: float, y: float, yaw: float, goal: tuple[float, float]) -> tuple[float, float]:
    """Distance [m] and heading offset [rad, (-pi, pi]] from the robot to the goal."""
    dx, dy = goal[0] - x, goal[1] - y
    return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - yaw)


def observation(
    ranges: np.ndarray,
    x: float,
    y: float,
    yaw: float,
    v: float,
    w: float,
    goal: tuple[float, float],
    task: TaskConfig,
) -> np.ndarray:
    if len(ranges) != task.beams:
        raise ValueError(f"the scan has {len(ranges)} beams; the policy expects {task.beams}")
    distance, heading = goal_polar(x, y, yaw, goal)
    f = task.frame
    out = np.empty(f.size, dtype=np.float32)
    out[f.ranges] = np.clip(np.asarray(ranges, dtype=np.float32) / task.range_max, 0.0, 1.0)
    out[f.distance] = distance / task.distance_scale
    out[f.heading] = heading / math.pi
    out[f.v] = v / task.v_max
    out[f.w] = w / task.w_max
    return out


class DecisionHistory:
    """The policy's input from one decision's frame after another (TaskConfig.history).

    push(frame) at each decision returns the frames of that decision and of the decisions
    history_stride, 2 history_stride, ... before it, newest first, as one vector; an episode's
    first push stands in for the decisions before it (the robot has not moved yet). With
    history 1 it returns the frame itself. By hand rather than Gymnasium's FrameStackObservation:
    that one stacks every env step (here a scan, not a decision), without a stride, and the
    evaluator and the robot's driver, which hold no gym env, need the same history.
    """

    def __init__(self, task: TaskConfig) -> None:
        self.history, self.stride = task.history, task.history_stride
        if self.history < 1 or self.stride < 1:
            raise ValueError(f"history {self.history} and history_stride {self.stride} must be >= 1")
        self._frames: deque[np.ndarray] = deque(maxlen=(self.history - 1) * self.stride + 1)

    def clear(self) -> None:
        """A new episode: the next push is its first."""
        self._frames.clear()

    def push(self, frame: np.ndarray) -> np.ndarray:
        """Records the frame of a new decision; the policy's input for it."""
        stacked = self.peek(frame)
        if self.history == 1:
            return stacked
        if self._frames:
            self._frames.appendleft(frame)
        else:  # the episode's first decision stands in for those before it
            self._frames.extend([frame] * self._frames.maxlen)
        return stacked

    def peek(self, frame: np.ndarray) -> np.ndarray:
        """The input push(frame) would return, without recording the frame (a scan inside a decision)."""
        if self.history == 1:
            return frame
        past = list(self._frames)[self.stride - 1 :: self.stride] if self._frames else [frame] * self.history
        return np.concatenate([frame, *past[: self.history - 1]])


def frame_parts(obs: np.ndarray, task: TaskConfig) -> tuple[np.ndarray, float, float, float, float]:
    """The current decision's frame of an observation, in units: (ranges [m], the goal's distance [m]
    and heading [rad], v [m/s], w [rad/s]); what `observation` put in, up to its clipping."""
    f = task.frame
    ranges = np.asarray(obs[f.ranges], dtype=np.float64) * task.range_max
    return (ranges, float(obs[f.distance]) * task.distance_scale, float(obs[f.heading]) * math.pi,
            float(obs[f.v]) * task.v_max, float(obs[f.w]) * task.w_max)  # fmt: skip


def goal_distance(obs: np.ndarray, task: TaskConfig) -> float:
    """The distance to the goal [m] that an observation holds (s2's first number)."""
    return float(obs[task.frame.distance]) * task.distance_scale


def action_to_velocity(action: np.ndarray, task: TaskConfig) -> tuple[float, float]:
    """Policy action in [-1, 1]^2 to (v [m/s], w [rad/s])."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return float((a[0] + 1.0) / 2.0 * task.v_max), float(a[1] * task.w_max)
