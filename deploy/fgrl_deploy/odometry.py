"""Wheel odometry as turtlebot3_node computes it (encoders, with the IMU's yaw)."""

from __future__ import annotations

import math
from dataclasses import dataclass

TICK_TO_RAD = 2 * math.pi / 4096


@dataclass(frozen=True)
class Wheels:
    radius: float  # [m]
    separation: float  # [m]


BURGER_WHEELS = Wheels(0.033, 0.160)
WAFFLE_WHEELS = Wheels(0.033, 0.287)


def imu_yaw(w: float, x: float, y: float, z: float) -> float:
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class WheelOdometry:
    """Integrates ticks into (x, y, yaw, v, w) in the odometry frame of the start."""

    def __init__(self, wheels: Wheels, *, use_imu: bool = True) -> None:
        self.wheels, self.use_imu = wheels, use_imu
        self.x = self.y = self.yaw = self.v = self.w = 0.0
        self._ticks: tuple[int, int] | None = None
        self._imu_yaw: float | None = None
        self._imu_offset = 0.0
        self._t: float | None = None

    def update(self, ticks: tuple[int, int], t: float, imu: float | None = None) -> None:
        """New encoder ticks (left, right) at time t [s], with the IMU yaw [rad] if there is one."""
        if self._ticks is None:
            self._ticks, self._t = ticks, t
            if imu is not None:
                self._imu_offset = imu - self.yaw
                self._imu_yaw = imu
            return
        dl = (ticks[0] - self._ticks[0]) * TICK_TO_RAD
        dr = (ticks[1] - self._ticks[1]) * TICK_TO_RAD
        r, sep = self.wheels.radius, self.wheels.separation
        ds = r * (dr + dl) / 2
        if self.use_imu and imu is not None and self._imu_yaw is not None:
            dtheta = math.remainder(imu - self._imu_yaw, 2 * math.pi)
        else:
            dtheta = r * (dr - dl) / sep
        self.x += ds * math.cos(self.yaw + dtheta / 2)
        self.y += ds * math.sin(self.yaw + dtheta / 2)
        self.yaw = math.remainder(self.yaw + dtheta, 2 * math.pi)
        dt = t - self._t
        if dt > 0:
            self.v, self.w = ds / dt, dtheta / dt
        self._ticks, self._t = ticks, t
        if imu is not None:
            self._imu_yaw = imu
