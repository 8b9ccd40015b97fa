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


LEAVE_AN_ORPHAN = """
import json, subprocess, sys, time
from fgrl.process import Child, Orphans, adopt_orphans, children, end_strays
assert adopt_orphans()
# A child that starts a grandchild deaf to SIGTERM and dies, as a SuperExec leaving its ClientApp.
orphan = ("import signal, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
          "print('ready', flush=True); time.sleep(600)")
leaver = ("import subprocess, sys; p = subprocess.Popen([sys.executable, '-c', sys.argv[1]], "
          "stdout=subprocess.PIPE, text=True); p.stdout.readline(); print(p.pid, flush=True)")


def orphaned():
    child = Child([sys.executable, "-c", leaver, orphan], stdout=subprocess.PIPE)
    grandchild = int(child.popen.stdout.readline())
    child.popen.wait()
    deadline = time.monotonic() + 60
    while grandchild not in children() and time.monotonic() < deadline:
        time.sleep(0.05)
    return grandchild, grandchild in children()


if sys.argv[1] == "at-the-end":
    grandchild, adopted = orphaned()
    ended = list(end_strays(timeout_s=1.0))
else:  # while the program goes on, beside a child of its own that must be left alone
    own = Child([sys.executable, "-c", "import time; time.sleep(600)"])
    grandchild, adopted = orphaned()
    orphans, ended, deadline = Orphans(grace_s=0.5), [], time.monotonic() + 60
    while grandchild in children(zombies=True) and time.monotonic() < deadline:
        ended += list(orphans.sweep([own.pid]))
        time.sleep(0.1)
    assert own.alive() and own.pid in children()
    own.stop()
print(json.dumps({"grandchild": grandchild, "adopted": adopted, "ended": ended}))
"""


@pytest.mark.parametrize("when", ["at-the-end", "during"])
def test_what_a_dead_child_left_behind_is_adopted_and_ended_even_when_it_ignores_sigterm(when):
    """fgrl-launch (fgrl.process): a grandchild orphaned by its parent's death, and deaf to SIGTERM,
    is handed to the launcher and ended, during the run (Orphans.sweep, which leaves the launcher's
    own children alone) or at its end (end_strays); it outlives neither."""
    import json

    out = subprocess.run([sys.executable, "-c", LEAVE_AN_ORPHAN, when], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    said = json.loads(out.stdout.splitlines()[-1])
    grandchild = said["grandchild"]
    try:
        assert said["adopted"], "the orphan was not handed to the program that adopts orphans"
        assert said["ended"] == [grandchild]
        assert ended(grandchild)
    finally:
        if not ended(grandchild):
            os.kill(grandchild, signal.SIGKILL)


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
