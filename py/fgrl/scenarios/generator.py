"""Layouts: a fresh, feasible obstacle placement for every episode.

Deterministic: layout i of seed s is always the same (random access, so
evaluation can give every model the same episodes). Every layout returned
keeps the scenario's clearances and has a collision-free path from the start
to its goal for a disc of radius robot.radius + robot.collision_distance; a
draw that does not is drawn again, and a scenario that cannot produce one in
placement.max_draws draws fails with the rule it could not meet.

Clearances are checked with shapely (GEOS) on the footprints rather than with
trimesh's CollisionManager on the meshes: the manager builds a BVH for every
object added, measured at 39 ms for a 30-obstacle layout against a 5 ms
budget, and only the footprint at the LiDAR height reaches the simulator. The
tests check the layouts independently with python-fcl on the meshes.
"""

from __future__ import annotations

import math
import zlib
from collections import Counter
from dataclasses import dataclass

import numpy as np
import shapely

from fgrl.scenarios.config import ObstacleGroup, Scenario, ScenarioError
from fgrl.sim.world import (
    Arena,
    Circle,
    ClosedLoop,
    ConvexPolygon,
    Obstacle,
    RobotStart,
    WorldSpec,
    reset_message,
)
from fgrl.transport import msgs

MAX_POLYGON_VERTICES = 8  # Box2D's limit; larger convex outlines go as closed loops
BUFFER_QUAD_SEGMENTS = 4  # chords per quarter circle where footprints are grown
PLACEMENT_BATCH = 8  # candidate positions drawn and pre-tested together


@dataclass(frozen=True)
class PlacedObstacle:
    """One obstacle of a layout, world frame."""

    kind: str
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    length: float  # [m]
    width: float  # [m]
    rings: tuple[np.ndarray, ...]  # footprint pieces, counter-clockwise, (n, 2) [m]
    circle: tuple[float, float, float] | None  # (cx, cy, r) when the footprint is a disc

    def sim_obstacles(self) -> list[Obstacle]:
        """What the simulator gets: circles, convex polygons, or closed loops for the rest."""
        if self.circle is not None:
            return [Circle((self.circle[0], self.circle[1]), self.circle[2])]
        out: list[Obstacle] = []
        for ring in self.rings:
            pts = [(float(px), float(py)) for px, py in ring]
            poly = shapely.Polygon(pts)
            convex = math.isclose(poly.area, poly.convex_hull.area, rel_tol=1e-9)
            out.append(ConvexPolygon(pts) if convex and len(pts) <= MAX_POLYGON_VERTICES else ClosedLoop(pts))
        return out

    def geometry(self) -> shapely.Geometry:
        return shapely.MultiPolygon([shapely.Polygon(r) for r in self.rings])

    def hull_polygon(self) -> shapely.Geometry:
        return shapely.MultiPoint(np.concatenate(self.rings)).convex_hull


@dataclass(frozen=True)
class Layout:
    """One episode's world: obstacles, the robot's start and its goal."""

    scenario: str
    seed: int  # the generator's seed
    index: int  # which layout of that seed
    sim_seed: int  # seeds the simulator's sensor noise for this episode
    start: tuple[float, float, float]  # x [m], y [m], yaw [rad]
    goal: tuple[float, float]  # [m]
    obstacles: tuple[PlacedObstacle, ...]
    arena: Arena
    draws: int  # draws it took (1 = the first was feasible)
    stream: str = "train"  # the layout stream it was drawn from (STREAMS)

    def world_spec(self, robot: str = "r0") -> WorldSpec:
        x, y, yaw = self.start
        sim = [o for p in self.obstacles for o in p.sim_obstacles()]
        return WorldSpec(robots=[RobotStart(robot, x, y, yaw, goal=self.goal)], obstacles=sim, arena=self.arena)

    def reset(self, *, robot: str = "r0", episode_id: int) -> msgs.episode_reset_t:
        """The simulator's reset message for this layout."""
        return reset_message(self.world_spec(robot), episode_id=episode_id, seed=self.sim_seed)


