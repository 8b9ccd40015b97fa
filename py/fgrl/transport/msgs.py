"""The project's LCM message classes, generated from lcmtypes/ by `make sim`."""

from __future__ import annotations

try:
    from fgrl_msgs import (
        episode_reset_t,
        laser_scan_t,
        model_chunk_t,
        obstacle_t,
        odometry_t,
        robot_start_t,
        sim_status_t,
        transfer_request_t,
        velocity_command_t,
    )
except ImportError as exc:  # pragma: no cover - only on a tree that was never built
    raise ImportError("the LCM message classes are missing: run `make sim` (it runs lcm-gen on lcmtypes/)") from exc

__all__ = [
    "episode_reset_t",
    "laser_scan_t",
    "model_chunk_t",
    "obstacle_t",
    "odometry_t",
    "robot_start_t",
    "sim_status_t",
    "transfer_request_t",
    "velocity_command_t",
]
