"""The two conversions where a trained policy most often fails on a real robot, each one function.

Scan: a LiDAR's full revolution -> the policy's beams. Training (fgrl-sim, the spec)
uses 24 beams over the front 180 degrees, beam 0 at the robot's right (-90 deg), the
last at its left (+90 deg), counter-clockwise, REP 103 (x forward, y left); a beam with
no return reads range_max (3.5 m). A full scan arrives as ranges[i] at angle
angle_min + i * angle_increment (counter-clockwise, radians; ROS's LaserScan and the
bridge's LDS drivers both deliver this order). Each policy beam takes the reading whose
angle is nearest to its own (what fgrl-sim's single ray per beam does) or, with
`sector=True`, the nearest of all readings within half a beam spacing of its angle (what
`fgrl-sim --rays-per-beam N` does: a chair leg between two beams is still seen); 0,
negative, NaN and infinite readings, and readings below the sensor's range_min, are
"no return".

Speed: the policy acts in the training profile's units (paper: v in [0, 1] m/s,
w in [-1, 1] rad/s); a Burger tops out at 0.22 m/s and 2.84 rad/s. A command is first
clamped to the range the policy was trained on (anything outside it is not the policy's
doing), then scaled by one factor k = min(v_robot / v_train, w_robot / w_train), so the
robot drives the very paths the policy chose (same curvature v / w), k times slower.
Last, the wheels: each wheel runs at v -+ w L / 2, and neither may exceed the robot's top
linear speed (what one motor gives); when one would, v and w shrink together by the same
factor, so the turn's curvature is kept. The odometry the policy sees is divided by k, so
its observation stays in training units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def policy_beams(
    ranges,
    angle_min: float,
    angle_increment: float,
    *,
    beams: int = 24,
    fov: float = math.pi,
    range_max: float = 3.5,
    range_min: float = 0.0,
    sector: bool = False,
) -> np.ndarray:
    """The policy's `beams` readings [m] over the front `fov`, beam 0 at -fov/2, from a full scan."""
    r = np.asarray(ranges, dtype=np.float64)
    n = len(r)
    if n == 0:
        raise ValueError("an empty scan")
    if not (math.isfinite(angle_increment) and angle_increment > 0):
        raise ValueError(f"angle_increment must be positive (counter-clockwise), got {angle_increment}")
    valid = np.isfinite(r) & (r > 0) & (r >= range_min)
    clean = np.where(valid, np.minimum(r, range_max), range_max)
    spacing = fov / (beams - 1) if beams > 1 else 0.0
    targets = -fov / 2 + np.arange(beams) * spacing
    if sector:
        # Signed angle of every reading from every beam, on the circle: (beams, n).
        angles = angle_min + np.arange(n) * angle_increment
        offset = np.mod(angles[None, :] - targets[:, None] + math.pi, 2 * math.pi) - math.pi
        inside = np.abs(offset) <= spacing / 2 + 1e-9
        # A beam narrower than the scan's own spacing still takes its nearest reading.
        nearest = np.argmin(np.abs(offset), axis=1)
        inside[np.arange(beams), nearest] |= np.abs(offset[np.arange(beams), nearest]) <= angle_increment / 2 + 1e-9
        out = np.where(inside, clean[None, :], range_max).min(axis=1)
        return out.astype(np.float32)
    # Index of the reading nearest each target angle, on the circle.
    offsets = np.mod(targets - angle_min, 2 * math.pi)
    index = np.rint(offsets / angle_increment).astype(np.int64)
    covered = n * angle_increment >= 2 * math.pi - 1e-6
    index = np.mod(index, n) if covered else index
    out = np.full(beams, range_max, dtype=np.float64)
    inside = (index >= 0) & (index < n)
    out[inside] = clean[index[inside]]
    return out.astype(np.float32)


@dataclass(frozen=True)
class SpeedLimits:
    v_max: float  # [m/s], also the top speed of one wheel
    w_max: float  # [rad/s]
    wheel_separation: float | None = None  # [m]; None: no wheels to limit (the training profile)


PAPER = SpeedLimits(1.0, 1.0)
BURGER = SpeedLimits(0.22, 2.84, 0.160)
WAFFLE_PI = SpeedLimits(0.26, 1.82, 0.287)
PROFILES = {"burger": BURGER, "waffle_pi": WAFFLE_PI, "waffle": WAFFLE_PI}


def time_scale(train: SpeedLimits, robot: SpeedLimits) -> float:
    """k: the robot runs the training paths k times slower (k <= 1 keeps both speeds in limits)."""
    return min(robot.v_max / train.v_max, robot.w_max / train.w_max, 1.0)


def wheel_speeds(v: float, w: float, separation: float) -> tuple[float, float]:
    """(left, right) wheel speeds [m/s] of a differential drive at (v, w)."""
    return v - w * separation / 2, v + w * separation / 2


def to_robot(v: float, w: float, train: SpeedLimits, robot: SpeedLimits) -> tuple[float, float]:
    """A policy command (training units) -> the robot's command (module docstring: the three steps)."""
    v = min(max(v, 0.0), train.v_max)  # the policy never reverses
    w = min(max(w, -train.w_max), train.w_max)
    k = time_scale(train, robot)
    v, w = v * k, w * k
    shrink = 1.0
    if robot.wheel_separation is not None:
        fastest = max(abs(s) for s in wheel_speeds(v, w, robot.wheel_separation))
        if fastest > robot.v_max:
            shrink = robot.v_max / fastest
    if abs(w) * shrink > robot.w_max:
        shrink = robot.w_max / abs(w)
    return v * shrink, w * shrink


def to_policy(v: float, w: float, train: SpeedLimits, robot: SpeedLimits) -> tuple[float, float]:
    """The robot's measured speeds -> the training units the policy's observation expects."""
    k = time_scale(train, robot)
    return v / k, w / k
