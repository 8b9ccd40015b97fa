"""How the bridge reaches a TurtleBot3: serial (LDS + OpenCR, no ROS) or ROS 2 over DDS.

A transport delivers full scans with the odometry of the moment, says when its odometry
last arrived, takes velocity commands in the robot's own units, and stops the robot:
`stop_motors()` and `shutdown()` return True only when the stop is confirmed (the
OpenCR's registers read back as zero; a ROS 2 robot's reliable reader acknowledged the
zero). It never raises for a bad byte or a vanished port: it reports the reason through
`log`, counts, and reopens the port every second.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, replace

from fgrl_deploy import dxl, lds
from fgrl_deploy.odometry import WheelOdometry, Wheels, imu_yaw
from fgrl_deploy.opencr import OpenCr, PortUnavailable, open_with_retries


def _stderr(message: str) -> None:
    print(f"fgrl-bridge: {message}", file=sys.stderr, flush=True)


@dataclass
class Sample:
    """One full scan with the robot's odometry when it arrived (robot units)."""

    t: float  # [s], wall clock
    ranges: list[float]  # [m], counter-clockwise from angle_min
    angle_min: float  # [rad]
    angle_increment: float  # [rad]
    range_min: float  # [m]
    x: float
    y: float
    yaw: float
    v: float  # [m/s]
    w: float  # [rad/s]


