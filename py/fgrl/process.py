"""A child process this program started, stopped by its id only, ending with this program."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import IO

PR_SET_PDEATHSIG = 1  # linux/prctl.h
PR_SET_CHILD_SUBREAPER = 36


def end_with_parent(parent: int) -> Callable[[], None] | None:
    """A preexec_fn that has the kernel send the child SIGTERM when this process dies: a
    program killed with SIGKILL (or crashing) cannot stop its children, and a run's simulator
    and agents left behind would go on training and holding the bus. The kernel sends it when
    the thread that started the child ends, so children are started from the main thread."""
    if not sys.platform.startswith("linux"):
        return None

    def arm() -> None:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:  # it died before the line above: nobody will send the signal
            os.kill(os.getpid(), signal.SIGTERM)

    return arm


class Child:
    """A process this program started; stop() ends it and only it. It ends with this process,
    too, however this process ends."""

    def __init__(
        self,
        argv: Sequence[str],
        *,
        stderr: IO | int | None = None,
        stdout: IO | int | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.argv = list(argv)
        self.popen = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=stdout,
            stderr=stderr,
            env=env,
            preexec_fn=end_with_parent(os.getpid()),
        )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def cpu_s(self) -> float | None:
        """User and system CPU seconds the process has used so far (Linux; None where that cannot
        be read, or once it ended)."""
        try:
            stat = Path(f"/proc/{self.pid}/stat").read_text()
        except OSError:
            return None
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) ": state is fields[0]
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGTERM, then SIGKILL after timeout_s; returns the exit status."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        return self.popen.returncode


def adopt_orphans() -> bool:
    """Makes this process the one that an orphan below it is handed to (Linux's child subreaper), so
    that end_strays() can end what a child of this program left behind. Flower's SuperNode starts each
    ClientApp through a SuperExec; a ClientApp whose SuperExec had gone was seen to hang in its own
    shutdown, ignoring SIGTERM, long after the run that started it ended. False where it cannot be done."""
    if not sys.platform.startswith("linux"):
        return False
    return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1) == 0


def children(of: int | None = None, *, zombies: bool = False) -> dict[int, str]:
    """The children of process `of` (this one's by default) by id, each with its command line; those
    that ended and wait to be reaped (zombies) only when asked."""
    me, out = os.getpid() if of is None else of, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            state, ppid = stat[stat.rindex(")") + 2 :].split()[:2]
            if int(ppid) == me and (zombies or state != "Z"):
                out[int(entry)] = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
        except (OSError, ValueError):
            continue  # it ended while being read
    return out


def _reap(pid: int) -> bool:
    """Whether child `pid` has ended (and is reaped now)."""
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:  # not ours to reap, or reaped already
        return True
    return done == pid


class Orphans:
    """What this process's children leave behind when they die (handed to it: adopt_orphans), ended as
    soon as it is seen: SIGTERM, then SIGKILL once it has outlived grace_s; reaped once it ends, so
    that a long run whose processes restart collects neither strays nor zombies."""

    def __init__(self, grace_s: float = 5.0) -> None:
        self.grace_s = grace_s
        self.told: dict[int, float] = {}
        """The orphans sent SIGTERM, and when."""

    def sweep(self, ours: Iterable[int]) -> dict[int, str]:
        """One look at this process's children; `ours`: the ids of those it started itself (never
        touched, not even reaped: their Popen does that). Returns the orphans seen for the first time."""
        ours, now, new = set(ours), time.monotonic(), {}
        for pid, argv in children(zombies=True).items():
            if pid in ours or _reap(pid):
                self.told.pop(pid, None)
                continue
            if pid not in self.told:
                new[pid], self.told[pid] = argv, now
                _signal(pid, signal.SIGTERM)
            elif now - self.told[pid] > self.grace_s:
                _signal(pid, signal.SIGKILL)
        return new


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:
        pass


def end_strays(timeout_s: float = 5.0) -> dict[int, str]:
    """Ends every child this process still has (call it once the children it started are stopped:
    what is left was adopted, adopt_orphans), as Orphans does with a grace of timeout_s. Returns them."""
    orphans, ended = Orphans(grace_s=timeout_s), {}
    deadline = time.monotonic() + timeout_s + 5.0  # SIGKILL's own end is not instant
    while True:
        ended |= orphans.sweep(())
        if not children(zombies=True) or time.monotonic() > deadline:
            return ended
        time.sleep(0.05)
