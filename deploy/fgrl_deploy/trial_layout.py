"""The field trial's layouts: the arena, each robot's start pose and goal, and every obstacle, as
data a person tapes out on a floor (`fgrl-field-trial --print-layout`) and every record keeps.

- "paper" (the default): the paper's trial (its section 4.5) as far as its text gives it: two
  robots at opposite ends of a walled map, facing each other; goals at its lower-left and
  upper-right corners, so each robot's way runs beside the other's (each a moving obstacle for
  the other); four obstacles of different shapes on those ways. A 6 m square with ways of
  4.47 m (the paper's 11.89 s at a Burger's 0.22 m/s is about 2.6 m): smaller ones were tried in
  fgrl-sim with models/fgrl.pt and failed (a 3.6 m square and a 5 m one with the obstacles on
  the straight ways: collisions of every robot run; the task's collision distance is 0.5 m).
- "wide": the trial before it, in the 10 m training arena: goals 7.8 m away, four discs that no
  straight way passes within 0.76 m of (only the other robot is ever near).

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
            hx, hy = self.size[0] / 2, self.size[1] / 2
            local = [(sx * hx, sy * hy) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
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


def _paper() -> TrialLayout:
    robots = (Robot((1.0, 3.0, 0.0), (5.0, 5.0)), Robot((5.0, 3.0, 180.0), (1.0, 1.0)))
    # A third and two thirds along each straight way, 0.35 m off it towards the other way:
    # driven straight, each robot would come within the collision distance of every one.
    obstacles = (
        Obstacle("disc", (0.2,), 2.4, 3.35),  # a bin on robot A's way
        Obstacle("box", (0.3, 0.3), 3.72, 4.01, 20.0),  # a carton further on it
        Obstacle("box", (0.5, 0.12), 3.6, 2.65, 60.0),  # a board on robot B's way
        Obstacle("triangle", (0.35,), 2.28, 1.99),  # a wedge further on it
    )
    return TrialLayout("paper", (6.0, 6.0), robots, obstacles)


LAYOUTS = {"paper": _paper(), "wide": _wide()}
