"""Starting and stopping the processes of a run, by their ids only."""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from fgrl import channels, msgs, paths
from fgrl.simclient import SimClient


class Child:
    """A process this program started; stop() ends it and only it."""

    def __init__(
        self,
        argv: Sequence[str],
        *,
        stderr: IO | int | None = None,
        stdout: IO | int | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.argv = list(argv)
        self.popen = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=stdout, stderr=stderr, env=env)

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
