"""An agent's side of a federated round: send the local model and the round's two
scalars (zeta, phi), receive the global model and what to do with it."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import torch

from fgrl.federated.exchange import Exchange, pack_model, unpack_model
from fgrl.transport import channels, msgs


@dataclass(frozen=True)
class GlobalUpdate:
    round: int
    apply: str  # "soft", "replace" or "keep"
    lam: float
    model: dict[str, torch.Tensor] | None


# While it waits for the global model, an agent offers its local model again this often
# (one chunk): an aggregator that restarted and lost it asks for the rest, one that has it
# just confirms again.
REOFFER_S = 2.0


def read_metadata(payload: bytes) -> dict[str, str]:
    """The safetensors header's __metadata__ (the first 8 bytes give the header's length)."""
    n = int.from_bytes(payload[:8], "little")
    return json.loads(payload[8 : 8 + n]).get("__metadata__", {})


def global_update(payload: bytes) -> GlobalUpdate:
    """The aggregator's global payload (as sent, or as its global.safetensors file) as an update."""
    meta = read_metadata(payload)
    model = unpack_model(payload) if meta.get("has_model") == "1" else None
    return GlobalUpdate(int(meta.get("round", "0")), meta.get("apply", "keep"), float(meta.get("lambda", "0.9")), model)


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
        self, round: int, zeta: float, phi: float, model: dict[str, torch.Tensor]
    ) -> GlobalUpdate | None:
        """Sends this round's local model and waits for the round's global model; None on timeout."""
        self.round = round
        self.exchange.completed = [r for r in self.exchange.completed if r.round == round]
        t = self.exchange.start(
            self.local_channel,
            pack_model(model),
            kind=msgs.model_chunk_t.LOCAL_MODEL,
            round=round,
            receivers={"aggregator"},
            zeta=zeta,
            phi=phi,
        )
        got = []
        deadline = time.monotonic() + self.timeout_s
        offered = time.monotonic()
        while not got and time.monotonic() < deadline and not t.rejected:
            got = self.exchange.take(0.2, count=1)
            if not got and t.complete and time.monotonic() - offered > REOFFER_S:
                self.exchange.reoffer(t)
                offered = time.monotonic()
        self.exchange.forget(t)
        if not got:
            return None
        update = global_update(got[0].payload)
        return GlobalUpdate(round, update.apply, update.lam, update.model)

    def close(self) -> None:
        self.exchange.close()
