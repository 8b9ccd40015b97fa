"""fgrl-render: an episode of a bus log as pictures: a PNG of the arena, obstacles, goal and the
robot's path, and an animated GIF of the robot driving with its LiDAR beams.

  fgrl-render bus.lcmlog --robot agent0 --episode 3 --out pictures/
  fgrl-render bus.lcmlog --list          the episodes in the log, per robot

Episodes are cut at the simulator's resets (<prefix>/SIM/RESET); each holds the
odometry and scans of that robot until its next reset.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from fgrl.logs.codec import DecodeError, decode  # noqa: E402
from fgrl.logs.mcap_export import read_log  # noqa: E402
from fgrl.scenarios.render import BEAM_COLOUR, OBSTACLE_COLOUR, draw_way  # noqa: E402
from fgrl.transport import msgs  # noqa: E402


@dataclass
class Episode:
    robot: str
    reset: msgs.episode_reset_t
    goal: tuple[float, float]
    poses: list[tuple[float, float, float]] = field(default_factory=list)  # x, y, yaw per step
    scans: list[tuple[float, float, list[float]]] = field(default_factory=list)  # angle_min, increment, ranges
    contact: bool = False


def episodes_from_log(path: Path) -> dict[str, list[Episode]]:
    """Every robot's episodes in a log, in order; a reset retransmitted with the same id starts none."""
    out: dict[str, list[Episode]] = {}
    current: dict[str, Episode] = {}
    for _, _, data in read_log(path):
        try:
            m = decode(data)
        except DecodeError:
            continue
        if isinstance(m, msgs.episode_reset_t):
            for r in m.robots:
                ep = current.get(r.robot)
                if ep is not None and ep.reset.episode_id == m.episode_id:
                    continue
                current[r.robot] = Episode(r.robot, m, (r.goal_x, r.goal_y))
                out.setdefault(r.robot, []).append(current[r.robot])
        elif isinstance(m, msgs.odometry_t) and m.robot in current:
            current[m.robot].poses.append((m.x, m.y, m.yaw))
            current[m.robot].contact |= m.in_contact
        elif isinstance(m, msgs.laser_scan_t) and m.robot in current:
            current[m.robot].scans.append((m.angle_min, m.angle_increment, list(m.ranges)))
    return out


