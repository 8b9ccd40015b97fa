"""A relay from a multi-port LCM bus (mpudpm) to a single-port one (udpm), for LCM's Java tools.

LCM's Java library, and so lcm-spy, speaks udpm but not mpudpm, the provider the project's bus
uses to keep each client's packets flat in the fleet size (docs/benchmarks.md). fgrl-spy on an
mpudpm bus starts this relay: every message of the source bus is published unchanged on the
target, where lcm-spy listens. The target is another group and a port below the source's range,
so the relay's copies never meet the source's sockets.

    python -m fgrl.logs.relay SOURCE_URL TARGET_URL
"""

from __future__ import annotations

import select
import signal
import sys

import lcm

from fgrl.logs.cli import QUEUE_CAPACITY, listening_url

SPY_URL = "udpm://239.255.76.68:7666?ttl=0"
"""Where fgrl-spy's lcm-spy listens to a relayed mpudpm bus (on this host only)."""


def is_multi_port(url: str | None) -> bool:
    return bool(url) and url.startswith("mpudpm://")


def relay(source: str, target: str) -> None:
    """Republishes every message of source on target until SIGTERM or SIGINT."""
    inbound, outbound = lcm.LCM(listening_url(source)), lcm.LCM(target)
    sub = inbound.subscribe(".*", lambda channel, data: outbound.publish(channel, data))
    sub.set_queue_capacity(QUEUE_CAPACITY)
    stopping = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stopping.append(True))
    fd = inbound.fileno()
    while not stopping:
        try:
            ready, _, _ = select.select([fd], [], [], 0.2)
        except InterruptedError:
            continue
        if ready:
            inbound.handle()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        return 0 if argv[:1] in (["-h"], ["--help"]) else 2
    relay(*argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
