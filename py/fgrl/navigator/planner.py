"""The navigator's planner: the shortest way to the goal over what the robot has seen
(fgrl.navigator.grid.SeenGrid), and the waypoint on it that the learned policy is sent to.

Each decision: the distance of every cell of the grid's window to the nearest seen point (scipy's
distance transform), a cost per cell from it (PlannerConfig: never across a wall, dear within the
policy's collision distance, falling to 1 in the open), and scipy's Dijkstra from the goal over the
16-neighbour grid (fgrl.gridgraph). The robot's cell then follows its chain of predecessors towards
the goal; the waypoint is the point `lookahead` metres along it. Unseen cells are free, so in the
open the way is the straight line and the waypoint lies on the way to the goal itself: the planner
changes nothing where a memoryless policy already does well, and where what the robot has seen
closes the straight way (the back of a U it drove into, a wall it turned away from) the way
goes round it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra

from fgrl.gridgraph import grid_graph
from fgrl.navigator.config import PlannerConfig
from fgrl.navigator.grid import SeenGrid


@dataclass(frozen=True)
class Plan:
    """One decision's plan, in the odometry frame."""

    waypoint: tuple[float, float]
    """Where the policy is sent [m]."""
    length: float
    """The way's length from the robot to the goal [m]."""
    way: np.ndarray
    """(n, 2) the way's cell centres from the robot's to the goal's [m]."""


def cell_cost(clearance: np.ndarray, config: PlannerConfig) -> np.ndarray:
    """Each cell's cost factor from its distance to the nearest seen point [m]; inf: never crossed."""
    c = config
    span = max(c.comfort - c.keep_clear, 1e-9)
    slope = np.clip((c.comfort - clearance) / span, 0.0, 1.0)  # 0 in the open, 1 at keep_clear
    cost = 1.0 + slope * (c.edge_cost - 1.0)
    cost = np.where(clearance < c.keep_clear, c.near_cost, cost)
    return np.where(clearance < c.wall, np.inf, cost)


@dataclass(frozen=True)
class _Tree:
    """The shortest ways to the goal from every cell of one window, while nothing new is seen."""

    key: tuple
    offset: np.ndarray
    clearance: np.ndarray
    free: np.ndarray
    index: np.ndarray
    cells: np.ndarray
    """Each node's cell (node numbers run over the free cells in row-major order)."""
    previous: np.ndarray | None
    """Each node's next node towards the goal (None: the goal's cell is not free)."""
    goal_node: int


class WayPlanner:
    """One episode's planner: the way from the robot to `goal` [m] over `grid`. The shortest-way
    tree from the goal is kept while the grid's window and its seen cells stay the same (once a
    place has been looked at, most decisions see nothing new), so such a decision only follows it."""

    def __init__(self, grid: SeenGrid, goal: tuple[float, float], config: PlannerConfig) -> None:
        self.grid, self.goal, self.config = grid, goal, config
        self._tree: _Tree | None = None

    def plan(self, robot: tuple[float, float]) -> Plan | None:
        """The way from `robot`; None where there is none (the goal or the robot inside what was seen,
        or walled off from each other): then the goal itself is the waypoint."""
        grid = self.grid
        tree = self._grow(robot)
        r = tuple(grid.index(np.array([robot]))[0] - tree.offset)
        if tree.previous is None or not tree.free[r]:
            return None
        node = int(tree.index[r])
        if node != tree.goal_node and tree.previous[node] < 0:
            return None
        chain = [node]
        while chain[-1] != tree.goal_node:
            chain.append(int(tree.previous[chain[-1]]))
        way = grid.centre(tree.cells[chain] + tree.offset)
        way[0], way[-1] = robot, self.goal
        steps = np.linalg.norm(np.diff(way, axis=0), axis=1)
        along = np.concatenate([[0.0], np.cumsum(steps)])
        corner = grid.centre(tree.offset) - grid.cell / 2
        waypoint = way[_in_sight(way, along, tree.clearance, corner, grid.cell, self.config)]
        return Plan((float(waypoint[0]), float(waypoint[1])), float(along[-1]), way)

    def _grow(self, robot: tuple[float, float]) -> _Tree:
        grid = self.grid
        rows, cols = grid.window(robot, self.goal, margin=self.config.margin)
        key = (grid.version, rows.start, rows.stop, cols.start, cols.stop)
        if self._tree is not None and self._tree.key == key:
            return self._tree
        occupied = grid.occupied[rows, cols]
        clearance = ndimage.distance_transform_edt(~occupied) * grid.cell
        cost = cell_cost(clearance, self.config)
        free = np.isfinite(cost)
        offset = np.array([rows.start, cols.start])
        g = tuple(grid.index(np.array([self.goal]))[0] - offset)
        graph, index = grid_graph(free, grid.cell, np.where(free, cost, 1.0))
        previous, goal_node = None, int(index[g])
        if goal_node >= 0:
            _, previous = dijkstra(graph.tocsr(), directed=False, indices=goal_node, return_predecessors=True)
        self._tree = _Tree(key, offset, clearance, free, index, np.argwhere(free), previous, goal_node)
        return self._tree


def _in_sight(way: np.ndarray, along: np.ndarray, clearance: np.ndarray, corner, cell: float, config) -> int:
    """The index of the waypoint on `way`: the furthest point within `lookahead` metres along it
    that the straight line from the robot reaches keeping as clear as the way does (at least
    keep_clear, or the robot's own clearance where it is nearer than that), so that the policy,
    sent straight at it, does not cut the corners the way goes round; the next point at least."""
    last = max(1, int(np.searchsorted(along, config.lookahead, side="right")) - 1)
    last = min(last, len(way) - 1)

    def clear_at(points: np.ndarray) -> np.ndarray:
        ij = np.clip(np.floor((points - corner) / cell).astype(np.int64), 0, np.array(clearance.shape) - 1)
        return clearance[ij[:, 0], ij[:, 1]]

    need = min(config.keep_clear, float(clear_at(way[:1])[0]))
    for k in range(last, 1, -1):
        n = max(2, int(np.ceil(np.linalg.norm(way[k] - way[0]) / (cell / 2))))
        t = np.linspace(0.0, 1.0, n)[:, None]
        if clear_at(way[0] + t * (way[k] - way[0])).min() >= need - 1e-9:
            return k
    return 1
