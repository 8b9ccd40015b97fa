"""Scenario files: what a user writes, read strictly.

A scenario is a TOML file. Every key is checked: an unknown key, a wrong type,
a negative size or a mesh that does not load fails with the file and the field
named, before any process starts. Defaults live here and nowhere else.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import fgrl.scenarios.shapes as shapes


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class ArenaConfig:
    """The walled rectangle, its lower-left corner at the origin."""

    width: float = 10.0
    """Extent along x [m]."""
    height: float = 10.0
    """Extent along y [m]."""


@dataclass(frozen=True)
class RobotConfig:
    """The robot as the generator sees it: where it starts and what it must clear."""

    start: tuple[float, float] | None = None
    """Start position [m]; default: the arena's centre."""
    start_yaw: float | None = None
    """Start heading [rad]; default (none): uniform in [-pi, pi) per episode."""
    radius: float = 0.2
    """Robot radius [m] (the simulator's profile must match)."""
    collision_distance: float = 0.5
    """d_lim: a LiDAR reading at or below this is a collision [m]."""
    lidar_height: float = 0.17
    """Height of the LiDAR's scanning plane above the floor [m]; footprints are cut there."""


@dataclass(frozen=True)
class GoalConfig:
    """The goal set; each episode draws one goal uniformly from it."""

    corner_margin: float = 1.5
    """Goals at the four corners, this far from both walls [m] (when points is empty).
    1.5 = 2 d_lim + the arrival distance: the whole arrival disc lies outside the walls'
    near-obstacle band of eq. 5 (readings <= 1 m cost 25 to 212 per step). At 1.0 m every
    way into the goal but the exact diagonal crosses that band, and TD3 learns to stay out."""
    points: tuple[tuple[float, float], ...] = ()
    """Explicit goal positions [m]; replaces the corners."""


@dataclass(frozen=True)
class PlacementConfig:
    """Rules every obstacle placement keeps."""

    start_clearance: float = 1.5
    """Least distance from the start position to any obstacle [m]. Above 2 d_lim = 1 m, so
    no episode starts inside eq. 5's near-obstacle band, where escaping costs more than crashing."""
    goal_clearance: float = 1.5
    """Least distance from every goal to any obstacle [m]: the arrival disc stays out of the band."""
    obstacle_clearance: float = 0.3
    """Least distance between two obstacles [m]."""
    wall_clearance: float = 0.0
    """Least distance from an obstacle to the arena walls [m]."""
    max_tries_per_obstacle: int = 100
    """Positions tried for one obstacle before the draw is given up."""
    max_draws: int = 200
    """Layouts drawn before the scenario is declared unable to produce a feasible one."""


@dataclass(frozen=True)
class ObstacleGroup:
    """Obstacles of one shape: how many and how big."""

    kind: str
    """Name of the shape (a built-in shape's name, or the mesh file's stem)."""
    count: tuple[int, int]
    """Number per layout, drawn uniformly from [min, max]."""
    length: tuple[float, float]
    """Extent of the bounding box along the shape's own x [m], drawn uniformly."""
    width: tuple[float, float] | None
    """Extent along its own y [m]; None: the same as the drawn length (even scaling)."""
    footprint: shapes.Footprint = field(repr=False, compare=False)
    """The shape's cross-section at the LiDAR height, in its own frame."""
    source: str = ""
    """Where the shape comes from: a built-in shape's name or the mesh file's path."""
    mesh_path: Path | None = None
    """The mesh file, when the shape is not built in."""


@dataclass(frozen=True)
class Scenario:
    """One environment: arena, robot, goals, placement rules and obstacle groups."""

    name: str
    description: str
    familiar: bool
    arena: ArenaConfig
    robot: RobotConfig
    goals: GoalConfig
    placement: PlacementConfig
    obstacles: tuple[ObstacleGroup, ...]
    path: Path | None = None

    @property
    def start(self) -> tuple[float, float]:
        if self.robot.start is not None:
            return self.robot.start
        return (self.arena.width / 2, self.arena.height / 2)

    @property
    def goal_points(self) -> tuple[tuple[float, float], ...]:
        if self.goals.points:
            return self.goals.points
        m, w, h = self.goals.corner_margin, self.arena.width, self.arena.height
        return ((m, m), (w - m, m), (m, h - m), (w - m, h - m))

    @property
    def path_clearance(self) -> float:
        """What the robot's centre must keep from obstacles along a feasible path [m]."""
        return self.robot.radius + self.robot.collision_distance

    @property
    def kinds(self) -> frozenset[str]:
        return frozenset(g.kind for g in self.obstacles)


