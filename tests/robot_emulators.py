"""Emulated TurtleBot3 parts for the bridge's tests: an LDS-01 and an OpenCR on pseudo-terminals,
a ROS 2 robot as a plain DDS peer, and the LCM side a policy would be.

Written from the hardware's protocol facts (deploy/README.md), not from the bridge's code.
"""

from __future__ import annotations

import math
import os
import pty
import select
import struct
import threading
import time
import tty
from pathlib import Path

import lcm

from fgrl.transport import msgs
from fgrl_deploy import dxl, lds


class BusListener:
    """The bridge's LCM output, and a way to command it, from the test."""

    def __init__(self, url: str, robot: str, prefix: str = "fgrl") -> None:
        self.lc, self.prefix, self.robot = lcm.LCM(url), prefix, robot
        self.scans: list = []
        self.odoms: list = []
        self.lc.subscribe(f"{prefix}/{robot}/SCAN", lambda c, d: self.scans.append(msgs.laser_scan_t.decode(d)))
        self.lc.subscribe(f"{prefix}/{robot}/ODOM", lambda c, d: self.odoms.append(msgs.odometry_t.decode(d)))

    def pump(self, seconds: float, until=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.lc.handle_timeout(20)
            if until and until():
                return

    def command(self, v: float, w: float, prefix: str | None = None) -> None:
        c = msgs.velocity_command_t()
        c.utime, c.robot, c.answers_seq, c.v, c.w = int(time.time() * 1e6), self.robot, 0, v, w
        self.lc.publish(f"{prefix or self.prefix}/{self.robot}/CMD", c.encode())


def wait_for(predicate, timeout_s: float = 10.0, step=None) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        if step:
            step()
        else:
            time.sleep(0.02)
    return predicate()


# -- ROS 2 over DDS ---------------------------------------------------------------------
class Ros2Robot:
    """The robot's side of a stock TurtleBot3 ROS 2 bringup: publishes scan and odom, subscribes to cmd_vel."""

    def __init__(self, namespace: str, domain: int, stamped: bool, *, odom_best_effort: bool = False) -> None:
        from cyclonedds.core import Qos
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.qos import Policy
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from fgrl_deploy import ros2_types as rt

        self.rt = rt
        dp = self.dp = DomainParticipant(domain)
        sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
        reliable = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), Policy.History.KeepLast(10))
        self.scan = DataWriter(dp, Topic(dp, rt.topic(namespace, "scan"), rt.LaserScan), qos=sensor)
        odom_qos = sensor if odom_best_effort else reliable
        self.odom = DataWriter(dp, Topic(dp, rt.topic(namespace, "odom"), rt.Odometry), qos=odom_qos)
        kind = rt.TwistStamped if stamped else rt.Twist
        self.cmd = DataReader(dp, Topic(dp, rt.topic(namespace, "cmd_vel"), kind), qos=reliable)
        self.commands: list[tuple[float, float]] = []

    def publish(self, ranges, *, x=1.2, yaw=0.5, v=0.11, w=0.33) -> None:
        rt = self.rt
        o = rt.Odometry(child_frame_id="base_footprint")
        o.pose.pose.position.x = x
        o.pose.pose.orientation = rt.Quaternion(z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        o.twist.twist.linear.x, o.twist.twist.angular.z = v, w
        self.odom.write(o)
        self.scan.write(rt.LaserScan(angle_min=0.0, angle_max=2 * math.pi, angle_increment=math.radians(1.0),
                                     range_min=0.12, range_max=3.5, ranges=list(ranges)))  # fmt: skip

    def close(self) -> None:
        """Deletes the participant now: the process's DDS domain is bound to the network namespace
        it was created in, and a participant that outlived its test would keep it there."""
        self.dp.__del__()  # dds_delete of the participant and everything in it; GC later finds it gone

    def received(self) -> list[tuple[float, float]]:
        for m in self.cmd.take(N=50):
            twist = m.twist if hasattr(m, "twist") else m
            self.commands.append((twist.linear.x, twist.angular.z))
        return self.commands


def ring(fn) -> list[float]:
    return [fn(float(a)) for a in range(360)]


# -- serial: an LDS-01 and an OpenCR on pseudo-terminals --------------------------------
class Pty:
    """A pseudo-terminal whose slave is reachable at a stable path (a symlink we can re-point)."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.open()

    def open(self) -> None:
        self.master, slave = pty.openpty()
        tty.setraw(self.master)
        self.slave_name = os.ttyname(slave)
        os.close(slave)
        tmp = self.link.with_suffix(".tmp")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(self.slave_name)
        os.replace(tmp, self.link)

    def close(self) -> None:
        os.close(self.master)


class Lds01Emulator(threading.Thread):
    """Sends revolutions of a known geometry at about 5 Hz, with damaged bytes between them."""

    def __init__(self, port: Pty, fn_mm) -> None:
        super().__init__(daemon=True)
        self.port, self.fn_mm, self.running, self.paused = port, fn_mm, True, False

    def revolution(self) -> bytes:
        return b"".join(lds.lds01_packet(p, [self.fn_mm(359 - (6 * p + k)) for k in range(6)]) for p in range(60))

    def run(self) -> None:
        damaged = bytearray(lds.lds01_packet(5, [300] * 6))  # 0.3 m readings that fail their checksum
        damaged[40] ^= 0x33
        junk = [
            b"\xfa\xff" + bytes(40),
            b"\x00\x01\x02",
            lds.lds01_packet(3, [1] * 6)[:20],
        ]  # wrong sync, noise, truncated
        k = 0
        while self.running:
            if not self.paused:
                try:
                    # A packet that fails its checksum once in ten turns: it costs the next turn (dropped
                    # whole), a gap of two periods, the scan timeout's own length.
                    bad = bytes(damaged) if k % 10 == 9 else b""
                    os.write(self.port.master, self.revolution() + junk[k % len(junk)] + bad)
                except OSError:
                    pass
                k += 1
            time.sleep(0.2)


class OpenCrEmulator(threading.Thread):
    """The OpenCR's control table behind Protocol 2.0: answers reads, records writes, plays ticks.

    As the firmware, it zeroes the goal velocity when the heartbeat (address 19) has not
    changed for 0.5 s. Faults to inject: `late_every` (every n-th reply comes after `late_s`,
    past the SDK's timeout), `drop_zero_writes` (that many zero-velocity writes are lost on the
    wire: no reply, not applied), `corrupt_status` (every status-block reply fails its CRC),
    `corrupt_next_status` (the next one does).
    """

    def __init__(self, port: Pty, *, heartbeat_watchdog: bool = True) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.table = bytearray(256)
        struct.pack_into("<H", self.table, dxl.MODEL_NUMBER, 0x5000)
        struct.pack_into("<ffff", self.table, dxl.ORIENTATION_W, 1.0, 0.0, 0.0, 0.0)
        self.writes: list[tuple[int, bytes]] = []
        self.velocity_log: list[tuple[float, tuple[int, int]]] = []  # (monotonic time, registers x 100)
        self.running = True
        self.corrupt_next_status = False
        self.corrupt_status = False
        self.late_every, self.late_s, self.late_replies = 0, 0.08, 0
        self.drop_zero_writes = 0
        self.heartbeat_watchdog = heartbeat_watchdog
        self.watchdog_zeroed = 0
        self._replies = 0
        self._last_beat = (None, time.monotonic())

    def set_ticks(self, left: int, right: int) -> None:
        struct.pack_into("<ii", self.table, dxl.PRESENT_POSITION_L, left, right)

    def velocity(self) -> tuple[int, int]:
        """The goal velocity registers now (x 100)."""
        values = struct.unpack_from("<6i", self.table, dxl.CMD_LINEAR_X)
        return values[0], values[5]

    def _firmware_watchdog(self) -> None:
        beat, since = self._last_beat
        if self.table[dxl.HEARTBEAT] != beat:
            self._last_beat = (self.table[dxl.HEARTBEAT], time.monotonic())
        elif self.heartbeat_watchdog and time.monotonic() - since > 0.5 and self.velocity() != (0, 0):
            self.table[dxl.CMD_LINEAR_X : dxl.CMD_LINEAR_X + 24] = bytes(24)
            self.watchdog_zeroed += 1

    def _answer(self, inst: int, params: bytes) -> bytes | None:
        if inst == dxl.PING:
            return dxl.status(dxl.OPENCR_ID, 0, struct.pack("<HB", 0x5000, 1))
        if inst == dxl.READ:
            address, length = struct.unpack("<HH", params)
            reply = dxl.status(dxl.OPENCR_ID, 0, bytes(self.table[address : address + length]))
            if length > 100 and (self.corrupt_status or self.corrupt_next_status):
                self.corrupt_next_status = False
                reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
            return reply
        if inst == dxl.WRITE:
            address, data = struct.unpack_from("<H", params)[0], bytes(params[2:])
            if address == dxl.CMD_LINEAR_X and data == bytes(24) and self.drop_zero_writes > 0:
                self.drop_zero_writes -= 1
                return None  # lost on the wire
            self.table[address : address + len(data)] = data
            self.writes.append((address, data))
            if address == dxl.CMD_LINEAR_X and len(data) == 24:
                values = struct.unpack("<6i", data)
                self.velocity_log.append((time.monotonic(), (values[0], values[5])))
            return dxl.status(dxl.OPENCR_ID, 0)
        return dxl.status(dxl.OPENCR_ID, 2)  # instruction error

    def run(self) -> None:
        buf = bytearray()
        while self.running:
            self._firmware_watchdog()
            try:
                ready, _, _ = select.select([self.port.master], [], [], 0.01)
            except (OSError, ValueError):  # the port is unplugged (its master closed) for now
                time.sleep(0.01)
                continue
            if not ready:
                continue
            try:
                data = os.read(self.port.master, 4096)
            except OSError:
                time.sleep(0.01)
                continue
            buf += data
            for packet in dxl.split(buf):
                try:
                    dxl_id, inst, params = dxl.parse(packet)
                except dxl.PacketError:
                    continue
                if dxl_id != dxl.OPENCR_ID:
                    continue
                reply = self._answer(inst, params)
                if reply is None:
                    continue
                self._replies += 1
                if self.late_every and self._replies % self.late_every == 0:
                    time.sleep(self.late_s)  # past the SDK's ~34 ms: a timeout, then a stale reply it flushes
                    self.late_replies += 1
                try:
                    os.write(self.port.master, reply)
                except OSError:
                    pass

    def velocity_writes(self) -> list[tuple[int, int]]:
        out = []
        for address, data in self.writes:
            if address == dxl.CMD_LINEAR_X and len(data) == 24:
                values = struct.unpack("<6i", data)
                out.append((values[0], values[5]))
        return out

    def values_written(self, address: int) -> list[int]:
        return [d[0] for a, d in self.writes if a == address and len(d) == 1]
