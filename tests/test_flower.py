"""The strategy under Flower's Message API aggregates as the LCM aggregator does: the same recorded
models and metrics give the same global model, to the bit (fgrl.federated.flower)."""

from __future__ import annotations

import torch
from flwr.app import ArrayRecord, ConfigRecord, Message, MessageType, RecordDict

from fgrl.federated.aggregator import Aggregator
from fgrl.federated.exchange import Exchange, pack_model
from fgrl.federated.flower import CONFIG, GrowthStrategy, arrays_key, metric_record, metrics_key, round_config
from fgrl.federated.records import RoundMetrics, to_metadata
from fgrl.federated.strategy import FGRL
from fgrl.rl.config import TD3Config
from fgrl.rl.td3 import TD3
from fgrl.transport import channels, msgs

AGENTS = ("agent0", "agent1", "agent2")


def _recorded(round: int) -> dict[str, tuple[dict, float, float, RoundMetrics]]:
    """Each agent's local model of a round (a TD3's, perturbed by its own seed) and its metrics."""
    out = {}
    for k, agent in enumerate(AGENTS):
        model = TD3(28, 2, TD3Config(hidden=(16, 16)), seed=k, init_seed=0).model_tensors()
        g = torch.Generator().manual_seed(100 * round + k)
        model = {n: t + 0.01 * torch.randn(t.shape, generator=g) for n, t in model.items()}
        zeta, phi = [(0.2, 600.0), (0.5, 400.0), (0.0, 1000.0)][k] if round == 1 else [(0.0, 1000.0), (0.6, 300.0),
                                                                                        (0.1, 900.0)][k]  # fmt: skip
        out[agent] = (model, zeta, phi, RoundMetrics(episodes=4, successes=round, mean_return=1.5 * k))
    return out


class _Grid:
    def get_node_ids(self):
        return [11, 12]


def _site_reply(agents, recorded) -> Message:
    """One site's answer to a train message: each of its agents' model and metrics."""
    content = RecordDict()
    for agent in agents:
        model, zeta, phi, metrics = recorded[agent]
        content[arrays_key(agent)] = ArrayRecord(model)
        content[metrics_key(agent)] = metric_record(zeta, phi, metrics)
    return Message(content=content, message_type=MessageType.TRAIN, dst_node_id=0)


def test_flower_and_lcm_aggregate_the_same_rounds_to_the_same_global_model(lcm_bus, monkeypatch):
    from flwr.supercore.task_identity import TaskIdentity

    monkeypatch.setattr(TaskIdentity, "_run_id", 1)  # what a ServerApp's process has: messages belong to a run
    monkeypatch.setattr(TaskIdentity, "_node_id", 1)
    monkeypatch.setattr(TaskIdentity, "_task_id", 1)
    lcm = Aggregator(FGRL(), list(AGENTS), rounds=2, round_timeout_s=5.0, run_dir=None, lcm_url=lcm_bus)
    flower = GrowthStrategy(FGRL(), rounds=2, deadline_s=5.0)
    senders = {a: Exchange(a, lcm_url=lcm_bus) for a in AGENTS}
    try:
        for m in (1, 2):
            recorded = _recorded(m)
            for agent, (model, zeta, phi, metrics) in recorded.items():
                senders[agent].start(channels.local_models("fgrl"), pack_model(model, to_metadata(metrics)),
                                     kind=msgs.model_chunk_t.LOCAL_MODEL, round=m, receivers={"aggregator"},
                                     zeta=zeta, phi=phi)  # fmt: skip
            over_lcm = lcm.run_round()
            # Flower: two sites, one with agent0 and agent1, one with agent2.
            sent = flower.configure_train(m, ArrayRecord({"w": torch.zeros(1)}), ConfigRecord(), _Grid())
            assert [s.metadata.dst_node_id for s in sent] == [11, 12]
            instructions = round_config(sent[0].content.config_records[CONFIG])
            assert instructions.round == m and instructions.apply == ("keep" if m == 1 else over_lcm.apply)
            replies = [_site_reply(["agent0", "agent1"], recorded), _site_reply(["agent2"], recorded)]
            arrays, _ = flower.aggregate_train(m, replies)
            over_flower = flower.last
            assert [(v.agent, v.g, v.eta, v.kept) for v in over_flower.verdicts] == [
                (v.agent, v.g, v.eta, v.kept) for v in over_lcm.verdicts
            ]
            global_model = arrays.to_torch_state_dict()
            assert global_model.keys() == over_lcm.global_model.keys()
            for name, t in over_lcm.global_model.items():
                assert torch.equal(global_model[name], t), name  # to the bit
            assert [r.metrics for r in flower.results[m]] == [recorded[a][3] for a in AGENTS]
            # After the last round only, the final global model goes to every site (Flower's evaluate step).
            final = flower.configure_evaluate(m, arrays, ConfigRecord(), _Grid())
            assert len(final) == (2 if m == 2 else 0)
        assert any(not v.kept for v in over_lcm.verdicts)  # round 2 left one out: eta and Omega were compared too
        assert round_config(final[0].content.config_records[CONFIG]).round == 3
    finally:
        for s in senders.values():
            s.close()
        lcm.exchange.close()
