"""Every equation of the growth-weighted aggregation against numbers worked out by hand,
and every edge case of docs/contract.md."""

from __future__ import annotations

import math
import re

import pytest
import torch

from fgrl.agent.config import AgentProcess
from fgrl.federated import arithmetic as A
from fgrl.federated.strategy import FGRL, FedAvg, LocalResult, make_strategy
from fgrl.task.outcomes import outcome_rates, success_rate


def model(value: float) -> dict:
    return {"actor.w": torch.full((2, 2), value), "critic.b": torch.tensor([value, -value])}


def result(agent, round, zeta, phi, value):
    return LocalResult(agent, round, zeta, phi, model(value))


def test_success_rate_and_average_steps():
    outcomes = ["success", "collision", "success", "timeout"]
    assert success_rate(outcomes) == 0.5
    assert A.average_success_steps(outcomes, [400, 100, 500, 1000], step_limit=1000) == 450.0
    # no successful episode: phi is the step limit, the worst case
    assert A.average_success_steps(["collision", "timeout"], [10, 1000], step_limit=1000) == 1000.0


def test_rates_are_computed_in_one_place_with_one_rule_for_none():
    rates = outcome_rates(["success", "collision", "success", "timeout"], [400, 100, 500, 1000])
    assert rates == {"episodes": 4, "success_rate": 0.5, "collision_rate": 0.25, "timeout_rate": 0.25,
                     "avg_success_steps": 450.0}  # fmt: skip
    assert outcome_rates(["timeout"], [1000])["avg_success_steps"] is None
    for none in ([], ["success", "aborted"]):  # no episodes have no rate; an aborted one counts nowhere
        with pytest.raises(ValueError):
            success_rate(none)


def test_growth_eq_10_and_11_by_hand():
    # zeta 0.4 -> 0.6, phi 500 -> 450, psi 0.5:
    # g = 0.5 (0.2 / 0.6) - 0.5 (-50 / 500) = 0.166667 + 0.05 = 0.216667; eta = 0.553956
    g = A.growth(0.6, 0.4, 450.0, 500.0, psi=0.5)
    assert g == pytest.approx(0.216667, abs=1e-6)
    assert A.growth_weight(g) == pytest.approx(0.553956, abs=1e-6)
    # zeta 0.5 -> 0.3 (the first denominator is zeta_m = 0.3), phi 450 -> 600:
    # g = 0.5 (-0.2 / 0.3) - 0.5 (150 / 450) = -0.333333 - 0.166667 = -0.5; eta = 0.377541
    g = A.growth(0.3, 0.5, 600.0, 450.0)
    assert g == pytest.approx(-0.5, abs=1e-9)
    assert A.growth_weight(g) == pytest.approx(0.377541, abs=1e-6)


def test_growth_edge_cases():
    # zeta_m = 0 and zeta_{m-1} = 0: the success term is 0 (phi is the step limit both times)
    assert A.growth(0.0, 0.0, 1000.0, 1000.0) == 0.0
    assert A.growth_weight(A.growth(0.0, 0.0, 1000.0, 1000.0)) == 0.5
    # zeta_m = 0 after zeta_{m-1} > 0: degraded completely, eta = 0
    assert A.growth(0.0, 0.3, 1000.0, 480.0) is None
    assert A.growth_weight(None) == 0.0
    assert A.growth_weight(-1e6) == 0.0  # no overflow
    with pytest.raises(ValueError):
        A.growth(1.5, 0.2, 400, 400)
    with pytest.raises(ValueError):
        A.growth(0.5, 0.2, 0, 400)


def test_weighted_average_and_soft_update_by_hand():
    avg = A.weighted_average([model(1.0), model(3.0)], [1.0, 3.0])  # (1 + 9) / 4 = 2.5
    assert torch.allclose(avg["actor.w"], torch.full((2, 2), 2.5))
    assert torch.allclose(avg["critic.b"], torch.tensor([2.5, -2.5]))
    soft = A.soft_update(model(1.0), model(2.0), lam=0.9)  # 0.9 + 0.2 = 1.1
    assert torch.allclose(soft["actor.w"], torch.full((2, 2), 1.1))
    with pytest.raises(ValueError, match="shapes differ"):
        A.weighted_average([model(1.0), {"actor.w": torch.zeros(3), "critic.b": torch.zeros(2)}], [1, 1])
    with pytest.raises(ValueError, match="same tensors"):
        A.weighted_average([model(1.0), {"other": torch.zeros(2)}], [1, 1])
    with pytest.raises(ValueError, match="more than 0"):
        A.weighted_average([model(1.0)], [0.0])


