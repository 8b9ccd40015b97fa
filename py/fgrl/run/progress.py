"""A run's progress, per agent: episodes done of all, elapsed and estimated time left, and the
recent success rate labelled as what it is (rich's live bars on a terminal, a plain line for
logs and pipes)."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from fgrl.files import atomic_write_text
from fgrl.run.plots import read_episodes

RECENT = 20
"""The recent success rate is over this many of an agent's last episodes."""


def clock_text(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class TrainingProgress:
    """Reads each agent's episodes.csv and shows where the run stands."""

    def __init__(self, run_dir: Path, agents: list[str], episodes: int, per_round: int, *, live: bool,
                 decisions: int | None = None) -> None:  # fmt: skip
        """decisions: the run's budget in decisions (fgrl-launch --total-decisions), which its
        progress then counts; otherwise it counts episodes of `episodes`, in rounds of per_round."""
        self.run_dir, self.agents, self.episodes, self.per_round = run_dir, agents, episodes, per_round
        self.decisions = decisions
        self.started = time.monotonic()
        self.at_start = {name: len(self._rows(name)) for name in agents}  # a resumed run's earlier episodes
        self.decisions_at_start = {name: self._decisions(self._rows(name)) for name in agents}
        self.live = live
        self._printed: tuple | None = None  # plain lines: (episodes, rounds, when) at the last one
        self._bars = None
        if live:
            self._bars = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("decisions" if decisions else "episodes"),
                TimeElapsedColumn(),
                TextColumn("elapsed"),
                TimeRemainingColumn(),
                TextColumn("left,"),
                TextColumn("{task.fields[recent]}"),
                console=Console(file=sys.stdout),
            )
            self._tasks = {
                name: self._bars.add_task(name, total=decisions or episodes, completed=self._done(name), recent="")
                for name in agents
            }
            self._bars.start()

    def _rows(self, name: str) -> list[dict]:
        path = self.run_dir / name / "episodes.csv"
        return read_episodes(path) if path.exists() else []  # aborted episodes left out: they are played again

    @staticmethod
    def _decisions(rows: list[dict]) -> int:
        """Decisions made by the last of these episodes (0 for none, or rows from before they were counted)."""
        last = rows[-1].get("total_decisions") if rows else None
        return int(last) if last else 0

    def _done(self, name: str) -> int:
        rows = self._rows(name)
        return self._decisions(rows) if self.decisions else len(rows)

    def _state(self, name: str) -> tuple[int, int, str, float | None]:
        """(episodes done, decisions made, the recent success in words, seconds left by this run's pace)."""
        rows = self._rows(name)
        recent = rows[-RECENT:]
        rate = sum(r["outcome"] == "success" for r in recent) / len(recent) if recent else None
        words = f"success {rate:.0%} of the last {len(recent)}" if recent else "no episode yet"
        decisions = self._decisions(rows)
        elapsed = time.monotonic() - self.started
        if self.decisions:  # the pace in decisions since this launch began
            new, todo = decisions - self.decisions_at_start[name], self.decisions - decisions
        else:
            new, todo = len(rows) - self.at_start[name], self.episodes - len(rows)
        left = elapsed / new * max(todo, 0) if new > 0 else None
        return len(rows), decisions, words, left

    def line(self) -> str:
        """One plain line: every agent's episodes, round and recent success; elapsed and time left."""
        parts, lefts = [], []
        for name in self.agents:
            done, decisions, words, left = self._state(name)
            if self.decisions:
                parts.append(f"{name} {decisions}/{self.decisions} decisions ({done} episodes), {words}")
            else:
                rounds = -(-self.episodes // self.per_round)
                parts.append(f"{name} {done}/{self.episodes} episodes (round {min(done // self.per_round + 1, rounds)}"
                             f"/{rounds}, {decisions} decisions), {words}")  # fmt: skip
            if left is not None:
                lefts.append(left)
        eta = f", about {clock_text(max(lefts))} left" if lefts else ""
        return "; ".join(parts) + f" [{clock_text(time.monotonic() - self.started)} elapsed{eta}]"

    PLAIN_EVERY_S = 60.0
    """Without a terminal: a line per round any agent finished, else one at most this often while
    episodes come in (a log file gets what happened, not a line per second)."""

    def update(self) -> None:
        if self._bars is None:
            done = [self._state(name)[0] for name in self.agents]
            if self.decisions:  # a line per tenth of the budget
                rounds = [10 * self._state(name)[1] // self.decisions for name in self.agents]
            else:
                rounds = [d // self.per_round for d in done]
            printed = self._printed
            due = printed is None or rounds != printed[1]
            due = due or (done != printed[0] and time.monotonic() - printed[2] >= self.PLAIN_EVERY_S)
            if due:
                print(self.line(), flush=True)
                self._printed = (done, rounds, time.monotonic())
            return
        for name in self.agents:
            done, decisions, words, _ = self._state(name)
            self._bars.update(self._tasks[name], completed=decisions if self.decisions else done, recent=words)

    def say(self, text: str) -> None:
        """A line of its own (a finished round) above the bars."""
        if self._bars is None:
            print(text, flush=True)
        else:
            self._bars.console.print(text, highlight=False)

    def stop(self) -> None:
        if self._bars is not None:
            self._bars.stop()
        elif self._printed is None or [self._state(name)[0] for name in self.agents] != self._printed[0]:
            print(self.line(), flush=True)  # the last episodes, which no line said yet


class RunClock:
    """A run's wall time over all its runs (an interrupted run resumed with --resume goes on
    counting), kept in RUN_DIR/wall.json as it passes and at the end: a SIGKILL, which no
    handler sees, loses at most SAVE_EVERY_S of it."""

    SAVE_EVERY_S = 2.0

    def __init__(self, path: Path) -> None:
        self.path, self.started, self.saved_at = path, time.monotonic(), -math.inf
        try:
            saved = json.loads(path.read_text())
            self.before_s, self.runs = float(saved["wall_s"]), int(saved["runs"]) + 1
        except (OSError, ValueError, KeyError, TypeError):  # a first run (or a damaged file: start over)
            self.before_s, self.runs = 0.0, 1

    def elapsed_s(self) -> float:
        return time.monotonic() - self.started

    def total_s(self) -> float:
        return self.before_s + self.elapsed_s()

    def save(self, *, force: bool = False) -> None:
        if not force and time.monotonic() - self.saved_at < self.SAVE_EVERY_S:
            return
        self.saved_at = time.monotonic()
        try:
            atomic_write_text(self.path, json.dumps({"wall_s": round(self.total_s(), 1), "runs": self.runs}) + "\n")
        except OSError:
            pass  # a record of time, not of training: a full disk is reported by the checkpoints


class RoundLines:
    """A line per round the aggregator finished, from its rounds.csv (read only when it grew)."""

    def __init__(self, path: Path) -> None:
        self.path, self.seen, self.size = path, 0, -1

    def new(self) -> list[str]:
        """Lines for the rounds finished since the last call."""
        if not self.path.exists() or self.path.stat().st_size == self.size:
            return []
        self.size = self.path.stat().st_size
        with self.path.open() as f:
            rows = list(csv.DictReader(f))
        by_round: dict[str, list] = {}
        for r in rows[self.seen :]:
            by_round.setdefault(r["round"], []).append(r)
        self.seen = len(rows)
        return [f"round {m}: " + "; ".join(_cell(r) for r in rs) for m, rs in by_round.items()]


def _cell(r: dict) -> str:
    if r["arrived"] != "1":
        return f"{r['agent']} missing"
    if not r["zeta"]:  # arrived but refused (a poisoned model)
        return f"{r['agent']} {r['reason']}"
    g = f" g {float(r['g']):+.2f}" if r["g"] else ""
    left_out = "" if r["kept"] == "1" else " (left out)"
    return f"{r['agent']} zeta {float(r['zeta']):.1f} phi {float(r['phi']):.0f}{g} eta {float(r['eta']):.2f}{left_out}"
