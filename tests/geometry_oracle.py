"""Expected LiDAR ranges worked out from the geometry alone, for the tests."""

from __future__ import annotations

import math

from fgrl.sim.world import Circle, ClosedLoop, ConvexPolygon, WorldSpec
from fgrl.task.config import TaskConfig

SIM_RAYS_PER_BEAM = TaskConfig().rays_per_beam  # fgrl-sim's default (tests/test_sim_process.py)


def _ray_segment(ox, oy, dx, dy, ax, ay, bx, by):
    ex, ey = bx - ax, by - ay
    den = dx * ey - dy * ex
    if abs(den) < 1e-12:
        return math.inf
    t = ((ax - ox) * ey - (ay - oy) * ex) / den
    u = ((ax - ox) * dy - (ay - oy) * dx) / den
    return t if t >= 0 and -1e-12 <= u <= 1 + 1e-12 else math.inf


def _ray_circle(ox, oy, dx, dy, cx, cy, r):
    fx, fy = ox - cx, oy - cy
    b = fx * dx + fy * dy
    disc = b * b - (fx * fx + fy * fy - r * r)
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


def expected_scan(
    spec: WorldSpec,
    x,
    y,
    yaw,
    *,
    beams=24,
    fov=math.pi,
    range_max=3.5,
    other_robots=(),
    robot_radius=0.2,
    rays_per_beam=SIM_RAYS_PER_BEAM,
):
    """Each beam: the nearest hit of rays_per_beam rays spread evenly over its sector (fgrl-sim's default)."""
    a = spec.arena
    segments = [
        ((a.min_x, a.min_y), (a.max_x, a.min_y)),
        ((a.max_x, a.min_y), (a.max_x, a.max_y)),
        ((a.max_x, a.max_y), (a.min_x, a.max_y)),
        ((a.min_x, a.max_y), (a.min_x, a.min_y)),
    ]
    circles = [((rx, ry), robot_radius) for rx, ry in other_robots]
    for o in spec.obstacles:
        if isinstance(o, Circle):
            circles.append((o.center, o.radius))
        elif isinstance(o, (ConvexPolygon, ClosedLoop)):
            v = list(o.vertices)
            segments += [(v[i], v[(i + 1) % len(v)]) for i in range(len(v))]
    out = []
    spacing = fov / (beams - 1)
    for k in range(beams):
        best = range_max
        for j in range(rays_per_beam):
            angle = yaw - fov / 2 + (k + (j + 0.5) / rays_per_beam - 0.5) * spacing
            dx, dy = math.cos(angle), math.sin(angle)
            for (ax, ay), (bx, by) in segments:
                best = min(best, _ray_segment(x, y, dx, dy, ax, ay, bx, by))
            for (cx, cy), r in circles:
                best = min(best, _ray_circle(x, y, dx, dy, cx, cy, r))
        out.append(best)
    return out
