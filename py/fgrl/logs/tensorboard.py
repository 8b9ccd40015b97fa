"""TensorBoard event files in a run's directory, what every RL user looks at first:
`tensorboard --logdir RUN` shows each agent (a run per agentK/ directory) and the aggregator.

Per agent, by episode: its return (the paper's scale), success (1 or 0), steps, and the means of
what TD3's updates measured in it (critic and actor loss, the first critic's Q). Per round, in
aggregator/: each agent's zeta, phi, growth g, weight eta, whether it was kept, and the metrics it
sent with its model (mean return and losses over the round).

The events are a view of episodes.csv and rounds.csv, which stay the record: a resumed process
opens its writer with purge_step at the first episode (or round) it does again, so TensorBoard
drops what the killed process had logged past its checkpoint, as the CSV files do.
"""

from __future__ import annotations

from pathlib import Path

from torch.utils.tensorboard import SummaryWriter

FLUSH_S = 10
"""Seconds between writes of the events to disk (TensorBoard's default is 120)."""


class Scalars:
    """One directory's event files."""

    def __init__(self, directory: Path, *, first_step: int) -> None:
        """first_step: the step the process logs first; a resumed one's events from there on replace
        those an earlier process wrote."""
        self.writer = SummaryWriter(log_dir=str(directory), purge_step=first_step or None, flush_secs=FLUSH_S)

    def episode(self, record: dict) -> None:
        """One row of episodes.csv (fgrl.agent.learner.EPISODE_FIELDS)."""
        step = int(record["episode"])
        self.writer.add_scalar("episode/return", float(record["return"]), step)
        self.writer.add_scalar("episode/success", float(record["outcome"] == "success"), step)
        self.writer.add_scalar("episode/steps", int(record["steps"]), step)
        for name in ("critic_loss", "actor_loss", "q"):
            if record.get(name, "") != "":
                self.writer.add_scalar(f"td3/{name}", float(record[name]), step)

    def round(self, rows: list[dict]) -> None:
        """One round's rows of rounds.csv (fgrl.federated.round_log.ROUND_FIELDS)."""
        for row in rows:
            step, agent = int(row["round"]), row["agent"]
            for name in ("zeta", "phi", "g", "eta", "kept", "mean_return", "critic_loss", "actor_loss", "q"):
                if row.get(name, "") != "":
                    self.writer.add_scalar(f"round/{name}/{agent}", float(row[name]), step)

    def close(self) -> None:
        self.writer.close()
