"""What the robot has seen, as cells of a grid in its odometry frame: each decision's LiDAR returns
mark the cells they fall in. Nothing else goes in: no prior map, and a cell never seen is free
(the planner is optimistic about the unknown, so it first heads straight for the goal)."""

from __future__ import annotations

import math

import numpy as np


class SeenGrid:
    """The cells that a LiDAR return fell in, within `reach` [m] of where the episode began."""

    def __init__(self, origin: tuple[float, float], reach: float, cell: float) -> None:
        self.cell = cell
        self.size = int(math.ceil(2 * reach / cell))
        self.corner = (origin[0] - reach, origin[1] - reach)
        """The odometry position of cell (0, 0)'s lower left corner [m]."""
        self.occupied = np.zeros((self.size, self.size), dtype=bool)
        self.lo = np.array([self.size, self.size])
        self.hi = np.array([-1, -1])
        """The bounds of the occupied cells' indices (lo > hi: none yet)."""
        self.version = 0
        """Counts the records that marked a cell not marked before."""
        self._marked: list[np.ndarray] = []
        """The cells each of those records marked first, in order."""

    def index(self, points: np.ndarray) -> np.ndarray:
        """(n, 2) integer cells of (n, 2) odometry points [m] (outside the grid: out of [0, size))."""
        return np.floor((points - np.asarray(self.corner)) / self.cell).astype(np.int64)

    def centre(self, cells: np.ndarray) -> np.ndarray:
        """Odometry positions [m] of the cells' centres."""
        return np.asarray(self.corner) + (np.asarray(cells) + 0.5) * self.cell

    def record(self, ranges: np.ndarray, angles: np.ndarray, pose: tuple[float, float, float], range_max: float):
        """A scan's returns (ranges [m] at angles [rad] in the robot's frame; a reading of range_max or
        more saw nothing) from the odometry pose (x, y, yaw)."""
        x, y, yaw = pose
        hit = ranges < range_max
        a = yaw + angles[hit]
        points = np.stack([x + ranges[hit] * np.cos(a), y + ranges[hit] * np.sin(a)], axis=1)
        cells = self.index(points)
        inside = ((cells >= 0) & (cells < self.size)).all(axis=1)
        cells = cells[inside]
        new = cells[~self.occupied[cells[:, 0], cells[:, 1]]]
        if len(new):
            self.version += 1
            self._marked.append(new)
            self.occupied[new[:, 0], new[:, 1]] = True
            self.lo = np.minimum(self.lo, cells.min(axis=0))
            self.hi = np.maximum(self.hi, cells.max(axis=0))

    def marked_since(self, version: int) -> np.ndarray:
        """(n, 2) the cells marked first after `version`."""
        chunks = self._marked[version:]
        return np.concatenate(chunks) if chunks else np.empty((0, 2), dtype=np.int64)

    def window(self, *points: tuple[float, float], margin: float) -> tuple[slice, slice]:
        """The part of the grid that holds every occupied cell and the given points, `margin` [m]
        beyond them."""
        cells = self.index(np.asarray(points, dtype=np.float64))
        lo = np.minimum(self.lo, cells.min(axis=0))
        hi = np.maximum(self.hi, cells.max(axis=0))
        pad = int(math.ceil(margin / self.cell))
        lo = np.clip(lo - pad, 0, self.size - 1)
        hi = np.clip(hi + pad, 0, self.size - 1)
        return slice(int(lo[0]), int(hi[0]) + 1), slice(int(lo[1]), int(hi[1]) + 1)
