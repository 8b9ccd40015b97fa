#!/usr/bin/env python3
"""The fingerprint of a finished run directory: what a change to the code must not change.

Hashes the behaviour columns of each agent's episodes.csv and the aggregator's rounds.csv (not
their wall-clock ones, nor columns added since: a new metric is not a change of behaviour), and
each final policy's actor weights (the tensors' bytes, in name order). Two runs
of the same command and seeds on the same code print the same lines; a refactoring that keeps
the behaviour prints them too. Used before and after a redesign:

    fgrl-launch --run-dir /tmp/a --algo fgrl --agents 2 --rounds 3 --episodes-per-round 2 --max-steps 80 --seed 0
    scripts/run-fingerprint.py /tmp/a
"""

from __future__ import annotations

import csv
import hashlib
import sys
from pathlib import Path

import torch

from fgrl.rl.policy import load_policy

BEHAVIOUR = {
    "episodes.csv": ("episode", "layout", "outcome", "steps", "return", "total_steps", "updates"),
    "rounds.csv": ("round", "agent", "arrived", "zeta", "phi", "g", "eta", "kept", "reason"),
}


def table_hash(path: Path) -> str:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    h = hashlib.sha256()
    for row in rows:
        h.update(repr([(k, row[k]) for k in BEHAVIOUR[path.name]]).encode())
    return f"{len(rows)} rows {h.hexdigest()[:16]}"


def actor_hash(path: Path) -> str:
    actor = load_policy(path).actor.state_dict()
    h = hashlib.sha256()
    for name in sorted(actor):
        h.update(name.encode())
        h.update(actor[name].detach().to(torch.float32).contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_dir():
        print("usage: run-fingerprint.py RUN_DIR", file=sys.stderr)
        return 2
    run = Path(argv[0])
    for agent in sorted(p for p in run.iterdir() if (p / "episodes.csv").is_file()):
        print(f"{agent.name}/episodes.csv {table_hash(agent / 'episodes.csv')}")
        if (agent / "policy.pt").is_file():
            print(f"{agent.name}/policy.pt actor {actor_hash(agent / 'policy.pt')}")
    rounds = run / "aggregator" / "rounds.csv"
    if rounds.is_file():
        print(f"aggregator/rounds.csv {table_hash(rounds)}")
    if (run / "aggregator" / "global-policy.pt").is_file():
        print(f"aggregator/global-policy.pt actor {actor_hash(run / 'aggregator' / 'global-policy.pt')}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
