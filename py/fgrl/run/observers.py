"""What watches a run from the side, started first and stopped last: the bus recorder (--log)
and the Foxglove live view (--foxglove, --foxglove-wait)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from fgrl.process import Child


def _next_free(path: Path) -> Path:
    """path, or path with .1, .2, ... before its suffix when a resumed run already logged there."""
    k = 0
    candidate = path
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.stem}.{k}{path.suffix}")
    return candidate


def wait_for_viewer(server: Child, log: Path, offset: int, port: int) -> None:
    """Holds the run until the live view's log (after offset bytes) says a viewer has subscribed
    to what it will watch (fgrl.logs.cli: every channel the run will use is advertised first)."""
    print(f"fgrl-launch: waiting for a Foxglove viewer on ws://127.0.0.1:{port} (Ctrl-C gives up)", flush=True)
    next_note, connected = time.monotonic() + 10, False
    while True:
        with open(log, "rb") as f:
            f.seek(offset)
            said = f.read().decode(errors="replace")
        if not connected and "a viewer connected" in said:
            connected = True
            print("fgrl-launch: a Foxglove viewer connected; waiting for its subscriptions", flush=True)
        ready = [line for line in said.splitlines() if line.endswith("the run may start")]
        if ready:
            print(f"fgrl-launch: {ready[0].removeprefix('fgrl-log: ')}: starting", flush=True)
            return
        if not server.alive():
            raise SystemExit(f"fgrl-launch: error: the live view exited before a viewer connected (see {log})")
        if time.monotonic() >= next_note and not connected:
            next_note += 10
            print(f"fgrl-launch: still waiting for a Foxglove viewer on ws://127.0.0.1:{port}", flush=True)
        time.sleep(0.1)


def start_observers(args, run_dir: Path, bus_args: list[str]) -> list[Child]:
    """The bus recorder (--log) and the live view (--foxglove): first to start, last to stop."""
    observers = []
    if args.log:
        recorder = [sys.executable, "-m", "fgrl.logs.cli", "record", str(_next_free(run_dir / "bus.lcmlog"))]
        observers.append(Child([*recorder, *bus_args], stderr=open(run_dir / "recorder.log", "a")))
    if args.foxglove is not None:
        foxglove_log = run_dir / "foxglove.log"
        seen = foxglove_log.stat().st_size if foxglove_log.exists() else 0
        robots = ",".join(f"agent{k}" for k in range(args.agents))  # their channels advertised before the run
        view = [sys.executable, "-m", "fgrl.logs.cli", "foxglove", "--port", str(args.foxglove)]
        view += ["--prefix", args.prefix, "--robots", robots, *bus_args]
        observers.append(Child(view, stderr=open(foxglove_log, "a")))
        print(f"fgrl-launch: Foxglove live view on ws://127.0.0.1:{args.foxglove}", flush=True)
        if args.foxglove_wait:
            wait_for_viewer(observers[-1], foxglove_log, seen, args.foxglove)
    if observers:
        time.sleep(0.5)  # let them subscribe before the first message
    return observers