class SerialTransport:
    """LDS-01/02 on one serial port, the OpenCR board over DYNAMIXEL Protocol 2.0 on another."""

    HEARTBEAT_S = 0.1  # the firmware zeroes the command after 0.5 s without a changing heartbeat
    STATUS_S = 0.05  # what turtlebot3_node does: read addresses 10..181 every 50 ms
    RECONNECT_S = 1.0
    DIAGNOSE_S = 2.0  # how often bytes that give no scan are explained

    def __init__(
        self,
        lidar_port: str,
        opencr_port: str,
        *,
        lidar: str = "lds01",
        lidar_checksum: bool = True,
        wheels: Wheels,
        log=_stderr,
    ) -> None:
        import serial

        self._serial = serial
        self.lidar_port, self.opencr_port, self.lidar_model = lidar_port, opencr_port, lidar
        self.counters: Counter[str] = Counter()
        self.log = log
        self.odometry = WheelOdometry(wheels)
        self.last_odometry: float | None = None  # [s], monotonic: the last good status read
        self._lidar = None
        self._parser = lds.Lds01Parser(checksum=lidar_checksum) if lidar == "lds01" else lds.Lds02Parser()
        self._diagnosed = replace(self._parser.counters)
        self._next_diagnosis = self._repeat_diagnosis = 0.0
        self.opencr = OpenCr(opencr_port, on_lost=self._opencr_lost)
        self._driving = False  # the last command written moved the wheels: heartbeats keep it alive
        self._next_heartbeat = self._next_status = self._next_reconnect = 0.0
        self._heartbeat = 0
        self._why_closed = {"lidar": "", "opencr": ""}  # the last reason reported, to report changes only

    # -- connections ---------------------------------------------------------------------
    def _open_lidar(self) -> None:
        baud = lds.LDS01_BAUD if self.lidar_model == "lds01" else lds.LDS02_BAUD
        try:
            self._lidar = self._serial.Serial(self.lidar_port, baud, timeout=0)
            if self.lidar_model == "lds01":
                self._lidar.write(b"b")  # spin up (newer firmware streams anyway)
        except (OSError, self._serial.SerialException) as exc:
            self._close_lidar()
            raise PortUnavailable(f"{self.lidar_port}: {exc}") from None
        self._diagnosed = replace(self._parser.counters)
        self._next_diagnosis = time.monotonic() + self.DIAGNOSE_S

    def _opencr_lost(self, reason: str) -> None:
        self.counters["opencr_lost"] += 1
        self._driving = False
        self.log(f"error: OpenCR on {self.opencr_port} lost: {reason}; reopening every {self.RECONNECT_S:g} s")
        self._next_reconnect = time.monotonic() + self.RECONNECT_S

    def _report_closed(self, which: str, reason: str) -> None:
        if reason != self._why_closed[which]:  # each new reason once, not a line a second
            self._why_closed[which] = reason
            self.log(f"error: cannot open the {'LiDAR' if which == 'lidar' else 'OpenCR'}: {reason}")

    def _reconnect(self, now: float) -> list[str]:
        """Opens what is closed (at most once a second); the reasons of what stays closed."""
        if now < self._next_reconnect:
            return []
        self._next_reconnect = now + self.RECONNECT_S
        problems = []
        if self._lidar is None:
            self._try_open("lidar", self._open_lidar, f"LiDAR on {self.lidar_port} open", problems)
        if not self.opencr.ok:  # its first write is zero velocity
            self._try_open("opencr", self.opencr.open, f"OpenCR on {self.opencr_port} open, velocity zero, torque on",
                           problems)  # fmt: skip
        return problems

    def _try_open(self, which: str, open_port, opened: str, problems: list[str]) -> None:
        try:
            open_port()
        except PortUnavailable as exc:
            self.counters[f"{which}_reconnect_failures"] += 1
            self._report_closed(which, str(exc))
            problems.append(str(exc))
            return
        self.log(opened)
        self._why_closed[which] = ""

    def start(self, *, wait_for_ports: bool = False) -> None:
        """Opens both ports; PortUnavailable naming every reason unless wait_for_ports."""
        problems = self._reconnect(time.monotonic())
        if problems and not wait_for_ports:
            self.shutdown()
            raise PortUnavailable("; ".join(problems))

    # -- the loop ------------------------------------------------------------------------
    def poll(self) -> list[Sample]:
        now = time.monotonic()
        if self._lidar is None or not self.opencr.ok:
            self._reconnect(now)
        if self.opencr.ok:
            self._service_opencr(now)
        if self._lidar is None:
            return []
        try:
            data = self._lidar.read(4096)
        except (OSError, self._serial.SerialException) as exc:
            self.counters["lidar_disconnects"] += 1
            self.log(f"error: LiDAR on {self.lidar_port} lost: {exc}; no scans, so no motion, until it is back")
            self._close_lidar()
            return []
        out = []
        for rev in self._parser.feed(data):
            o = self.odometry
            out.append(Sample(time.time(), rev.ranges, 0.0, rev.angle_increment, 0.12, o.x, o.y, o.yaw, o.v, o.w))
        c = self._parser.counters
        self.counters["lidar_bad_sync"] = c.bad_sync
        self.counters["lidar_bad_checksum"] = c.bad_checksum
        self.counters["lidar_dropped_revolutions"] = c.bad_packets
        if now >= self._next_diagnosis:
            self._next_diagnosis = now + self.DIAGNOSE_S
            why = lds.lidar_diagnosis(self.lidar_model, self._diagnosed, c)
            # Said when it starts, then every 30 s while it lasts: an error, not a stream.
            if why and now >= self._repeat_diagnosis:
                self.log(f"error: LiDAR on {self.lidar_port}: {why}")
                self._repeat_diagnosis = now + 30.0
            elif not why:
                self._repeat_diagnosis = 0.0
            self._diagnosed = replace(c)
        return out

    def _service_opencr(self, now: float) -> None:
        # Heartbeats only while driving: after a stop the firmware's own 0.5 s timeout then zeroes
        # the command even if every write of ours were lost.
        if self._driving and now >= self._next_heartbeat:
            self._beat(now)
        if now >= self._next_status:
            self._next_status = now + self.STATUS_S
            data = self.opencr.read(*dxl.STATUS_BLOCK)
            if data is None:
                self.counters["opencr_bad_status"] += 1
                return
            try:
                status = dxl.decode_status_block(data)
            except dxl.PacketError:
                self.counters["opencr_bad_status"] += 1
                return
            w, x, y, z = status["orientation"]
            yaw = imu_yaw(w, x, y, z) if all(math.isfinite(q) for q in (w, x, y, z)) and (w or x or y or z) else None
            self.odometry.update(status["ticks"], now, imu=yaw)
            self.last_odometry = now

    def _beat(self, now: float) -> None:
        self._next_heartbeat = now + self.HEARTBEAT_S
        self._heartbeat = (self._heartbeat + 1) % 256
        if not self.opencr.write(dxl.HEARTBEAT, bytes([self._heartbeat])):
            self.counters["opencr_failures"] += 1

    def _close_lidar(self) -> None:
        try:
            if self._lidar is not None:
                self._lidar.close()
        except Exception:  # a vanished port may fail to close; it is gone either way
            pass
        self._lidar = None

    def command(self, v: float, w: float) -> None:
        if not self.opencr.ok:
            self.counters["commands_without_opencr"] += 1
            return
        if v or w:
            if not self._driving:
                self._beat(time.monotonic())  # a fresh heartbeat before the first motion after a stop
            self._driving = True
        if not self.opencr.write(dxl.CMD_LINEAR_X, dxl.velocity_command(v, w)):
            self.counters["opencr_failures"] += 1

    def stop_motors(self) -> bool:
        """Zero velocity, confirmed by reading the goal velocity registers back."""
        self._driving = False
        return self.opencr.ok and self.opencr.stop()

    def shutdown(self, deadline_s: float = 2.0) -> bool:
        """Zero velocity and torque off, confirmed, reopening the board if it must; LiDAR stopped."""
        self._driving = False
        end = time.monotonic() + deadline_s
        confirmed = False
        while not confirmed and time.monotonic() < end:
            if not self.opencr.ok and not open_with_retries(self.opencr, end - time.monotonic()):
                break
            confirmed = self.opencr.stop(torque_off=True)
        if not confirmed:
            self.log(
                f"error: the stop on exit is NOT confirmed ({self.opencr.last_error or 'no reply'}): "
                "the firmware zeroes the wheels 0.5 s after the last heartbeat; check the robot"
            )
        self.opencr.close()
        if self._lidar is not None:
            try:
                if self.lidar_model == "lds01":
                    self._lidar.write(b"e")
            except (OSError, self._serial.SerialException):
                pass
            self._close_lidar()
        return confirmed
