"""Children end with the program that started them, however it ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

START_A_CHILD = """
import sys, time
from fgrl.process import Child
child = Child([sys.executable, "-c", "import time; time.sleep(600)"])
print(child.pid, flush=True)
time.sleep(600)
"""


def ended(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat")
    try:  # a zombie nobody has reaped yet has ended too
        return stat.read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, ProcessLookupError):
        return True


@pytest.mark.slow
def test_a_program_killed_with_sigkill_leaves_no_child_behind():
    parent = subprocess.Popen([sys.executable, "-c", START_A_CHILD], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        assert not ended(child)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 60
        while not ended(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ended(child), "the child outlived its parent"
    finally:
        if not ended(child):
            os.kill(child, signal.SIGKILL)


@pytest.mark.parametrize("module", ["fgrl.run.launch", "fgrl.agent.cli", "fgrl.federated.aggregator"])
def test_help_names_each_default_once(module):
    """An option whose help states its default, or that has none (None), gets no second
    "(default: None)" from argparse; the others still show theirs."""
    text = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, check=True).stdout
    options: list[str] = []
    for line in text.splitlines():
        if line.startswith("  -"):
            options.append(line)
        elif options and line.startswith("      "):
            options[-1] += " " + line.strip()
    assert len(options) > 5
    assert not [o for o in options if "(default: None)" in o or o.count("default:") > 1]
    assert all("default:" in o for o in options if "--help" not in o and "--agents " not in o)
