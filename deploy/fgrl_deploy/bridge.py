"""fgrl-bridge: a real TurtleBot3 on the LCM bus, speaking exactly the simulator's messages.

Publishes <prefix>/<robot>/ODOM and SCAN (the policy's 24 beams over the front 180
degrees, in training units) for every full LiDAR revolution, and forwards
<prefix>/<robot>/CMD to the robot, scaled to its limits (deploy/README.md says how).
Safety: no command for --deadman seconds stops the robot; speeds are clamped to the
robot's profile; a reading closer than --stop-distance in the direction of travel stops
forward motion; commands on other run prefixes are refused (counted); on exit, Ctrl-C
or a lost port the robot gets zero velocity and (serial) torque off.

  fgrl-bridge --robot tb3_0 --transport serial --lidar-port /dev/ttyUSB0 --opencr-port /dev/ttyACM0
  fgrl-bridge --robot tb3_0 --transport ros2 --namespace tb3_0 [--stamped]   # ROS 2 bringup running
"""

from __future__ import annotations

import argparse
import math
import re
import select
import signal
import sys
import time
from collections import Counter, deque

import lcm
from fgrl import channels, msgs
from fgrl.auth import AuthError, AuthLCM, host_local, key_from_environment, load_key
from fgrl.bus import open_lcm
from fgrl.nav.config import TaskConfig

from fgrl_deploy.conventions import PAPER, PROFILES, SpeedLimits, policy_beams, to_policy, to_robot
from fgrl_deploy.odometry import BURGER_WHEELS, WAFFLE_WHEELS
from fgrl_deploy.safety import Deadman, SafetyConfig, blocked


def beam_model(rays_per_beam: int) -> str:
    """The bridge's --beam-model that gives a real scan what fgrl-sim --rays-per-beam N gave in training."""
    return "sector" if rays_per_beam > 1 else "nearest"


DEFAULT_BEAM_MODEL = beam_model(TaskConfig().rays_per_beam)


