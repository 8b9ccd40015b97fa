"""The typed records a round's messages carry beside the parameters (Flower's shape: the server's
configuration of a round, a client's metrics of it), as JSON in the safetensors header.

A round's global payload carries the RoundConfig of the round that follows: how to apply the
global model it brings, and how many episodes to train before the next exchange; an agent obeys
it and decides nothing about rounds. Round 1 has no global model; its configuration is the run's
record (E episodes). A local payload carries the agent's RoundMetrics; zeta and phi, which the
aggregation weighs, travel as the model_chunk_t's own fields, checked on arrival.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Literal

APPLY = ("soft", "replace", "keep")


def _counts(*values) -> bool:
    """Whether each value is an int (JSON's 5, not 5.0, "5" or true)."""
    return all(isinstance(n, int) and not isinstance(n, bool) for n in values)


@dataclass(frozen=True)
class RoundConfig:
    """What the strategy tells every agent of a round, with the global model it sends them."""

    round: int
    """The round these instructions are for (the global model comes from the round before)."""
    episodes: int
    """Episodes each agent trains in it before it sends its local model (the paper's E)."""
    apply: Literal["soft", "replace", "keep"]
    """How to apply the global model: soft-update it in with weight lam (eq. 13), replace the
    local model with it (FedAvg), or keep the local model (no agent grew enough)."""
    lam: float
    """Eq. 13's weight of the local model, for apply "soft"."""
    deadline_s: float
    """The round's deadline at the aggregator [s]: an agent waits longer than this for its answer."""

    def __post_init__(self) -> None:
        if not _counts(self.round, self.episodes):
            raise ValueError(f"not a round configuration: {self}")
        if self.round < 1 or self.episodes < 1 or self.apply not in APPLY:
            raise ValueError(f"not a round configuration: {self}")
        if not (0.0 <= self.lam <= 1.0 and math.isfinite(self.deadline_s) and self.deadline_s >= 0.0):
            raise ValueError(f"not a round configuration: {self}")


@dataclass(frozen=True)
class RoundMetrics:
    """What an agent measured in a round, beside zeta and phi: for rounds.csv and TensorBoard."""

    episodes: int
    """Episodes of the round (aborted ones left out)."""
    successes: int
    """Of them, those that reached the goal."""
    mean_return: float
    """Their mean return, at the paper's scale."""
    critic_loss: float | None = None
    """The mean of TD3's critic loss over the round's measured updates (None: no update yet)."""
    actor_loss: float | None = None
    """The same of the actor's loss."""
    q: float | None = None
    """The same of the first critic's mean Q."""

    def __post_init__(self) -> None:
        numbers = [self.mean_return] + [x for x in (self.critic_loss, self.actor_loss, self.q) if x is not None]
        if not _counts(self.episodes, self.successes):
            raise ValueError(f"not a round's metrics: {self}")
        if not (0 <= self.successes <= self.episodes) or not all(math.isfinite(x) for x in numbers):
            raise ValueError(f"not a round's metrics: {self}")


_KEYS = {RoundConfig: "fgrl.round_config", RoundMetrics: "fgrl.round_metrics"}


def to_metadata(record: RoundConfig | RoundMetrics) -> dict[str, str]:
    """The record as a safetensors metadata entry."""
    return {_KEYS[type(record)]: json.dumps(dataclasses.asdict(record))}


def from_metadata(cls: type, meta: dict[str, str]):
    """The record of type cls in safetensors metadata, None when there is none; ValueError when
    what is there is not one (an unknown field, a wrong type, a value out of range)."""
    text = meta.get(_KEYS[cls])
    if text is None:
        return None
    try:
        values = json.loads(text)
        if not isinstance(values, dict):
            raise TypeError("not an object")
        return cls(**values)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{_KEYS[cls]}: {exc}") from None
