"""A record's steps (fgrl-experiment realism, navigator): each one command whose output is one file,
run when that file is missing, its command, code and date kept in provenance.json as it ends, so
that a crash or a stop loses no finished step and a second run takes up where the first stopped.
Two processes may fill one record at once (two cores: run the command twice): each step is claimed
with a lock, and provenance.json is merged into under another."""

from __future__ import annotations

import fcntl
import json
import subprocess
from collections.abc import Callable
from pathlib import Path

from fgrl.files import atomic_write_text

IGNORED = "*.lcmlog\n*.claim\n*.lock\n"
"""The record's .gitignore: the field trial's bus logs, the steps' claims and provenance's lock."""


class Provenance:
    """provenance.json: each step's command, code and date. Each entry is merged into what the file
    holds when it is written, under a lock, so that two processes keep each other's."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @property
    def steps(self) -> dict:
        return json.loads(self.path.read_text()) if self.path.is_file() else {}

    def record(self, key: str, entry: dict) -> None:
        with self.path.with_suffix(".lock").open("w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            atomic_write_text(self.path, json.dumps(self.steps | {key: entry}, indent=2) + "\n")


class Steps:
    """The steps of the record `out` of `fgrl-experiment NAME`; stamp(argv): a step's provenance."""

    def __init__(self, name: str, out: Path, stamp: Callable[[list[str]], dict]) -> None:
        self.name, self.stamp = name, stamp
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / ".gitignore", IGNORED)
        self.provenance = Provenance(out / "provenance.json")

    def run(self, argv: list[str], log: Path, key: str, what: str, *, result: Path, mark: bool = False) -> list[str]:
        """Runs one step (its output to `log`) unless `result` is there or another process has
        claimed it; mark: write `result` once the step succeeds (a step whose command writes nothing
        of its own). [] or what failed; a failed step runs again next time."""
        log.parent.mkdir(parents=True, exist_ok=True)
        claimed = log.with_suffix(".claim")
        with claimed.open("w") as claim:
            try:
                fcntl.flock(claim, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                print(f"fgrl-experiment {self.name}: {what}: another process runs it", flush=True)
                return []
            if result.exists():  # the other process finished it while this one was getting here
                return []
            print(f"fgrl-experiment {self.name}: {what}", flush=True)
            stamp = self.stamp(argv)  # the code as the step starts: a checkout meanwhile is not what ran
            try:
                with log.open("w") as out:
                    if subprocess.run(argv, stdout=out, stderr=subprocess.STDOUT).returncode != 0:
                        return [f"{what} (see {log})"]
                if mark:
                    atomic_write_text(result, "\n")
                self.provenance.record(key, stamp)
                return []
            finally:  # whoever opens it later finds `result` (or runs the step again after a failure)
                claimed.unlink(missing_ok=True)
