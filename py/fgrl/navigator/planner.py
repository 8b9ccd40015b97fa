"""The navigator's planner: the shortest way to the goal over what the robot has seen
(fgrl.navigator.grid.SeenGrid), and the waypoint on it that the learned policy is sent to.

Each decision: the distance of every cell of the grid's window to the nearest seen point (scipy's
distance transform), a cost per cell from it (PlannerConfig: never across a wall, dear within the
policy's collision distance, falling to 1 in the open), and scipy's Dijkstra from the goal over the
16-neighbour grid (fgrl.gridgraph). The robot's cell then follows its chain of predecessors towards
the goal; the waypoint is the point `lookahead` metres along it. The tree is kept while what is seen
lies away from the robot's way (WayPlanner.reach): 42% of the decisions of evaluation episodes keep
it, 23% when it was made again at every new sighting. Unseen cells are free, so in the open the way
is the straight line and the waypoint lies on the way to the goal itself: the planner changes
nothing where a memoryless policy already does well, and where what the robot has seen closes the
straight way (the back of a U it drove into, a wall it turned away from) the way goes round it.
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
    """The shortest ways to the goal from every cell of one window, over what was seen by then."""

    window: tuple[int, int, int, int]
    version: int
    """The grid's version it was made at."""
    offset: np.ndarray
    clearance: np.ndarray
    free: np.ndarray
    index: np.ndarray
    cells: np.ndarray
    """Each node's cell (node numbers run over the free cells in row-major order)."""
    previous: np.ndarray | None
    """Each node's next node towards the goal (None: the goal's cell is not free)."""
    goal_node: int

    def chain(self, cell: np.ndarray) -> list[int] | None:
        """The nodes from the window's `cell` to the goal's; None where it is not free or has no way."""
        r = tuple(cell - self.offset)
        if self.previous is None or not self.free[r]:
            return None
        node = int(self.index[r])
        if node != self.goal_node and self.previous[node] < 0:
            return None
        chain = [node]
        while chain[-1] != self.goal_node:
            chain.append(int(self.previous[chain[-1]]))
        return chain


class WayPlanner:
    """One episode's planner: the way from the robot to `goal` [m] over `grid`. The shortest-way tree
    from the goal is made again only when the grid's window changes, or when a cell seen since it was
    made lies near enough to the robot's way to change it (`reach`); otherwise a decision only follows
    the tree it has (a quarter of the decisions that see something new, in evaluation episodes)."""

    def __init__(self, grid: SeenGrid, goal: tuple[float, float], config: PlannerConfig) -> None:
        self.grid, self.goal, self.config = grid, goal, config
        self._tree: _Tree | None = None
        c = config
        self.reach = max(c.comfort, c.keep_clear + c.lookahead / 2) + 2 * grid.cell
        """[m] A way's cost depends on what lies within `comfort` of its cells, and the waypoint's
        sight line (a chord of at most `lookahead` along the way, so within lookahead / 2 of it) on
        what lies within `keep_clear` of the line; a cell seen further from the way than both (and
        two cells for the grid) changes neither. Sightings only raise costs, so a way whose cost is
        unchanged is still a shortest one: keeping the tree gives the way a new tree would give
        (up to a tie between two ways of equal cost)."""

    def plan(self, robot: tuple[float, float]) -> Plan | None:
        """The way from `robot`; None where there is none (the goal or the robot inside what was seen,
        or walled off from each other): then the goal itself is the waypoint."""
        grid = self.grid
        cell = grid.index(np.array([robot]))[0]
        tree, chain = self._grow(robot, cell)
        if chain is None:
            return None
        way = grid.centre(tree.cells[chain] + tree.offset)
        way[0], way[-1] = robot, self.goal
        steps = np.linalg.norm(np.diff(way, axis=0), axis=1)
        along = np.concatenate([[0.0], np.cumsum(steps)])
        corner = grid.centre(tree.offset) - grid.cell / 2
        waypoint = way[_in_sight(way, along, tree.clearance, corner, grid.cell, self.config)]
        return Plan((float(waypoint[0]), float(waypoint[1])), float(along[-1]), way)

    def _grow(self, robot: tuple[float, float], cell: np.ndarray) -> tuple[_Tree, list[int] | None]:
        """The tree to plan on, and the robot's chain of nodes on it."""
        grid = self.grid
        rows, cols = grid.window(robot, self.goal, margin=self.config.margin)
        window = (rows.start, rows.stop, cols.start, cols.stop)
        tree = self._tree
        if tree is not None and tree.window == window:
            chain = tree.chain(cell)
            if tree.version == grid.version or (chain is not None and self._untouched(tree, chain)):
                return tree, chain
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
        self._tree = _Tree(window, grid.version, offset, clearance, free, index, np.argwhere(free), previous,
                           goal_node)  # fmt: skip
        return self._tree, self._tree.chain(cell)

    def _untouched(self, tree: _Tree, chain: list[int]) -> bool:
        """Whether every cell seen since `tree` was made lies further than `reach` from the chain."""
        seen = self.grid.marked_since(tree.version) - tree.offset
        way = tree.cells[chain]
        reach = self.reach / self.grid.cell
        near = seen[((seen >= way.min(axis=0) - reach) & (seen <= way.max(axis=0) + reach)).all(axis=1)]
        if not len(near):
            return True
        return float(((way[:, None, :] - near[None, :, :]) ** 2).sum(axis=2).min()) > reach**2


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
