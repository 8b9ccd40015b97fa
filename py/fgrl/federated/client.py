"""An agent's side of a federated round: send the local model and the round's two
scalars (zeta, phi), receive the global model and what to do with it."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import torch
from safetensors.torch import load as load_tensors

from fgrl import channels, msgs
from fgrl.federated.exchange import Exchange, pack_model


@dataclass(frozen=True)
class GlobalUpdate:
    round: int
    apply: str  # "soft", "replace" or "keep"
    lam: float
    model: dict[str, torch.Tensor] | None


def read_metadata(payload: bytes) -> dict[str, str]:
    """The safetensors header's __metadata__ (the first 8 bytes give the header's length)."""
    n = int.from_bytes(payload[:8], "little")
    return json.loads(payload[8 : 8 + n]).get("__metadata__", {})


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
        while not got and time.monotonic() < deadline and not t.rejected:
            got = self.exchange.take(0.2, count=1)
        self.exchange.forget(t)
        if not got:
            return None
        meta = read_metadata(got[0].payload)
        model_out = dict(load_tensors(got[0].payload)) if meta.get("has_model") == "1" else None
        return GlobalUpdate(round, meta.get("apply", "keep"), float(meta.get("lambda", "0.9")), model_out)

    def close(self) -> None:
        self.exchange.close()
