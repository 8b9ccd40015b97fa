"""fgrl-bridge without hardware: a ROS 2 peer over DDS, and LDS-01 + OpenCR emulators on pseudo-terminals.

Every test runs on a private network namespace (the lcm_bus fixture), so DDS discovery
and LCM stay inside it.
"""

from __future__ import annotations

import math
import os
import pty
import struct
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import lcm
import numpy as np
import pytest
from fgrl import msgs
from fgrl.processes import Child
from fgrl_deploy import dxl, lds

BRIDGE = [sys.executable, "-m", "fgrl_deploy.bridge"]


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

    def __init__(self, namespace: str, domain: int, stamped: bool) -> None:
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
        self.odom = DataWriter(dp, Topic(dp, rt.topic(namespace, "odom"), rt.Odometry), qos=reliable)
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

    def received(self) -> list[tuple[float, float]]:
        for m in self.cmd.take(N=50):
            twist = m.twist if hasattr(m, "twist") else m
            self.commands.append((twist.linear.x, twist.angular.z))
        return self.commands


def ring(fn) -> list[float]:
    return [fn(float(a)) for a in range(360)]


@pytest.mark.parametrize("stamped", [False, True], ids=["humble-twist", "jazzy-twiststamped"])
def test_ros2_bridge_converts_both_ways_with_the_safety_rules(lcm_bus, tmp_path, stamped):
    robot = Ros2Robot("tb3_0", 11, stamped)
    log = tmp_path / "bridge.log"
    args = ["--robot", "tb3_0", "--transport", "ros2", "--namespace", "tb3_0", "--domain-id", "11",
            "--lcm-url", lcm_bus, "--status-every", "0.3"] + (["--stamped"] if stamped else [])  # fmt: skip
    bridge = Child([*BRIDGE, *args], stderr=log.open("w"))
    bus = BusListener(lcm_bus, "tb3_0")
    try:
        # An obstacle inside the last beam's sector only (86-94 degrees): both beam models see it there alone.
        left = ring(lambda a: 0.8 if 88 <= a <= 92 else (0.0 if a == 180 else 3.0))
        assert wait_for(lambda: bool(bus.scans), 20, step=lambda: (robot.publish(left), bus.pump(0.1)))
        s, o = bus.scans[-1], bus.odoms[-1]
        assert s.seq == o.seq and s.num_ranges == 24 and s.angle_min == pytest.approx(-math.pi / 2)
        assert s.ranges[-1] == pytest.approx(0.8) and np.allclose(s.ranges[:-1], 3.0)
        assert (o.x, o.yaw) == pytest.approx((1.2, 0.5), abs=1e-6)
        assert (o.v, o.w) == pytest.approx((0.5, 1.5))  # robot units / k (k = 0.22 for a Burger)

        bus.command(1.0, -1.0)  # training units: full speed, full right turn
        assert wait_for(lambda: robot.received(), 5)
        assert robot.commands[-1] == pytest.approx((0.22, -0.22))

        bus.command(1.0, 0.0, prefix="other-run")  # another run's command: refused
        blocked = ring(lambda a: 0.2 if a < 10 or a > 350 else 3.0)  # something 0.2 m ahead
        for _ in range(5):
            robot.publish(blocked)
            bus.pump(0.05)
        n = len(robot.received())
        bus.command(1.0, 0.5)
        assert wait_for(lambda: len(robot.received()) > n, 5)
        assert robot.commands[-1] == pytest.approx((0.0, 0.11))  # forward stopped, turning allowed
        # the deadman: no command for 0.5 s, and the robot gets a zero
        n = len(robot.received())
        assert wait_for(lambda: len(robot.received()) > n, 3)
        assert robot.commands[-1] == (0.0, 0.0)
        assert wait_for(lambda: "foreign_prefix_commands 1" in log.read_text(), 3)
        assert wait_for(lambda: "emergency_stops 1" in log.read_text() and "deadman_stops" in log.read_text(), 3)
    finally:
        assert bridge.stop() == 0
    assert robot.received()[-1] == (0.0, 0.0)  # zero on exit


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
        junk = [
            b"\xfa\xff" + bytes(40),
            b"\x00\x01\x02",
            lds.lds01_packet(3, [1] * 6)[:20],
        ]  # wrong sync, noise, truncated
        k = 0
        while self.running:
            if not self.paused:
                try:
                    os.write(self.port.master, self.revolution() + junk[k % 3])
                except OSError:
                    pass
                k += 1
            time.sleep(0.2)


class OpenCrEmulator(threading.Thread):
    """The OpenCR's control table behind Protocol 2.0: answers reads, records writes, plays ticks."""

    def __init__(self, port: Pty) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.table = bytearray(256)
        struct.pack_into("<H", self.table, dxl.MODEL_NUMBER, 0x5000)
        struct.pack_into("<ffff", self.table, dxl.ORIENTATION_W, 1.0, 0.0, 0.0, 0.0)
        self.writes: list[tuple[int, bytes]] = []
        self.running = True
        self.corrupt_next_status = False

    def set_ticks(self, left: int, right: int) -> None:
        struct.pack_into("<ii", self.table, dxl.PRESENT_POSITION_L, left, right)

    def run(self) -> None:
        buf = bytearray()
        while self.running:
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
                if inst == dxl.PING:
                    reply = dxl.status(dxl.OPENCR_ID, 0, struct.pack("<HB", 0x5000, 1))
                elif inst == dxl.READ:
                    address, length = struct.unpack("<HH", params)
                    reply = dxl.status(dxl.OPENCR_ID, 0, bytes(self.table[address : address + length]))
                    if self.corrupt_next_status and length > 100:
                        self.corrupt_next_status = False
                        reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
                elif inst == dxl.WRITE:
                    address = struct.unpack_from("<H", params)[0]
                    self.table[address : address + len(params) - 2] = params[2:]
                    self.writes.append((address, bytes(params[2:])))
                    reply = dxl.status(dxl.OPENCR_ID, 0)
                else:
                    reply = dxl.status(dxl.OPENCR_ID, 2)  # instruction error
                os.write(self.port.master, reply)

    def velocity_writes(self) -> list[tuple[int, int]]:
        out = []
        for address, data in self.writes:
            if address == dxl.CMD_LINEAR_X and len(data) == 24:
                values = struct.unpack("<6i", data)
                out.append((values[0], values[5]))
        return out

    def values_written(self, address: int) -> list[int]:
        return [d[0] for a, d in self.writes if a == address and len(d) == 1]


