"""One robot's side of the simulator protocol, over LCM.

The same messages come from fgrl-sim and from the real-robot bridge, so this
client does not know which one it talks to. In lockstep a lost command or a
lost observation must not hang anyone: the client re-sends the same command
(the simulator republishes an observation it already produced) and gives up
with SimulatorSilent after a bounded number of tries.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import lcm
import numpy as np

from fgrl.transport import channels, msgs
from fgrl.transport.bus import open_lcm


class SimulatorSilent(RuntimeError):
    """No answer from the simulator (or bridge) within the client's timeout."""


ESTABLISHED = 3
"""Statuses of one simulator instance naming a robot before the client counts that instance
(a real simulator says one every heartbeat; garbage or a forged status is not repeated)."""


class SimulatorConflict(RuntimeError):
    """Two simulators answer for this robot at once (another run on this bus and prefix): its
    observations would be a mix of two worlds."""


class ResetRejected(RuntimeError):
    """The simulator refused a reset; the message says why."""


@dataclass(frozen=True)
class Observation:
    """One robot's scan and odometry of one step (they share seq)."""

    seq: int
    utime: int  # [us]
    ranges: np.ndarray  # [m], float32, beam 0 on the robot's right
    angle_min: float  # [rad]
    angle_increment: float  # [rad]
    range_max: float  # [m]
    x: float  # [m]
    y: float  # [m]
    yaw: float  # [rad]
    v: float  # [m/s]
    w: float  # [rad/s]
    in_contact: bool


MAX_HOLD_STEPS = msgs.velocity_command_t.MAX_HOLD_STEPS

ALWAYS_CARRIED_BYTES = 16_384
"""A reset this small reaches any simulator: its max_reset_bytes is nine tenths of its socket
buffer, and no kernel grants one this small. A larger reset is checked against the limit the
simulator states in every status, waiting for the first where none has come yet."""


@dataclass(frozen=True)
class _Held:
    """The command in flight: it answers observation `answered` and holds hold_steps steps."""

    v: float
    w: float
    answered: int
    hold_steps: int

    @property
    def last(self) -> int:
        return self.answered + self.hold_steps