def test_fgrl_first_round_is_a_plain_average():
    s = FGRL()
    out = s.aggregate_round(1, [result("a", 1, 0.1, 900, 0.0), result("b", 1, 0.9, 400, 4.0)])
    assert [d.eta for d in out.verdicts] == [1.0, 1.0] and out.apply == "soft" and out.lam == 0.9
    assert torch.allclose(out.global_model["actor.w"], torch.full((2, 2), 2.0))


def test_fgrl_weights_by_growth_and_leaves_out_the_degraded():
    s = FGRL()
    s.aggregate_round(1, [result("a", 1, 0.4, 500, 0.0), result("b", 1, 0.5, 450, 0.0), result("c", 1, 0.3, 480, 0.0)])
    out = s.aggregate_round(
        2, [result("a", 2, 0.6, 450, 1.0), result("b", 2, 0.3, 600, 5.0), result("c", 2, 0.0, 1000, 100.0)]
    )
    d = {x.agent: x for x in out.verdicts}
    assert d["a"].eta == pytest.approx(0.553956, abs=1e-6) and d["a"].kept
    assert d["b"].eta == pytest.approx(0.377541, abs=1e-6) and d["b"].kept
    assert d["c"].eta == 0.0 and not d["c"].kept and "degraded" in d["c"].reason
    expected = (0.553956 * 1.0 + 0.377541 * 5.0) / (0.553956 + 0.377541)  # eq. 12: c is not mixed in
    assert out.global_model["actor.w"][0, 0].item() == pytest.approx(expected, abs=1e-5)


def test_fgrl_no_agent_above_the_threshold_keeps_everything():
    s = FGRL()
    first = s.aggregate_round(1, [result("a", 1, 1.0, 400, 1.0), result("b", 1, 1.0, 400, 3.0)])
    # zeta 1.0 -> 0.1: g = 0.5 (-0.9 / 0.1) = -4.5 (phi unchanged), eta = 0.010987 <= 0.1
    out = s.aggregate_round(2, [result("a", 2, 0.1, 400, 50.0), result("b", 2, 0.1, 400, 70.0)])
    assert all(not x.kept and x.eta == pytest.approx(0.010987, abs=1e-6) for x in out.verdicts)
    assert out.apply == "keep"
    assert out.global_model is first.global_model  # the global model stays as it was


def test_fgrl_an_agent_missing_a_round_keeps_its_history():
    s = FGRL()
    s.aggregate_round(1, [result("a", 1, 0.4, 500, 0.0), result("b", 1, 0.5, 450, 0.0)])
    s.aggregate_round(2, [result("a", 2, 0.5, 450, 0.0)])  # b missed round 2
    out = s.aggregate_round(3, [result("b", 3, 0.3, 600, 1.0)])  # compared with its round 1
    assert out.verdicts[0].eta == pytest.approx(0.377541, abs=1e-6)


def test_fedavg_replaces_and_unknown_strategies_are_refused():
    out = FedAvg().aggregate_round(4, [result("a", 4, 0.0, 1000, 1.0), result("b", 4, 1.0, 300, 3.0)])
    assert out.apply == "replace" and torch.allclose(out.global_model["actor.w"], torch.full((2, 2), 2.0))
    assert FedAvg(replace=False).aggregate_round(1, [result("a", 1, 0.5, 400, 1.0)]).apply == "soft"
    assert make_strategy("fgrl", psi=0.3).psi == 0.3
    with pytest.raises(ValueError, match="unknown strategy"):
        make_strategy("median")


def test_defaults_are_table_1():
    s = FGRL()
    assert (s.psi, s.omega, s.lam, AgentProcess().episodes_per_round) == (0.5, 0.1, 0.9, 10)


# -- beyond the paper: poisoned models and a robust rule --------------------------------
def _honest(seed: int, base: dict) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {k: v + 0.001 * torch.randn(v.shape, generator=g) for k, v in base.items()}