# -- reading --------------------------------------------------------------------------


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {problem}")

    def table(self, data: dict, key: str, allowed: set[str]) -> dict:
        value = data.get(key, {})
        if not isinstance(value, dict):
            raise self.fail(key, f"must be a table, got {type(value).__name__}")
        for k in value:
            if k not in allowed:
                raise self.fail(f"{key}.{k}", f"unknown key (known: {', '.join(sorted(allowed))})")
        return value

    def number(self, t: dict, key: str, where: str, default: float, *, low=None, high=None, strict_low=False) -> float:
        if key not in t:
            return default
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(f"{where}.{key}", f"must be a finite number, got {v!r}")
        v = float(v)
        if low is not None and (v < low or (strict_low and v == low)):
            raise self.fail(f"{where}.{key}", f"must be {'>' if strict_low else '>='} {low}, got {v}")
        if high is not None and v > high:
            raise self.fail(f"{where}.{key}", f"must be <= {high}, got {v}")
        return v

    def integer(self, t: dict, key: str, where: str, default: int, *, low: int = 0) -> int:
        if key not in t:
            return default
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(f"{where}.{key}", f"must be an integer, got {v!r}")
        if v < low:
            raise self.fail(f"{where}.{key}", f"must be >= {low}, got {v}")
        return v

    def point(self, v: Any, where: str) -> tuple[float, float]:
        if (
            not isinstance(v, list)
            or len(v) != 2
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
        ):
            raise self.fail(where, f"must be [x, y] in metres, got {v!r}")
        return (float(v[0]), float(v[1]))

    def size_range(self, v: Any, where: str) -> tuple[float, float]:
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v, v]
        lo, hi = self.point(v, where)
        if lo <= 0 or hi < lo:
            raise self.fail(where, f"must be positive with min <= max, got {[lo, hi]}")
        return (lo, hi)

    def count_range(self, v: Any, where: str) -> tuple[int, int]:
        if isinstance(v, int) and not isinstance(v, bool):
            v = [v, v]
        if not (isinstance(v, list) and len(v) == 2 and all(isinstance(c, int) and not isinstance(c, bool) for c in v)):
            raise self.fail(where, f"must be an integer or [min, max], got {v!r}")
        if v[0] < 0 or v[1] < v[0] or v[1] > 500:
            raise self.fail(where, f"must satisfy 0 <= min <= max <= 500, got {v}")
        return (v[0], v[1])


_TOP = {"name", "description", "familiar", "arena", "robot", "goals", "placement", "obstacles"}
_GROUP = {"shape", "mesh", "kind", "count", "size", "length", "width"}


def parse_scenario(data: dict, *, source: str, base_dir: Path | None = None) -> Scenario:
    r = _Reader(source)
    for k in data:
        if k not in _TOP:
            raise r.fail(k, f"unknown key (known: {', '.join(sorted(_TOP))})")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise r.fail("name", "must be a non-empty string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", "must be a string")
    familiar = data.get("familiar", True)
    if not isinstance(familiar, bool):
        raise r.fail("familiar", "must be true or false")
    a = r.table(data, "arena", {"width", "height"})
    arena = ArenaConfig(
        width=r.number(a, "width", "arena", 10.0, low=1.0, high=1000.0),
        height=r.number(a, "height", "arena", 10.0, low=1.0, high=1000.0),
    )
    robot, goals, placement = _robot(r, data), _goals(r, data), _placement(r, data)
    groups_data = data.get("obstacles", [])
    if not isinstance(groups_data, list):
        raise r.fail("obstacles", "must be an array of tables ([[obstacles]])")
    groups = tuple(_group(r, gd, f"obstacles[{i}]", robot.lidar_height, base_dir) for i, gd in enumerate(groups_data))
    scenario = Scenario(name, description, familiar, arena, robot, goals, placement, groups)
    _check_reachable(r, scenario)
    return scenario


def _robot(r: _Reader, data: dict) -> RobotConfig:
    t = r.table(data, "robot", {"start", "start_yaw", "radius", "collision_distance", "lidar_height"})
    return RobotConfig(
        start=r.point(t["start"], "robot.start") if "start" in t else None,
        start_yaw=r.number(t, "start_yaw", "robot", 0.0) if "start_yaw" in t else None,
        radius=r.number(t, "radius", "robot", 0.2, low=0.0, strict_low=True, high=5.0),
        collision_distance=r.number(t, "collision_distance", "robot", 0.5, low=0.0, high=10.0),
        lidar_height=r.number(t, "lidar_height", "robot", 0.17, low=0.0, strict_low=True, high=10.0),
    )


def _goals(r: _Reader, data: dict) -> GoalConfig:
    g = r.table(data, "goals", {"corner_margin", "points"})
    points = g.get("points", [])
    if not isinstance(points, list):
        raise r.fail("goals.points", "must be a list of [x, y]")
    return GoalConfig(
        corner_margin=r.number(g, "corner_margin", "goals", GoalConfig.corner_margin, low=0.0, strict_low=True),
        points=tuple(r.point(p, f"goals.points[{i}]") for i, p in enumerate(points)),
    )


