"""Channel names of a run; the C++ side is cpp/sim/channels.hpp.

Every channel starts with the run prefix (default "fgrl"), so that runs on one
LCM bus do not mix. Per robot: <prefix>/<robot>/SCAN, ODOM and CMD; for the
simulator: <prefix>/SIM/RESET and <prefix>/SIM/STATUS. "SIM" is not a robot name.
"""

from __future__ import annotations

DEFAULT_PREFIX = "fgrl"
RESERVED_ROBOT_NAMES = frozenset({"SIM"})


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
