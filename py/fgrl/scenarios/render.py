"""Pictures of layouts, like the paper's figure 4: arena, obstacles, start, goal
and the robot's LiDAR beams at its start."""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")  # files only: no screen needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import shapely  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from fgrl.scenarios.generator import Layout  # noqa: E402
from fgrl.sim.world import Circle  # noqa: E402

OBSTACLE_COLOUR = "#3a9d3a"
BEAM_COLOUR = "#2f6fdf"


def beam_ranges(layout: Layout, *, beams: int = 24, fov: float = math.pi, range_max: float = 3.5) -> np.ndarray:
    """What the robot's LiDAR reads at its start, by casting rays against the footprints."""
    x, y, yaw = layout.start
    a = layout.arena
    geoms = [shapely.LinearRing([(a.min_x, a.min_y), (a.max_x, a.min_y), (a.max_x, a.max_y), (a.min_x, a.max_y)])]
    for ob in layout.obstacles:
        for sim in ob.sim_obstacles():
            if isinstance(sim, Circle):
                geoms.append(shapely.Point(sim.center).buffer(sim.radius, quad_segs=32).exterior)
            else:
                geoms.append(shapely.LinearRing(sim.vertices))
    scene = shapely.union_all(geoms)
    out = np.full(beams, range_max)
    origin = shapely.Point(x, y)
    for k in range(beams):
        t = yaw - fov / 2 + k * fov / (beams - 1)
        ray = shapely.LineString([(x, y), (x + range_max * math.cos(t), y + range_max * math.sin(t))])
        hit = ray.intersection(scene)
        if not hit.is_empty:
            out[k] = min(range_max, origin.distance(hit))
    return out


def draw_layout(ax, layout: Layout, *, title: str | None = None, robot_radius: float = 0.2) -> None:
    a = layout.arena
    ax.add_patch(
        Rectangle(
            (a.min_x, a.min_y),
            a.max_x - a.min_x,
            a.max_y - a.min_y,
            facecolor="#d9d9d9",
            edgecolor="#404040",
            linewidth=2,
        )
    )
    for ob in layout.obstacles:
        for sim in ob.sim_obstacles():
            if isinstance(sim, Circle):
                ax.add_patch(CirclePatch(sim.center, sim.radius, facecolor=OBSTACLE_COLOUR, edgecolor="#1f5f1f"))
            else:
                ax.add_patch(
                    PolygonPatch(list(sim.vertices), closed=True, facecolor=OBSTACLE_COLOUR, edgecolor="#1f5f1f")
                )
    x, y, yaw = layout.start
    ranges = beam_ranges(layout)
    for k, r in enumerate(ranges):
        t = yaw - math.pi / 2 + k * math.pi / (len(ranges) - 1)
        ax.plot([x, x + r * math.cos(t)], [y, y + r * math.sin(t)], color=BEAM_COLOUR, linewidth=0.8)
    ax.add_patch(CirclePatch((x, y), robot_radius, facecolor="#202020", edgecolor="white", zorder=5))
    ax.annotate(
        "",
        xy=(x + 0.6 * math.cos(yaw), y + 0.6 * math.sin(yaw)),
        xytext=(x, y),
        zorder=6,
        arrowprops={"arrowstyle": "-|>", "color": "#e07020", "linewidth": 1.8},
    )
    gx, gy = layout.goal
    ax.add_patch(Rectangle((gx - 0.25, gy - 0.25), 0.5, 0.5, facecolor="white", edgecolor="black", zorder=5))
    ax.set_xlim(a.min_x - 0.2, a.max_x + 0.2)
    ax.set_ylim(a.min_y - 0.2, a.max_y + 0.2)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title or f"{layout.scenario}  (seed {layout.seed}, layout {layout.index})", fontsize=10)


def draw_way(ax, way: np.ndarray) -> None:
    """A shortest way to the goal (fgrl.scenarios.detour: cell centres, (n, 2) [m]), dashed."""
    ax.plot(way[:, 0], way[:, 1], color="#2060c0", linewidth=1.6, linestyle="--", zorder=4)


def render(layout: Layout, path: str, *, description: str = "", way: np.ndarray | None = None) -> None:
    """A PNG of the layout; `way`, the cell centres of a path ((n, 2) [m]), dashed over it."""
    fig, ax = plt.subplots(figsize=(5, 5.3), dpi=120)
    draw_layout(ax, layout)
    if way is not None:
        draw_way(ax, way)
    if description:
        fig.text(0.5, 0.02, description, ha="center", fontsize=8, wrap=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def gallery(layouts: Sequence[tuple[Layout, str]], path: str) -> None:
    """Several layouts side by side, three to a row."""
    cols = 3
    rows = math.ceil(len(layouts) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.5 * rows), dpi=110, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, (layout, caption) in zip(axes.flat, layouts, strict=False):
        ax.axis("on")
        draw_layout(ax, layout, title=f"{layout.scenario}: {caption}")
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
