"""Where an agent's time goes: wall and CPU seconds of each part of the training loop.

A run on a machine with fewer cores than processes spends wall time that no CPU counter shows
(a process ready to run but not running); wall and the thread's CPU side by side tell that
apart from the process's own work. The cost is two clock reads per part per decision
(about a microsecond), against a decision of some ten milliseconds.
"""

from __future__ import annotations

import time
from contextlib import contextmanager


class TimeSpent:
    """Seconds of wall clock and of this thread's CPU, accumulated per part."""

    def __init__(self) -> None:
        self.wall: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self._started_wall, self._started_cpu = time.perf_counter(), time.process_time()

    @contextmanager
    def part(self, name: str):
        w, c = time.perf_counter(), time.thread_time()
        try:
            yield
        finally:
            self.wall[name] = self.wall.get(name, 0.0) + time.perf_counter() - w
            self.cpu[name] = self.cpu.get(name, 0.0) + time.thread_time() - c

    def summary(self) -> dict:
        """{part: {wall_s, cpu_s}} with `other` (the rest of the loop) and the process's totals
        (its CPU counts every thread: LCM's receiving one too)."""
        wall = time.perf_counter() - self._started_wall
        parts = {k: {"wall_s": round(self.wall[k], 2), "cpu_s": round(self.cpu[k], 2)} for k in sorted(self.wall)}
        parts["other"] = {"wall_s": round(wall - sum(self.wall.values()), 2)}
        cpu = time.process_time() - self._started_cpu
        return {"parts": parts, "wall_s": round(wall, 2), "process_cpu_s": round(cpu, 2)}
