"""How far a layout makes the robot go round: its shortest way to the goal against the straight line.

A memoryless policy that sees the front half-plane heads for the goal unless an obstacle is in
the way; a layout whose only way to the goal starts by going away from it asks for more than
that. detour_ratio measures it: the shortest path of the robot's centre from the start to the
goal keeping `clearance` from every obstacle piece and wall, over the straight distance (1 when
the straight line is free).

The path is a shortest path on a grid of `cell` metres with 16 neighbours per cell (the
8 neighbours and the knight's moves), whose lengths are at most 2.8% longer than the Euclidean ones
in any direction (exact at 0, 26.6, 45 degrees and their mirror images; the corner goals of
the shipped scenarios lie at 45 degrees from the start). Why a grid and not a visibility
graph over the grown obstacles: the grown shapes of env6's shelves and racks are unions of
rounded pieces with hundreds of vertices, where a grid's cost does not depend on the shapes
(about 0.1 s per layout at 5 cm, scipy's Dijkstra over fgrl.gridgraph's graph).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from fgrl.gridgraph import grid_graph
from fgrl.scenarios.generator import Layout


def free_cells(layout: Layout, clearance: float, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell centres (x, y: (nx, ny) each) and whether each is more than `clearance` from every
    obstacle piece and wall."""
    a = layout.arena
    xs = np.arange(a.min_x + cell / 2, a.max_x, cell)
    ys = np.arange(a.min_y + cell / 2, a.max_y, cell)
    x, y = np.meshgrid(xs, ys, indexing="ij")
    to_wall = np.minimum(np.minimum(x - a.min_x, a.max_x - x), np.minimum(y - a.min_y, a.max_y - y))
    if not layout.obstacles:
        return x, y, to_wall > clearance
    pieces = shapely.union_all([ob.geometry() for ob in layout.obstacles])
    occupied = shapely.contains_xy(pieces, x, y)
    # The raster's distance transform is off by up to a cell either way (a thin piece can miss
    # every cell centre); within two cells of the clearance the exact distance decides.
    to_obstacle = ndimage.distance_transform_edt(~occupied) * cell
    near = ~occupied & (to_obstacle < clearance + 2 * cell)
    to_obstacle[near] = shapely.distance(shapely.points(x[near], y[near]), pieces)
    to_obstacle[occupied] = 0.0
    return x, y, np.minimum(to_obstacle, to_wall) > clearance


def _cell_of(layout: Layout, shape: tuple[int, int], cell: float, px: float, py: float) -> tuple[int, int]:
    """The grid cell holding a point (the nearest edge cell for one outside the arena)."""
    i = min(max(int((px - layout.arena.min_x) / cell), 0), shape[0] - 1)
    j = min(max(int((py - layout.arena.min_y) / cell), 0), shape[1] - 1)
    return i, j


def shortest_way(layout: Layout, clearance: float, *, cell: float = 0.05) -> tuple[float, np.ndarray | None]:
    """The shortest way of the robot's centre from the start to the goal keeping `clearance` [m]
    from every obstacle piece and wall, on the grid: its length and its cell centres from the
    start's to the goal's ((n, 2) [m]); (inf, None) when there is none at that clearance (or the
    start or the goal is closer than it to something)."""
    x, y, free = free_cells(layout, clearance, cell)
    graph, index = grid_graph(free, cell)
    start = int(index[_cell_of(layout, free.shape, cell, *layout.start[:2])])
    goal = int(index[_cell_of(layout, free.shape, cell, *layout.goal)])
    if start < 0 or goal < 0:
        return math.inf, None
    distances, previous = dijkstra(graph.tocsr(), directed=False, indices=start, return_predecessors=True)
    if math.isinf(distances[goal]):
        return math.inf, None
    chain = [goal]
    while chain[-1] != start:
        chain.append(int(previous[chain[-1]]))
    centres = np.stack([x[free], y[free]], axis=1)
    return float(distances[goal]), centres[chain[::-1]]