def test_poisoned_models_are_named_for_what_is_wrong():
    from fgrl.federated.arithmetic import model_problem

    base = {"a": torch.zeros(3, 4), "b": torch.zeros(5)}
    assert model_problem(base, None, max_norm=10) is None
    assert "NaN" in model_problem({**base, "b": torch.tensor([0, float("nan"), 0, 0, 0.0])}, base, max_norm=10)
    assert "shape" in model_problem({**base, "a": torch.zeros(4, 3)}, base, max_norm=10)
    assert "names differ" in model_problem({"a": base["a"]}, base, max_norm=10)
    assert "norm" in model_problem({**base, "b": torch.full((5,), 100.0)}, base, max_norm=10)


def test_one_byzantine_agent_wrecks_the_plain_rule_and_not_the_robust_one():
    base = {"w": torch.randn(64, 64, generator=torch.Generator().manual_seed(0)), "b": torch.zeros(64)}
    honest = [_honest(k, base) for k in range(3)]
    garbage = {k: 1e3 * torch.randn(v.shape) for k, v in base.items()}
    results = [LocalResult(f"a{k}", 2, 0.5, 300.0, m) for k, m in enumerate(honest)]
    results.append(LocalResult("byzantine", 2, 1.0, 50.0, garbage))  # claims a perfect round

    def distance(model):
        return math.sqrt(sum(float((model[k] - base[k]).pow(2).sum()) for k in base))

    outcomes = {}
    for robust in (False, True):
        s = FGRL(robust=robust)
        s.history = {f"a{k}": (0.4, 320.0) for k in range(3)} | {"byzantine": (0.4, 320.0)}
        outcomes[robust] = s.aggregate_round(2, results)
    assert distance(outcomes[False].global_model) > 100  # the garbage dominates eq. 12
    honest_mean = {k: sum(m[k] for m in honest) / 3 for k in base}
    # trimmed out, coordinate by coordinate: as close to the truth as the honest agents' own mean
    assert distance(outcomes[True].global_model) < 2 * distance(honest_mean) < 0.2


def test_the_robust_rule_equals_the_plain_one_on_agreeing_models_without_trimming():
    from fgrl.federated.arithmetic import robust_weighted_average, weighted_average

    base = {"w": torch.randn(8, 8, generator=torch.Generator().manual_seed(1))}
    models = [_honest(k, base) for k in range(4)]
    weights = [0.2, 0.5, 0.7, 0.9]
    plain = weighted_average(models, weights)
    robust = robust_weighted_average(models, weights, trim=0, clip_factor=100.0)
    assert torch.allclose(plain["w"], robust["w"], atol=1e-6)


def test_the_aggregator_refuses_poisoned_local_models_with_the_reason(lcm_bus):
    from types import SimpleNamespace

    from safetensors.torch import save as save_tensors

    from fgrl.federated.aggregator import Aggregator

    agg = Aggregator(FGRL(), ["a0", "a1"], rounds=1, round_timeout_s=1.0, run_dir=None, lcm_url=lcm_bus)
    good = {"w": torch.zeros(4, 4), "b": torch.zeros(4)}

    def arrival(model, zeta=0.5, phi=100.0, payload=None):
        return SimpleNamespace(sender="a0", zeta=zeta, phi=phi, payload=payload or save_tensors(model))

    result, problem = agg._check(arrival(good), 1)
    assert problem is None and result.model["w"].shape == (4, 4)
    for got, why in (
        (arrival({**good, "w": torch.full((4, 4), float("nan"))}), "NaN"),
        (arrival({**good, "w": torch.zeros(2, 8)}), "shape"),
        (arrival({**good, "b": torch.full((4,), 1e9)}), "norm"),
        (arrival(good, zeta=1.5), "out of range"),
        (arrival(good, payload=b"not safetensors at all"), "not a model"),
    ):
        result, problem = agg._check(got, 1)
        assert result is None and why in problem, problem


