"""Federated growing aggregation (paper section 3.2): strategies and their arithmetic."""

# The aggregator's latest global payload (as sent) in its run directory: an agent that
# missed it over LCM, or restarted, catches up from this file.
GLOBAL_FILE = "global.safetensors"

ROUND_TIMEOUT_S = 600.0
"""The round's deadline by default: seconds the aggregator waits for a round's local models."""


def confirmation_wait_s(round_timeout_s: float) -> float:
    """How long the aggregator waits for the agents to confirm a round's global model."""
    return max(5.0, round_timeout_s / 4)


def global_model_wait_s(round_timeout_s: float) -> float:
    """How long an agent waits for a round's global model: longer than the aggregator's round
    deadline (an agent that sent its model at the round's start would otherwise give up just as
    the deadline's global model leaves), plus the aggregator's wait for the transfer to be
    confirmed, plus a margin for a loaded machine."""
    return round_timeout_s + confirmation_wait_s(round_timeout_s) + 10.0