def test_serial_bridge_against_lds01_and_opencr_emulators(lcm_bus, tmp_path):
    lidar_pty, opencr_pty = Pty(tmp_path / "lidar"), Pty(tmp_path / "opencr")
    geometry = lambda a: 800 if 88 <= a <= 92 else (0 if 175 <= a <= 185 else 3000)  # noqa: E731
    lidar, opencr = Lds01Emulator(lidar_pty, geometry), OpenCrEmulator(opencr_pty)
    lidar.start()
    opencr.start()
    log = tmp_path / "bridge.log"
    bridge = Child(
        [*BRIDGE, "--robot", "tb3_1", "--transport", "serial", "--lidar-port", str(lidar_pty.link),
         "--opencr-port", str(opencr_pty.link), "--lcm-url", lcm_bus, "--status-every", "0.3"],
        stderr=log.open("w"),
    )  # fmt: skip
    bus = BusListener(lcm_bus, "tb3_1")
    try:
        assert wait_for(lambda: len(bus.scans) >= 2, 20, step=lambda: bus.pump(0.1)), log.read_text()
        s = bus.scans[-1]
        assert s.ranges[-1] == pytest.approx(0.8) and np.allclose(s.ranges[:-1], 3.0)
        assert (dxl.TORQUE_ENABLE, b"\x01") in opencr.writes
        # A changing heartbeat (one write per 100 ms: waited for, a loaded machine may be slow).
        assert wait_for(lambda: len(set(opencr.values_written(dxl.HEARTBEAT))) >= 3, 20)

        per_metre = 4096 / (2 * math.pi * 0.033)
        opencr.set_ticks(round(per_metre), round(per_metre))  # both wheels rolled one metre
        assert wait_for(lambda: bus.odoms and bus.odoms[-1].x > 0.99, 10, step=lambda: bus.pump(0.1))
        assert bus.odoms[-1].x == pytest.approx(1.0, abs=0.01)

        bus.command(0.5, 0.5)  # training units -> 0.11 m/s, 0.11 rad/s -> registers 11, 11
        assert wait_for(lambda: (11, 11) in opencr.velocity_writes(), 5)
        opencr.corrupt_next_status = True  # one bad status packet: survived
        assert wait_for(lambda: opencr.velocity_writes()[-1] == (0, 0), 3)  # the deadman
        assert wait_for(lambda: "opencr_bad_status" in log.read_text() or "deadman_stops" in log.read_text(), 5)

        # The LiDAR's port vanishes: counted, motors zeroed; it comes back: scans again.
        lidar.paused = True
        lidar_pty.close()
        assert wait_for(lambda: "lidar_disconnects 1" in log.read_text(), 10), log.read_text()
        lidar_pty.open()
        lidar.paused = False
        n = len(bus.scans)
        assert wait_for(lambda: len(bus.scans) > n + 1, 20, step=lambda: bus.pump(0.1)), log.read_text()
        text = log.read_text()
        assert "lidar_bad_sync" in text and bridge.alive()
    finally:
        assert bridge.stop() == 0
        lidar.running = opencr.running = False
    assert opencr.velocity_writes()[-1] == (0, 0)
    assert opencr.writes[-1] == (dxl.TORQUE_ENABLE, b"\x00")  # torque off on exit


def test_field_trial_in_the_simulator_end_to_end(lcm_bus, tmp_path):
    import json

    import torch
    from fgrl.nav.config import TaskConfig, TD3Config
    from fgrl.nav.networks import Actor
    from fgrl.nav.policy import save_policy

    torch.manual_seed(0)
    policy = tmp_path / "policy.pt"
    # A policy that sees its last decisions (TaskConfig.history): the driver keeps them as training did.
    task = TaskConfig(history=3, history_stride=2)
    save_policy(policy, Actor(task.observation_size, 2, TD3Config().hidden), task, TD3Config().hidden)
    out = tmp_path / "trial"
    done = subprocess.run(
        [sys.executable, "-m", "fgrl_deploy.field_trial", "--policy", str(policy), "--sim", "--trials", "3",
         "--out", str(out), "--max-steps", "150", "--lcm-url", lcm_bus],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 3 and summary["robot_runs"] == 6 and summary["mode"] == "sim"
    assert summary["success_rate"] + summary["collision_rate"] + summary["timeout_rate"] == pytest.approx(1.0)
    from fgrl.logs.mcap_export import read_log

    for k in range(3):
        record = json.loads((out / f"trial-{k:02d}.json").read_text())
        assert set(record["robots"]) == {"tb3_0", "tb3_1"}
        for r in record["robots"].values():
            assert r["outcome"] in ("success", "collision", "timeout") and 0 < r["steps"] <= 150
        channels = {c for _, c, _ in read_log(out / record["log"])}
        assert {"fgrl/tb3_0/CMD", "fgrl/tb3_1/SCAN", "fgrl/SIM/RESET"} <= channels  # the trial's whole bus
