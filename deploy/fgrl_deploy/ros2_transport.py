"""The ROS 2 transport: a plain DDS participant with ROS 2's types and QoS (cyclonedds).

rt/<ns>/scan and rt/<ns>/odom in, rt/<ns>/cmd_vel out. The readers are best effort, so
they match what any TurtleBot3 bringup publishes (a best-effort reader matches reliable
and best-effort writers alike). The command writer is reliable, as the robot's reader
requires, and its type follows the robot: with `cmd_vel="auto"` the bridge waits until
it sees the robot's cmd_vel subscription (DDS's built-in discovery topics) and writes
that type, Twist (Humble) or TwistStamped (Jazzy). Whatever does not match within two
seconds is reported by name: a topic nobody publishes (and where that type is published
instead: a wrong --namespace), a subscriber of another type, an incompatible QoS.
"""

from __future__ import annotations

import math
import time
from collections import Counter

from fgrl_deploy import ros2_types as rt
from fgrl_deploy.odometry import imu_yaw
from fgrl_deploy.transports import Sample, _stderr

CMD_VEL_TYPES = {"twist": rt.Twist, "stamped": rt.TwistStamped}


class Ros2Transport:
    """A DDS participant in the robot's ROS 2 domain; see the module docstring."""

    DIAGNOSE_S = 2.0

    def __init__(self, namespace: str = "", *, domain_id: int = 0, cmd_vel: str = "auto", log=_stderr) -> None:
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
        from cyclonedds.core import Qos
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.qos import Policy
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        if cmd_vel not in ("auto", *CMD_VEL_TYPES):
            raise ValueError(f"cmd_vel is auto, twist or stamped, got {cmd_vel!r}")
        self.log, self.domain_id, self.cmd_vel = log, domain_id, cmd_vel
        self.counters: Counter[str] = Counter()
        self.topics = {name: rt.topic(namespace, name) for name in ("scan", "odom", "cmd_vel")}
        self.participant = DomainParticipant(domain_id)
        self._Topic = Topic
        best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
        self._reliable = Qos(
            Policy.Reliability.Reliable(max_blocking_time=100_000_000),
            Policy.History.KeepLast(10),
            Policy.Durability.Volatile,
        )
        dp = self.participant
        self.scan_reader = DataReader(dp, Topic(dp, self.topics["scan"], rt.LaserScan), qos=best_effort)
        self.odom_reader = DataReader(dp, Topic(dp, self.topics["odom"], rt.Odometry), qos=best_effort)
        self._publications = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
        self._subscriptions = BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
        self._remote: dict[str, dict] = {"pub": {}, "sub": {}}  # endpoint key -> (topic, type, qos)
        self.cmd_writer = None
        if cmd_vel != "auto":
            self._make_writer(CMD_VEL_TYPES[cmd_vel])
        self._odom = None
        self.last_odometry: float | None = None
        self._next_diagnosis = time.monotonic() + self.DIAGNOSE_S
        self._reported: str | None = None  # the problems last said (None: nothing said yet)

    def start(self, *, wait_for_ports: bool = False) -> None:
        self.log(
            f"ROS 2 domain {self.domain_id}: reading {self.topics['scan']}, {self.topics['odom']}; "
            f"writing {self.topics['cmd_vel']} ({self.cmd_vel})"
        )

    def _make_writer(self, kind) -> None:
        from cyclonedds.pub import DataWriter

        dp = self.participant
        self.cmd_kind = kind
        self.cmd_writer = DataWriter(dp, self._Topic(dp, self.topics["cmd_vel"], kind), qos=self._reliable)

    # -- discovery ------------------------------------------------------------------------
    def _discover(self) -> None:
        from cyclonedds.core import InstanceState

        own = self.participant.guid
        for side, reader in (("pub", self._publications), ("sub", self._subscriptions)):
            for e in reader.take(N=100):
                if e.sample_info.instance_state != InstanceState.Alive:
                    self._remote[side].pop(e.key, None)
                elif e.participant_key != own:
                    self._remote[side][e.key] = (e.topic_name, e.type_name, e.qos)

    def _robot_cmd_vel_kind(self):
        for topic, type_name, _ in self._remote["sub"].values():
            if topic == self.topics["cmd_vel"]:
                for kind in CMD_VEL_TYPES.values():
                    if type_name == kind.__idl_typename__:
                        return kind
        return None

    def _problems(self) -> list[str]:
        """What does not match, each in words that name the topic, the type and the fix."""
        out = []
        for name, reader, kind in (("scan", self.scan_reader, rt.LaserScan), ("odom", self.odom_reader, rt.Odometry)):
            if reader.get_subscription_matched_status().current_count:
                continue
            topic, wanted = self.topics[name], kind.__idl_typename__
            here = [t for t, ty, _ in self._remote["pub"].values() if t == topic]
            there = sorted({t for t, ty, _ in self._remote["pub"].values() if ty == wanted and t != topic})
            if here:
                types = sorted({ty for t, ty, _ in self._remote["pub"].values() if t == topic})
                out.append(f"{topic} is published as {', '.join(types)}, not {wanted}")
            elif there:
                out.append(f"nothing publishes {topic}; {wanted} is published on {', '.join(there)} (--namespace?)")
            else:
                out.append(f"nothing publishes {topic} in domain {self.domain_id} (is the robot's bringup running?)")
        topic = self.topics["cmd_vel"]
        subs = [(ty, q) for t, ty, q in self._remote["sub"].values() if t == topic]
        if self.cmd_writer is None:
            elsewhere = sorted({t for t, ty, _ in self._remote["sub"].values() if t.endswith("/cmd_vel")})
            hint = f"; cmd_vel is subscribed on {', '.join(elsewhere)} (--namespace?)" if elsewhere else ""
            kinds = f" as {', '.join(sorted({ty for ty, _ in subs}))}" if subs else ""
            out.append(f"no Twist or TwistStamped subscriber on {topic}{kinds} yet: commands are dropped{hint}")
        elif not self.cmd_writer.get_publication_matched_status().current_count:
            ours = self.cmd_kind.__idl_typename__
            other = sorted({ty for ty, _ in subs if ty != ours})
            incompatible = self.cmd_writer.get_offered_incompatible_qos_status()
            if other:
                out.append(
                    f"the robot subscribes to {topic} as {', '.join(other)}, the bridge writes {ours}: "
                    "the robot never moves (--cmd-vel auto follows the robot)"
                )
            elif incompatible.total_count:
                out.append(f"{topic}: the robot's reader asks for a QoS this writer does not offer (policy "
                           f"id {incompatible.last_policy_id})")  # fmt: skip
            else:
                out.append(f"nothing subscribes to {topic} in domain {self.domain_id}: commands reach no robot")
        return out

    def _diagnose(self, now: float) -> None:
        self._discover()
        if self.cmd_writer is None:
            kind = self._robot_cmd_vel_kind()
            if kind is not None:
                self._make_writer(kind)
                self.log(f"{self.topics['cmd_vel']}: the robot subscribes {kind.__idl_typename__}; writing that")
        if now < self._next_diagnosis:
            return
        self._next_diagnosis = now + self.DIAGNOSE_S
        found = self._problems()
        problems = "; ".join(found)
        if problems != self._reported:
            self.log(f"error: ROS 2: {problems}" if problems else "ROS 2: scan, odom and cmd_vel matched")
            self._reported = problems
        self.counters["ros2_unmatched"] = len(found)

    # -- the loop -------------------------------------------------------------------------
    def poll(self) -> list[Sample]:
        now = time.monotonic()
        self._diagnose(now)
        for m in self.odom_reader.take(N=20):
            if isinstance(m, rt.Odometry):
                self._odom, self.last_odometry = m, now
        out = []
        for s in self.scan_reader.take(N=10):
            if not isinstance(s, rt.LaserScan):
                continue
            if not (math.isfinite(s.angle_increment) and s.angle_increment > 0 and s.ranges):
                self.counters["bad_scans"] += 1
                continue
            o = self._odom
            if o is None:
                self.counters["scans_before_odometry"] += 1
                continue
            q = o.pose.pose.orientation
            out.append(Sample(
                time.time(), list(s.ranges), s.angle_min, s.angle_increment, s.range_min,
                o.pose.pose.position.x, o.pose.pose.position.y, imu_yaw(q.w, q.x, q.y, q.z),
                o.twist.twist.linear.x, o.twist.twist.angular.z,
            ))  # fmt: skip
        return out

    def command(self, v: float, w: float) -> None:
        if self.cmd_writer is None:
            self.counters["commands_without_subscriber"] += 1
            return
        twist = rt.Twist(linear=rt.Vector3(x=v), angular=rt.Vector3(z=w))
        if self.cmd_kind is rt.TwistStamped:
            now = time.time()
            header = rt.Header(stamp=rt.Time(sec=int(now), nanosec=int((now % 1) * 1e9)), frame_id="base_link")
            self.cmd_writer.write(rt.TwistStamped(header=header, twist=twist))
        else:
            self.cmd_writer.write(twist)

    def stop_motors(self, wait_s: float = 0.05) -> bool:
        """Zero, confirmed when a matched reader of the robot's acknowledged it (reliable QoS)."""
        from cyclonedds.util import duration

        if self.cmd_writer is None:
            return False
        self.command(0.0, 0.0)
        if not self.cmd_writer.get_publication_matched_status().current_count:
            return False
        return bool(self.cmd_writer.wait_for_acks(duration(seconds=wait_s)))

    def shutdown(self, deadline_s: float = 2.0) -> bool:
        end = time.monotonic() + deadline_s
        while time.monotonic() < end:
            if self.stop_motors(wait_s=0.2):
                return True
        self.log(f"error: the stop on exit is NOT confirmed: no reader of {self.topics['cmd_vel']} acknowledged it")
        return False
