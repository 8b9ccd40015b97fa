"""LCM log to MCAP conversion speed, and what recording a run with --log costs it.

messages_per_s: LCM messages converted per second (fgrl-log mcap) from a synthetic log
of four robots at 30 Hz (scan, odometry, command per step, a reset per 300 steps);
hour_log_s: what a one-hour log of four robots takes at that rate (target: under 60 s).
log_overhead: the fraction of training throughput (env1, TD3 updates, one agent) lost
when the bus recorder (fgrl-log record) runs beside it (target: under 0.05), from
alternating runs with and without it.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lcm
import numpy as np

from fgrl.bench.train import measure_overhead
from fgrl.logs.mcap_export import export_mcap
from fgrl.process import Child
from fgrl.transport import msgs
from fgrl.transport.netns import private_network_or_default

ROBOTS = 4
RATE_HZ = 30
MESSAGES_PER_STEP = 3  # scan, odometry, command


def synthetic_log(path: Path, seconds: float, seed: int = 0) -> int:
    """Writes `seconds` of four robots' traffic; returns the number of events."""
    rng = np.random.default_rng(seed)
    log = lcm.EventLog(str(path), "w", overwrite=True)
    n = 0
    steps = int(seconds * RATE_HZ)
    for k in range(steps):
        utime = int(k * 1e6 / RATE_HZ)
        for r in range(ROBOTS):
            name = f"agent{r}"
            if k % 300 == 0:
                reset = msgs.episode_reset_t()
                reset.utime, reset.episode_id, reset.seed = utime, k + r, k
                reset.arena_min_x = reset.arena_min_y = 0.0
                reset.arena_max_x = reset.arena_max_y = 10.0
                for _ in range(8):
                    o = msgs.obstacle_t()
                    o.kind, o.num_vertices = msgs.obstacle_t.CONVEX_POLYGON, 4
                    cx, cy = rng.uniform(1, 9, 2)
                    o.x, o.y = [cx, cx + 0.5, cx + 0.5, cx], [cy, cy, cy + 0.5, cy + 0.5]
                    reset.obstacles.append(o)
                reset.num_obstacles = len(reset.obstacles)
                start = msgs.robot_start_t()
                start.robot, start.x, start.y, start.goal_x, start.goal_y = name, 5.0, 5.0, 1.5, 1.5
                reset.robots, reset.num_robots = [start], 1
                log.write_event(utime, "fgrl/SIM/RESET", reset.encode())
                n += 1
            scan = msgs.laser_scan_t()
            scan.utime, scan.robot, scan.seq = utime, name, k
            scan.angle_min, scan.angle_increment = -math.pi / 2, math.pi / 23
            scan.range_min, scan.range_max = 0.0, 3.5
            scan.ranges = rng.uniform(0.3, 3.5, 24).astype(np.float32).tolist()
            scan.num_ranges = 24
            odom = msgs.odometry_t()
            odom.utime, odom.robot, odom.seq = utime, name, k
            odom.x, odom.y, odom.yaw, odom.v, odom.w = 5.0 + 0.001 * k, 5.0, 0.1, 0.5, 0.1
            cmd = msgs.velocity_command_t()
            cmd.utime, cmd.robot, cmd.answers_seq, cmd.hold_steps, cmd.v, cmd.w = utime, name, k, 1, 0.5, 0.1
            log.write_event(utime, f"fgrl/{name}/SCAN", scan.encode())
            log.write_event(utime, f"fgrl/{name}/ODOM", odom.encode())
            log.write_event(utime, f"fgrl/{name}/CMD", cmd.encode())
            n += 3
    log.close()
    return n


def measure_conversion(seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "bench.lcmlog", Path(tmp) / "bench.mcap"
        events = synthetic_log(src, seconds)
        t0 = time.perf_counter()
        summary = export_mcap(src, dst)
        wall = time.perf_counter() - t0
        size = dst.stat().st_size
    rate = events / wall
    hour = ROBOTS * RATE_HZ * MESSAGES_PER_STEP * 3600
    return {
        "messages_per_s": round(rate, 1),
        "hour_log_s": round(hour / rate, 1),
        "converted_messages": events,
        "mcap_messages": summary.mcap_messages,
        "mcap_bytes_per_message": round(size / max(summary.mcap_messages, 1), 1),
    }


def measure_log_overhead(steps: int, repeats: int) -> dict:

    with_log, without = [], []
    with private_network_or_default() as url, tempfile.TemporaryDirectory() as tmp:
        bus = ["--lcm-url", url] if url else []
        for i in range(repeats):
            without.append(measure_overhead(steps, url)["training_steps_per_s"])
            recorder = Child(
                [sys.executable, "-m", "fgrl.logs.cli", "record", "--quiet", str(Path(tmp) / f"{i}.lcmlog"), *bus],
                stderr=subprocess.DEVNULL,
            )
            try:
                time.sleep(0.5)
                with_log.append(measure_overhead(steps, url)["training_steps_per_s"])
            finally:
                recorder.stop()
    best_without, best_with = max(without), max(with_log)
    return {
        "training_steps_per_s_without_log": best_without,
        "training_steps_per_s_with_log": best_with,
        "log_overhead": round(max(0.0, 1.0 - best_with / best_without), 4),
    }


def add_arguments(p) -> None:
    p.add_argument("--seconds", type=float, default=300.0, help="simulated seconds of the synthetic log")
    p.add_argument("--steps", type=int, default=1500, help="training steps per overhead run")
    p.add_argument("--repeats", type=int, default=2, help="overhead runs with and without the recorder")
    p.add_argument("--no-overhead", action="store_true", help="only the conversion")


def run(args) -> dict:
    out = measure_conversion(args.seconds)
    if not args.no_overhead:
        out.update(measure_log_overhead(args.steps, args.repeats))
    return out


def report(r: dict) -> list[str]:
    lines = [
        f"LCM log to MCAP: {r['messages_per_s']:.0f} messages/s; "
        f"a one-hour log of 4 robots at 30 Hz: {r['hour_log_s']:.0f} s"
    ]
    if "log_overhead" in r:
        lines.append(
            f"recording the bus: training {r['training_steps_per_s_with_log']:.0f} steps/s with, "
            f"{r['training_steps_per_s_without_log']:.0f} without ({r['log_overhead']:.1%} lost)"
        )
    return lines