def _placement(r: _Reader, data: dict) -> PlacementConfig:
    keys = {"start_clearance", "goal_clearance", "obstacle_clearance", "wall_clearance", "max_tries_per_obstacle",
            "max_draws"}  # fmt: skip
    p = r.table(data, "placement", keys)
    return PlacementConfig(
        start_clearance=r.number(p, "start_clearance", "placement", PlacementConfig.start_clearance, low=0.0),
        goal_clearance=r.number(p, "goal_clearance", "placement", PlacementConfig.goal_clearance, low=0.0),
        obstacle_clearance=r.number(p, "obstacle_clearance", "placement", 0.3, low=0.0),
        wall_clearance=r.number(p, "wall_clearance", "placement", 0.0, low=0.0),
        max_tries_per_obstacle=r.integer(p, "max_tries_per_obstacle", "placement", 100, low=1),
        max_draws=r.integer(p, "max_draws", "placement", 200, low=1),
    )


def _footprint(r: _Reader, gd: dict, where: str, height: float, base_dir: Path | None):
    """(kind, footprint at the LiDAR's height, mesh path or None) of a group's shape or mesh."""
    if "shape" in gd:
        shape = gd["shape"]
        if shape not in shapes.BUILTIN:
            raise r.fail(f"{where}.shape", f"unknown shape {shape!r} (built in: {', '.join(shapes.BUILTIN)})")
        return shape, shapes.builtin_footprint(shape, height), None
    if not isinstance(gd["mesh"], str):
        raise r.fail(f"{where}.mesh", "must be a file path")
    mesh_path = Path(gd["mesh"])
    if not mesh_path.is_absolute():
        mesh_path = (base_dir or Path.cwd()) / mesh_path
    if not mesh_path.is_file():
        raise r.fail(f"{where}.mesh", f"no such file: {mesh_path}")
    try:
        fp = shapes.file_footprint(str(mesh_path), height, mesh_path.stat().st_mtime)
    except shapes.ShapeError as exc:
        raise r.fail(f"{where}.mesh", str(exc)) from exc
    return mesh_path.stem, fp, mesh_path


def _group(r: _Reader, gd: Any, where: str, height: float, base_dir: Path | None) -> ObstacleGroup:
    if not isinstance(gd, dict):
        raise r.fail(where, "must be a table")
    for k in gd:
        if k not in _GROUP:
            raise r.fail(f"{where}.{k}", f"unknown key (known: {', '.join(sorted(_GROUP))})")
    if ("shape" in gd) == ("mesh" in gd):
        raise r.fail(where, "needs exactly one of shape (built in) or mesh (a file)")
    kind, fp, mesh_path = _footprint(r, gd, where, height, base_dir)
    if "kind" in gd:
        if not isinstance(gd["kind"], str) or not gd["kind"]:
            raise r.fail(f"{where}.kind", "must be a non-empty string")
        kind = gd["kind"]
    if fp.empty:
        raise r.fail(where, f"shape {kind!r} has no cross-section at the LiDAR height {height} m (it is invisible)")
    if "count" not in gd:
        raise r.fail(f"{where}.count", "is required")
    count = r.count_range(gd["count"], f"{where}.count")
    if "size" in gd and ("length" in gd or "width" in gd):
        raise r.fail(where, "give either size (even scaling) or length and width")
    if "size" in gd:
        length, width = r.size_range(gd["size"], f"{where}.size"), None
    elif "length" in gd and "width" in gd:
        length = r.size_range(gd["length"], f"{where}.length")
        width = r.size_range(gd["width"], f"{where}.width")
    else:
        raise r.fail(where, "needs size, or length and width [m]")
    return ObstacleGroup(kind, count, length, width, fp, gd.get("shape") or str(mesh_path), mesh_path)


def _check_reachable(r: _Reader, s: Scenario) -> None:
    """Rules that no draw can meet, caught before any drawing."""
    w, h = s.arena.width, s.arena.height
    sx, sy = s.start
    c = s.path_clearance
    if not (c <= sx <= w - c and c <= sy <= h - c):
        raise r.fail("robot.start", f"{s.start} is closer than radius + collision_distance ({c} m) to a wall")
    for i, (gx, gy) in enumerate(s.goal_points):
        if not (c <= gx <= w - c and c <= gy <= h - c):
            where = f"goals.points[{i}]" if s.goals.points else "goals.corner_margin"
            raise r.fail(where, f"goal {(gx, gy)} is closer than radius + collision_distance ({c} m) to a wall")
    for g_i, g in enumerate(s.obstacles):
        longest = max(g.length[0], g.width[0] if g.width else g.length[0])
        if longest + 2 * s.placement.wall_clearance > min(w, h) * math.sqrt(2):
            raise r.fail(f"obstacles[{g_i}]", f"{g.kind} does not fit in the arena with the wall clearance")


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None
    s = parse_scenario(data, source=str(path), base_dir=path.parent)
    return dataclasses.replace(s, path=path)
