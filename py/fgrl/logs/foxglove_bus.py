"""The project's LCM messages as Foxglove messages, for an MCAP file or a live Foxglove view.

One translator serves both sinks (foxglove-sdk routes a Context's channels to
an MCAP writer or a WebSocket server), so a recording and a live session look
the same in Foxglove:

  <prefix>/<robot>/SCAN   foxglove.LaserScan in the robot's frame <robot>
  <prefix>/<robot>/tf     foxglove.FrameTransform world -> <robot>, from ODOM
  <prefix>/<robot>/path   foxglove.PosesInFrame, the robot's path this episode
  <prefix>/<robot>/scene  foxglove.SceneUpdate: arena, obstacles, goal of each episode
  every channel else      JSON with a JSON Schema (ODOM, CMD, RESET, STATUS, FL/...)

Times are the simulation's own: a robot's messages carry its world's simulated
time (each world of a lockstep simulator has its own clock); a command takes
the time of the observation it answers; a reset takes the time of its robots'
last observation; messages of the whole bus (status, model exchange) take the
latest simulated time seen. On a real robot, through the bridge, all of these
are wall-clock times.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from typing import Any

import foxglove
from foxglove import channels as fc
from foxglove import messages as fm

from fgrl.logs.codec import SELF_TEST_CHANNEL, DecodeError, decode, json_schema, to_dict, type_name
from fgrl.transport import channels, msgs

WORLD_FRAME = "world"
_PATH_EVERY = 10  # publish a robot's path every this many odometry messages
_PATH_STRIDE = 3  # and keep every this many poses in it
_ARENA = fm.Color(r=0.6, g=0.6, b=0.6, a=1.0)
_OBSTACLE = fm.Color(r=0.9, g=0.45, b=0.1, a=1.0)
_GOAL = fm.Color(r=0.1, g=0.8, b=0.2, a=0.8)
_MODEL_BYTES = frozenset({"data"})


def _time(utime: int) -> fm.Timestamp:
    return fm.Timestamp(sec=utime // 1_000_000, nsec=(utime % 1_000_000) * 1000)


def _yaw_quaternion(yaw: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def _pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=_yaw_quaternion(yaw))


def _loop(xs, ys, color: fm.Color, thickness: float) -> fm.LinePrimitive:
    points = [fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in zip(xs, ys, strict=True)]
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineLoop, pose=_pose(0.0, 0.0), thickness=thickness, points=points, color=color
    )


class FoxgloveBus:
    """Feeds decoded LCM messages to Foxglove channels of one foxglove.Context."""

    def __init__(self, context: foxglove.Context, *, model_data: bool = False) -> None:
        self.context = context
        self.model_data = model_data
        self.counts: Counter[str] = Counter()  # Foxglove messages written, per topic
        self.decode_errors: Counter[str] = Counter()  # per LCM channel
        self._channels: dict[str, Any] = {}
        self._robot_time: dict[str, int] = {}
        self._bus_time = 0
        self._paths: dict[str, list[fm.Pose]] = {}
        self._odometry_seen: Counter[str] = Counter()

    # -- channels --------------------------------------------------------------------------
    def _typed(self, topic: str, kind: type) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = kind(topic, context=self.context)
        return channel

    def _json(self, topic: str, kind: type) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            omit = self._omit(kind)
            schema = foxglove.Schema(
                name=type_name(kind), encoding="jsonschema", data=json.dumps(json_schema(kind, omit=omit)).encode()
            )
            channel = self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=self.context
            )
        return channel

    def _omit(self, kind: type) -> frozenset[str]:
        return _MODEL_BYTES if kind is msgs.model_chunk_t and not self.model_data else frozenset()

    def advertise(self, prefix: str, robots: list[str]) -> int:
        """Makes every channel a run of these robots will use, before its first message, so a
        viewer can subscribe to them all before the run starts (a channel made at its first
        message reaches a viewer only after that message). Returns the number of channels."""
        for robot in robots:
            base = f"{prefix}/{robot}"
            self._typed(channels.scan(prefix, robot), fc.LaserScanChannel)
            self._typed(f"{base}/tf", fc.FrameTransformChannel)
            self._typed(f"{base}/path", fc.PosesInFrameChannel)
            self._typed(f"{base}/scene", fc.SceneUpdateChannel)
            self._json(channels.odometry(prefix, robot), msgs.odometry_t)
            self._json(channels.command(prefix, robot), msgs.velocity_command_t)
        self._json(channels.reset(prefix), msgs.episode_reset_t)
        self._json(channels.status(prefix), msgs.sim_status_t)
        self._json(channels.local_models(prefix), msgs.model_chunk_t)
        self._json(channels.global_model(prefix), msgs.model_chunk_t)
        self._json(channels.transfer_requests(prefix), msgs.transfer_request_t)
        return len(self._channels)

    def _log(self, channel: Any, topic: str, message: Any, utime: int) -> None:
        channel.log(message, log_time=max(utime, 0) * 1000)
        self.counts[topic] += 1

    # -- messages --------------------------------------------------------------------------
    def handle(self, channel: str, data: bytes) -> None:
        """Translates one LCM message; an undecodable one is counted, never raised."""
        if channel == SELF_TEST_CHANNEL:
            return
        try:
            msg = decode(data)
        except DecodeError:
            self.decode_errors[channel] += 1
            return
        base = channel.rsplit("/", 1)[0]
        if isinstance(msg, msgs.laser_scan_t):
            self._scan(channel, msg)
        elif isinstance(msg, msgs.odometry_t):
            self._odometry(channel, base, msg)
        elif isinstance(msg, msgs.velocity_command_t):
            self._log(
                self._json(channel, type(msg)), channel, to_dict(msg), self._robot_time.get(msg.robot, self._bus_time)
            )
        elif isinstance(msg, msgs.episode_reset_t):
            self._reset(channel, base.rsplit("/", 1)[0], msg)
        else:
            self._log(self._json(channel, type(msg)), channel, to_dict(msg, omit=self._omit(type(msg))), self._bus_time)

    def _advance(self, robot: str, utime: int) -> None:
        self._robot_time[robot] = utime
        self._bus_time = max(self._bus_time, utime)

    def _scan(self, channel: str, m: msgs.laser_scan_t) -> None:
        self._advance(m.robot, m.utime)
        end = m.angle_min + m.angle_increment * max(m.num_ranges - 1, 0)
        scan = fm.LaserScan(
            timestamp=_time(m.utime), frame_id=m.robot, pose=_pose(0.0, 0.0),
            start_angle=float(m.angle_min), end_angle=float(end), ranges=[float(r) for r in m.ranges],
        )  # fmt: skip
        self._log(self._typed(channel, fc.LaserScanChannel), channel, scan, m.utime)

    def _odometry(self, channel: str, base: str, m: msgs.odometry_t) -> None:
        self._advance(m.robot, m.utime)
        stamp = _time(m.utime)
        tf = fm.FrameTransform(
            timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=m.robot,
            translation=fm.Vector3(x=m.x, y=m.y, z=0.0), rotation=_yaw_quaternion(m.yaw),
        )  # fmt: skip
        self._log(self._typed(f"{base}/tf", fc.FrameTransformChannel), f"{base}/tf", tf, m.utime)
        self._log(self._json(channel, type(m)), channel, to_dict(m), m.utime)
        seen = self._odometry_seen[m.robot]
        self._odometry_seen[m.robot] += 1
        path = self._paths.setdefault(m.robot, [])
        if seen % _PATH_STRIDE == 0:
            path.append(_pose(m.x, m.y, m.yaw))
        if seen % _PATH_EVERY == 0:
            self._publish_path(base, m.robot, m.utime)

    def _publish_path(self, base: str, robot: str, utime: int) -> None:
        poses = fm.PosesInFrame(timestamp=_time(utime), frame_id=WORLD_FRAME, poses=list(self._paths.get(robot, [])))
        self._log(self._typed(f"{base}/path", fc.PosesInFrameChannel), f"{base}/path", poses, utime)

    def _reset(self, channel: str, prefix: str, m: msgs.episode_reset_t) -> None:
        names = [r.robot for r in m.robots]
        utime = max((self._robot_time.get(n, self._bus_time) for n in names), default=self._bus_time)
        self._log(self._json(channel, type(m)), channel, to_dict(m), utime)
        stamp = _time(utime)
        x0, y0, x1, y1 = m.arena_min_x, m.arena_min_y, m.arena_max_x, m.arena_max_y
        walls = _loop([x0, x1, x1, x0], [y0, y0, y1, y1], _ARENA, 0.05)
        arena = fm.SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="arena", lines=[walls])
        lines, cylinders = [], []
        for o in m.obstacles:
            if o.kind == msgs.obstacle_t.CIRCLE:
                cylinders.append(fm.CylinderPrimitive(
                    pose=_pose(o.x[0], o.y[0], z=0.15), size=fm.Vector3(x=2 * o.radius, y=2 * o.radius, z=0.3),
                    bottom_scale=1.0, top_scale=1.0, color=_OBSTACLE,
                ))  # fmt: skip
            else:
                lines.append(_loop(o.x, o.y, _OBSTACLE, 0.04))
        obstacles = fm.SceneEntity(
            timestamp=stamp, frame_id=WORLD_FRAME, id="obstacles", lines=lines, cylinders=cylinders
        )  # fmt: skip
        goals = fm.SceneEntity(
            timestamp=stamp, frame_id=WORLD_FRAME, id="goals",
            spheres=[fm.SpherePrimitive(pose=_pose(r.goal_x, r.goal_y, z=0.15),
                                        size=fm.Vector3(x=0.3, y=0.3, z=0.3), color=_GOAL) for r in m.robots],
        )  # fmt: skip
        # Everything of the previous episode goes: deletions apply to this topic only.
        update = fm.SceneUpdate(
            deletions=[fm.SceneEntityDeletion(timestamp=stamp, type=fm.SceneEntityDeletionType.All)],
            entities=[arena, obstacles, goals],
        )
        for name in names:
            base = f"{prefix}/{name}"
            self._log(self._typed(f"{base}/scene", fc.SceneUpdateChannel), f"{base}/scene", update, utime)
            self._paths[name] = []
            self._odometry_seen[name] = 0
            self._publish_path(base, name, utime)
