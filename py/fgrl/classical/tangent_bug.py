"""Tangent Bug (Kamon, Rivlin and Rimon, "TangentBug: A Range-Sensor-Based Navigation Algorithm",
IJRR 17(9), 1998) on the policy's sensor: a front half-circle of 24 beams, up to 3.5 m.

Two behaviours, as the paper has them:
- motion to goal: straight at the goal while the way there is free; otherwise towards the end
  point O of the blocking obstacle's visible outline that minimises |x O| + |O goal|, until that
  heuristic distance stops falling (a local minimum: the robot is in a trap);
- boundary following: along the obstacle, keeping it on the side it was met on, while
  remembering d_followed, the smallest distance to the goal of any point of the outline sensed so
  far; it leaves as soon as the free way towards the goal reaches a point nearer the goal than
  that (d_reach < d_followed).
Its memory is carried by odometry: the hit point where the following began and the way driven
since. Back at the hit point after driving round, the obstacle was circled without a way out
on that side: it turns round and follows the other way (the paper would stop: goal unreachable;
here every layout has a way, so trying the other side is the useful answer).

The sensor sees only ahead, so the obstacle is followed with the beams on its side (the right
or left quarter of the scan); a corner that passes out of view is rounded by turning towards it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fgrl.classical.scan import Scan, clearance_along
from fgrl.task.config import TaskConfig, wrap_angle


@dataclass(frozen=True)
class TangentBugConfig:
    """The controller's settings (defaults tuned by hand on the U-trap and long wall of tests/test_classical.py
    and 32 train-stream layouts of seed 0 in env1 and concave-bays, never on evaluation episodes)."""

    margin: float = 0.12
    """Distance kept beyond the task's collision distance where the way ahead counts as free [m]."""
    wall_distance: float = 0.8
    """Distance from the followed outline's nearest reading [m]."""
    jump: float = 0.5
    """A range difference between neighbouring beams that ends one outline [m]."""
    stall: float = 0.15
    """How much the heuristic distance may rise over its best before the robot is trapped [m]."""
    leave_gain: float = 0.1
    """How much nearer the goal d_reach must be than d_followed to leave the outline [m]."""
    turn_gain: float = 2.0
    """w per radian of heading error [1/s]."""
    wall_gain: float = 1.0
    """Heading correction per metre of distance error while following [rad/m]."""
    back_at_hit: float = 0.4
    """How near the hit point the robot must come again, after driving round, to have circled [m]."""
    circled_after: float = 2.0
    """Way driven since the hit point before a return to it counts as circling [m]."""
    lost_after: float = 0.7
    """How much farther than wall_distance the nearest reading on the followed side may be before
    the outline counts as passed [m]."""
    commitment: float = 0.5
    """How much shorter the other side's heuristic distance must be to give up the side chosen [m]
    (without it, a trap that looks the same both ways has the robot turn left and right for ever)."""
    patience: int = 40
    """Decisions without a better heuristic distance that also count as a local minimum."""


@dataclass
class BugMemory:
    """What the controller carries from decision to decision within one episode."""

    following: bool = False
    side: int = 1
    """+1: the outline kept on the left, -1: on the right."""
    best_heuristic: float = math.inf
    """The smallest heuristic distance of this motion to goal [m]."""
    since_best: int = 0
    """Decisions since it last fell."""
    towards: int = 0
    """The open side of the end point it drives to: +1 left, -1 right, 0 none chosen."""
    d_followed: float = math.inf
    """The smallest distance to the goal of the outline's sensed points while following [m]."""
    hit: tuple[float, float] | None = None
    """Odometry position where the following began [m]."""
    driven: float = 0.0
    """Way driven since the hit point [m]."""
    last: tuple[float, float] | None = None
    """The previous decision's odometry position [m]."""


