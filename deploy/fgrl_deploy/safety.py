"""What stands between a policy and the motors: limits, a deadman, an emergency stop."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SafetyConfig:
    """The bridge's safety rules."""

    deadman_s: float = 0.5
    """No command for this long: stop."""
    scan_timeout_s: float = 0.4
    """No scan for this long (two LDS-01 turns at 5 Hz): stop, and refuse commands until scans return [s]."""
    odometry_timeout_s: float = 0.4
    """No odometry for this long (eight OpenCR status reads): the same [s]."""
    stop_distance: float = 0.25
    """Emergency stop when a reading ahead (within the cone below) is closer than this [m]."""
    cone: float = math.radians(30.0)
    """Half-angle of the cone, around the direction of travel, that the stop distance watches [rad]."""


def direction_of_travel(v: float, w: float, horizon_s: float = 0.5) -> float:
    """Bearing [rad] of where the robot will be after horizon_s on its arc (0: straight ahead)."""
    if abs(v) < 1e-6:
        return 0.0
    return w * horizon_s / 2  # the chord of an arc of angle w t points at half that angle


def blocked(ranges, angle_min: float, angle_increment: float, v: float, w: float, config: SafetyConfig) -> bool:
    """True when moving forward at (v, w) heads into a reading closer than the stop distance."""
    if v <= 0.0:
        return False  # turning in place or stopped moves nothing into anything ahead
    r = np.asarray(ranges, dtype=np.float64)
    angles = angle_min + np.arange(len(r)) * angle_increment
    bearing = direction_of_travel(v, w)
    offset = np.abs(np.remainder(angles - bearing + math.pi, 2 * math.pi) - math.pi)
    near = np.isfinite(r) & (r > 0) & (r < config.stop_distance) & (offset <= config.cone)
    return bool(near.any())


class Deadman:
    """Tracks the last command; stale() after deadman_s without one."""

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.last: float | None = None

    def feed(self, t: float) -> None:
        self.last = t

    def stale(self, t: float) -> bool:
        return self.last is None or t - self.last > self.timeout_s
