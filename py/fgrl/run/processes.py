"""Starting and stopping the processes of a run, by their ids only."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

from fgrl.process import Child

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
        self.cpu_s_at_stop: float | None = None  # the CPU it had used when stopped (None: it had ended)

    def launch(self) -> None:
        self.child = self.start()

    def stop(self) -> None:
        if self.child is not None:
            self.cpu_s_at_stop = self.child.cpu_s() if self.child.alive() else None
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
