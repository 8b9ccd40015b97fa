"""The project's aggregation as a Flower strategy, on Flower's Message API (flwr, pinned).

`GrowthStrategy(FGRL())` is a `flwr.serverapp.strategy.Strategy` usable in any Flower app whose
clients answer a round as a site does here: for each of its agents an ArrayRecord of the local
model (the keys of `TD3.model_tensors`) and a MetricRecord with the agent's zeta and phi (and,
optionally, the rest of its RoundMetrics), all in one reply, keyed by the agent's name. It
sends each round's RoundConfig (fgrl.federated.records) as a ConfigRecord beside the global
model, and aggregates with the very strategy the LCM aggregator runs (fgrl.federated.strategy):
one implementation of eq. 10-13, the Omega filter and the robust options, under both carriers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable

import torch
from flwr.app import ArrayRecord, ConfigRecord, Message, MessageType, MetricRecord, RecordDict
from flwr.serverapp import Grid
from flwr.serverapp.strategy import Strategy

from fgrl.federated import ROUND_TIMEOUT_S
from fgrl.federated import arithmetic as A
from fgrl.federated.records import RoundConfig, RoundMetrics
from fgrl.federated.strategy import LocalResult, RoundOutcome

CONFIG = "fgrl.round_config"
"""The ConfigRecord of a round's instructions in a train message."""
GLOBAL = "fgrl.global_model"
"""The ArrayRecord of the global model in a train message."""


def arrays_key(agent: str) -> str:
    """The ArrayRecord of one agent's local model in a site's reply."""
    return f"{agent}/model"


def metrics_key(agent: str) -> str:
    """The MetricRecord of one agent's zeta, phi and RoundMetrics in a site's reply."""
    return f"{agent}/metrics"


def config_record(config: RoundConfig) -> ConfigRecord:
    return ConfigRecord(dataclasses.asdict(config))


def round_config(record: ConfigRecord) -> RoundConfig:
    """A train message's RoundConfig; ValueError when it is not one."""
    try:
        return RoundConfig(**dict(record))
    except TypeError as exc:
        raise ValueError(f"{CONFIG}: {exc}") from None


def metric_record(zeta: float, phi: float, metrics: RoundMetrics | None) -> MetricRecord:
    values = {"zeta": float(zeta), "phi": float(phi)}
    if metrics is not None:
        values |= {k: v for k, v in dataclasses.asdict(metrics).items() if v is not None}
    return MetricRecord(values)


def local_results(round: int, reply: Message) -> list[LocalResult]:
    """Every agent's result in one site's reply (a MetricRecord per agent, with its ArrayRecord)."""
    content = reply.content
    out = []
    for key in content.metric_records:
        if not key.endswith("/metrics"):
            continue
        agent = key.removesuffix("/metrics")
        values = dict(content.metric_records[key])
        zeta, phi = float(values.pop("zeta")), float(values.pop("phi"))
        fields = {f.name for f in dataclasses.fields(RoundMetrics)}
        metrics = RoundMetrics(**{k: v for k, v in values.items() if k in fields}) if "episodes" in values else None
        model = content.array_records[arrays_key(agent)].to_torch_state_dict()
        out.append(LocalResult(agent, round, zeta, phi, model, metrics))
    return out


