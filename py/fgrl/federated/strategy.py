"""Aggregation strategies behind one small interface, in Flower's shape: aggregate_round takes a
round's results (parameters and metrics) and gives the global model and what each agent does with
it; configure_round gives the next round's instructions (fgrl.federated.records.RoundConfig). The
arithmetic is in arithmetic.py. (TD3 alone has no strategy: fgrl-launch --algo td3 starts no
aggregator.)

- FGRL: growth-weighted average of the agents that grew enough, soft-updated into each
  local model (paper 3.2);
- FedAvg: the plain average of all, replacing each local model (FL-TD3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from fgrl.federated import ROUND_TIMEOUT_S
from fgrl.federated import arithmetic as A
from fgrl.federated.records import RoundConfig, RoundMetrics


@dataclass(frozen=True)
class LocalResult:
    """What one agent reports after a round's E episodes: parameters, the two scalars the aggregation
    weighs, and what else it measured."""

    agent: str
    round: int
    zeta: float  # success rate of the round
    phi: float  # average steps of its successful episodes (the step limit if none)
    model: A.Model
    metrics: RoundMetrics | None = None  # None: an agent that sent none (it weighs nothing)


@dataclass(frozen=True)
class Verdict:
    """What the strategy made of one agent's result in one round."""

    agent: str
    g: float | None  # growth; None on the first round or after a complete degradation
    eta: float  # weight before the threshold
    kept: bool
    reason: str  # why it was left out, or ""


@dataclass(frozen=True)
class RoundOutcome:
    round: int
    global_model: dict | None  # None: no global model this round
    verdicts: tuple[Verdict, ...]
    apply: str  # "soft" (eq. 13), "replace" (FedAvg) or "keep" (local models stay)
    lam: float = 0.9


class Strategy(Protocol):
    name: str
    episodes: int

    def aggregate_round(self, round: int, results: list[LocalResult]) -> RoundOutcome:
        """The round's global model and what each agent does with it."""

    def configure_round(self, round: int, outcome: RoundOutcome, *, deadline_s: float) -> RoundConfig:
        """The instructions of `round`, sent with the global model of the round before (`outcome`)."""


def configure(strategy, round: int, outcome: RoundOutcome, *, deadline_s: float) -> RoundConfig:
    """Both strategies' configure_round: E episodes, the outcome's way of applying its model."""
    return RoundConfig(round=round, episodes=strategy.episodes, apply=outcome.apply, lam=outcome.lam,
                       deadline_s=deadline_s)  # fmt: skip


def options_problem(*, lam: float, psi: float, omega: float) -> str | None:
    """Why these eq. 10-13 options cannot be used, or None: each is a weight or a threshold in [0, 1]."""
    if not all(0.0 <= x <= 1.0 for x in (lam, psi, omega)):
        return "--lam, --psi and --omega must lie in [0, 1]"
    return None


@dataclass
class FGRL:
    """Federated growing aggregation, with the paper's Table 1 defaults."""

    psi: float = 0.5
    """Eq. 10's weight psi of the success rate's change (the steps' change weighs psi - 1: fewer is growth)."""
    omega: float = 0.1
    """Threshold Omega on eta: an agent whose weight is at or below it is left out of the round."""
    lam: float = 0.9
    """Eq. 13's soft-update weight lambda (the local model's share)."""
    robust: bool = False
    """Beyond the paper: norm clipping and a coordinate-wise trimmed mean inside eq. 12."""
    trim: int = 1
    """--robust: values dropped at each end per coordinate."""
    clip_factor: float = 3.0
    """--robust: norms clipped to this x the median."""
    episodes: int = 10
    """E: each agent's episodes per round, in every round's configuration."""
    name: str = "fgrl"
    history: dict[str, tuple[float, float]] = field(default_factory=dict)  # agent -> previous (zeta, phi)
    global_model: dict | None = None

    def configure_round(self, round: int, outcome: RoundOutcome, *, deadline_s: float = ROUND_TIMEOUT_S) -> RoundConfig:
        return configure(self, round, outcome, deadline_s=deadline_s)

    def aggregate_round(self, round: int, results: list[LocalResult]) -> RoundOutcome:
        verdicts, kept_models, kept_weights = [], [], []
        for r in sorted(results, key=lambda r: r.agent):
            previous = self.history.get(r.agent)
            if previous is None:  # first round (for this agent): eta_1 = 1, a plain average
                g, eta = None, 1.0
            else:
                g = A.growth(r.zeta, previous[0], r.phi, previous[1], psi=self.psi)
                eta = A.growth_weight(g)
            kept = eta > self.omega
            reason = (
                ""
                if kept
                else (
                    "degraded completely (success rate fell to 0)"
                    if g is None
                    else f"eta {eta:.3f} <= omega {self.omega}"
                )
            )
            verdicts.append(Verdict(r.agent, g, eta, kept, reason))
            if kept:
                kept_models.append(r.model)
                kept_weights.append(eta)
            self.history[r.agent] = (r.zeta, r.phi)
        if not kept_models:  # nobody grew: the global model stays, agents keep theirs
            return RoundOutcome(round, self.global_model, tuple(verdicts), "keep", self.lam)
        if self.robust:
            average = A.robust_weighted_average(kept_models, kept_weights, trim=self.trim, clip_factor=self.clip_factor)
        else:
            average = A.weighted_average(kept_models, kept_weights)
        self.global_model = average
        return RoundOutcome(round, self.global_model, tuple(verdicts), "soft", self.lam)


@dataclass
class FedAvg:
    """FL-TD3: the plain average of every model; it replaces each local model (or soft-updates)."""

    replace: bool = True
    lam: float = 0.9
    episodes: int = 10
    """E: each agent's episodes per round, in every round's configuration."""
    name: str = "fedavg"
    global_model: dict | None = None

    def configure_round(self, round: int, outcome: RoundOutcome, *, deadline_s: float = ROUND_TIMEOUT_S) -> RoundConfig:
        return configure(self, round, outcome, deadline_s=deadline_s)

    def aggregate_round(self, round: int, results: list[LocalResult]) -> RoundOutcome:
        results = sorted(results, key=lambda r: r.agent)
        model = A.weighted_average([r.model for r in results], [1.0] * len(results))
        self.global_model = model
        verdicts = tuple(Verdict(r.agent, None, 1.0, True, "") for r in results)
        return RoundOutcome(round, model, verdicts, "replace" if self.replace else "soft", self.lam)


def strategy_of_run(record: dict) -> Strategy:
    """The aggregation strategy of the run a record describes (fgrl.runconfig), its options from the
    record (a record from before an option was recorded ran with the paper's default)."""
    episodes = int(record["episodes_per_round"])
    if record["algo"] == "fgrl":
        return FGRL(lam=float(record.get("lam", FGRL.lam)), psi=float(record.get("psi", FGRL.psi)),
                    omega=float(record.get("omega", FGRL.omega)), episodes=episodes)  # fmt: skip
    if record["algo"] == "fedavg":
        return FedAvg(episodes=episodes)
    raise ValueError(f"--algo {record['algo']} has no aggregator")


def make_strategy(name: str, **options) -> Strategy:
    table = {"fgrl": FGRL, "fedavg": FedAvg}
    if name not in table:
        raise ValueError(f"unknown strategy {name!r} (fgrl, fedavg)")
    return table[name](**options)
