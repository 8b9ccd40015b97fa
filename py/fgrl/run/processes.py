"""Starting and stopping the processes of a run, by their ids only."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

from fgrl.process import Child

# Exit statuses that a restart cannot cure, by process (fgrl-sim is "sim"; every other is an agent
# or the aggregator). An agent's 3 is a simulator that fell silent, which a restart may cure.
PERMANENT_EXITS = {
    2: "bad arguments or configuration",
    4: "a checkpoint could not be written",
    5: "no global model reached it",
    6: "what it hears is refused: its key is not the run's",
}
PERMANENT_SIM_EXITS = {2: "bad arguments", 3: "another simulator already serves this prefix"}


def permanent_exit(name: str, code: int) -> str | None:
    """Why a process's exit status is one a restart cannot cure, or None."""
    return (PERMANENT_SIM_EXITS if name.startswith("sim") else PERMANENT_EXITS).get(code)


def describe_exit(name: str, code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    why = permanent_exit(name, code)
    return f"exited with status {code}" + (f" ({why})" if why else "")


def last_error(log: Path | None) -> str:
    """The last error line a process wrote to its log, or "" (for the launcher to say why)."""
    if log is None or not log.is_file():
        return ""
    try:
        with log.open("rb") as f:
            f.seek(max(0, f.seek(0, 2) - 16384))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return ""
    return next((line.strip() for line in reversed(lines) if ": error: " in line), "")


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

    def __init__(
        self,
        name: str,
        start: Callable[[], Child],
        log: Path | None = None,
        *,
        serves: bool = False,
        restartable: bool = True,
    ) -> None:
        """serves: it serves the others until it is stopped (a simulator, Flower's SuperLink and
        SuperNodes), so it is never done; restartable: False for a process whose exit ends the run
        whatever its status (`flwr run`: starting it again would start another run)."""  # fmt: skip
        self.name, self.start, self.log = name, start, log
        self.serves, self.restartable = serves or name == "sim", restartable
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
        if code == 0 and not p.serves:
            p.done = True
            continue
        why = f"{p.name} {describe_exit(p.name, code)}"
        said = last_error(p.log)
        if said:
            why += f": {said}"
        if permanent_exit(p.name, code) or not p.restartable:
            return f"{why}; see {p.log or 'its log'}"
        if p.restarts >= max_restarts:
            return f"{why}, after {p.restarts} restarts; see its log"
        p.restarts += 1
        p.child, p.restart_at = None, now + restart_delay_s
        event(f"{why}; restarting it in {restart_delay_s:g} s")
    return None
