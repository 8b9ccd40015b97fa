"""Channel names of a run; the C++ side is cpp/sim/channels.hpp.

Every channel starts with the run prefix (default "fgrl"), so that runs on one
LCM bus do not mix. Per robot: <prefix>/<robot>/SCAN, ODOM and CMD; for the
simulator: <prefix>/SIM/RESET and <prefix>/SIM/STATUS. "SIM" is not a robot name.
"""

from __future__ import annotations

DEFAULT_PREFIX = "fgrl"
RESERVED_ROBOT_NAMES = frozenset({"SIM", "FL"})


def scan(prefix: str, robot: str) -> str:
    return f"{prefix}/{robot}/SCAN"


def odometry(prefix: str, robot: str) -> str:
    return f"{prefix}/{robot}/ODOM"


def command(prefix: str, robot: str) -> str:
    return f"{prefix}/{robot}/CMD"


def reset(prefix: str) -> str:
    return f"{prefix}/SIM/RESET"


def status(prefix: str) -> str:
    return f"{prefix}/SIM/STATUS"


def local_models(prefix: str) -> str:
    """Agents' local models, in chunks, to the aggregator."""
    return f"{prefix}/FL/LOCAL"


def global_model(prefix: str) -> str:
    """The aggregator's global model, in chunks, to the agents."""
    return f"{prefix}/FL/GLOBAL"


def transfer_requests(prefix: str) -> str:
    """Receivers' answers to transfers: missing chunks, complete, rejected."""
    return f"{prefix}/FL/REQUEST"


_REGEX_SPECIAL = frozenset("\\^$.|?*+()[]{}")


def exact(channel: str) -> str:
    """The LCM subscription pattern that matches `channel` alone. LCM takes a regular
    expression; the characters that mean something there are escaped, and nothing else, so
    that a plain name stays plain: LCM's multi-port provider binds a plain name's port at once
    and learns a pattern's ports only from announcements (missing what came before)."""
    return "".join("\\" + c if c in _REGEX_SPECIAL else c for c in channel)
