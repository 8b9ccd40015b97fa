"""What a classical controller reads from a decision: the policy's own observation, decoded.

The controllers see exactly what a learned policy sees (fgrl.task.observation's frame: the 24
beams over the front 180 degrees, the goal's distance and heading, the robot's v and w), plus
the robot's odometry pose for the memories that need one (fgrl.task.episode.Percept). They
decode the frame here rather than read the simulator, so they can never see more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fgrl.task.config import TaskConfig
from fgrl.task.observation import frame_parts


@dataclass(frozen=True)
class Scan:
    """One decision's view in the robot's frame (x forward, y left)."""

    ranges: np.ndarray
    """Each beam's reading [m]; range_max where nothing returned."""
    angles: np.ndarray
    """Each beam's direction [rad], beam 0 on the right."""
    goal_distance: float
    """[m]"""
    goal_heading: float
    """[rad], positive to the left."""
    v: float
    """[m/s]"""
    w: float
    """[rad/s]"""
    range_max: float
    """[m]"""

    @property
    def goal(self) -> np.ndarray:
        """The goal's position in the robot's frame [m]."""
        return self.goal_distance * np.array([math.cos(self.goal_heading), math.sin(self.goal_heading)])

    def points(self, *, returns_only: bool = True) -> np.ndarray:
        """(n, 2) positions of the beams' readings [m]; returns_only: without the beams that saw nothing."""
        keep = self.ranges < self.range_max - 1e-6 if returns_only else np.ones(len(self.ranges), bool)
        r, a = self.ranges[keep], self.angles[keep]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=1)

    def beam_towards(self, angle: float) -> int | None:
        """The beam whose sector holds this direction [rad], or None outside the field of view."""
        step = float(self.angles[1] - self.angles[0]) if len(self.angles) > 1 else math.pi
        i = int(round((angle - float(self.angles[0])) / step))
        return i if 0 <= i < len(self.angles) else None


def read_scan(obs: np.ndarray, task: TaskConfig) -> Scan:
    ranges, distance, heading, v, w = frame_parts(obs, task)
    angles = task.angle_min + task.angle_increment * np.arange(task.beams)
    return Scan(ranges, angles, distance, heading, v, w, task.range_max)


def clearance_along(scan: Scan, direction: float, length: float) -> float:
    """The smallest distance [m] from the straight segment of `length` [m] in `direction` [rad]
    to any reading: how close a robot driving it would come to what it sees."""
    points = scan.points()
    if len(points) == 0:
        return math.inf
    d = np.array([math.cos(direction), math.sin(direction)])
    t = np.clip(points @ d, 0.0, length)
    return float(np.min(np.linalg.norm(points - t[:, None] * d, axis=1)))
