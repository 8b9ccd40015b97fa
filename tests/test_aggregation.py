"""Every equation of the growth-weighted aggregation against numbers worked out by hand,
and every edge case of shared/reference/fgrl-spec.md."""

from __future__ import annotations

import pytest
import torch
from fgrl.federated import arithmetic as A
from fgrl.federated.strategy import FGRL, FedAvg, LocalResult, NoAggregation, make_strategy


def model(value: float) -> dict:
    return {"actor.w": torch.full((2, 2), value), "critic.b": torch.tensor([value, -value])}


def result(agent, round, zeta, phi, value):
    return LocalResult(agent, round, zeta, phi, model(value))


def test_success_rate_and_average_steps():
    outcomes = ["success", "collision", "success", "timeout"]
    assert A.success_rate(outcomes) == 0.5
    assert A.average_success_steps(outcomes, [400, 100, 500, 1000], step_limit=1000) == 450.0
    # no successful episode: phi is the step limit, the worst case
    assert A.average_success_steps(["collision", "timeout"], [10, 1000], step_limit=1000) == 1000.0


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
    out = s.aggregate(1, [result("a", 1, 0.1, 900, 0.0), result("b", 1, 0.9, 400, 4.0)])
    assert [d.eta for d in out.decisions] == [1.0, 1.0] and out.apply == "soft" and out.lam == 0.9
    assert torch.allclose(out.global_model["actor.w"], torch.full((2, 2), 2.0))


def test_fgrl_weights_by_growth_and_leaves_out_the_degraded():
    s = FGRL()
    s.aggregate(1, [result("a", 1, 0.4, 500, 0.0), result("b", 1, 0.5, 450, 0.0), result("c", 1, 0.3, 480, 0.0)])
    out = s.aggregate(
        2, [result("a", 2, 0.6, 450, 1.0), result("b", 2, 0.3, 600, 5.0), result("c", 2, 0.0, 1000, 100.0)]
    )
    d = {x.agent: x for x in out.decisions}
    assert d["a"].eta == pytest.approx(0.553956, abs=1e-6) and d["a"].kept
    assert d["b"].eta == pytest.approx(0.377541, abs=1e-6) and d["b"].kept
    assert d["c"].eta == 0.0 and not d["c"].kept and "degraded" in d["c"].reason
    expected = (0.553956 * 1.0 + 0.377541 * 5.0) / (0.553956 + 0.377541)  # eq. 12: c is not mixed in
    assert out.global_model["actor.w"][0, 0].item() == pytest.approx(expected, abs=1e-5)


def test_fgrl_no_agent_above_the_threshold_keeps_everything():
    s = FGRL()
    first = s.aggregate(1, [result("a", 1, 1.0, 400, 1.0), result("b", 1, 1.0, 400, 3.0)])
    # zeta 1.0 -> 0.1: g = 0.5 (-0.9 / 0.1) = -4.5 (phi unchanged), eta = 0.010987 <= 0.1
    out = s.aggregate(2, [result("a", 2, 0.1, 400, 50.0), result("b", 2, 0.1, 400, 70.0)])
    assert all(not x.kept and x.eta == pytest.approx(0.010987, abs=1e-6) for x in out.decisions)
    assert out.apply == "keep"
    assert out.global_model is first.global_model  # the global model stays as it was


def test_fgrl_an_agent_missing_a_round_keeps_its_history():
    s = FGRL()
    s.aggregate(1, [result("a", 1, 0.4, 500, 0.0), result("b", 1, 0.5, 450, 0.0)])
    s.aggregate(2, [result("a", 2, 0.5, 450, 0.0)])  # b missed round 2
    out = s.aggregate(3, [result("b", 3, 0.3, 600, 1.0)])  # compared with its round 1
    assert out.decisions[0].eta == pytest.approx(0.377541, abs=1e-6)


def test_fedavg_replaces_and_td3_keeps():
    out = FedAvg().aggregate(4, [result("a", 4, 0.0, 1000, 1.0), result("b", 4, 1.0, 300, 3.0)])
    assert out.apply == "replace" and torch.allclose(out.global_model["actor.w"], torch.full((2, 2), 2.0))
    assert FedAvg(replace=False).aggregate(1, [result("a", 1, 0.5, 400, 1.0)]).apply == "soft"
    none = NoAggregation().aggregate(1, [result("a", 1, 0.5, 400, 1.0)])
    assert none.apply == "keep" and none.global_model is None
    assert make_strategy("fgrl", psi=0.3).psi == 0.3
    with pytest.raises(ValueError, match="unknown strategy"):
        make_strategy("median")


def test_defaults_are_table_1():
    s = FGRL()
    assert (s.psi, s.omega, s.lam, s.episodes_per_round) == (0.5, 0.1, 0.9, 10)
