"""Starting fgrl-sim, the C++ simulator, as a child of this program."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from fgrl import paths
from fgrl.process import Child
from fgrl.sim.client import SimClient
from fgrl.transport import channels, msgs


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
