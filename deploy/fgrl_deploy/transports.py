"""How the bridge reaches a TurtleBot3: serial (LDS + OpenCR, no ROS) or ROS 2 over DDS.

A transport delivers full scans with the odometry of the moment, takes velocity
commands in the robot's own units, and stops the robot. It never raises for a bad
byte or a vanished port: it counts, stops the motors and reconnects.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass

from fgrl_deploy import dxl, lds
from fgrl_deploy.odometry import WheelOdometry, Wheels, imu_yaw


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

    def __init__(self, lidar_port: str, opencr_port: str, *, lidar: str = "lds01", wheels: Wheels) -> None:
        import serial
        from dynamixel_sdk import PacketHandler, PortHandler

        self._serial = serial
        self.lidar_port, self.opencr_port, self.lidar_model = lidar_port, opencr_port, lidar
        self.counters: Counter[str] = Counter()
        self.odometry = WheelOdometry(wheels)
        self._lidar = None
        self._parser = lds.Lds01Parser() if lidar == "lds01" else lds.Lds02Parser()
        self._port = PortHandler(opencr_port)
        self._packets = PacketHandler(2.0)
        self._opencr_ok = False
        self._next_heartbeat = self._next_status = self._next_reconnect = 0.0
        self._heartbeat = 0

    # -- connections ---------------------------------------------------------------------
    def _open_lidar(self) -> None:
        baud = lds.LDS01_BAUD if self.lidar_model == "lds01" else lds.LDS02_BAUD
        self._lidar = self._serial.Serial(self.lidar_port, baud, timeout=0)
        if self.lidar_model == "lds01":
            self._lidar.write(b"b")  # spin up (newer firmware streams anyway)

    def _open_opencr(self) -> None:
        from dynamixel_sdk import COMM_SUCCESS

        if not self._port.openPort() or not self._port.setBaudRate(dxl.OPENCR_BAUD):
            raise OSError(f"cannot open {self.opencr_port}")
        model, result, _ = self._packets.read2ByteTxRx(self._port, dxl.OPENCR_ID, dxl.MODEL_NUMBER)
        if result != COMM_SUCCESS:
            self._port.closePort()
            raise OSError(f"no OpenCR answers on {self.opencr_port} (ID {dxl.OPENCR_ID})")
        self._write1(dxl.TORQUE_ENABLE, 1)
        self._opencr_ok = True

    def _write1(self, address: int, value: int) -> bool:
        from dynamixel_sdk import COMM_SUCCESS

        result, _ = self._packets.write1ByteTxRx(self._port, dxl.OPENCR_ID, address, value)
        return result == COMM_SUCCESS

    def _reconnect(self, now: float) -> None:
        if now < self._next_reconnect:
            return
        self._next_reconnect = now + self.RECONNECT_S
        try:
            if self._lidar is None:
                self._open_lidar()
        except (OSError, self._serial.SerialException):
            self.counters["lidar_reconnect_failures"] += 1
        try:
            if not self._opencr_ok:
                self._open_opencr()
        except OSError:
            self.counters["opencr_reconnect_failures"] += 1

    def start(self) -> None:
        self._reconnect(time.monotonic())

    # -- the loop ------------------------------------------------------------------------
    def poll(self) -> list[Sample]:
        now = time.monotonic()
        if self._lidar is None or not self._opencr_ok:
            self._reconnect(now)
        if self._opencr_ok:
            self._service_opencr(now)
        out = []
        if self._lidar is not None:
            try:
                data = self._lidar.read(4096)
            except (OSError, self._serial.SerialException):
                self.counters["lidar_disconnects"] += 1
                self._close_lidar()
                self.stop_motors()  # no eyes, no motion
                return out
            for rev in self._parser.feed(data):
                o = self.odometry
                out.append(Sample(time.time(), rev.ranges, 0.0, rev.angle_increment, 0.12, o.x, o.y, o.yaw, o.v, o.w))
            c = self._parser.counters
            self.counters["lidar_bad_sync"] = c.bad_sync
            self.counters["lidar_bad_checksum"] = c.bad_checksum
            self.counters["lidar_incomplete_revolutions"] = c.bad_packets
        return out

    def _service_opencr(self, now: float) -> None:
        from dynamixel_sdk import COMM_SUCCESS

        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.HEARTBEAT_S
            self._heartbeat = (self._heartbeat + 1) % 256
            if not self._write1(dxl.HEARTBEAT, self._heartbeat):
                self._opencr_failure()
                return
        if now >= self._next_status:
            self._next_status = now + self.STATUS_S
            data, result, _ = self._packets.readTxRx(self._port, dxl.OPENCR_ID, *dxl.STATUS_BLOCK)
            if result != COMM_SUCCESS or len(data) != dxl.STATUS_BLOCK[1]:
                self.counters["opencr_bad_status"] += 1
                return
            try:
                status = dxl.decode_status_block(bytes(data))
            except dxl.PacketError:
                self.counters["opencr_bad_status"] += 1
                return
            w, x, y, z = status["orientation"]
            yaw = imu_yaw(w, x, y, z) if all(math.isfinite(q) for q in (w, x, y, z)) and (w or x or y or z) else None
            self.odometry.update(status["ticks"], now, imu=yaw)

    def _opencr_failure(self) -> None:
        self.counters["opencr_failures"] += 1
        if self.counters["opencr_failures"] % 5 == 0:  # five in a row: the port is gone; reopen
            self._opencr_ok = False
            self._port.closePort()

    def _close_lidar(self) -> None:
        try:
            if self._lidar is not None:
                self._lidar.close()
        except Exception:  # a vanished port may fail to close; it is gone either way
            pass
        self._lidar = None

    def command(self, v: float, w: float) -> None:
        from dynamixel_sdk import COMM_SUCCESS

        if not self._opencr_ok:
            return
        result, _ = self._packets.writeTxRx(
            self._port, dxl.OPENCR_ID, dxl.CMD_LINEAR_X, 24, list(dxl.velocity_command(v, w))
        )
        if result != COMM_SUCCESS:
            self._opencr_failure()

    def stop_motors(self) -> None:
        self.command(0.0, 0.0)

    def stop(self) -> None:
        """Zero velocity, torque off, LiDAR stopped, ports closed."""
        if self._opencr_ok:
            self.command(0.0, 0.0)
            self._write1(dxl.TORQUE_ENABLE, 0)
            self._port.closePort()
            self._opencr_ok = False
        if self._lidar is not None:
            try:
                if self.lidar_model == "lds01":
                    self._lidar.write(b"e")
            except (OSError, self._serial.SerialException):
                pass
            self._close_lidar()


class Ros2Transport:
    """A plain DDS participant with ROS 2's types: rt/<ns>/scan and odom in, cmd_vel out."""

    def __init__(self, namespace: str = "", *, domain_id: int = 0, stamped: bool = False) -> None:
        from cyclonedds.core import Qos
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.qos import Policy
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from fgrl_deploy import ros2_types as rt

        self.rt, self.stamped = rt, stamped
        self.counters: Counter[str] = Counter()
        self.participant = DomainParticipant(domain_id)
        sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile)
        reliable = Qos(
            Policy.Reliability.Reliable(max_blocking_time=100_000_000),
            Policy.History.KeepLast(10),
            Policy.Durability.Volatile,
        )
        self.scan_reader = DataReader(
            self.participant, Topic(self.participant, rt.topic(namespace, "scan"), rt.LaserScan), qos=sensor
        )
        self.odom_reader = DataReader(
            self.participant, Topic(self.participant, rt.topic(namespace, "odom"), rt.Odometry), qos=reliable
        )
        kind = rt.TwistStamped if stamped else rt.Twist
        self.cmd_writer = DataWriter(
            self.participant, Topic(self.participant, rt.topic(namespace, "cmd_vel"), kind), qos=reliable
        )
        self._odom = None

    def start(self) -> None:
        pass

    def poll(self) -> list[Sample]:
        for m in self.odom_reader.take(N=20):
            if isinstance(m, self.rt.Odometry):
                self._odom = m
        out = []
        for s in self.scan_reader.take(N=10):
            if not isinstance(s, self.rt.LaserScan):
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
        twist = self.rt.Twist(linear=self.rt.Vector3(x=v), angular=self.rt.Vector3(z=w))
        if self.stamped:
            now = time.time()
            header = self.rt.Header(
                stamp=self.rt.Time(sec=int(now), nanosec=int((now % 1) * 1e9)), frame_id="base_link"
            )
            self.cmd_writer.write(self.rt.TwistStamped(header=header, twist=twist))
        else:
            self.cmd_writer.write(twist)

    def stop_motors(self) -> None:
        self.command(0.0, 0.0)

    def stop(self) -> None:
        for _ in range(3):  # reliable, but the robot's reader may be catching up
            self.command(0.0, 0.0)
            time.sleep(0.02)
