"""fgrl-bridge: a real TurtleBot3 on the LCM bus, speaking exactly the simulator's messages.

Publishes <prefix>/<robot>/ODOM and SCAN (the policy's 24 beams over the front 180
degrees, in training units) for every full LiDAR revolution, and forwards
<prefix>/<robot>/CMD to the robot, clamped and scaled to its wheels (deploy/README.md
says how). It fails safe: no command for --deadman seconds, no scan for --scan-timeout or
no odometry for --odometry-timeout stops the robot, and the last two refuse commands until
fresh data returns; every stop is confirmed (serial: the goal velocity registers read back
as zero; ROS 2: the robot's reader acknowledged it) and an unconfirmed one is an error
every second; a reading closer than --stop-distance in the direction of travel stops
forward motion; commands on other run prefixes are refused (counted). SIGTERM, SIGINT,
SIGHUP and SIGQUIT end in zero velocity and (serial) torque off; the exit status is 0 when
that stop was confirmed, 1 when not, 2 for bad flags or (without --wait-for-ports) a port
that cannot be opened.

  fgrl-bridge --robot tb3_0 --transport serial --lidar-port /dev/ttyUSB0 --opencr-port /dev/ttyACM0
  fgrl-bridge --robot tb3_0 --transport ros2      # topics rt/tb3_0/scan, odom, cmd_vel (--namespace)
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

from fgrl.task.config import TaskConfig
from fgrl.transport import channels, msgs
from fgrl.transport.auth import AuthLCM, run_key
from fgrl.transport.bus import open_lcm
from fgrl_deploy.conventions import PAPER, PROFILES, SpeedLimits, policy_beams, to_policy, to_robot
from fgrl_deploy.opencr import PortUnavailable
from fgrl_deploy.safety import Deadman, SafetyConfig, blocked
from fgrl_deploy.transport_choice import MissingDependency, make_transport
from fgrl_deploy.transports import _stderr


def beam_model(rays_per_beam: int) -> str:
    """The bridge's --beam-model that gives a real scan what fgrl-sim --rays-per-beam N gave in training."""
    return "sector" if rays_per_beam > 1 else "nearest"


DEFAULT_BEAM_MODEL = beam_model(TaskConfig().rays_per_beam)
STOP_RETRY_S = 0.05  # an unconfirmed stop is written and read back again this often
ERROR_EVERY_S = 1.0  # an unconfirmed stop, and refused commands, are said this often