class GrowthStrategy(Strategy):
    """A project strategy (FGRL, FedAvg) on Flower's Message API; see the module."""

    def __init__(
        self,
        strategy,
        *,
        rounds: int,
        deadline_s: float = ROUND_TIMEOUT_S,
        max_model_norm: float = 1e4,
        on_round=None,
        resumed: RoundOutcome | None = None,
    ) -> None:
        """rounds: the run's M (after the last, the final global model goes to every node in an evaluate
        message, as the LCM aggregator's last global model does); on_round(round, outcome, results by
        agent, rejected by agent, wall_s): after each round (the ServerApp writes rounds.csv with it);
        resumed: the last round a restarted run had closed. Flower counts its rounds from 1 in every
        run: its round r is the run's round r + resumed.round."""
        self.strategy, self.rounds, self.deadline_s, self.max_model_norm = strategy, rounds, deadline_s, max_model_norm
        self.on_round, self._started = on_round, time.monotonic()
        self.offset = resumed.round if resumed is not None else 0
        self.last: RoundOutcome | None = resumed
        """The last round's outcome, with every agent's verdict (what configures the next round)."""
        self.results: dict[int, list[LocalResult]] = {}
        """The last round's results as they arrived, by round (their metrics for rounds.csv and TensorBoard)."""
        self.rejected: dict[int, dict[str, str]] = {}
        """The last round's refused models, by round and agent, with the reason."""

    def summary(self) -> None:
        pass  # the run's files say what it did (rounds.csv)

    def configure_train(
        self, server_round: int, arrays: ArrayRecord, config: ConfigRecord, grid: Grid
    ) -> Iterable[Message]:
        """Every node trains the round its RoundConfig says (round 1: keep the local model)."""
        server_round += self.offset
        last = self.last or RoundOutcome(0, None, (), "keep", self.strategy.lam)
        instructions = self.strategy.configure_round(server_round, last, deadline_s=self.deadline_s)
        self._started = time.monotonic()
        record = RecordDict({GLOBAL: arrays, CONFIG: config_record(instructions)})
        return [Message(content=record, message_type=MessageType.TRAIN, dst_node_id=n) for n in grid.get_node_ids()]

    def aggregate_train(
        self, server_round: int, replies: Iterable[Message]
    ) -> tuple[ArrayRecord | None, MetricRecord | None]:
        """The strategy's aggregate_round over every valid agent's result of the round's replies."""
        server_round += self.offset
        results, rejected = [], {}
        reference = getattr(self.strategy, "global_model", None)
        for reply in replies:
            if reply.has_error():
                continue  # a site that failed the round: missing, as at the LCM aggregator's deadline
            for r in local_results(server_round, reply):
                problem = A.model_problem(r.model, reference, max_norm=self.max_model_norm)
                if problem or not (0.0 <= r.zeta <= 1.0 and r.phi > 0):
                    rejected[r.agent] = problem or f"zeta {r.zeta} or phi {r.phi} out of range"
                    continue
                results.append(r)
                reference = reference or r.model
        # The last round's only: a run of M rounds would otherwise hold M x K models.
        self.results, self.rejected = {server_round: results}, {server_round: rejected}
        if not results:
            outcome = RoundOutcome(server_round, getattr(self.strategy, "global_model", None), (), "keep")
        else:
            outcome = self.strategy.aggregate_round(server_round, results)
        self.last = outcome
        if self.on_round is not None:
            by_agent = {r.agent: r for r in results}
            self.on_round(server_round, outcome, by_agent, rejected, time.monotonic() - self._started)
        arrays = None if outcome.global_model is None else ArrayRecord(_tensors(outcome.global_model))
        return arrays, MetricRecord({"kept": sum(v.kept for v in outcome.verdicts), "arrived": len(results)})

    def configure_evaluate(self, server_round: int, arrays: ArrayRecord, config: ConfigRecord, grid: Grid):
        """After the last round only: the final global model and the configuration of the round that
        would follow, so each agent mixes it in, then writes its policy and evaluates itself."""
        server_round += self.offset
        if server_round < self.rounds or self.last is None:
            return []
        final = self.strategy.configure_round(server_round + 1, self.last, deadline_s=self.deadline_s)
        record = RecordDict({GLOBAL: arrays, CONFIG: config_record(final)})
        return [Message(content=record, message_type=MessageType.EVALUATE, dst_node_id=n) for n in grid.get_node_ids()]

    def aggregate_evaluate(self, server_round: int, replies: Iterable[Message]) -> MetricRecord | None:
        return None  # each agent's evaluation is in its summary.json


def _tensors(model: A.Model) -> dict[str, torch.Tensor]:
    return {k: v.detach().contiguous() for k, v in model.items()}
