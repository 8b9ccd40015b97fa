"""A simulator this process starts for its own environments, on a bus that stays on this host.

`gymnasium.make("fgrl/Navigation-v0")` needs a running fgrl-sim and a bus nobody else hears.
The first environment of a process starts one (per LiDAR: its fgrl-sim flags) and
every later one shares it; the last to close stops it. The bus is a private network namespace
where the process may make one (root): the simulator is started inside it and each
environment's sockets are opened inside it, so nothing reaches a real interface. Elsewhere it
is LCM's URL with ttl=0, whose packets never leave the host, with a channel prefix claimed on
this machine (fgrl.transport.buslock), so another run on the same host is never heard. Never
the LAN.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import subprocess
import threading
from collections.abc import Iterator
from typing import ClassVar

from fgrl.process import Child
from fgrl.sim.process import start_sim
from fgrl.transport.buslock import claim
from fgrl.transport.netns import PRIVATE_LCM_URL, NamespaceUnavailable, PrivateNetwork

HOSTED_PREFIX = "fgrl-gym"
"""The channel prefix of a hosted simulator (fgrl-gym-2, ... where another process holds it)."""


class HostedSimulator:
    """fgrl-sim for this process's environments of one LiDAR: acquire() it, release() it."""

    _running: ClassVar[dict[tuple[str, ...], HostedSimulator]] = {}
    _guard: ClassVar[threading.Lock] = threading.Lock()
    _names: ClassVar[Iterator[int]] = itertools.count()

    def __init__(self, sensor: tuple[str, ...]) -> None:
        """sensor: fgrl-sim's LiDAR flags (fgrl.task.config.simulator_flags)."""
        try:
            self.network: PrivateNetwork | None = PrivateNetwork()
        except NamespaceUnavailable:
            self.network = None
        self.url = self.network.url if self.network else PRIVATE_LCM_URL
        self.sensor = tuple(sensor)
        self.users = 0
        with self.inside():
            holder = f"a Gymnasium environment's simulator (pid {os.getpid()})"
            self.prefix, self._lock = claim(HOSTED_PREFIX, self.url, may_choose=True, holder=holder)
            try:
                self.child: Child = start_sim(lcm_url=self.url, prefix=self.prefix, stderr=subprocess.DEVNULL,
                                              extra_args=list(self.sensor))  # fmt: skip
            except BaseException:
                os.close(self._lock)
                raise

    @classmethod
    def acquire(cls, sensor: tuple[str, ...]) -> HostedSimulator:
        """The running simulator of this LiDAR (its fgrl-sim flags; started on first use), held once more."""
        sensor = tuple(sensor)
        with cls._guard:
            sim = cls._running.get(sensor)
            if sim is None or not sim.child.alive():
                sim = cls._running[sensor] = cls(sensor)
            sim.users += 1
            return sim

    def release(self) -> None:
        """One user fewer; the last one stops the simulator and lets the bus go."""
        with self._guard:
            self.users -= 1
            if self.users > 0:
                return
            if self._running.get(self.sensor) is self:
                del self._running[self.sensor]
        self.child.stop()
        os.close(self._lock)
        if self.network:
            self.network.close()

    @contextlib.contextmanager
    def inside(self) -> Iterator[None]:
        """The calling thread on this simulator's bus for the block (open sockets here)."""
        with self.network.inside() if self.network else contextlib.nullcontext():
            yield

    @classmethod
    def robot_name(cls) -> str:
        """A robot name no other environment of this process has."""
        return f"gym{next(cls._names)}"
