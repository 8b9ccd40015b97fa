"""The dynamic window approach (Fox, Burgard and Thrun, "The Dynamic Window Approach to Collision
Avoidance", IEEE Robotics & Automation Magazine, 1997) on the policy's sensor.

At each decision it samples velocities (v, w) inside the window the robot can reach within one
decision period, predicts each as a circular arc over a short horizon, drops those that would
come within the collision distance of a reading before they could brake, and picks the one of
the highest score

    heading_weight * heading + clearance_weight * clearance + velocity_weight * velocity,

each term in [0, 1]: heading, how straight the arc's end faces the goal (1 on an arc that
reaches the goal); clearance, Fox et al.'s dist(v, w), how far along its circle the velocity runs
before it comes within the collision distance of a reading, up to clearance_cap; velocity,
v / v_max. Fox et al. normalise the three over the
window; fixed scales are used here so that a small difference in a near-constant term is not
blown up. Memoryless: it has no way out of a trap whose mouth faces away from the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fgrl.classical.scan import Scan
from fgrl.task.config import TaskConfig


@dataclass(frozen=True)
class DWAConfig:
    """The controller's settings (defaults tuned by hand on 32 train-stream layouts of seed 0 in env1-env3 and
    concave-bays, never on evaluation episodes)."""

    heading_weight: float = 1.0
    """alpha: weight of facing the goal at the arc's end."""
    clearance_weight: float = 0.5
    """beta: weight of the arc's distance to the nearest reading."""
    velocity_weight: float = 0.3
    """gamma: weight of forward speed."""
    horizon_s: float = 1.5
    """How far ahead each velocity is predicted [s]."""
    v_samples: int = 9
    """Forward speeds sampled across the window."""
    w_samples: int = 21
    """Turn rates sampled across the window."""
    v_min: float = 0.1
    """The slowest forward speed sampled [m/s]."""
    accel_v: float = 2.5
    """The window's reach in v per second [m/s^2] (fgrl-sim applies a command at once; a Burger does not)."""
    accel_w: float = 5.0
    """The window's reach in w per second [rad/s^2]."""
    brake_v: float = 2.5
    """Deceleration an admissible velocity must be able to stop with before a reading [m/s^2]."""
    margin: float = 0.05
    """Distance kept beyond the task's collision distance [m]."""
    clearance_cap: float = 3.0
    """How far along its circle a velocity's free run is looked at [m]: a longer one scores no better."""
    arc_points: int = 30
    """Points along that length where the circle is checked."""


def arcs(v: np.ndarray, w: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(len(v), len(times), 3): x, y [m] and heading [rad] along each constant (v, w) from the origin."""
    v, w, t = v[:, None], w[:, None], times[None, :]
    theta = w * t
    straight = np.abs(w) < 1e-6
    safe_w = np.where(straight, 1.0, w)
    x = np.where(straight, v * t, v / safe_w * np.sin(theta))
    y = np.where(straight, 0.0, v / safe_w * (1.0 - np.cos(theta)))
    return np.stack([x, y, theta], axis=-1)


class DWA:
    """classical:dwa."""

    name = "dwa"

    def __init__(self, task: TaskConfig, config: DWAConfig | None = None) -> None:
        self.task, self.config = task, config or DWAConfig()

    def begin(self) -> None:
        return None  # memoryless

    def velocity(self, scan: Scan) -> tuple[float, float]:
        c, task = self.config, self.task
        dt = task.decision_period_s
        vs = np.linspace(max(0.0, scan.v - c.accel_v * dt), min(task.v_max, scan.v + c.accel_v * dt), c.v_samples)
        ws = np.linspace(max(-task.w_max, scan.w - c.accel_w * dt), min(task.w_max, scan.w + c.accel_w * dt),
                         c.w_samples)  # fmt: skip
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        # Creeping is no sample: a crawl on a tight circle faces the goal at no risk and would win for
        # ever. Standing still is the recovery's (below).
        v = np.maximum(v, c.v_min)
        times = np.arange(1, int(round(c.horizon_s / dt)) + 1) * dt
        path = arcs(v, w, times)
        # Fox et al.'s dist(v, w): how far along its circle each velocity runs free, whatever its speed.
        lengths = np.linspace(c.clearance_cap / c.arc_points, c.clearance_cap, c.arc_points)
        circle = arcs(np.ones_like(v), w / v, lengths)
        points = scan.points()
        if len(points):
            gaps = np.linalg.norm(circle[:, :, None, :2] - points[None, None], axis=-1).min(axis=-1)
            blocked = gaps - task.collision_distance < c.margin
            first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(lengths))
            free = np.where(first > 0, lengths[np.maximum(first - 1, 0)], 0.0)
        else:
            free = np.full(len(v), c.clearance_cap)
        admissible = (free > 0) & (v**2 <= 2 * c.brake_v * free)
        clearance = free / c.clearance_cap
        goal = scan.goal
        to_goal = goal[None, :] - path[:, -1, :2]
        off = np.arctan2(to_goal[:, 1], to_goal[:, 0]) - path[:, -1, 2]
        heading = 1.0 - np.abs(np.arctan2(np.sin(off), np.cos(off))) / math.pi
        reaches = np.linalg.norm(path[:, :, :2] - goal, axis=-1).min(axis=1) < task.arrival_distance
        heading = np.where(reaches, 1.0, heading)
        score = c.heading_weight * heading + c.clearance_weight * clearance + c.velocity_weight * v / task.v_max
        score = np.where(admissible, score, -np.inf)
        # Standing still would face the goal behind an obstacle for ever: where nothing that moves is
        # safe, the recovery (as ROS's planners have one) turns on the spot towards the more open side.
        if not np.isfinite(score.max()):
            right, left = scan.ranges[: len(scan.ranges) // 2].mean(), scan.ranges[len(scan.ranges) // 2 :].mean()
            return 0.0, task.w_max if left >= right else -task.w_max
        best = int(np.argmax(score))
        return float(v[best]), float(w[best])