def test_a_model_from_outside_the_roster_is_ignored(lcm_bus, tmp_path):
    import csv

    from fgrl.federated.aggregator import Aggregator
    from fgrl.federated.exchange import Exchange, pack_model
    from fgrl.transport import channels, msgs

    agg = Aggregator(FGRL(), ["a0"], rounds=1, round_timeout_s=2.0, run_dir=tmp_path, lcm_url=lcm_bus)
    model = {"w": torch.ones(4, 4)}
    for name, value in (("intruder", 100.0), ("a0", 1.0)):
        sender = Exchange(name, lcm_url=lcm_bus)
        payload = pack_model({"w": torch.full((4, 4), value)})
        kind = msgs.model_chunk_t.LOCAL_MODEL
        sender.start(
            channels.local_models("fgrl"), payload, kind=kind, round=1, receivers={"aggregator"}, zeta=1.0, phi=10.0
        )
    outcome = agg.run_round()
    assert [d.agent for d in outcome.verdicts] == ["a0"]
    assert torch.equal(outcome.global_model["w"], model["w"])  # the intruder's 100s are nowhere
    rows = list(csv.DictReader((tmp_path / "rounds.csv").open()))
    assert [(r["agent"], r["arrived"]) for r in rows] == [("a0", "1")]


def test_the_aggregator_cli_refuses_options_out_of_range():
    import subprocess
    import sys

    def run(*args):  # memq: LCM's in-process bus, so a regression that starts an aggregator stays private
        argv = [sys.executable, "-m", "fgrl.federated.aggregator", "--lcm-url", "memq://", "--rounds", "1", *args]
        return subprocess.run(argv, capture_output=True, text=True, timeout=60)

    for flag in ("--lam", "--psi", "--omega"):
        bad = run("--agents", "agent0", flag, "1.5")
        assert bad.returncode == 2 and "must lie in [0, 1]" in bad.stderr
    assert run("--agents", "", "--lam", "0.5").returncode == 2  # and still refuses an empty roster
    for flag in ("--lam", "--psi", "--omega", "--robust"):  # FedAvg takes none of FGRL's options
        bad = run("--agents", "agent0", "--algo", "fedavg", flag, *([] if flag == "--robust" else ["0.5"]))
        assert bad.returncode == 2 and f"{flag}: FGRL's options; --algo fedavg takes none of them" in bad.stderr


def test_a_restarted_aggregator_keeps_the_rounds_it_checkpointed_and_no_more(lcm_bus, tmp_path):
    """Killed between logging a round and checkpointing it, the aggregator does that round
    again: its rows go, so rounds.csv holds each (round, agent) once."""
    import csv as csv_

    from fgrl.federated.aggregator import Aggregator
    from fgrl.federated.round_log import ROUND_FIELDS

    with (tmp_path / "rounds.csv").open("w", newline="") as f:
        w = csv_.DictWriter(f, ROUND_FIELDS)
        w.writeheader()
        w.writerows({"round": m, "agent": a, "arrived": 1} for m in (1, 2, 3) for a in ("a0", "a1"))
    torch.save({"round": 2, "history": {}, "global_model": None}, tmp_path / "aggregator.pt")
    agg = Aggregator(FGRL(), ["a0", "a1"], rounds=4, round_timeout_s=1.0, run_dir=tmp_path, lcm_url=lcm_bus)
    try:
        kept = [(int(r["round"]), r["agent"]) for r in csv_.DictReader((tmp_path / "rounds.csv").open())]
        assert agg.round == 3 and kept == [(1, "a0"), (1, "a1"), (2, "a0"), (2, "a1")]
    finally:
        agg.exchange.close()


def test_a_restarted_aggregator_refuses_other_settings_than_its_checkpoints(lcm_bus, tmp_path):
    from fgrl.federated.aggregator import Aggregator, ResumeRefused, strategy_settings

    saved = strategy_settings(FGRL(lam=0.5), ["a0", "a1"])
    torch.save({"settings": saved, "round": 2, "history": {}, "global_model": None}, tmp_path / "aggregator.pt")
    for strategy, roster, named in ((FGRL(), ["a0", "a1"], "lam 0.5 (given 0.9)"),
                                    (FGRL(lam=0.5), ["a0"], "agents ['a0', 'a1'] (given ['a0'])"),
                                    (FedAvg(lam=0.5), ["a0", "a1"], "name 'fgrl' (given 'fedavg')")):  # fmt: skip
        with pytest.raises(ResumeRefused, match=re.escape(named)):
            Aggregator(strategy, roster, rounds=4, round_timeout_s=1.0, run_dir=tmp_path, lcm_url=lcm_bus)
    agg = Aggregator(FGRL(lam=0.5), ["a1", "a0"], rounds=9, round_timeout_s=1.0, run_dir=tmp_path, lcm_url=lcm_bus)
    assert agg.round == 3  # the same aggregation, more rounds: it goes on
    agg.exchange.close()