class Bridge:
    """The LCM side: samples in, commands out, with the safety rules in between.

    Two states: driving (commands are forwarded) and stopping (a stop was asked for and is
    written again every STOP_RETRY_S until the transport confirms it). A stop is asked for by
    the deadman, by missing scans and by missing odometry; the last two also refuse every
    command until fresh data returns. Stops are counted by reason when confirmed.
    """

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
        log=_stderr,
    ) -> None:
        self.transport, self.robot, self.lc, self.prefix = transport, robot, lc, prefix
        self.limits, self.train, self.safety = limits, train, safety or SafetyConfig()
        self.beams, self.range_max, self.sector, self.log = beams, range_max, sector, log
        self.counters: Counter[str] = Counter()
        self.deadman = Deadman(self.safety.deadman_s)
        self.seq = 0
        self._last_full = None  # the last full scan, for the emergency stop
        self._last_scan: float | None = None  # [s], monotonic
        self._started = time.monotonic()
        self._driving = False
        self._stop_reason: str | None = None  # a stop asked for and not yet confirmed
        self._stop_since = self._next_stop_try = self._next_stop_error = self._next_refusal_note = 0.0
        self._own_cmd = channels.command(prefix, robot)
        # Its own run's commands on their exact channel: on LCM's multi-port provider a pattern
        # learns a new channel's port from its publisher's announcement and misses what came first.
        # Every other run's commands for a robot of this name by pattern (its own excluded: each
        # message meets one subscription, and is verified once), so that they are counted.
        others = f"(?!{channels.exact(self._own_cmd)}$).*/{re.escape(robot)}/CMD"
        self._subs = [lc.subscribe(channels.exact(self._own_cmd), self._on_command),
                      lc.subscribe(others, self._on_foreign_command)]  # fmt: skip
        # When each observation left, to time the command that answers it (fgrl-bench bridge).
        self._published: dict[int, float] = {}
        self.latencies_s: deque[float] = deque(maxlen=10_000)

    # -- what may move the robot ----------------------------------------------------------
    def hold_reason(self, now: float) -> str | None:
        """Why no command may move the robot now: 'no_scan', 'no_odometry', or None."""
        scan = self._last_scan if self._last_scan is not None else self._started
        if now - scan > self.safety.scan_timeout_s:
            return "no_scan"
        odometry = self.transport.last_odometry if self.transport.last_odometry is not None else self._started
        if now - odometry > self.safety.odometry_timeout_s:
            return "no_odometry"
        return None

    def _ask_stop(self, reason: str, now: float) -> None:
        self._driving = False
        if self._stop_reason is None:
            self._stop_reason, self._stop_since = reason, now
            self._next_stop_try = self._next_stop_error = now
        self._confirm_stop(now)

    def _confirm_stop(self, now: float) -> None:
        if now < self._next_stop_try:
            return
        self._next_stop_try = now + STOP_RETRY_S
        if self.transport.stop_motors():
            self.counters[f"{self._stop_reason}_stops"] += 1
            if now - self._stop_since > ERROR_EVERY_S:
                self.log(f"stop ({self._stop_reason}) confirmed after {now - self._stop_since:.1f} s")
            self._stop_reason = None
            self.counters.pop("UNCONFIRMED_STOP_S", None)
            return
        self.counters["stop_retries"] += 1
        self.counters["UNCONFIRMED_STOP_S"] = round(now - self._stop_since, 1)
        if now >= self._next_stop_error:
            self._next_stop_error = now + ERROR_EVERY_S
            self.log(
                f"error: stop ({self._stop_reason}) NOT confirmed for {now - self._stop_since:.1f} s; "
                "writing zero again every 50 ms"
            )

    def _refuse(self, reason: str, now: float) -> None:
        self.counters[f"refused_commands ({reason})"] += 1
        if now >= self._next_refusal_note:
            self._next_refusal_note = now + ERROR_EVERY_S
            what = {"no_scan": "no scan", "no_odometry": "no odometry"}[reason]
            self.log(f"refusing commands: {what} for longer than the timeout; the robot stays stopped")

    # -- LCM in and out -------------------------------------------------------------------
    def _on_foreign_command(self, _channel: str, _data: bytes) -> None:
        self.counters["foreign_prefix_commands"] += 1

    def _on_command(self, channel: str, data: bytes) -> None:
        try:
            m = msgs.velocity_command_t.decode(data)
        except Exception:
            self.counters["decode_errors"] += 1
            return
        if m.robot != self.robot or not (math.isfinite(m.v) and math.isfinite(m.w)):
            self.counters["rejected_commands"] += 1
            return
        now = time.monotonic()
        hold = self.hold_reason(now)
        if hold is not None:
            self._refuse(hold, now)
            return
        v, w = to_robot(m.v, m.w, self.train, self.limits)
        if not (0.0 <= m.v <= self.train.v_max and abs(m.w) <= self.train.w_max):
            self.counters["clamped_commands"] += 1
        if self._last_full is not None and blocked(*self._last_full, v, w, self.safety):
            self.counters["emergency_stops"] += 1
            v = 0.0  # turning in place stays allowed: it is how the policy gets out
        self.deadman.feed(now)
        self._stop_reason = None  # a fresh command supersedes a deadman stop still being confirmed
        self.counters.pop("UNCONFIRMED_STOP_S", None)
        self._driving = True
        self.transport.command(v, w)
        self.counters["commands"] += 1
        sent = self._published.pop(m.answers_seq, None)
        if sent is not None:
            self.latencies_s.append(now - sent)

    def publish(self, s) -> None:
        """One sample as ODOM then SCAN with a shared seq (what fgrl-sim does)."""
        arrived = time.monotonic()
        self._last_full = (s.ranges, s.angle_min, s.angle_increment)
        self._last_scan = arrived
        odometry = self.transport.last_odometry
        if odometry is None or arrived - odometry > self.safety.odometry_timeout_s:
            self.counters["scans_without_odometry"] += 1  # an observation must be true, or absent
            return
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
        hold = self.hold_reason(now)
        if self._driving and hold is not None:
            self._ask_stop(hold, now)
        elif self._driving and self.deadman.stale(now):
            self._ask_stop("deadman", now)
        elif self._stop_reason is not None:
            self._confirm_stop(now)

    def close(self) -> bool:
        """Zero velocity and (serial) torque off, confirmed; True when it was."""
        for sub in self._subs:
            self.lc.unsubscribe(sub)
        return self.transport.shutdown()