class Bridge:
    """The LCM side: samples in, commands out, with the safety rules in between."""

    def __init__(
        self,
        transport,
        *,
        robot: str,
        lc: lcm.LCM,
        prefix: str = channels.DEFAULT_PREFIX,
        limits: SpeedLimits,
        train: SpeedLimits = PAPER,
        safety: SafetyConfig | None = None,
        beams: int = 24,
        range_max: float = 3.5,
        sector: bool = False,
    ) -> None:
        self.transport, self.robot, self.lc, self.prefix = transport, robot, lc, prefix
        self.limits, self.train, self.safety = limits, train, safety or SafetyConfig()
        self.beams, self.range_max, self.sector = beams, range_max, sector
        self.counters: Counter[str] = Counter()
        self.deadman = Deadman(self.safety.deadman_s)
        self.seq = 0
        self._last_full = None  # the last full scan, for the emergency stop
        self._stopped_by_deadman = True
        self._own_cmd = channels.command(prefix, robot)
        # Every run's commands for a robot of this name, so that foreign ones are counted, not just unheard.
        self._sub = lc.subscribe(f".*/{re.escape(robot)}/CMD", self._on_command)
        # When each observation left, to time the command that answers it (fgrl-bench bridge).
        self._published: dict[int, float] = {}
        self.latencies_s: deque[float] = deque(maxlen=10_000)

    def _on_command(self, channel: str, data: bytes) -> None:
        if channel != self._own_cmd:
            self.counters["foreign_prefix_commands"] += 1
            return
        try:
            m = msgs.velocity_command_t.decode(data)
        except Exception:
            self.counters["decode_errors"] += 1
            return
        if m.robot != self.robot or not (math.isfinite(m.v) and math.isfinite(m.w)):
            self.counters["rejected_commands"] += 1
            return
        v, w = to_robot(m.v, m.w, self.train, self.limits)
        if not (0.0 <= m.v <= self.train.v_max and abs(m.w) <= self.train.w_max):
            self.counters["clamped_commands"] += 1
        if self._last_full is not None and blocked(*self._last_full, v, w, self.safety):
            self.counters["emergency_stops"] += 1
            v = 0.0  # turning in place stays allowed: it is how the policy gets out
        self.deadman.feed(time.monotonic())
        self._stopped_by_deadman = False
        self.transport.command(v, w)
        self.counters["commands"] += 1
        sent = self._published.pop(m.answers_seq, None)
        if sent is not None:
            self.latencies_s.append(time.monotonic() - sent)

    def publish(self, s) -> None:
        """One sample as ODOM then SCAN with a shared seq (what fgrl-sim does)."""
        arrived = time.monotonic()
        self._last_full = (s.ranges, s.angle_min, s.angle_increment)
        beams = policy_beams(
            s.ranges,
            s.angle_min,
            s.angle_increment,
            beams=self.beams,
            range_max=self.range_max,
            range_min=s.range_min,
            sector=self.sector,
        )
        utime = int(s.t * 1e6)
        v, w = to_policy(s.v, s.w, self.train, self.limits)
        o = msgs.odometry_t()
        o.utime, o.robot, o.seq = utime, self.robot, self.seq
        o.x, o.y, o.yaw, o.v, o.w, o.in_contact = s.x, s.y, s.yaw, v, w, False
        scan = msgs.laser_scan_t()
        scan.utime, scan.robot, scan.seq = utime, self.robot, self.seq
        scan.angle_min, scan.angle_increment = -math.pi / 2, math.pi / (self.beams - 1)
        scan.range_min, scan.range_max = 0.0, self.range_max
        scan.ranges, scan.num_ranges = [float(r) for r in beams], self.beams
        self._published[self.seq] = arrived
        if len(self._published) > 100:  # unanswered ones: forget the oldest
            del self._published[min(self._published)]
        self.lc.publish(channels.odometry(self.prefix, self.robot), o.encode())
        self.lc.publish(channels.scan(self.prefix, self.robot), scan.encode())
        self.seq += 1
        self.counters["scans"] += 1

    def spin_once(self, timeout_s: float = 0.01) -> None:
        ready, _, _ = select.select([self.lc.fileno()], [], [], timeout_s)
        if ready:
            self.lc.handle()
        for sample in self.transport.poll():
            self.publish(sample)
        now = time.monotonic()
        if self.deadman.stale(now) and not self._stopped_by_deadman:
            self.transport.stop_motors()
            self.counters["deadman_stops"] += 1
            self._stopped_by_deadman = True

    def close(self) -> None:
        self.lc.unsubscribe(self._sub)
        self.transport.stop()


