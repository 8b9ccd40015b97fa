"""The two-robot field trial in the simulator, as the tests run it (fgrl-field-trial --sim)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def sim_trial(out: Path, lcm_bus: str, *flags: str, python: str = sys.executable, **run) -> dict:
    """fgrl-field-trial --sim --out OUT on the test's bus with `flags`; its summary.json, once it
    has exited 0 (run: subprocess.run's cwd, env)."""
    done = subprocess.run([python, "-m", "fgrl_deploy.field_trial", "--sim", "--out", str(out), "--lcm-url", lcm_bus,
                           *flags], capture_output=True, text=True, timeout=300, **run)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return json.loads((Path(out) / "summary.json").read_text())
