"""The benchmark's world: 30 boxes around a robot at the centre of a 10 m arena."""

from __future__ import annotations

import math

import numpy as np

from fgrl.sim.world import ConvexPolygon, RobotStart, WorldSpec


def thirty_boxes(robot: str, seed: int = 7) -> WorldSpec:
    rng = np.random.default_rng(seed)
    boxes = []
    while len(boxes) < 30:
        cx, cy = rng.uniform(0.5, 9.5, size=2)
        if math.hypot(cx - 5.0, cy - 5.0) < 1.2:
            continue  # keep the start clear
        h, a = rng.uniform(0.15, 0.4), rng.uniform(0, math.pi)
        corners = [a + math.pi / 4 + k * math.pi / 2 for k in range(4)]
        boxes.append(
            ConvexPolygon([(cx + h * math.sqrt(2) * math.cos(t), cy + h * math.sqrt(2) * math.sin(t)) for t in corners])
        )
    return WorldSpec(robots=[RobotStart(robot, 5.0, 5.0, 0.0, goal=(9.5, 9.5))], obstacles=boxes)