def build_parser() -> argparse.ArgumentParser:
    s = SafetyConfig()
    p = argparse.ArgumentParser(
        prog="fgrl-bridge", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--robot", required=True, help="robot name on the bus (its channels <prefix>/<robot>/...)")
    p.add_argument("--transport", choices=["serial", "ros2"], required=True)
    p.add_argument("--model", choices=sorted(PROFILES), default="burger", help="TurtleBot3 model (default: burger)")
    p.add_argument("--prefix", default=channels.DEFAULT_PREFIX, help="run prefix (default: fgrl)")
    p.add_argument("--lcm-url", default=None, help="LCM provider URL (default: LCM's, host-local)")
    p.add_argument(
        "--auth-key",
        default=None,
        metavar="FILE",
        help="the run's key file: commands must carry its HMAC (default: $FGRL_AUTH_KEY_FILE; "
        "required when --lcm-url reaches beyond this host)",
    )
    p.add_argument("--insecure", action="store_true", help="accept unauthenticated commands on a network URL")
    p.add_argument("--lidar", choices=["lds01", "lds02"], default="lds01", help="serial: the LiDAR model")
    p.add_argument(
        "--beam-model",
        choices=["nearest", "sector"],
        default=DEFAULT_BEAM_MODEL,
        help="each policy beam is the scan's reading nearest its angle, or the nearest hit within its sector; "
        "match the policy's training: fgrl-sim --rays-per-beam 1 is nearest, more is sector "
        f"(default: {DEFAULT_BEAM_MODEL}, fgrl-sim's default)",
    )
    p.add_argument("--lidar-port", default="/dev/ttyUSB0", help="serial: the LiDAR's port")
    p.add_argument("--opencr-port", default="/dev/ttyACM0", help="serial: the OpenCR board's port")
    p.add_argument("--namespace", default="", help="ros2: the robot's ROS namespace (topics rt/<ns>/scan, ...)")
    p.add_argument("--domain-id", type=int, default=None, help="ros2: DDS domain (default: ROS_DOMAIN_ID or 0)")
    p.add_argument("--stamped", action="store_true", help="ros2: cmd_vel as TwistStamped (Jazzy) instead of Twist")
    p.add_argument(
        "--deadman", type=float, default=s.deadman_s, help=f"stop after this long without a command [s] ({s.deadman_s})"
    )
    p.add_argument(
        "--stop-distance",
        type=float,
        default=s.stop_distance,
        help=f"emergency stop distance ahead [m] ({s.stop_distance})",
    )
    p.add_argument("--status-every", type=float, default=5.0, help="seconds between counter lines on stderr (0: none)")
    return p


def make_transport(args):
    from fgrl_deploy.transports import Ros2Transport, SerialTransport

    if args.transport == "serial":
        wheels = BURGER_WHEELS if args.model == "burger" else WAFFLE_WHEELS
        return SerialTransport(args.lidar_port, args.opencr_port, lidar=args.lidar, wheels=wheels)
    import os

    domain = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0"))
    return Ros2Transport(args.namespace, domain_id=domain, stamped=args.stamped)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.robot in channels.RESERVED_ROBOT_NAMES or "/" in args.robot:
        print(f"fgrl-bridge: error: {args.robot!r} is not a robot name", file=sys.stderr)
        return 2
    if args.deadman <= 0 or args.stop_distance < 0:
        print("fgrl-bridge: error: --deadman must be > 0 and --stop-distance >= 0", file=sys.stderr)
        return 2
    try:
        key = load_key(args.auth_key) if args.auth_key else key_from_environment()
    except AuthError as exc:
        print(f"fgrl-bridge: error: {exc}", file=sys.stderr)
        return 2
    if key is None and not host_local(args.lcm_url) and not args.insecure:
        print(
            f"fgrl-bridge: error: {args.lcm_url or 'the LCM URL'} reaches beyond this host, and anyone on that "
            "network could drive the robot: pass --auth-key FILE (the run's key; docs/multi-host.md), "
            "or --insecure to accept unauthenticated commands",
            file=sys.stderr,
        )
        return 2
    try:
        transport = make_transport(args)
    except Exception as exc:
        print(f"fgrl-bridge: error: {exc}", file=sys.stderr)
        return 2
    lc = open_lcm(args.lcm_url, key=key)
    safety = SafetyConfig(deadman_s=args.deadman, stop_distance=args.stop_distance)
    bridge = Bridge(
        transport,
        robot=args.robot,
        lc=lc,
        prefix=args.prefix,
        limits=PROFILES[args.model],
        safety=safety,
        sector=args.beam_model == "sector",
    )
    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    transport.start()
    print(
        f"fgrl-bridge: {args.robot} ({args.model}, {args.transport}) on prefix {args.prefix}",
        file=sys.stderr,
        flush=True,
    )
    next_status = time.monotonic() + args.status_every
    try:
        while not stopping:
            bridge.spin_once()
            if args.status_every and time.monotonic() >= next_status:
                next_status += args.status_every
                counts = {**bridge.counters, **transport.counters}
                if isinstance(lc, AuthLCM):
                    counts.update({f"refused ({why})": n for why, n in lc.verifier.dropped.items()})
                print(
                    "fgrl-bridge: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())),
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        bridge.close()  # zero velocity and torque off, whatever ended the loop
    return 0


if __name__ == "__main__":
    sys.exit(main())
