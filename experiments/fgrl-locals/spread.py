"""How far apart a seed's agents' final models lie: python spread.py experiments/paper-convex/seed-0
(reads each run's agent checkpoint.pt, which the record keeps only on the machine that trained it)."""

import itertools
import os
import sys

import torch

root = sys.argv[1]


def actor(path):
    d = torch.load(path, weights_only=False, map_location="cpu")
    sd = d["td3"]["actor"]
    return torch.cat([v.flatten() for v in sd.values()])


def critic(path):
    d = torch.load(path, weights_only=False, map_location="cpu")
    sd = d["td3"]["critic"]
    return torch.cat([v.flatten() for v in sd.values()])


groups = {
    "FGRL agents": [f"{root}/fgrl/agent{k}/checkpoint.pt" for k in range(4)],
    "FL-TD3 agents": [f"{root}/fedavg/agent{k}/checkpoint.pt" for k in range(4)],
    "TD3-env1..4 (independent)": [f"{root}/td3-env{k}/agent0/checkpoint.pt" for k in range(1, 5)],
}
for name, paths in groups.items():
    if not all(os.path.isfile(p) for p in paths):  # a group taken from another record has no checkpoints here
        print(f"{name:28s} (checkpoints not on this machine)")
        continue
    for part, f in (("actor", actor), ("critic", critic)):
        ws = [f(p) for p in paths]
        rel = [float((a - b).norm() / ((a.norm() + b.norm()) / 2)) for a, b in itertools.combinations(ws, 2)]
        mean = torch.stack(ws).mean(0)
        shrink = float(mean.norm() / torch.stack([w.norm() for w in ws]).mean())
        print(
            f"{name:28s} {part:6s} pairwise relative distance {sum(rel) / len(rel):.3f} "
            f"(range {min(rel):.3f}-{max(rel):.3f}); |mean| / mean |w| = {shrink:.3f}"
        )