# -- geometry helpers (numpy) -----------------------------------------------------------


def ring_distance(px: np.ndarray, py: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """Distance from points to a closed polygon (0 inside) [m]."""
    return pieces_distance(px, py, ring, np.roll(np.arange(len(ring)), -1), np.array([0]))


def pieces_distance(px, py, pts: np.ndarray, nxt: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Distance from points to the nearest of several closed polygons (0 inside any) [m].

    pts holds every ring's vertices one ring after the other, nxt the index of
    each vertex's successor in its ring, starts where each ring begins: one
    vectorised pass for all pieces, which matters for a shelf of four legs.
    """
    a, b = pts, pts[nxt]
    ab = b - a
    apx = px[:, None] - a[None, :, 0]
    apy = py[:, None] - a[None, :, 1]
    t = np.clip((apx * ab[:, 0] + apy * ab[:, 1]) / np.maximum((ab**2).sum(axis=1), 1e-300), 0.0, 1.0)
    d2 = ((apx - t * ab[:, 0]) ** 2 + (apy - t * ab[:, 1]) ** 2).min(axis=1)
    crosses = (a[None, :, 1] > py[:, None]) != (b[None, :, 1] > py[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = (b[:, 0] - a[:, 0]) * (py[:, None] - a[:, 1]) / (b[:, 1] - a[:, 1]) + a[:, 0]
    odd = np.add.reduceat(crosses & (px[:, None] < x_at), starts, axis=1) % 2 == 1
    return np.where(odd.any(axis=1), 0.0, np.sqrt(d2))


class _Candidate:
    """An obstacle being placed: its bounding box, and (made when first needed) its
    hull, its pieces and their shapely geometry."""

    def __init__(self, footprint, scale, cos: float, sin: float, centre, lo, hi) -> None:
        self.centre, self.lo, self.hi = centre, lo, hi
        self._footprint, self._scale, self._cos, self._sin = footprint, scale, cos, sin
        self._hull = self._points = self._rings = self._hull_geom = self._geom = None

    def _place(self, local: np.ndarray) -> np.ndarray:
        x, y = local[:, 0] * self._scale[0], local[:, 1] * self._scale[1]
        return np.stack(
            [x * self._cos - y * self._sin + self.centre[0], x * self._sin + y * self._cos + self.centre[1]],
            axis=1,
        )

    @property
    def rotation(self) -> np.ndarray:
        """The matrix that turns row vectors by the candidate's yaw."""
        return np.array([[self._cos, self._sin], [-self._sin, self._cos]])

    @property
    def hull(self) -> np.ndarray:
        if self._hull is None:
            self._hull = self._place(self._footprint.hull)
        return self._hull

    @property
    def points(self) -> np.ndarray:
        """Every piece's vertices, laid end to end, in the world frame."""
        if self._points is None:
            self._points = self._place(self._footprint.points)
        return self._points

    @property
    def rings(self) -> list[np.ndarray]:
        if self._rings is None:
            self._rings = np.split(self.points, self._footprint.starts[1:])
        return self._rings

    def distance(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        fp = self._footprint
        return pieces_distance(px, py, self.points, fp.nxt, fp.starts)

    def hull_geom(self) -> shapely.Geometry:
        if self._hull_geom is None:
            self._hull_geom = shapely.Polygon(self.hull)
        return self._hull_geom

    def geom(self) -> shapely.Geometry:
        if self._geom is None:
            self._geom = shapely.MultiPolygon([shapely.Polygon(r) for r in self.rings])
        return self._geom

    def closer_than(self, other: _Candidate, clearance: float) -> bool:
        """Whether the two footprints come closer than clearance (bounding boxes already do)."""
        if shapely.distance(self.hull_geom(), other.hull_geom()) >= clearance:
            return False
        return shapely.distance(self.geom(), other.geom()) < clearance


STREAMS = ("train", "eval")
"""The layout streams, by purpose. A training environment draws from "train" only and the
evaluator from "eval" by default, so no seed of one can give a layout of the other: the eval
stream's generator keys carry a tag the train stream's never do."""
_EVAL_TAG = zlib.crc32(b"fgrl evaluation layouts")


class LayoutGenerator:
    """Draws layouts of one scenario for one seed of one stream (STREAMS)."""

    def __init__(self, scenario: Scenario, *, seed: int = 0, stream: str = "train") -> None:
        if stream not in STREAMS:
            raise ValueError(f"layout stream must be one of {', '.join(STREAMS)}, got {stream!r}")
        self.scenario = scenario
        self.seed = int(seed)
        self.stream = stream
        self._next = 0
        s = scenario
        c = s.path_clearance
        self._inner = shapely.box(c, c, s.arena.width - c, s.arena.height - c)
        self._points = np.array([s.start, *s.goal_points], dtype=float)
        self._point_clearance = np.array(
            [s.placement.start_clearance] + [s.placement.goal_clearance] * len(s.goal_points)
        )

    def __iter__(self):
        return self

    def __next__(self) -> Layout:
        layout = self.layout(self._next)
        self._next += 1
        return layout

    def layout(self, index: int) -> Layout:
        s = self.scenario
        # The scenario's name is part of the stream: env1 and env2 of one seed differ. The train
        # stream's key is what every layout was drawn with before streams existed.
        key = [self.seed, int(index), zlib.crc32(s.name.encode())]
        rng = np.random.default_rng(key if self.stream == "train" else [*key, _EVAL_TAG])
        goal = s.goal_points[int(rng.integers(len(s.goal_points)))]
        yaw = s.robot.start_yaw if s.robot.start_yaw is not None else float(rng.uniform(-math.pi, math.pi))
        sim_seed = int(rng.integers(0, 2**62))
        failures: Counter[str] = Counter()
        for draw in range(1, s.placement.max_draws + 1):
            placed = self._place_all(rng, failures)
            if placed is None:
                continue
            if not self.path_exists(placed, goal):
                failures["no collision-free path from the start to the goal"] += 1
                continue
            return Layout(
                s.name,
                self.seed,
                int(index),
                sim_seed,
                (*s.start, yaw),
                goal,
                tuple(placed),
                Arena(0.0, 0.0, s.arena.width, s.arena.height),
                draw,
                self.stream,
            )
        rule, times = failures.most_common(1)[0]
        where = s.path or s.name
        raise ScenarioError(
            f"{where}: no feasible layout in {s.placement.max_draws} draws "
            f"(seed {self.seed}, layout {index}); the rule that failed most often ({times} times): {rule}"
        )

    # -- placement ------------------------------------------------------------------------

    def _place_all(self, rng: np.random.Generator, failures: Counter) -> list[PlacedObstacle] | None:
        placed: list[PlacedObstacle] = []
        candidates: list[_Candidate] = []
        for g_i, group in enumerate(self.scenario.obstacles):
            n = int(rng.integers(group.count[0], group.count[1] + 1))
            if n and not self._place_group(rng, group, n, g_i, candidates, placed, failures):
                return None
        return placed

    def _draw_pool(self, rng, group: ObstacleGroup, k: int, placed: list[_Candidate]) -> dict:
        """k candidate placements of one group, with their cheap tests done at once.

        The tests (fits inside the walls; bounding box against the start, the goals
        and every obstacle placed so far) are vectorised over the pool; a candidate
        gets the exact, per-candidate tests only where a bounding box says it must.
        """
        s, p = self.scenario, self.scenario.placement
        fp = group.footprint
        w, h, wc = s.arena.width, s.arena.height, p.wall_clearance
        circular = fp.circular and group.width is None
        # The section is a polygon inscribed in a disc; the tests use one that
        # circumscribes it, so they never let the true disc break a clearance.
        inflate = 1.0 / math.cos(math.pi / len(fp.pieces[0])) if circular else 1.0
        length = rng.uniform(*group.length, size=k)
        width = rng.uniform(*group.width, size=k) if group.width else length
        yaw = rng.uniform(0.0, math.pi, size=k)
        u = rng.random((k, 2))
        sx, sy = length / fp.extent[0] * inflate, width / fp.extent[1] * inflate
        cos, sin = np.cos(yaw), np.sin(yaw)
        hx, hy = fp.hull[None, :, 0] * sx[:, None], fp.hull[None, :, 1] * sy[:, None]
        rx, ry = hx * cos[:, None] - hy * sin[:, None], hx * sin[:, None] + hy * cos[:, None]
        lo = np.stack([rx.min(axis=1), ry.min(axis=1)], axis=1)
        hi = np.stack([rx.max(axis=1), ry.max(axis=1)], axis=1)
        # Uniform over the positions where it fits inside the walls: the same
        # distribution as drawing over the whole arena and rejecting, without the waste.
        span_lo = wc - lo
        span_hi = np.array([w - wc, h - wc]) - hi
        fits = (span_lo <= span_hi).all(axis=1)
        centre = span_lo + u * (span_hi - span_lo)
        lo, hi = lo + centre, hi + centre
        pts = self._points
        dx = np.maximum(np.maximum(lo[:, None, 0] - pts[None, :, 0], pts[None, :, 0] - hi[:, None, 0]), 0.0)
        dy = np.maximum(np.maximum(lo[:, None, 1] - pts[None, :, 1], pts[None, :, 1] - hi[:, None, 1]), 0.0)
        pool = {
            "length": length, "width": width, "yaw": yaw, "sx": sx, "sy": sy, "cos": cos, "sin": sin,
            "lo": lo, "hi": hi, "fits": fits, "centre": centre,
            "point_close": self._hull_point_close(rx + centre[:, :1], ry + centre[:, 1:], dx, dy),
            "known": len(placed), "obstacle_close": None,
        }  # fmt: skip
        if placed:
            p_lo = np.array([c.lo for c in placed])
            p_hi = np.array([c.hi for c in placed])
            gx = np.maximum(np.maximum(p_lo[None, :, 0] - hi[:, None, 0], lo[:, None, 0] - p_hi[None, :, 0]), 0)
            gy = np.maximum(np.maximum(p_lo[None, :, 1] - hi[:, None, 1], lo[:, None, 1] - p_hi[None, :, 1]), 0)
            pool["obstacle_close"] = gx * gx + gy * gy < p.obstacle_clearance**2
        return pool

    def _place_group(self, rng, group: ObstacleGroup, n: int, g_i: int, candidates, placed, failures) -> bool:
        """Places n obstacles of one group; False (and the rule that failed) if one cannot be."""
        p = self.scenario.placement
        fp = group.footprint
        circular = fp.circular and group.width is None
        clear2 = p.obstacle_clearance**2
        pool, used = self._draw_pool(rng, group, n * PLACEMENT_BATCH, candidates), 0
        for _ in range(n):
            last_rule = ""
            for _try in range(p.max_tries_per_obstacle):
                if used == len(pool["fits"]):
                    pool, used = self._draw_pool(rng, group, PLACEMENT_BATCH, candidates), 0
                i = used
                used += 1
                if not pool["fits"][i]:
                    last_rule = f"inside the arena with wall_clearance {p.wall_clearance} m"
                    continue
                x, y = float(pool["centre"][i, 0]), float(pool["centre"][i, 1])
                lo, hi = pool["lo"][i], pool["hi"][i]
                cand = _Candidate(fp, (pool["sx"][i], pool["sy"][i]), pool["cos"][i], pool["sin"][i], (x, y), lo, hi)
                broken = np.flatnonzero(pool["point_close"][i])
                if broken.size:
                    name = "start_clearance" if broken[0] == 0 else "goal_clearance"
                    last_rule = f"{name} {getattr(p, name)} m"
                    continue
                known = pool["known"]
                near = list(np.flatnonzero(pool["obstacle_close"][i])) if known else []
                for j in range(known, len(candidates)):  # placed after the pool was drawn
                    o = candidates[j]
                    gx = max(o.lo[0] - hi[0], lo[0] - o.hi[0], 0.0)
                    gy = max(o.lo[1] - hi[1], lo[1] - o.hi[1], 0.0)
                    if gx * gx + gy * gy < clear2:
                        near.append(j)
                if any(cand.closer_than(candidates[j], p.obstacle_clearance) for j in near):
                    last_rule = f"obstacle_clearance {p.obstacle_clearance} m"
                    continue
                candidates.append(cand)
                length = float(pool["length"][i])
                rings, circle = tuple(cand.rings), None
                if circular:
                    circle = (x, y, length / 2)
                    true_size = length / fp.extent[0]
                    rings = tuple((piece * true_size) @ cand.rotation + (x, y) for piece in fp.pieces)
                placed.append(
                    PlacedObstacle(
                        group.kind,
                        x,
                        y,
                        float(pool["yaw"][i]),
                        length,
                        float(pool["width"][i]),
                        rings,
                        circle,
                    )
                )
                break
            else:
                failures[f"obstacles[{g_i}] ({group.kind}): {last_rule or 'placement'}"] += 1
                return False
        return True

    def _hull_point_close(self, hx: np.ndarray, hy: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """(pool, points): whether each candidate's convex hull comes nearer a point than its clearance.

        The start and the goals keep their clearance from each obstacle's convex hull, not
        only from its pieces: no robot starts under a shelf or inside a U. hx, hy are the
        hulls' vertices (pool, n), counter-clockwise; dx, dy the points' distances to the
        bounding boxes, which rule most pairs out first.
        """
        need = self._point_clearance[None, :]
        close = dx * dx + dy * dy < need**2
        if not close.any():
            return close
        ax, ay = hx[:, :, None], hy[:, :, None]  # (pool, n, 1)
        ex, ey = np.roll(hx, -1, axis=1)[:, :, None] - ax, np.roll(hy, -1, axis=1)[:, :, None] - ay
        px, py = self._points[None, None, :, 0] - ax, self._points[None, None, :, 1] - ay  # (pool, n, points)
        t = np.clip((px * ex + py * ey) / np.maximum(ex * ex + ey * ey, 1e-300), 0.0, 1.0)
        d2 = ((px - t * ex) ** 2 + (py - t * ey) ** 2).min(axis=1)
        inside = (ex * py - ey * px >= 0.0).all(axis=1)
        return close & (inside | (d2 < need**2))

    # -- feasibility ----------------------------------------------------------------------

    def path_exists(self, placed: list[PlacedObstacle], goal: tuple[float, float]) -> bool:
        """Whether a disc of radius path_clearance can go from the start to the goal.

        Exact geometry: the free space is the arena shrunk by the clearance minus
        every footprint grown by it, and the start and the goal must lie in one
        piece of it. Buffers approximate round corners by chords inside the true
        circle, so they grow by the clearance over cos(pi / 4q): never too little.
        """
        c = self.scenario.path_clearance
        grow = c / math.cos(math.pi / (4 * BUFFER_QUAD_SEGMENTS))
        hulls = [ob.hull_polygon() for ob in placed]
        # Most layouts leave the straight line free: then there is nothing more to ask.
        line = shapely.LineString([self.scenario.start, goal])
        if not hulls or float(shapely.distance(line, hulls).min()) >= grow:
            return True
        # Each obstacle stands for the convex hull of its pieces: the hull holds them,
        # so this can only call a layout infeasible that is not, never the other way
        # round (a disc this wide cannot pass between a shelf's legs or into a U anyway).
        grown = shapely.buffer(hulls, grow, quad_segs=BUFFER_QUAD_SEGMENTS)
        free = shapely.difference(self._inner, shapely.union_all(grown))
        start, end = shapely.Point(self.scenario.start), shapely.Point(goal)
        for part in getattr(free, "geoms", [free]):
            if part.contains(start):
                return bool(part.contains(end))
        return False