class DistanceField:
    """The length of the shortest way to a layout's goal from any point of its arena [m]: on
    shortest_way's grid, from the goal, interpolated bilinearly between cell centres.
    A point where no such way starts (closer than the clearance to something, or in a pocket
    cut off from the goal) takes the nearest cell's that has one, plus the straight distance to
    that cell: the field is continuous everywhere, so its differences along a robot's track
    stay small. Where the straight line to the goal keeps clear the field is the straight distance
    to within the grid's 2.8% (its steepest way down then points up to 13 degrees off the goal's
    direction, costing at most 2.7% of the progress of a step straight at it)."""

    def __init__(self, layout: Layout, clearance: float, *, cell: float = 0.05) -> None:
        x, y, free = free_cells(layout, clearance, cell)
        graph, index = grid_graph(free, cell)
        self._origin = (float(x[0, 0]), float(y[0, 0]))
        self._cell = cell
        # The way starts at the goal itself, not at its cell's centre: a node of its own, joined
        # straight to the free cells within three cells of it (their line to it keeps clear
        # when they are free and the goal is).
        gx, gy = layout.goal
        near = free & (np.hypot(x - gx, y - gy) <= 3 * cell)
        field = np.full(free.shape, np.inf)
        if near.any():
            n = graph.shape[0]
            ends = index[near]
            rows = np.concatenate([graph.row, np.full(ends.size, n)])
            cols = np.concatenate([graph.col, ends])
            # + 1e-9: a sparse graph drops an edge of length 0 (a cell centre on the goal itself)
            lengths = np.concatenate([graph.data, np.hypot(x[near] - gx, y[near] - gy) + 1e-9])
            graph = coo_matrix((lengths, (rows, cols)), shape=(n + 1, n + 1)).tocsr()
            field[free] = dijkstra(graph, directed=False, indices=n)[:n]
        reachable = np.isfinite(field)
        self.reachable = bool(reachable.any())
        if not self.reachable:  # no way at all at this clearance: the straight distance
            field = np.hypot(x - layout.goal[0], y - layout.goal[1])
        elif not reachable.all():
            gap, (ni, nj) = ndimage.distance_transform_edt(~reachable, return_indices=True)
            field = np.where(reachable, field, field[ni, nj] + gap * cell)
        self.field = field

    def __call__(self, px: float, py: float) -> float:
        fi = (px - self._origin[0]) / self._cell
        fj = (py - self._origin[1]) / self._cell
        nx, ny = self.field.shape
        fi = min(max(fi, 0.0), nx - 1.0)
        fj = min(max(fj, 0.0), ny - 1.0)
        i, j = min(int(fi), nx - 2), min(int(fj), ny - 2)
        a, b = fi - i, fj - j
        f = self.field
        return float(
            (1 - a) * ((1 - b) * f[i, j] + b * f[i, j + 1]) + a * ((1 - b) * f[i + 1, j] + b * f[i + 1, j + 1])
        )


def shortest_path_length(layout: Layout, clearance: float, *, cell: float = 0.05) -> float:
    """shortest_way's length alone [m] (inf: no way at that clearance)."""
    return shortest_way(layout, clearance, cell=cell)[0]


def detour_ratio(layout: Layout, clearance: float, *, cell: float = 0.05) -> float:
    """shortest_path_length over the straight distance from the start to the goal (>= 1; inf: no way).
    Where the grid finds no way, a grid 2.5 times finer looks again: a passage only just as wide
    as the clearance holds no cell centre of the coarse one (the generator lets such a passage
    through, its check being exact)."""
    return ratio_of(layout, way_with_refinement(layout, clearance, cell=cell)[0])


def ratio_of(layout: Layout, length: float) -> float:
    """A way's length [m] over the layout's straight distance from the start to the goal (>= 1)."""
    # On the grid a free straight line can come out a hair longer or shorter than itself.
    return max(1.0, length / math.dist(layout.start[:2], layout.goal))


def way_with_refinement(layout: Layout, clearance: float, *, cell: float = 0.05) -> tuple[float, np.ndarray | None]:
    """shortest_way, and on a grid 2.5 times finer where it finds none (see detour_ratio)."""
    length, way = shortest_way(layout, clearance, cell=cell)
    return (length, way) if way is not None else shortest_way(layout, clearance, cell=cell / 2.5)


METHOD = "grid16-exact-near-refined/1"
"""How detour ratios are computed (kept beside cached ratios: another method's are computed again)."""

DETOUR_BINS = (1.0, 1.05, 1.2, 1.5, 2.0)
"""Lower edges of the detour classes fgrl-scenario detours reports (the last is open)."""


def detour_bin(ratio: float) -> int:
    """Which of DETOUR_BINS a ratio falls in."""
    return max(k for k, lo in enumerate(DETOUR_BINS) if ratio >= lo)


def success_by_class(bins, outcomes: str) -> list[tuple[int, int]]:
    """(successes, episodes) in each of DETOUR_BINS, over the episodes that `bins` (each episode's
    class, detour_bin) and `outcomes` (fgrl-eval's letters, "s" a success) both hold."""
    won, episodes = [0] * len(DETOUR_BINS), [0] * len(DETOUR_BINS)
    for k, letter in zip(bins, outcomes, strict=False):
        episodes[k] += 1
        won[k] += letter == "s"
    return list(zip(won, episodes, strict=True))


def any_success(outcomes: list[str]) -> str:
    """One letter per episode, "s" where some model of `outcomes` (fgrl-eval's letters, the same
    episodes) succeeded: what picking the best model for each episode would win, the bound on
    what those models reach together."""
    return "".join("s" if "s" in letters else "f" for letters in zip(*outcomes, strict=False))


def bin_label(k: int) -> str:
    lo = DETOUR_BINS[k]
    return f">= {lo:g}" if k == len(DETOUR_BINS) - 1 else f"{lo:g}-{DETOUR_BINS[k + 1]:g}"
