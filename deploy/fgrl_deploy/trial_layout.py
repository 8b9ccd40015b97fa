"""The field trial's layouts: the arena, each robot's start pose and goal, and every obstacle, as
data a person tapes out on a floor (`fgrl-field-trial --print-layout`) and every record keeps.

- "wide" (today's only one): the 10 m training arena, robots at opposite ends facing each other,
  goals 7.8 m away at the lower-left and upper-right corners, four discs that no straight way
  passes within 0.76 m of (only the other robot is ever near). A layout like the paper's (a few
  metres, four obstacles of different shapes on the ways) is still to be found: tried in fgrl-sim
  with models/fgrl.pt, a 3.6 m and a 5 m square with the obstacles on the ways gave no success
  in 6 robot runs each (collisions: the task's collision distance is 0.5 m), a 6 m one 2 of 4.

All positions in metres in the arena's frame (x right, y up, origin at the lower-left corner);
yaw in degrees, counter-clockwise from +x.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

from fgrl.sim.world import Circle, ConvexPolygon


@dataclass(frozen=True)
class Robot:
    """One robot's part of the trial."""

    start: tuple[float, float, float]
    """x, y [m], yaw [deg]."""
    goal: tuple[float, float]
    """x, y [m]."""


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: a disc (size: its diameter), a box (size: length along its yaw, width) or an
    equilateral triangle (size: its side), centred at (x, y), turned by yaw."""

    shape: str
    size: tuple[float, ...]
    """[m]"""
    x: float
    """[m]"""
    y: float
    """[m]"""
    yaw: float = 0.0
    """[deg]"""

    def outline(self) -> list[tuple[float, float]]:
        """Its corners in the arena [m] (a disc has none)."""
        if self.shape == "box":
            half = [(self.size[0] / 2, self.size[1] / 2)]
            local = [(sx * half[0][0], sy * half[0][1]) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        elif self.shape == "triangle":
            r = self.size[0] / math.sqrt(3)  # centre to corner
            local = [(r * math.cos(math.radians(90 + 120 * i)), r * math.sin(math.radians(90 + 120 * i)))
                     for i in range(3)]  # fmt: skip
        else:
            return []
        c, s = math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))
        return [(round(self.x + c * px - s * py, 4), round(self.y + s * px + c * py, 4)) for px, py in local]

    def sim_obstacle(self):
        if self.shape == "disc":
            return Circle((self.x, self.y), self.size[0] / 2)
        return ConvexPolygon(self.outline())


@dataclass(frozen=True)
class TrialLayout:
    name: str
    arena: tuple[float, float]
    """Width and height of the walled area [m]."""
    robots: tuple[Robot, Robot]
    obstacles: tuple[Obstacle, ...]

    def starts(self) -> list[tuple[float, float, float]]:
        """(x, y, yaw [rad]) of each robot."""
        return [(r.start[0], r.start[1], math.radians(r.start[2])) for r in self.robots]

    def goals(self) -> list[tuple[float, float]]:
        return [r.goal for r in self.robots]

    def sim_obstacles(self) -> list:
        return [o.sim_obstacle() for o in self.obstacles]

    def to_json(self) -> dict:
        """The layout as JSON values (lists, not tuples): what the records and --print-layout --json hold."""
        out = asdict(self)
        for o, obstacle in zip(out["obstacles"], self.obstacles, strict=True):
            if obstacle.outline():
                o["corners"] = obstacle.outline()
        return json.loads(json.dumps(out))

    def table(self, robot_names: list[str]) -> str:
        """What a person tapes out: the arena, the robots' marks and the obstacles."""
        w, h = self.arena
        lines = [f"layout {self.name}: a walled area {w:g} m x {h:g} m; origin at its lower-left corner, x right, "
                 "y up, yaw counter-clockwise from +x", "", "robot   start x [m]  start y [m]  heading [deg]  "
                 "goal x [m]  goal y [m]  start to goal [m]"]  # fmt: skip
        for name, r in zip(robot_names, self.robots, strict=True):
            way = math.dist(r.start[:2], r.goal)
            lines.append(f"{name:7s} {r.start[0]:11.2f}  {r.start[1]:11.2f}  {r.start[2]:13.0f}  {r.goal[0]:10.2f}  "
                         f"{r.goal[1]:10.2f}  {way:17.2f}")  # fmt: skip
        lines += ["", "obstacle  shape     size [m]        centre x [m]  centre y [m]  yaw [deg]  corners [m]"]
        for i, o in enumerate(self.obstacles, 1):
            size = f"{o.size[0]:g} x {o.size[1]:g}" if o.shape == "box" else f"{_SIZE[o.shape]} {o.size[0]:g}"
            corners = " ".join(f"({x:.2f}, {y:.2f})" for x, y in o.outline()) or "-"
            lines.append(f"{i:8d}  {o.shape:8s}  {size:14s}  {o.x:12.2f}  {o.y:12.2f}  {o.yaw:9.0f}  {corners}")
        return "\n".join(lines)


_SIZE = {"disc": "diameter", "triangle": "side"}


def _wide() -> TrialLayout:
    size, margin = 10.0, 1.5
    mid, q = size / 2, size / 4
    robots = (Robot((margin, mid, 0.0), (size - margin, size - margin)), Robot((size - margin, mid, 180.0),
                                                                               (margin, margin)))  # fmt: skip
    discs = [((mid - q * 0.6, mid + q * 0.9), 0.25), ((mid + q * 0.6, mid - q * 0.9), 0.25),
             ((mid, mid + q * 1.6), 0.2), ((mid, mid - q * 1.6), 0.2)]  # fmt: skip
    obstacles = tuple(Obstacle("disc", (2 * r,), x, y) for (x, y), r in discs)
    return TrialLayout("wide", (size, size), robots, obstacles)


LAYOUTS = {"wide": _wide()}
