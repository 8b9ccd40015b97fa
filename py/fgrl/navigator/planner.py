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


def plan(grid: SeenGrid, robot: tuple[float, float], goal: tuple[float, float], config: PlannerConfig) -> Plan | None:
    """The way from `robot` to `goal` [m] over `grid`; None where there is none (the goal or the
    robot inside what was seen, or walled off from each other): then the goal itself is the waypoint."""
    rows, cols = grid.window(robot, goal, margin=config.margin)
    occupied = grid.occupied[rows, cols]
    clearance = ndimage.distance_transform_edt(~occupied) * grid.cell
    cost = cell_cost(clearance, config)
    free = np.isfinite(cost)
    offset = np.array([rows.start, cols.start])
    r = tuple(grid.index(np.array([robot]))[0] - offset)
    g = tuple(grid.index(np.array([goal]))[0] - offset)
    if not (free[r] and free[g]):
        return None
    graph, index = grid_graph(free, grid.cell, np.where(free, cost, 1.0))
    _, previous = dijkstra(graph.tocsr(), directed=False, indices=int(index[g]), return_predecessors=True)
    node, goal_node = int(index[r]), int(index[g])
    if node != goal_node and previous[node] < 0:
        return None
    chain = [node]
    while chain[-1] != goal_node:
        chain.append(int(previous[chain[-1]]))
    cells = np.argwhere(free)[chain]  # node numbers run over the free cells in row-major order
    way = grid.centre(cells + offset)
    way[0], way[-1] = robot, goal
    steps = np.linalg.norm(np.diff(way, axis=0), axis=1)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    k = int(np.searchsorted(along, config.lookahead))
    waypoint = tuple(way[min(k, len(way) - 1)])
    return Plan((float(waypoint[0]), float(waypoint[1])), float(along[-1]), way)
