"""A private network namespace for an LCM bus nobody else can hear.

Inside it only the loopback interface exists, brought up and with the
multicast range routed to it, so LCM's UDP multicast never reaches a real
interface and parallel runs (tests, benchmarks) cannot hear each other.
Needs CAP_SYS_ADMIN (root); the namespace applies to the calling thread and
every process it starts afterwards.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import subprocess
from collections.abc import Iterator

CLONE_NEWNET = 0x40000000
PRIVATE_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
FLEET_LCM_URL = "mpudpm://239.255.76.67:7667?ttl=0"
"""LCM's multi-port provider on this host: each channel on a port of its own, so a client's
sockets receive its own robot's traffic, not the fleet's (fgrl-bench scale). What it costs: a
pattern subscriber (a recorder, fgrl-log record) may miss the first message of a channel that
appears after it started, and LCM's Java tools do not speak it (fgrl-spy relays it)."""


class NamespaceUnavailable(RuntimeError):
    """This process may not create a network namespace."""


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise NamespaceUnavailable(f"ip {' '.join(args)} failed: {done.stderr.strip()}")


@contextlib.contextmanager
def private_network() -> Iterator[str]:
    """Moves the calling thread into a fresh network namespace; yields its LCM URL."""
    libc = _libc()
    previous = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    try:
        if libc.unshare(CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise NamespaceUnavailable(
                f"unshare(CLONE_NEWNET) failed: {os.strerror(err)} (needs root or CAP_SYS_ADMIN)"
            )
        try:
            _ip("link", "set", "lo", "up")
            _ip("route", "add", "224.0.0.0/4", "dev", "lo")
            yield PRIVATE_LCM_URL
        finally:
            if libc.setns(previous, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), "setns back to the original network failed")
    finally:
        os.close(previous)


@contextlib.contextmanager
def private_network_or_default() -> Iterator[str | None]:
    """A private bus where this process may make one, else LCM's default bus (None), said aloud."""
    try:
        cm = private_network()
        url = cm.__enter__()
    except NamespaceUnavailable as exc:
        print(f"note: {exc}; measuring on the default LCM bus")
        yield None
        return
    try:
        yield url
    finally:
        cm.__exit__(None, None, None)


class PrivateNetwork:
    """A private network namespace held open by a file descriptor, to go back into: sockets
    opened and processes started inside() it stay on its loopback for as long as they live,
    after the thread has left it. Raises NamespaceUnavailable where this process may not make one."""

    def __init__(self) -> None:
        with private_network() as url:
            self.url = url
            self._fd = os.open("/proc/thread-self/ns/net", os.O_RDONLY)

    @contextlib.contextmanager
    def inside(self) -> Iterator[str]:
        """The calling thread in this namespace for the block; yields its LCM URL."""
        libc = _libc()
        previous = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
        try:
            if libc.setns(self._fd, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), "setns into the private network failed")
            try:
                yield self.url
            finally:
                if libc.setns(previous, CLONE_NEWNET) != 0:
                    raise OSError(ctypes.get_errno(), "setns back to the original network failed")
        finally:
            os.close(previous)

    def close(self) -> None:
        """Lets the namespace go once nothing inside it is left (its sockets, its processes)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