def _add_transport_options(p: argparse.ArgumentParser) -> None:
    """Each transport's own flags, in a group of its own."""
    serial_group = p.add_argument_group("serial transport (LDS LiDAR + OpenCR, no ROS on the robot)")
    serial_group.add_argument("--lidar", choices=["lds01", "lds02"], default="lds01", help="the LiDAR model")
    serial_group.add_argument(
        "--lidar-checksum",
        choices=["check", "ignore"],
        default="check",
        help="LDS-01: drop packets that fail the checksum (default), or take them (a firmware with another rule)",
    )
    serial_group.add_argument("--lidar-port", default="/dev/ttyUSB0", help="the LiDAR's port")
    serial_group.add_argument("--opencr-port", default="/dev/ttyACM0", help="the OpenCR board's port")
    ros_group = p.add_argument_group("ros2 transport (a stock TurtleBot3 bringup on the robot)")
    ros_group.add_argument(
        "--namespace",
        default=None,
        help="the robot's ROS namespace: topics rt/<ns>/scan, odom, cmd_vel (default: the robot's name; "
        "'' for a bringup without one, topics rt/scan, ...)",
    )
    ros_group.add_argument("--domain-id", type=int, default=None, help="DDS domain (default: ROS_DOMAIN_ID or 0)")
    ros_group.add_argument(
        "--cmd-vel",
        choices=["auto", "twist", "stamped"],
        default="auto",
        help="cmd_vel's type: auto writes what the robot subscribes (Twist on Humble, TwistStamped on Jazzy)",
    )
    ros_group.add_argument("--stamped", action="store_true", help="the same as --cmd-vel stamped")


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
    p.add_argument(
        "--no-auth",
        "--insecure",
        dest="no_auth",
        action="store_true",
        help="accept unauthenticated commands on an --lcm-url that leaves this host (an isolated network only)",
    )
    p.add_argument(
        "--beam-model",
        choices=["nearest", "sector"],
        default=DEFAULT_BEAM_MODEL,
        help="each policy beam is the scan's reading nearest its angle, or the nearest hit within its sector; "
        "match the policy's training: fgrl-sim --rays-per-beam 1 is nearest, more is sector "
        f"(default: {DEFAULT_BEAM_MODEL}, fgrl-sim's default)",
    )
    p.add_argument(
        "--deadman", type=float, default=s.deadman_s, help=f"stop after this long without a command [s] ({s.deadman_s})"
    )
    p.add_argument(
        "--scan-timeout",
        type=float,
        default=s.scan_timeout_s,
        help=f"stop and refuse commands after this long without a scan [s] ({s.scan_timeout_s}: two LDS turns)",
    )
    p.add_argument(
        "--odometry-timeout",
        type=float,
        default=s.odometry_timeout_s,
        help=f"the same without odometry [s] ({s.odometry_timeout_s})",
    )
    p.add_argument(
        "--stop-distance",
        type=float,
        default=s.stop_distance,
        help=f"emergency stop distance ahead [m] ({s.stop_distance})",
    )
    p.add_argument(
        "--wait-for-ports",
        action="store_true",
        help="a port that cannot be opened at start is retried every second (default: an error, exit 2)",
    )
    p.add_argument("--status-every", type=float, default=5.0, help="seconds between counter lines on stderr (0: none)")
    _add_transport_options(p)
    return p


