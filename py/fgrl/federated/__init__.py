"""Federated growing aggregation (paper section 3.2): strategies and their arithmetic."""

# The aggregator's latest global payload (as sent) in its run directory: an agent that
# missed it over LCM, or restarted, catches up from this file.
GLOBAL_FILE = "global.safetensors"
