#!/usr/bin/env python3
"""Learning curves of several single-agent runs on one figure: success rate and mean
return per 10 episodes. Usage: td3-curves.py OUT.png LABEL=RUN_DIR [LABEL=RUN_DIR ...]"""

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

out, runs = sys.argv[1], [a.split("=", 1) for a in sys.argv[2:]]
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.8), dpi=110)
for label, run in runs:
    rows = list(csv.DictReader((Path(run) / "episodes.csv").open()))
    n = len(rows) // 10
    ok = np.array([r["outcome"] == "success" for r in rows[: n * 10]], float).reshape(n, 10).mean(1)
    ret = np.array([float(r["return"]) for r in rows[: n * 10]]).reshape(n, 10).mean(1)
    x = np.arange(1, n + 1) * 10
    ax1.plot(x, ok, label=label)
    ax2.plot(x, ret, label=label)
ax1.set(xlabel="episode", ylabel="success rate (per 10 episodes)", ylim=(0, 1.05))
ax2.set(xlabel="episode", ylabel="mean return (per 10 episodes)")
ax1.legend(fontsize=8)
fig.tight_layout()
fig.savefig(out, bbox_inches="tight")
print(out)