class TangentBug:
    """classical:tangent-bug."""

    name = "tangent-bug"

    def __init__(self, task: TaskConfig, config: TangentBugConfig | None = None) -> None:
        self.task, self.config = task, config or TangentBugConfig()

    def begin(self) -> BugMemory:
        return BugMemory()

    # -- the two behaviours -------------------------------------------------------------------

    def velocity(self, scan: Scan, memory: BugMemory, pose: tuple[float, float, float]) -> tuple[float, float]:
        self._odometry(memory, pose)
        free = self._free_length(scan)
        if memory.following:
            d_reach = scan.goal_distance - free if free is not None else math.inf
            if d_reach < memory.d_followed - self.config.leave_gain:  # a way nearer the goal: leave
                memory.following, memory.best_heuristic, memory.since_best, memory.towards = False, math.inf, 0, 0
            else:
                return self._follow(scan, memory)
        if free is not None and free >= min(scan.goal_distance, scan.range_max) - 1e-6:
            self._progress(memory, scan.goal_distance)
            memory.towards = 0
            return self._towards(scan, scan.goal_heading)
        if abs(scan.goal_heading) > math.pi / 2 and free is None:  # the goal behind: face it first
            return 0.0, math.copysign(self.task.w_max, scan.goal_heading)
        endpoint = self._best_endpoint(scan, memory.towards)
        if endpoint is None:
            return self._towards(scan, scan.goal_heading)
        heuristic, direction, towards = endpoint
        memory.towards = towards
        stalled = heuristic > memory.best_heuristic + self.config.stall or memory.since_best > self.config.patience
        near = float(scan.ranges.min()) < self.config.wall_distance + self.config.lost_after
        if stalled and near:  # a local minimum: follow the outline, kept on the side away from the open one
            self._start_following(memory, -towards, pose)
            return self._follow(scan, memory)
        self._progress(memory, heuristic)
        return self._towards(scan, direction)

    @staticmethod
    def _progress(memory: BugMemory, heuristic: float) -> None:
        if heuristic < memory.best_heuristic - 0.05:
            memory.best_heuristic, memory.since_best = heuristic, 0
        else:
            memory.best_heuristic, memory.since_best = min(memory.best_heuristic, heuristic), memory.since_best + 1

    def _odometry(self, memory: BugMemory, pose) -> None:
        here = (pose[0], pose[1])
        if memory.last is not None:
            memory.driven += math.dist(here, memory.last)
        memory.last = here
        if memory.following and memory.hit is not None and memory.driven > self.config.circled_after:
            if math.dist(here, memory.hit) < self.config.back_at_hit:  # circled it: the other way round
                memory.side, memory.hit, memory.driven, memory.d_followed = -memory.side, here, 0.0, math.inf

    @staticmethod
    def _start_following(memory: BugMemory, side: int, pose) -> None:
        memory.following, memory.side = True, side
        memory.hit, memory.driven, memory.d_followed = (pose[0], pose[1]), 0.0, math.inf

    def _follow(self, scan: Scan, memory: BugMemory) -> tuple[float, float]:
        c, s = self.config, memory.side
        on_side = s * scan.angles > 0
        readings = on_side & (scan.ranges < scan.range_max - 1e-6)
        points = scan.points(returns_only=False)
        if readings.any():
            memory.d_followed = min(memory.d_followed,
                                    float(np.min(np.linalg.norm(points[readings] - scan.goal, axis=1))))  # fmt: skip
        front = self._front_clearance(scan)
        if front < c.wall_distance:  # the outline turns in front: turn away from it on the spot
            return 0.0, -s * self.task.w_max
        i = int(np.argmin(np.where(readings, scan.ranges, np.inf)))
        if not readings.any() or scan.ranges[i] > c.wall_distance + c.lost_after:
            # The outline's end passed out of view behind (what is nearest on that side now is
            # something else): round the end on a circle that clears it.
            v = 0.6 * self.task.v_max
            return v, s * min(self.task.w_max, v / (c.wall_distance + 0.25))
        tangent = scan.angles[i] - s * math.pi / 2
        error = scan.ranges[i] - c.wall_distance
        heading = tangent + s * float(np.clip(c.wall_gain * error, -0.8, 0.8))
        return self._towards(scan, wrap_angle(heading))

    # -- what the scan says ------------------------------------------------------------------

    def _safe(self) -> float:
        return self.task.collision_distance + self.config.margin

    def _free_length(self, scan: Scan) -> float | None:
        """How far the straight way towards the goal is free [m] (up to the goal or the sensor's
        range), or None where the goal is outside the field of view."""
        if scan.beam_towards(scan.goal_heading) is None:
            return None
        reach = min(scan.goal_distance, scan.range_max)
        lo, hi = 0.0, reach
        if clearance_along(scan, scan.goal_heading, reach) > self._safe():
            return reach
        for _ in range(12):  # the longest free stretch, by bisection
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if clearance_along(scan, scan.goal_heading, mid) > self._safe() else (lo, mid)
        return lo

    def _front_clearance(self, scan: Scan) -> float:
        ahead = np.abs(scan.angles) < math.radians(25)
        return float(scan.ranges[ahead].min()) if ahead.any() else scan.range_max

    def _best_endpoint(self, scan: Scan, chosen: int) -> tuple[float, float, int] | None:
        """(heuristic distance, the direction to drive, its open side: +1 left, -1 right) of the best
        end point of a visible outline, or None where nothing is seen; the side chosen before is kept
        unless the other is better by the commitment."""
        r, a = scan.ranges, scan.angles
        seen = r < scan.range_max - 1e-6
        if not seen.any():
            return None
        goal, best = scan.goal, {}
        for i in range(len(r)):
            if not seen[i]:
                continue
            for j, towards in ((i - 1, -1), (i + 1, 1)):  # towards: the free side is to the left (+1) or right
                open_side = j < 0 or j >= len(r) or not seen[j] or r[j] - r[i] > self.config.jump
                if not open_side:
                    continue
                point = r[i] * np.array([math.cos(a[i]), math.sin(a[i])])
                heuristic = float(np.linalg.norm(point) + np.linalg.norm(goal - point))
                # pass the end point with the safe distance to spare, on its open side
                direction = a[i] + towards * math.asin(min(1.0, (self._safe() + 0.1) / max(r[i], 1e-6)))
                if towards not in best or heuristic < best[towards][0]:
                    best[towards] = (heuristic, float(direction), towards)
        if not best:
            return None
        winner = min(best.values())
        if chosen in best and best[chosen][0] <= winner[0] + self.config.commitment:
            return best[chosen]
        return winner

    def _towards(self, scan: Scan, heading: float) -> tuple[float, float]:
        """Drive with this heading [rad]: turn towards it, faster the straighter and freer the way."""
        task = self.task
        w = float(np.clip(self.config.turn_gain * heading, -task.w_max, task.w_max))
        room = (self._front_clearance(scan) - task.collision_distance) / 0.6
        v = task.v_max * max(0.0, math.cos(heading)) ** 2 * float(np.clip(room, 0.15, 1.0))
        return v, w
