"""rounds.csv of an aggregation directory and its TensorBoard view, the same under either carrier
(the LCM aggregator, Flower's ServerApp): one row per round and agent."""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

from fgrl.federated.strategy import LocalResult, RoundOutcome
from fgrl.files import atomic_write_text
from fgrl.logs.tensorboard import Scalars

METRIC_FIELDS = ["episodes", "successes", "mean_return", "critic_loss", "actor_loss", "q"]
"""Each agent's RoundMetrics (fgrl.federated.records), blank where it sent none."""
ROUND_FIELDS = ["round", "agent", "arrived", "zeta", "phi", "g", "eta", "kept", "reason", *METRIC_FIELDS, "wall_s"]


def _r6(x: float) -> float:
    return round(float(x), 6)


def _metric_cells(result: LocalResult | None) -> dict:
    """rounds.csv's METRIC_FIELDS of one agent's result ("" for what it did not send)."""
    metrics = result.metrics if result is not None else None
    values = dataclasses.asdict(metrics) if metrics is not None else {}
    return {name: "" if values.get(name) is None else values[name] for name in METRIC_FIELDS}


class RoundLog:
    """rounds.csv in `run_dir`, a row per round and agent of the roster; TensorBoard's events beside."""

    def __init__(self, run_dir: Path, agents: list[str]) -> None:
        self.path, self.agents, self.scalars = Path(run_dir) / "rounds.csv", sorted(agents), None

    def keep_rounds_up_to(self, last: int) -> None:
        """rounds.csv without the rows of rounds after `last` (the checkpoint's): a process killed
        between logging a round and checkpointing it does that round again, and logs it once."""
        if not self.path.exists():
            return
        with self.path.open() as f:
            kept = [r for r in csv.DictReader(f) if r.get("round", "").isdigit() and int(r["round"]) <= last]
        text = io.StringIO()
        w = csv.DictWriter(text, ROUND_FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(kept)
        atomic_write_text(self.path, text.getvalue())

    def write(
        self,
        round: int,
        results: dict[str, LocalResult],
        outcome: RoundOutcome,
        wall_s: float,
        missing: str = "missing at the deadline",
        rejected: dict[str, str] | None = None,
    ) -> None:
        """One round's rows: each agent's result and verdict, why it is missing, or why it was rejected."""
        new = not self.path.exists()
        decided = {v.agent: v for v in outcome.verdicts}
        rows = []
        for agent in self.agents:
            r, d = results.get(agent), decided.get(agent)
            if rejected and agent in rejected:
                rows.append({"round": round, "agent": agent, "arrived": 1, "kept": 0,
                             "reason": f"rejected: {rejected[agent]}", "wall_s": _r6(wall_s)})  # fmt: skip
                continue
            rows.append({
                "round": round, "agent": agent, "arrived": int(r is not None),
                "zeta": "" if r is None else r.zeta, "phi": "" if r is None else r.phi,
                "g": "" if d is None or d.g is None else _r6(d.g), "eta": "" if d is None else _r6(d.eta),
                "kept": int(bool(d and d.kept)), "reason": missing if r is None else d.reason,
                "wall_s": _r6(wall_s), **_metric_cells(r),
            })  # fmt: skip
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, ROUND_FIELDS)
            if new:
                w.writeheader()
            w.writerows(rows)
        if self.scalars is None:
            self.scalars = Scalars(self.path.parent, first_step=round)  # from the first round this process closes
        self.scalars.round(rows)

    def close(self) -> None:
        if self.scalars is not None:
            self.scalars.close()