def _draw_world(ax, ep: Episode) -> None:
    r = ep.reset
    ax.add_patch(
        Rectangle((r.arena_min_x, r.arena_min_y), r.arena_max_x - r.arena_min_x, r.arena_max_y - r.arena_min_y,
                  facecolor="#d9d9d9", edgecolor="#404040", linewidth=2)
    )  # fmt: skip
    for o in r.obstacles:
        if o.kind == msgs.obstacle_t.CIRCLE:
            ax.add_patch(CirclePatch((o.x[0], o.y[0]), o.radius, facecolor=OBSTACLE_COLOUR, edgecolor="#1f5f1f"))
        else:
            ax.add_patch(PolygonPatch(list(zip(o.x, o.y, strict=True)), closed=o.kind == msgs.obstacle_t.CONVEX_POLYGON,
                                      facecolor=OBSTACLE_COLOUR, edgecolor="#1f5f1f"))  # fmt: skip
    ax.add_patch(Rectangle((ep.goal[0] - 0.25, ep.goal[1] - 0.25), 0.5, 0.5, facecolor="white", edgecolor="black"))
    pad = 0.3
    ax.set_xlim(r.arena_min_x - pad, r.arena_max_x + pad)
    ax.set_ylim(r.arena_min_y - pad, r.arena_max_y + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _beam_segments(pose, scan):
    x, y, yaw = pose
    a0, inc, ranges = scan
    return [((x, x + d * math.cos(yaw + a0 + k * inc)), (y, y + d * math.sin(yaw + a0 + k * inc)))
            for k, d in enumerate(ranges) if math.isfinite(d)]  # fmt: skip


def render_png(ep: Episode, path: Path, *, title: str = "", way=None) -> None:
    """The episode's world, path and last scan; `way` ((n, 2) [m]), a shortest way to the goal, dashed."""
    fig, ax = plt.subplots(figsize=(5, 5))
    _draw_world(ax, ep)
    if way is not None:
        draw_way(ax, way)
    if ep.poses:
        xs, ys, _ = zip(*ep.poses, strict=True)
        ax.plot(xs, ys, color="#d04010", linewidth=1.5, label="path")
        if ep.scans:
            for bx, by in _beam_segments(ep.poses[-1], ep.scans[-1]):
                ax.plot(bx, by, color=BEAM_COLOUR, linewidth=0.6)
        ax.add_patch(CirclePatch(ep.poses[0][:2], 0.2, facecolor="none", edgecolor="#202020", linestyle="--"))
        ax.add_patch(CirclePatch(ep.poses[-1][:2], 0.2, facecolor="#202020", edgecolor="white", zorder=5))
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_gif(ep: Episode, path: Path, *, title: str = "", fps: int = 15, stride: int = 2) -> int:
    """An animation at `fps` frames per second showing every `stride`-th step; returns the frame count."""
    steps = min(len(ep.poses), len(ep.scans))
    frames = list(range(0, steps, stride)) or [0]
    fig, ax = plt.subplots(figsize=(4, 4))
    _draw_world(ax, ep)
    (trail,) = ax.plot([], [], color="#d04010", linewidth=1.2)
    beams = [
        ax.plot([], [], color=BEAM_COLOUR, linewidth=0.5)[0] for _ in range(len(ep.scans[0][2]) if ep.scans else 0)
    ]
    body = CirclePatch((0, 0), 0.2, facecolor="#202020", edgecolor="white", zorder=5)
    ax.add_patch(body)
    text = ax.set_title(title, fontsize=8)

    def draw(i):
        if steps == 0:
            return []
        trail.set_data([p[0] for p in ep.poses[: i + 1]], [p[1] for p in ep.poses[: i + 1]])
        for line, (bx, by) in zip(beams, _beam_segments(ep.poses[i], ep.scans[i]), strict=False):
            line.set_data(bx, by)
        body.center = ep.poses[i][:2]
        text.set_text(f"{title}  step {i}")
        return [trail, body, *beams]

    FuncAnimation(fig, draw, frames=frames, blit=False).save(path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return len(frames)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="fgrl-render", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("log", type=Path, help="an LCM log (fgrl-launch --log writes bus.lcmlog)")
    p.add_argument("--robot", default=None, help="robot name (default: the first in the log)")
    p.add_argument("--episode", type=int, default=-1, help="episode index of that robot in the log (-1: the last)")
    p.add_argument("--out", type=Path, default=Path("."), help="directory for <robot>-ep<N>.png and .gif")
    p.add_argument("--no-gif", action="store_true", help="only the PNG")
    p.add_argument("--fps", type=int, default=15, help="GIF frames per second")
    p.add_argument("--stride", type=int, default=2, help="GIF shows every this many steps")
    p.add_argument("--list", action="store_true", help="list the episodes and exit")
    args = p.parse_args(argv)
    try:
        episodes = episodes_from_log(args.log)
    except (FileNotFoundError, ValueError) as exc:
        print(f"fgrl-render: error: {exc}", file=sys.stderr)
        return 2
    if not episodes:
        print(f"fgrl-render: error: {args.log} holds no episode (no {'<prefix>/SIM/RESET'} message)", file=sys.stderr)
        return 2
    if args.list:
        for robot, eps in episodes.items():
            print(f"{robot}: " + ", ".join(f"{k} ({len(e.poses)} steps)" for k, e in enumerate(eps)))
        return 0
    robot = args.robot or next(iter(episodes))
    if robot not in episodes:
        print(f"fgrl-render: error: no robot {robot!r} in the log (robots: {', '.join(episodes)})", file=sys.stderr)
        return 2
    eps = episodes[robot]
    if not -len(eps) <= args.episode < len(eps):
        print(
            f"fgrl-render: error: {robot} has {len(eps)} episodes in the log; --episode {args.episode}", file=sys.stderr
        )
        return 2
    index = args.episode % len(eps)
    ep = eps[index]
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / f"{robot}-ep{index}"
    title = f"{robot}, episode {index} (id {ep.reset.episode_id}), {len(ep.poses)} steps"
    render_png(ep, stem.with_suffix(".png"), title=title)
    print(stem.with_suffix(".png"))
    if not args.no_gif:
        render_gif(ep, stem.with_suffix(".gif"), title=f"{robot} ep {index}", fps=args.fps, stride=args.stride)
        print(stem.with_suffix(".gif"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
