"""fgrl-bench: the project's benchmarks. `fgrl-bench NAME --json` prints one
JSON object on one line, as its last line."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from fgrl.bench import Unavailable, bridge, exchange, mcap, navigator, peer, policy, scale, scenarios, sim, train
from fgrl.bench import eval as eval_bench

BENCHMARKS = {
    "sim": sim,
    "scenarios": scenarios,
    "train": train,
    "exchange": exchange,
    "mcap": mcap,
    "eval": eval_bench,
    "bridge": bridge,
    "policy": policy,
    "navigator": navigator,
    "peer": peer,
    "scale": scale,
}


def machine() -> dict:

    return {
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fgrl-bench", description=__doc__)
    sub = parser.add_subparsers(dest="name", required=True, metavar="NAME")
    for name, module in BENCHMARKS.items():
        p = sub.add_parser(
            name,
            help=(module.__doc__ or "").strip().splitlines()[0],
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.add_argument("--json", action="store_true", help="end with one JSON object on one line")
        module.add_arguments(p)
    args = parser.parse_args(argv)
    module = BENCHMARKS[args.name]
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    try:
        results = module.run(args)
    except Unavailable as exc:
        print(f"fgrl-bench {args.name}: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a benchmark that fails says so, and exits non-zero
        print(f"fgrl-bench {args.name}: error: {exc}", file=sys.stderr)
        return 1
    results = {"benchmark": args.name, "date": started, **machine(), **results}
    for line in module.report(results):
        print(line)
    if args.json:
        print(json.dumps(results, separators=(",", ":")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
