"""Aggregation strategies behind one small interface, in the spirit of Flower's Strategy: a
round's results in, the global model and what each agent does with it out. The arithmetic is
in arithmetic.py. (TD3 alone has no strategy: fgrl-launch --algo td3 starts no aggregator.)

- FGRL: growth-weighted average of the agents that grew enough, soft-updated into each
  local model (paper 3.2);
- FedAvg: the plain average of all, replacing each local model (FL-TD3).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from fgrl.federated import arithmetic as A


@dataclass(frozen=True)
class LocalResult:
    """What one agent reports after a round's E episodes: parameters and two scalars only."""

    agent: str
    round: int
    zeta: float  # success rate of the round
    phi: float  # average steps of its successful episodes (the step limit if none)
    model: A.Model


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

    def aggregate(self, round: int, results: list[LocalResult]) -> RoundOutcome:
        """The round's global model and what each agent does with it."""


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
    name: str = "fgrl"
    history: dict[str, tuple[float, float]] = field(default_factory=dict)  # agent -> previous (zeta, phi)
    global_model: dict | None = None

    def aggregate(self, round: int, results: list[LocalResult]) -> RoundOutcome:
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
    name: str = "fedavg"
    global_model: dict | None = None

    def aggregate(self, round: int, results: list[LocalResult]) -> RoundOutcome:
        results = sorted(results, key=lambda r: r.agent)
        model = A.weighted_average([r.model for r in results], [1.0] * len(results))
        self.global_model = model
        verdicts = tuple(Verdict(r.agent, None, 1.0, True, "") for r in results)
        return RoundOutcome(round, model, verdicts, "replace" if self.replace else "soft", self.lam)


def strategy_of_run(record: dict) -> Strategy:
    """The aggregation strategy of the run a record describes (fgrl.runconfig), its options from the
    record (a record from before an option was recorded ran with the paper's default)."""
    if record["algo"] == "fgrl":
        return FGRL(lam=float(record.get("lam", FGRL.lam)), psi=float(record.get("psi", FGRL.psi)),
                    omega=float(record.get("omega", FGRL.omega)))  # fmt: skip
    if record["algo"] == "fedavg":
        return FedAvg()
    raise ValueError(f"--algo {record['algo']} has no aggregator")


def make_strategy(name: str, **options) -> Strategy:
    table = {"fgrl": FGRL, "fedavg": FedAvg}
    if name not in table:
        raise ValueError(f"unknown strategy {name!r} (fgrl, fedavg)")
    return table[name](**options)
