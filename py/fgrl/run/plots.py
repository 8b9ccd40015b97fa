"""Training curves like the paper's figure 6: average reward per round of E episodes."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fgrl.task.outcomes import ABORTED  # noqa: E402


def read_episodes(path: Path) -> list[dict]:
    """An agent's episodes.csv without the episodes a simulator's death aborted (they were played again)."""
    with Path(path).open() as f:
        return [r for r in csv.DictReader(f) if r["outcome"] != ABORTED]


def training_curves(runs: dict[str, Path], out: Path, *, round_size: int = 10, title: str = "") -> None:
    """One panel per agent: mean return per round (line) and success rate per round (bars)."""
    names = list(runs)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), dpi=110, squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        rows = read_episodes(runs[name])
        n = len(rows) // round_size
        if n == 0:  # said in words, not an empty frame
            ax.set_axis_off()
            ax.set_title(name, fontsize=10)
            text = "no episodes yet" if not rows else f"{len(rows)} episode(s): less than one round"
            ax.text(0.5, 0.5, f"{text}\n(a curve needs rounds of {round_size})", ha="center", va="center",
                    transform=ax.transAxes, fontsize=10)  # fmt: skip
            continue
        ret = np.array([float(r["return"]) for r in rows])
        ok = np.array([r["outcome"] == "success" for r in rows], dtype=float)
        rounds = np.arange(1, n + 1)
        ax.plot(rounds, ret[: n * round_size].reshape(n, round_size).mean(axis=1), color="#2f6fdf")
        ax.set_xlabel(f"round ({round_size} episodes)")
        ax.set_ylabel("average reward", color="#2f6fdf")
        twin = ax.twinx()
        twin.bar(rounds, ok[: n * round_size].reshape(n, round_size).mean(axis=1), color="#3a9d3a", alpha=0.25)
        twin.set_ylim(0, 1.05)
        twin.set_ylabel("success rate", color="#3a9d3a")
        ax.set_title(name, fontsize=10)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
