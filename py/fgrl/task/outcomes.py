"""How an episode can end, and the rates of many episodes: computed here and nowhere else.

An episode ends in "success", "collision" or "timeout" (fgrl.task.episode.judge), or is ABORTED.
"""

from __future__ import annotations

from collections.abc import Sequence

OUTCOMES = ("success", "collision", "timeout")

# An episode the simulator's death interrupted: logged, played again on the same layout,
# and counted nowhere (not in zeta, phi, curves or the episode count).
ABORTED = "aborted"


def success_rate(outcomes: Sequence[str]) -> float:
    """The share of episodes that reached their goal (the paper's zeta over a round's E).
    No episodes have no rate: ValueError, never 0 (a round or an evaluation of none is a bug)."""
    if not outcomes:
        raise ValueError("a success rate needs at least one episode")
    if ABORTED in outcomes:
        raise ValueError("an aborted episode counts nowhere: leave it out")
    return sum(o == "success" for o in outcomes) / len(outcomes)


def outcome_rates(outcomes: Sequence[str], steps: Sequence[int]) -> dict:
    """episodes, success, collision and timeout rates (paper section 4.1) and the mean steps of the
    successful episodes (None when none succeeded), of one set of episodes."""
    success = success_rate(outcomes)
    n = len(outcomes)
    won = [s for o, s in zip(outcomes, steps, strict=True) if o == "success"]
    return {
        "episodes": n,
        "success_rate": success,
        "collision_rate": sum(o == "collision" for o in outcomes) / n,
        "timeout_rate": sum(o == "timeout" for o in outcomes) / n,
        "avg_success_steps": sum(won) / len(won) if won else None,
    }