def flag_problem(args) -> str | None:
    if args.robot in channels.RESERVED_ROBOT_NAMES or "/" in args.robot:
        return f"{args.robot!r} is not a robot name"
    if not args.deadman > 0 or not args.stop_distance >= 0:
        return "--deadman must be > 0 and --stop-distance >= 0"
    if not (args.scan_timeout > 0 and args.odometry_timeout > 0):
        return "--scan-timeout and --odometry-timeout must be > 0"
    if args.stamped and args.cmd_vel not in ("auto", "stamped"):
        return "--stamped contradicts --cmd-vel " + args.cmd_vel
    return None


def bus_key(args):
    """The auth key, or an error sentence (an LCM URL beyond this host needs one)."""
    key, refused = run_key(args.auth_key, args.lcm_url, no_auth=args.no_auth)
    return (None, refused) if refused else (key, None)


def status_line(bridge: Bridge, lc) -> str:
    counts = {**bridge.counters, **bridge.transport.counters}
    if isinstance(lc, AuthLCM):
        counts.update({f"refused ({why})": n for why, n in lc.verifier.dropped.items()})
    if not any(counts.values()):
        return "fgrl-bridge: nothing yet (no command, scan or refusal since start)"
    return "fgrl-bridge: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))


def run(bridge: Bridge, lc, status_every: float) -> bool:
    """Spins until one of the four ending signals; True when the final stop was confirmed."""
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT):
        # A flag only: the transaction in flight completes, then the loop ends and the stop is written.
        signal.signal(sig, lambda signum, _frame: stopping.append(signum))
    next_status = time.monotonic() + status_every
    try:
        while not stopping:
            bridge.spin_once()
            if status_every and time.monotonic() >= next_status:
                next_status += status_every
                print(status_line(bridge, lc), file=sys.stderr, flush=True)
    finally:
        confirmed = bridge.close()  # zero velocity and torque off, whatever ended the loop
    why = signal.Signals(stopping[0]).name if stopping else "an error"
    print(
        f"fgrl-bridge: ended by {why}; the stop on exit {'is confirmed' if confirmed else 'is NOT confirmed'}",
        file=sys.stderr,
        flush=True,
    )
    return confirmed


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    problem = flag_problem(args)
    key, key_problem = bus_key(args)
    if problem or key_problem:
        print(f"fgrl-bridge: error: {problem or key_problem}", file=sys.stderr)
        return 2
    try:
        transport = make_transport(args)
        transport.start(wait_for_ports=args.wait_for_ports)
    except MissingDependency as exc:
        print(f"fgrl-bridge: error: {exc}", file=sys.stderr)
        return 2
    except (PortUnavailable, ValueError, OSError) as exc:
        hint = "" if args.wait_for_ports else " (--wait-for-ports keeps trying)"
        print(f"fgrl-bridge: error: {exc}{hint}", file=sys.stderr)
        return 2
    lc = open_lcm(args.lcm_url, key=key)
    safety = SafetyConfig(
        deadman_s=args.deadman,
        stop_distance=args.stop_distance,
        scan_timeout_s=args.scan_timeout,
        odometry_timeout_s=args.odometry_timeout,
    )
    bridge = Bridge(
        transport,
        robot=args.robot,
        lc=lc,
        prefix=args.prefix,
        limits=PROFILES[args.model],
        safety=safety,
        sector=args.beam_model == "sector",
    )
    print(
        f"fgrl-bridge: {args.robot} ({args.model}, {args.transport}) on prefix {args.prefix}",
        file=sys.stderr,
        flush=True,
    )
    return 0 if run(bridge, lc, args.status_every) else 1


if __name__ == "__main__":
    sys.exit(main())