class SimClient:
    """Drives one robot: reset its world, send commands, wait for observations."""

    def __init__(
        self,
        robot: str,
        *,
        lcm_url: str | None = None,
        prefix: str = channels.DEFAULT_PREFIX,
        timeout_s: float = 0.5,
        retries: int = 6,
        lc: lcm.LCM | None = None,
    ) -> None:
        """lc: an LCM instance to share with other clients (one socket for many robots)."""
        if robot in channels.RESERVED_ROBOT_NAMES or "/" in robot or not robot:
            raise ValueError(f"bad robot name {robot!r}")
        self.robot = robot
        self.prefix = prefix
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.lc = lc if lc is not None else open_lcm(lcm_url)
        self._scans: dict[int, msgs.laser_scan_t] = {}
        self._odoms: dict[int, msgs.odometry_t] = {}
        # Bounded: heartbeats keep coming whether anyone reads them or not.
        self._statuses: deque[msgs.sim_status_t] = deque(maxlen=256)
        # The simulator instance answering for this robot, and those it replaced (a restarted
        # simulator is a new instance; a replaced one that speaks again is a second simulator).
        self._instance, self._replaced, self.conflict = 0, set(), None
        self._heard: dict[int, tuple[int, int]] = {}  # statuses naming this robot by instance: count, newest utime
        self.max_reset_bytes: int | None = None  # what the simulator says its transport carries
        self.decode_errors = 0
        self.seq: int | None = None  # the observation the next command answers
        self._in_flight: _Held | None = None  # the command of step_async
        self._cmd_channel = channels.command(prefix, robot)
        self._reset_channel = channels.reset(prefix)
        self._subs = [
            self.lc.subscribe(channels.scan(prefix, robot), self._on_scan),
            self.lc.subscribe(channels.odometry(prefix, robot), self._on_odom),
            self.lc.subscribe(channels.status(prefix), self._on_status),
        ]

    # -- receiving ---------------------------------------------------------
    def _decode(self, cls, data):
        try:
            return cls.decode(data)
        except Exception:  # a malformed message must not kill the agent
            self.decode_errors += 1
            return None

    def _on_scan(self, _channel: str, data: bytes) -> None:
        m = self._decode(msgs.laser_scan_t, data)
        if m is None or m.robot != self.robot:
            return
        if not (m.num_ranges > 0 and all(math.isfinite(r) and r >= 0 for r in m.ranges)):
            self.decode_errors += 1  # a forged or broken scan must not reach a policy or a replay buffer
            return
        self._scans[m.seq] = m

    def _on_odom(self, _channel: str, data: bytes) -> None:
        m = self._decode(msgs.odometry_t, data)
        if m is None or m.robot != self.robot:
            return
        if not all(math.isfinite(x) for x in (m.x, m.y, m.yaw, m.v, m.w)):
            self.decode_errors += 1
            return
        self._odoms[m.seq] = m

    def _on_status(self, _channel: str, data: bytes) -> None:
        m = self._decode(msgs.sim_status_t, data)
        if m is not None:
            self._statuses.append(m)
            self.max_reset_bytes = m.max_reset_bytes or None
            if m.instance and self.robot in m.robots and m.clock in ("lockstep", "realtime"):
                self._note_instance(m.instance, m.utime)

    def _note_instance(self, instance: int, utime: int) -> None:
        heard, newest = self._heard.get(instance, (0, -1))
        if utime <= newest:  # replayed or out of order: proves nothing
            return
        heard += 1
        self._heard[instance] = (heard, utime)
        if heard < ESTABLISHED:  # a message or two prove nothing: garbage, a forged status
            if len(self._heard) > 256:
                self._heard = {i: h for i, h in self._heard.items() if h[0] >= ESTABLISHED}
            return
        if instance == self._instance:
            return
        if instance in self._replaced and self.conflict is None:
            self.conflict = (
                f"two simulators answer for robot {self.robot!r} on prefix {self.prefix!r} (instances "
                f"{self._instance} and {instance}): another run shares this bus and prefix; stopping instead "
                "of learning from a mix of two worlds"
            )
        elif instance != self._instance:
            if self._instance:
                self._replaced.add(self._instance)
            self._instance = instance

    def _pump(self, deadline: float) -> bool:
        """Handles messages until one arrives or the deadline passes."""
        if self.conflict:
            raise SimulatorConflict(self.conflict)
        left_ms = int((deadline - time.monotonic()) * 1000)
        try:
            return left_ms > 0 and self.lc.handle_timeout(left_ms) > 0
        except OSError:  # a signal (SIGTERM for a clean stop) interrupted the wait
            return False

    def _take(self, seq: int) -> Observation | None:
        if seq not in self._scans or seq not in self._odoms:
            return None
        s, o = self._scans.pop(seq), self._odoms.pop(seq)
        # Anything older is a duplicate or from a past episode.
        for book in (self._scans, self._odoms):
            for old in [k for k in book if k < seq]:
                del book[old]
        self.seq = seq
        return Observation(
            seq=seq,
            utime=o.utime,
            ranges=np.asarray(s.ranges, dtype=np.float32),
            angle_min=s.angle_min,
            angle_increment=s.angle_increment,
            range_max=s.range_max,
            x=o.x,
            y=o.y,
            yaw=o.yaw,
            v=o.v,
            w=o.w,
            in_contact=bool(o.in_contact),
        )

    def _newest_complete(self, newer_than: int) -> int | None:
        done = [k for k in self._scans if k in self._odoms and k > newer_than]
        return max(done) if done else None

    # -- the protocol ------------------------------------------------------
    def wait_status(self, kind: int, timeout_s: float, episode_id: int | None = None):
        """Waits for a status report of the given kind (and episode); None on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            while self._statuses:
                s = self._statuses.popleft()
                if s.kind == kind and (episode_id is None or s.episode_id == episode_id):
                    return s
            if not self._pump(deadline) and time.monotonic() >= deadline:
                return None

    def reset(self, reset: msgs.episode_reset_t) -> Observation:
        """Sends a reset and returns this robot's first observation of the episode."""
        data = reset.encode()
        if self.max_reset_bytes is None and len(data) > ALWAYS_CARRIED_BYTES:
            # The limit comes with the simulator's statuses: a first reset too large to be sure of
            # waits for one, so it gets the answer every later one would.
            deadline = time.monotonic() + self.timeout_s * self.retries
            while self.max_reset_bytes is None and (self._pump(deadline) or time.monotonic() < deadline):
                pass
            if self.max_reset_bytes is None:
                raise SimulatorSilent(self._silence("reset", self._reset_channel))
        if self.max_reset_bytes is not None and len(data) > self.max_reset_bytes:
            # Sent, it would be lost whole in the simulator's socket buffer, without an answer.
            raise ResetRejected(
                f"episode {reset.episode_id}: the reset is {len(data)} bytes, more than the {self.max_reset_bytes} "
                "bytes the simulator's transport carries (its max_reset_bytes: raise net.core.rmem_max, "
                "docs/simulator.md)"
            )
        # The past world's observations may still come, after this reset's answer even: channels
        # on ports of their own (LCM's mpudpm) are not delivered in the order they were sent. The
        # new world's first observation is newer than any the past world's last command can make.
        floor = max(-1 if self.seq is None else self.seq, self._in_flight.last if self._in_flight else -1)
        self._statuses.clear()
        self._in_flight = None
        for _ in range(self.retries):
            self.lc.publish(self._reset_channel, data)
            deadline = time.monotonic() + self.timeout_s
            while True:
                answers = [s for s in self._statuses if s.episode_id == reset.episode_id and self.robot in s.robots]
                for s in answers:
                    if s.kind == msgs.sim_status_t.RESET_REJECTED:
                        raise ResetRejected(f"episode {reset.episode_id}: {s.reason}")
                seq = self._newest_complete(floor)
                accepted = any(s.kind == msgs.sim_status_t.RESET_ACCEPTED for s in answers)
                if seq is not None and accepted:
                    self._statuses.clear()
                    return self._take(seq)
                if not self._pump(deadline) and time.monotonic() >= deadline:
                    break
        raise SimulatorSilent(self._silence("reset", self._reset_channel))

    def observe(self, timeout_s: float | None = None) -> Observation:
        """Waits for the next observation without commanding (realtime clock, bridge)."""
        floor = -1 if self.seq is None else self.seq
        wait_s = self.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + wait_s
        while True:
            seq = self._newest_complete(floor)
            if seq is not None:
                return self._take(seq)
            if not self._pump(deadline) and time.monotonic() >= deadline:
                raise SimulatorSilent(self._silence("observation", channels.scan(self.prefix, self.robot), wait_s))

    def send_command(self, v: float, w: float, answers_seq: int | None = None, hold_steps: int = 1) -> None:
        """Publishes one velocity command answering the current (or given) observation; in
        lockstep it holds for hold_steps steps (MAX_HOLD_STEPS at most)."""
        if answers_seq is None:
            if self.seq is None:
                raise RuntimeError("no observation yet: reset (or observe) first")
            answers_seq = self.seq
        if not 1 <= hold_steps <= MAX_HOLD_STEPS:
            raise ValueError(f"hold_steps must be 1 to {MAX_HOLD_STEPS}, got {hold_steps}")
        c = msgs.velocity_command_t()
        c.utime = int(time.time() * 1e6)
        c.robot = self.robot
        c.answers_seq = int(answers_seq)
        c.hold_steps = int(hold_steps)
        c.v = float(v)
        c.w = float(w)
        self.lc.publish(self._cmd_channel, c.encode())

    def step(self, v: float, w: float) -> Observation:
        """Lockstep: commands (v, w) and returns the observation of the next step."""
        self.step_async(v, w)
        return self.step_wait()

    def step_async(self, v: float, w: float, hold_steps: int = 1) -> None:
        """The first half of step(): sends the command and returns at once, so that the caller
        can compute (a TD3 update, say) while the simulator steps; step_wait() collects, once
        per step of the hold (one command, hold_steps observations)."""
        if self.seq is None:
            raise RuntimeError("no observation yet: reset first")
        if self.holding:
            raise RuntimeError(
                f"the command in flight holds until observation {self._in_flight.last}; "
                f"collect it with step_wait() (now at {self.seq}) or reset"
            )
        self.send_command(v, w, self.seq, hold_steps)
        self._in_flight = _Held(v, w, self.seq, hold_steps)

    @property
    def holding(self) -> bool:
        """Whether the command in flight has observations still to come (step_wait them)."""
        return self._in_flight is not None and self.seq < self._in_flight.last

    def step_wait(self) -> Observation:
        """The second half of step(): the next observation of the command in flight,
        re-sending the command when it does not come. An observation lost inside a hold is
        skipped (the simulator republishes only its newest): the next one comes instead."""
        if not self.holding:
            raise RuntimeError("no command in flight: step_async() first")
        held = self._in_flight
        for attempt in range(self.retries):
            if attempt:
                self.send_command(held.v, held.w, held.answered, held.hold_steps)
            obs = self.wait_for(self.seq + 1, self.timeout_s, last=held.last)
            if obs is not None:
                return obs
        raise SimulatorSilent(self._silence("observation", self._cmd_channel))

    def wait_for(self, seq: int, timeout_s: float, last: int | None = None) -> Observation | None:
        """The observation with this seq (a republished one too), or with the lowest seq up to
        last that has come; None on timeout."""
        last = seq if last is None else last
        deadline = time.monotonic() + timeout_s
        while True:
            if seq in self._scans and seq in self._odoms:
                return self._take(seq)
            later = [k for k in self._scans if seq < k <= last and k in self._odoms]
            if later:  # loopback delivers in order: seq was lost
                return self._take(min(later))
            if not self._pump(deadline) and time.monotonic() >= deadline:
                return None

    def _silence(self, what: str, channel: str, waited_s: float | None = None) -> str:
        """What went unanswered; waited_s for a plain wait (observe), else the retried sends."""
        if waited_s is None:
            waited = f"{self.timeout_s * self.retries:.1f} s after {self.retries} sends on {channel}"
        else:
            waited = f"{waited_s:.1f} s on {channel}"
        return (
            f"no {what} for robot {self.robot!r} within {waited}: is fgrl-sim (or fgrl-bridge) running "
            f"with --prefix {self.prefix} on this LCM URL?"
        )

    def wait_for_simulator(self, timeout_s: float) -> None:
        """After a SimulatorSilent: waits for a (perhaps restarted) simulator's heartbeat and
        forgets the old one's sequence numbers, which a new process starts again."""
        self._statuses.clear()  # a heartbeat of the dead one, read while waiting, says nothing
        if self.wait_status(msgs.sim_status_t.HEARTBEAT, timeout_s) is None:
            raise SimulatorSilent(
                f"no heartbeat from fgrl-sim on {channels.status(self.prefix)} within {timeout_s:.0f} s "
                f"after it went silent"
            )
        self.seq = None
        self._in_flight = None
        self._scans.clear()
        self._odoms.clear()

    def close(self) -> None:
        for sub in self._subs:
            self.lc.unsubscribe(sub)
        self._subs = []

    def __enter__(self) -> SimClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
