"""Worlds as plain Python data, and their reset message."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from fgrl.transport import msgs

Point = tuple[float, float]


@dataclass(frozen=True)
class ConvexPolygon:
    """A solid convex polygon, 3 to 8 vertices in the world frame [m]."""

    vertices: Sequence[Point]


@dataclass(frozen=True)
class ClosedLoop:
    """The closed outline of a concave body or a wall, world frame [m]."""

    vertices: Sequence[Point]


@dataclass(frozen=True)
class Circle:
    """A solid disc: centre [m] and radius [m]."""

    center: Point
    radius: float


Obstacle = ConvexPolygon | ClosedLoop | Circle


@dataclass(frozen=True)
class RobotStart:
    """Where a robot starts (x, y [m], yaw [rad]) and where its goal is [m]."""

    robot: str
    x: float
    y: float
    yaw: float
    goal: Point


@dataclass(frozen=True)
class Arena:
    """The walled rectangle of a world [m]."""

    min_x: float = 0.0
    min_y: float = 0.0
    max_x: float = 10.0
    max_y: float = 10.0


@dataclass(frozen=True)
class WorldSpec:
    """Everything a reset builds: arena, obstacles and the robots of one world."""

    robots: Sequence[RobotStart]
    obstacles: Sequence[Obstacle] = ()
    arena: Arena = field(default_factory=Arena)


def obstacle_message(o: Obstacle) -> msgs.obstacle_t:
    m = msgs.obstacle_t()
    if isinstance(o, Circle):
        m.kind, m.radius, points = msgs.obstacle_t.CIRCLE, float(o.radius), [o.center]
    elif isinstance(o, ConvexPolygon):
        m.kind, points = msgs.obstacle_t.CONVEX_POLYGON, list(o.vertices)
    elif isinstance(o, ClosedLoop):
        m.kind, points = msgs.obstacle_t.CLOSED_LOOP, list(o.vertices)
    else:
        raise TypeError(f"not an obstacle: {o!r}")
    m.num_vertices = len(points)
    m.x = [float(p[0]) for p in points]
    m.y = [float(p[1]) for p in points]
    return m


def reset_message(spec: WorldSpec, *, episode_id: int, seed: int) -> msgs.episode_reset_t:
    m = msgs.episode_reset_t()
    m.utime = int(time.time() * 1e6)
    m.episode_id = int(episode_id)
    m.seed = int(seed)
    a = spec.arena
    m.arena_min_x, m.arena_min_y, m.arena_max_x, m.arena_max_y = (
        float(a.min_x),
        float(a.min_y),
        float(a.max_x),
        float(a.max_y),
    )
    m.obstacles = [obstacle_message(o) for o in spec.obstacles]
    m.num_obstacles = len(m.obstacles)
    m.robots = []
    for r in spec.robots:
        s = msgs.robot_start_t()
        s.robot, s.x, s.y, s.yaw = r.robot, float(r.x), float(r.y), float(r.yaw)
        s.goal_x, s.goal_y = float(r.goal[0]), float(r.goal[1])
        m.robots.append(s)
    m.num_robots = len(m.robots)
    return m
