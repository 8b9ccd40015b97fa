"""Starting and stopping the processes of a run, by their ids only."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO

from fgrl import paths
from fgrl.sim.client import SimClient
from fgrl.transport import channels, msgs

PR_SET_PDEATHSIG = 1  # linux/prctl.h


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


def start_sim(
    *,
    lcm_url: str | None = None,
    prefix: str = channels.DEFAULT_PREFIX,
    extra_args: Sequence[str] = (),
    ready_timeout_s: float = 10.0,
    stderr: IO | int | None = None,
    binary: Path | None = None,
) -> Child:
    """Starts fgrl-sim and returns once its first heartbeat is on the bus."""
    argv = [str(binary or paths.sim_binary()), "--prefix", prefix, *extra_args]
    if lcm_url:
        argv += ["--lcm-url", lcm_url]
    probe = SimClient("probe", lcm_url=lcm_url, prefix=prefix)
    child = Child(argv, stderr=stderr)
    try:
        deadline = time.monotonic() + ready_timeout_s
        while time.monotonic() < deadline:
            if probe.wait_status(msgs.sim_status_t.HEARTBEAT, 0.2) is not None:
                return child
            if not child.alive():
                raise RuntimeError(f"fgrl-sim exited with status {child.popen.returncode}: {argv}")
        child.stop()
        raise RuntimeError(f"fgrl-sim sent no heartbeat within {ready_timeout_s} s: {argv}")
    finally:
        probe.close()


# Exit statuses that a restart cannot cure (fgrl-agent and fgrl-aggregator use them).
PERMANENT_EXITS = {2: "bad arguments or configuration", 4: "a checkpoint could not be written"}


def describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}" + (f" ({PERMANENT_EXITS[code]})" if code in PERMANENT_EXITS else "")


class EventLog:
    """What the launcher did to its processes: printed, and appended to a file with the time."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __call__(self, message: str) -> None:
        print(f"\nfgrl-launch: {message}", file=sys.stderr, flush=True)
        try:
            with self.path.open("a") as f:
                f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {message}\n")
        except OSError as exc:  # a full disk must not take the launcher down: the line is on stderr
            print(f"fgrl-launch: cannot append to {self.path}: {exc.strerror or exc}", file=sys.stderr)


class Supervised:
    """One process of a run, started by start() and started again when it dies."""

    def __init__(self, name: str, start: Callable[[], Child]) -> None:
        self.name, self.start = name, start
        self.child: Child | None = None
        self.restarts = 0
        self.done = False  # finished its work (exit status 0); the simulator never is
        self.restart_at: float | None = None

    def launch(self) -> None:
        self.child = self.start()

    def stop(self) -> None:
        if self.child is not None:
            self.child.stop()


def supervise(procs: list[Supervised], event: Callable[[str], None], *, max_restarts: int, restart_delay_s: float):
    """Restarts the processes that died; returns why the run must stop, or None."""
    now = time.monotonic()
    for p in procs:
        if p.done:
            continue
        if p.child is None:
            if now < p.restart_at:
                continue
            try:
                p.launch()
            except RuntimeError as exc:  # the simulator did not come up
                event(f"{p.name} did not restart: {exc}")
                if p.restarts >= max_restarts:
                    return f"{p.name} could not be restarted; see its log"
                p.restarts += 1
                p.restart_at = now + restart_delay_s
                continue
            event(f"{p.name} restarted (restart {p.restarts} of at most {max_restarts})")
            continue
        code = p.child.popen.poll()
        if code is None:
            continue
        if code == 0 and p.name != "sim":
            p.done = True
            continue
        why = f"{p.name} {describe_exit(code)}"
        if code in PERMANENT_EXITS:
            return f"{why}; see its log"
        if p.restarts >= max_restarts:
            return f"{why}, after {p.restarts} restarts; see its log"
        p.restarts += 1
        p.child, p.restart_at = None, now + restart_delay_s
        event(f"{why}; restarting it in {restart_delay_s:g} s")
    return None
