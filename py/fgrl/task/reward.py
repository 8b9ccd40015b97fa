"""The reward of eq. 4-9 as a pure function, every branch unit-tested."""

from __future__ import annotations

import math
from dataclasses import dataclass

from fgrl.task.config import RewardConfig, TaskConfig


@dataclass(frozen=True)
class RewardTerms:
    collision: float
    arrive: float
    distance: float
    speed: float

    @property
    def total(self) -> float:
        return self.collision + self.arrive + self.distance + self.speed


def reward(
    *,
    d_min: float,
    previous_distance: float,
    distance: float,
    v: float,
    w: float,
    arrived: bool,
    in_contact: bool = False,
    task: TaskConfig,
    config: RewardConfig,
) -> RewardTerms:
    """r = r_collision + r_arrive + r_distance + r_speed for one step.

    d_min is the smallest LiDAR reading [m]; distances are to the goal before
    and after the step [m]; v, w the commanded speeds [m/s, rad/s]. A physical
    contact counts as a collision, as d_min <= d_lim does.
    """
    d_lim, d_s = task.collision_distance, task.range_max
    if d_min <= d_lim or in_contact:
        r_collision = config.collision
    elif d_min <= 2 * d_lim:
        r_collision = -math.exp(config.delta * (d_min / d_s - 0.5))
    else:
        r_collision = 0.0
    r_arrive = config.arrive if arrived else 0.0
    r_distance = config.mu * (previous_distance - distance)
    r_speed = 0.0
    if v >= config.v_max_fraction * task.v_max:
        r_speed += config.speed_penalty
    if abs(w) >= config.w_max_fraction * task.w_max:
        r_speed += config.speed_penalty
    return RewardTerms(r_collision, r_arrive, r_distance, r_speed)
