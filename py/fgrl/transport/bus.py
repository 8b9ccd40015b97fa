"""Opening the LCM bus, with optional fault injection for tests and drills.

`open_lcm(url)` is `lcm.LCM(url)`, unless the environment variable FGRL_FAULTS is set,
for example `FGRL_FAULTS="drop=0.05,delay=0.05,delay_s=0.02,seed=3"`: then every message
this process receives is dropped with probability `drop`, and a fraction `delay` of what it
publishes leaves `delay_s` seconds late (so messages also arrive out of order).

Why by hand and not `tc netem`: netem is the better tool where the kernel has it (it
drops the simulator's packets too), but sch_netem is not built into every kernel (not
into these machines': "Specified qdisc kind is unknown"), and a test must run wherever
CI runs. Every Python process of a run opens its bus here, so with the variable set in
the launcher's environment the whole run sees a lossy network; the C++ simulator's own
receive path is not degraded, but each command it would lose is one its client re-sends,
which dropping the answer already exercises.
"""

from __future__ import annotations

import atexit
import heapq
import itertools
import os
import random
import sys
import time

import lcm

from fgrl.transport.auth import AuthLCM, KeylessLCM, key_from_environment
from fgrl.transport.lcm_wrapper import WrappedLCM

FAULTS_VARIABLE = "FGRL_FAULTS"


def parse_faults(spec: str) -> dict[str, float]:
    """`drop=0.05,delay=0.05,delay_s=0.02,seed=3` as a dict; a clear ValueError otherwise."""
    known = {"drop": 0.0, "delay": 0.0, "delay_s": 0.02, "seed": 0.0}
    out = dict(known)
    for part in filter(None, (p.strip() for p in spec.split(","))):
        key, sep, value = part.partition("=")
        if not sep or key not in known:
            raise ValueError(f"{FAULTS_VARIABLE}: {part!r}: expected one of {sorted(known)} as key=value")
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"{FAULTS_VARIABLE}: {part!r}: not a number") from None
    if not (0.0 <= out["drop"] < 1.0 and 0.0 <= out["delay"] <= 1.0 and out["delay_s"] >= 0.0):
        raise ValueError(f"{FAULTS_VARIABLE}: need 0 <= drop < 1, 0 <= delay <= 1, delay_s >= 0: {spec!r}")
    return out


class FaultyLCM(WrappedLCM):
    """An lcm.LCM that loses some of what it receives and sends some of what it publishes late."""

    def __init__(self, inner: lcm.LCM, *, drop: float, delay: float, delay_s: float, seed: float) -> None:
        super().__init__(inner)
        self.drop, self.delay, self.delay_s = drop, delay, delay_s
        # Each process its own stream: the same seed in every process would drop in step.
        self.rng = random.Random(int(seed) * 1_000_003 + os.getpid())
        self._late: list[tuple[float, int, str, bytes]] = []
        self._order = itertools.count()
        self.received = self.dropped = 0
        self.published = self.delayed = 0
        atexit.register(self._report)

    def _report(self) -> None:
        print(
            f"{FAULTS_VARIABLE}: pid {os.getpid()} dropped {self.dropped} of {self.received} messages received, "
            f"delayed {self.delayed} of {self.published} published",
            file=sys.stderr,
            flush=True,
        )

    def _flush(self) -> None:
        now = time.monotonic()
        while self._late and self._late[0][0] <= now:
            _, _, channel, data = heapq.heappop(self._late)
            self.inner.publish(channel, data)

    def publish(self, channel: str, data: bytes) -> None:
        self._flush()
        self.published += 1
        if self.delay and self.rng.random() < self.delay:
            self.delayed += 1
            heapq.heappush(self._late, (time.monotonic() + self.delay_s, next(self._order), channel, bytes(data)))
            return
        self.inner.publish(channel, data)

    def subscribe(self, channel: str, handler):
        def lossy(ch: str, data: bytes) -> None:
            self.received += 1
            if self.drop and self.rng.random() < self.drop:
                self.dropped += 1
                return
            handler(ch, data)

        return self.inner.subscribe(channel, lossy)

    def handle_timeout(self, timeout_ms: int) -> int:
        self._flush()
        if self._late:  # wake up in time to send what is due
            due_ms = max(0, int((self._late[0][0] - time.monotonic()) * 1000) + 1)
            timeout_ms = min(timeout_ms, due_ms)
        n = self.inner.handle_timeout(timeout_ms)
        self._flush()
        return n

    def handle(self) -> None:
        while not self.handle_timeout(1000):
            pass


def open_lcm(url: str | None = None, *, key: bytes | None = None):
    """The bus at url (LCM's default when None), degraded as FGRL_FAULTS says when it is set,
    and authenticated (fgrl.transport.auth) with key, or with the key file FGRL_AUTH_KEY_FILE names."""
    bus = lcm.LCM(url) if url else lcm.LCM()
    spec = os.environ.get(FAULTS_VARIABLE)
    if spec:
        bus = FaultyLCM(bus, **parse_faults(spec))
    key = key if key is not None else key_from_environment()
    return AuthLCM(bus, key) if key else KeylessLCM(bus)
