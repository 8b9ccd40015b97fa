"""What each host of a run shows and records of its own part (fgrl-launch --role): the
simulator's worlds and steps served, the aggregator's rounds closed and who arrived, an agents
host's own agents. docs/multi-host.md has the table of what each role's directory holds."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path

from fgrl.run.progress import clock_text
from fgrl.transport import channels, msgs
from fgrl.transport.bus import open_lcm

SIM_COUNTERS = ("num_worlds", "robot_steps", "decode_errors", "rejected_resets", "rejected_commands",
                "stale_commands", "expired_worlds", "refused_unauthenticated", "refused_bad_mac",
                "refused_stale", "refused_replayed")  # fmt: skip
"""The heartbeat's counters a simulator host records in its summary.json."""


class SimWatch:
    """The heartbeats of this host's simulator (the one serving these robots on this prefix),
    read without blocking; the newest one's counters."""

    def __init__(self, lcm_url: str | None, prefix: str, served: list[str]) -> None:
        self.lc, self.served, self.newest = open_lcm(lcm_url), sorted(served), None
        self.lc.subscribe(channels.status(prefix), self._on_status)

    def _on_status(self, _channel: str, data: bytes) -> None:
        try:
            m = msgs.sim_status_t.decode(data)
        except Exception:  # a malformed status is the simulator's to count, not the launcher's
            return
        if m.kind == msgs.sim_status_t.HEARTBEAT and sorted(m.served) == self.served:
            self.newest = m

    def poll(self) -> None:
        while self.lc.handle_timeout(0) > 0:
            pass

    def counters(self) -> dict:
        if self.newest is None:
            return {}
        return {name: getattr(self.newest, name) for name in SIM_COUNTERS}

    def line(self) -> str:
        c = self.counters()
        if not c:
            return "simulator: no heartbeat heard yet"
        refused = sum(c[k] for k in SIM_COUNTERS if k.startswith("refused_"))
        return (f"simulator: {c['num_worlds']} world(s), {c['robot_steps']} robot-steps served, "
                f"{c['rejected_resets']} resets rejected" + (f", {refused} messages refused for their key"
                                                             if refused else ""))  # fmt: skip


def aggregator_rounds(rounds_csv: Path) -> tuple[int, dict[str, int]]:
    """(rounds closed, how many rounds each agent's model arrived in) from rounds.csv."""
    if not rounds_csv.is_file():
        return 0, {}
    with rounds_csv.open() as f:
        rows = list(csv.DictReader(f))
    closed = {r["round"] for r in rows}
    arrived: dict[str, int] = {}
    for r in rows:
        arrived[r["agent"]] = arrived.get(r["agent"], 0) + (r.get("arrived") == "1")
    return len(closed), arrived


class RoleProgress:
    """The progress line of a host that runs no agent: its simulator, or its aggregator."""

    def __init__(self, role: str, run_dir: Path, rounds: int, sim: SimWatch | None) -> None:
        self.role, self.run_dir, self.rounds, self.sim = role, run_dir, rounds, sim
        self.started = time.monotonic()
        self.printed_at = -math.inf

    PRINT_EVERY_S = 30.0
    """A line this often (the launcher calls update every second)."""

    def line(self) -> str:
        if self.role == "sim":
            what = self.sim.line() if self.sim else "simulator"
        else:
            closed, arrived = aggregator_rounds(self.run_dir / "aggregator" / "rounds.csv")
            who = ", ".join(f"{a} {n}" for a, n in sorted(arrived.items())) or "no model yet"
            what = f"aggregator: {closed}/{self.rounds} rounds closed; models arrived per agent: {who}"
        return f"{what} [{clock_text(time.monotonic() - self.started)} elapsed]"

    def update(self) -> None:
        if self.sim:
            self.sim.poll()
        if time.monotonic() - self.printed_at >= self.PRINT_EVERY_S:
            print(self.line(), flush=True)
            self.printed_at = time.monotonic()

    def say(self, text: str) -> None:
        print(text, flush=True)

    def stop(self) -> None:
        pass


def role_summary(role: str, run_dir: Path, sim: SimWatch | None) -> dict:
    """What summary.json says of a host's own part beyond its agents: the simulator's counters
    (role sim and all), the aggregator's rounds and refusals (role aggregator and all)."""
    out: dict = {}
    if role in ("sim", "all") and sim is not None:
        sim.poll()
        out["simulator"] = sim.counters()
    if role in ("aggregator", "all"):
        closed, arrived = aggregator_rounds(run_dir / "aggregator" / "rounds.csv")
        record = run_dir / "aggregator" / "aggregator.json"
        refused = json.loads(record.read_text()).get("refused", {}) if record.is_file() else {}
        out["aggregator"] = {"rounds_closed": closed, "rounds_arrived": arrived, "refused": refused}
    return out
