"""The report's figures (the paper's Figures 6-9): training curves, success bars, detours."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fgrl.experiment.results import mean_sd, ordered
from fgrl.run.plots import read_episodes
from fgrl.scenarios.detour import DETOUR_BINS, bin_label


def training_figure(out: Path, trainings, path: Path) -> None:
    """Figure 6: success rate per round, mean and standard deviation over seeds, per training."""
    by_name: dict[str, list[np.ndarray]] = {}
    for t in trainings:
        d = t.run_dir(out)
        curves = []
        for k in range(t.agents):
            csv_path = d / f"agent{k}" / "episodes.csv"
            if csv_path.exists():
                ok = np.array([r["outcome"] == "success" for r in read_episodes(csv_path)], dtype=float)
                n = len(ok) // 10
                if n:
                    curves.append(ok[: n * 10].reshape(n, 10).mean(axis=1))
        if curves:
            n = min(len(c) for c in curves)
            by_name.setdefault(t.label, []).append(np.mean([c[:n] for c in curves], axis=0))
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for label in ordered(by_name):
        runs = by_name[label]
        n = min(len(r) for r in runs)
        a = np.array([r[:n] for r in runs])
        x = np.arange(1, n + 1)
        ax.plot(x, a.mean(axis=0), label=f"{label} ({len(runs)} seeds)")
        ax.fill_between(x, a.mean(axis=0) - a.std(axis=0), a.mean(axis=0) + a.std(axis=0), alpha=0.15)
    ax.set_xlabel("round (10 episodes; federated: mean over the four agents)")
    ax.set_ylabel("training success rate")
    ax.set_ylim(0, 1.05)
    if by_name:
        ax.legend(fontsize=7)
    else:
        ax.set_title("no training has ten episodes yet")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def bars(evals, envs: tuple[str, ...], path: Path, title: str) -> None:
    """Figures 7-9: success rate and average successful steps per model, mean over seeds with std."""
    labels = ordered(evals)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=110)
    width = 0.8 / max(len(envs), 1)
    for j, (key, scale, name) in enumerate((("success_rate", 100, "success rate [%]"),
                                            ("avg_success_steps", 1, "average successful steps"))):  # fmt: skip
        ax = axes[j]
        for i, e in enumerate(envs):
            stats = [mean_sd(evals[m].get(e, []), key, scale) or (0.0, 0.0) for m in labels]
            ax.bar(np.arange(len(labels)) + i * width, [s[0] for s in stats], width, yerr=[s[1] for s in stats],
                   label=e, capsize=2)  # fmt: skip
        ax.set_xticks(np.arange(len(labels)) + width * (len(envs) - 1) / 2, labels, rotation=30, fontsize=8)
        ax.set_ylabel(name)
        if len(envs) > 1:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def detour_figure(won: dict, layouts: dict, models: list[str], envs: tuple[str, ...], path: Path) -> None:
    """Success % against the detour class, a line per model, a panel per scenario."""

    cols = min(len(envs), 3)
    rows = -(-len(envs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.9 * rows), dpi=110, sharey=True, squeeze=False)
    for ax in axes.flat[len(envs) :]:
        ax.set_visible(False)
    for ax, env in zip(axes.flat, envs, strict=False):
        shown = [k for k in range(len(DETOUR_BINS)) if layouts.get((env, k))]
        for m in models:
            ax.plot(range(len(shown)), [100 * won.get((m, env, k), 0) / layouts[env, k] for k in shown], marker="o",
                    lw=2 if not m.startswith("TD3") else 1, label=m)  # fmt: skip
        ax.set_xticks(range(len(shown)), [f"{bin_label(k)}\n({layouts[env, k]})" for k in shown], fontsize=6)
        ax.set_title(env, fontsize=9)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    for row in axes:
        row[0].set_ylabel("success [%]")
    axes.flat[0].legend(fontsize=6, loc="lower left")
    fig.suptitle("Success by detour: shortest way to the goal / straight distance (episodes)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
