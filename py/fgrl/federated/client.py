"""An agent's side of a federated round: send the local model, the round's two scalars (zeta, phi)
and its metrics; receive the global model and the next round's configuration (what to do with
the model, how many episodes to train)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import torch

from fgrl.federated import ROUND_TIMEOUT_S
from fgrl.federated.exchange import Exchange, pack_model, read_metadata, unpack_model
from fgrl.federated.records import RoundConfig, RoundMetrics, from_metadata, to_metadata
from fgrl.transport import channels, msgs


@dataclass(frozen=True)
class GlobalUpdate:
    """Round `round`'s global model and the configuration of the round after it."""

    round: int
    next: RoundConfig
    model: dict[str, torch.Tensor] | None

    @property
    def apply(self) -> str:
        return self.next.apply

    @property
    def lam(self) -> float:
        return self.next.lam


# While it waits for the global model, an agent offers its local model again this often
# (one chunk): an aggregator that restarted and lost it asks for the rest, one that has it
# just confirms again.
REOFFER_S = 2.0


def global_update(payload: bytes, *, episodes: int) -> GlobalUpdate:
    """The aggregator's global payload (as sent, or as its global.safetensors file) as an update;
    ValueError when it is not one. A file from before the round's configuration was a record has
    the way to apply the model as loose strings, and no episodes: `episodes`, the run's E."""
    meta = read_metadata(payload)
    round = int(meta.get("round", "0"))
    model = unpack_model(payload) if meta.get("has_model") == "1" else None
    config = from_metadata(RoundConfig, meta)
    if config is None:  # written before RoundConfig
        config = RoundConfig(round=round + 1, episodes=episodes, apply=meta.get("apply", "keep"),
                             lam=float(meta.get("lambda", "0.9")), deadline_s=ROUND_TIMEOUT_S)  # fmt: skip
    return GlobalUpdate(round, config, model)


class FederatedClient:
    def __init__(
        self,
        name: str,
        *,
        lcm_url: str | None = None,
        prefix: str = channels.DEFAULT_PREFIX,
        timeout_s: float = 600.0,
        drop: float = 0.0,
        seed: int | None = None,
    ) -> None:
        self.name, self.timeout_s, self.round = name, timeout_s, 0
        self.exchange = Exchange(
            name, lcm_url=lcm_url, prefix=prefix, receive=(channels.global_model(prefix),), drop=drop, seed=seed
        )
        self.exchange.accept = lambda c: (
            c.kind == msgs.model_chunk_t.GLOBAL_MODEL and c.sender == "aggregator" and c.round == self.round
        )
        self.local_channel = channels.local_models(prefix)

    def exchange_round(
        self,
        round: int,
        zeta: float,
        phi: float,
        model: dict[str, torch.Tensor],
        *,
        metrics: RoundMetrics | None = None,
        episodes: int,
        wait_s: float | None = None,
    ) -> GlobalUpdate | None:
        """Sends this round's local model and metrics and waits for the round's global model (wait_s,
        default timeout_s); None on timeout, or when what came is not a global payload. episodes:
        the run's E, for a payload without a round configuration."""  # fmt: skip
        self.round = round
        self.exchange.completed = [r for r in self.exchange.completed if r.round == round]
        t = self.exchange.start(
            self.local_channel,
            pack_model(model, to_metadata(metrics) if metrics is not None else None),
            kind=msgs.model_chunk_t.LOCAL_MODEL,
            round=round,
            receivers={"aggregator"},
            zeta=zeta,
            phi=phi,
        )
        got = []
        deadline = time.monotonic() + (self.timeout_s if wait_s is None else wait_s)
        offered = time.monotonic()
        while not got and time.monotonic() < deadline and not t.rejected:
            got = self.exchange.take(0.2, count=1)
            if not got and t.complete and time.monotonic() - offered > REOFFER_S:
                self.exchange.reoffer(t)
                offered = time.monotonic()
        self.exchange.forget(t)
        if not got:
            return None
        try:
            update = global_update(got[0].payload, episodes=episodes)
        except ValueError as exc:
            print(f"{self.name}: round {round}'s global payload is not one ({exc}); ignored", file=sys.stderr)
            return None
        return GlobalUpdate(round, update.next, update.model)

    def close(self) -> None:
        self.exchange.close()
