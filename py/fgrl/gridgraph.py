"""Shortest ways on a grid of cells: the graph scipy's Dijkstra searches, for the detour measure of
the scenarios (fgrl.scenarios.detour, over the true obstacles) and the navigator's planner
(fgrl.navigator.planner, over what the robot has seen). numpy and scipy only: a robot's install
plans with it.

16 neighbours per cell (the 8 neighbours and the knight's moves): a way's length on the grid is at
most 2.8% longer than the Euclidean one in any direction (exact at 0, 26.6, 45 degrees and their
mirror images), where 8 neighbours give up to 8%.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix

MOVES = (
    ((1, 0), ()),
    ((0, 1), ()),
    ((1, 1), ()),
    ((1, -1), ()),
    ((2, 1), ((1, 0), (1, 1))),
    ((1, 2), ((0, 1), (1, 1))),
    ((2, -1), ((1, 0), (1, -1))),
    ((1, -2), ((0, -1), (1, -1))),
)
"""(di, dj) and the cells a move crosses besides its ends, for half of the 16 neighbours (the other
half are the same moves backwards: the graph is undirected)."""


def grid_graph(free: np.ndarray, cell: float, cost: np.ndarray | None = None):
    """The 16-neighbour graph over the free cells (coo; each edge its length [m], times the mean
    of its two ends' `cost` where one is given: a way near an obstacle made dearer) and each cell's
    node number (-1: not free)."""
    nx, ny = free.shape
    index = np.full(free.shape, -1)
    index[free] = np.arange(int(free.sum()))

    def at(i0, i1, j0, j1, di, dj):
        return (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))

    rows, cols, lengths = [], [], []
    for (di, dj), via in MOVES:
        i0, i1 = 0, nx - di
        j0, j1 = max(0, -dj), ny - max(0, dj)
        here = at(i0, i1, j0, j1, 0, 0)
        there = at(i0, i1, j0, j1, di, dj)
        ok = free[here] & free[there]
        for vi, vj in via:
            ok &= free[at(i0, i1, j0, j1, vi, vj)]
        rows.append(index[here][ok])
        cols.append(index[there][ok])
        length = cell * math.hypot(di, dj)
        if cost is None:
            lengths.append(np.full(int(ok.sum()), length))
        else:
            lengths.append(length * 0.5 * (cost[here][ok] + cost[there][ok]))
    n = int(free.sum())
    graph = coo_matrix((np.concatenate(lengths), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return graph, index
