"""Reading an experiment's evaluations and the tables of the report (the paper's Tables 2-4)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fgrl.scenarios import DEFAULT_SET, ScenarioSet, scenario_sets

# The paper's figures (docs/contract.md): success [%] and average successful steps, in its own
# (convex) setting; another set's tables have no paper column.
PAPER = {
    "TD3": {"familiar": "94-96% / 444-482", "env5": "0-92% / 505-523", "env6": "0-14%"},
    "FL-TD3": {"familiar": "99-100% / 439-447", "env5": "96% / 404", "env6": "31%"},
    "FGRL": {"familiar": "100% / 430-440", "env5": "100% / 349", "env6": "79%"},
}


PAPER_SET = "convex"


def family(label: str) -> str:
    return "TD3" if label.startswith("TD3") else label


def ordered(labels) -> list[str]:
    """The models as the tables list them: the TD3 ones in the order given (the set's), then
    FL-TD3, then FGRL, then the classical baselines (and anything else)."""
    rank = {"TD3": 0, "FL-TD3": 1, "FGRL": 2}
    return sorted(dict.fromkeys(labels), key=lambda m: rank.get(family(m), 3))


def experiment_set(out: Path) -> ScenarioSet:
    """The scenario set the experiment in `out` trains and evaluates on (experiment.json's
    scenarios; a record from before sets ran on the convex names)."""
    try:
        name = json.loads((out / "experiment.json").read_text()).get("scenarios", DEFAULT_SET)
    except (OSError, ValueError):
        name = DEFAULT_SET
    return scenario_sets()[name]


def load_evaluations(out: Path) -> dict[str, dict[str, list[dict]]]:
    """label -> env -> one result per seed."""
    acc: dict[str, dict[str, list[dict]]] = {}
    for path in sorted(out.glob("seed-*/eval.json")):
        for label, per_env in json.loads(path.read_text()).items():
            for env, r in per_env.items():
                acc.setdefault(label, {}).setdefault(env, []).append(r)
    return acc


def mean_sd(results: list[dict], key: str, scale: float = 1.0) -> tuple[float, float] | None:
    xs = [r[key] * scale for r in results if r.get(key) is not None]
    if not xs:
        return None
    return float(np.mean(xs)), float(np.std(xs))


def _fmt(stat, pct: bool) -> str:
    if stat is None:
        return "-"
    m, s = stat
    return f"{m:.0f} ± {s:.0f}%" if pct else f"{m:.0f} ± {s:.0f}"


def table(evals, envs: tuple[str, ...], paper_key: str | None) -> str:
    """Success and steps per model; with the paper's figure for its key (None: no paper column)."""
    paper = " paper (success / steps) |" if paper_key else ""
    head = "| model | " + " | ".join(f"{e} success | {e} steps" for e in envs) + " |" + paper
    lines = [head, "|" + "---|" * (2 * len(envs) + 1 + bool(paper_key))]
    for label in ordered(evals):
        cells = []
        for e in envs:
            rs = evals[label].get(e, [])
            cells += [_fmt(mean_sd(rs, "success_rate", 100), True), _fmt(mean_sd(rs, "avg_success_steps"), False)]
        figure = f" {PAPER.get(family(label), {}).get(paper_key, '-')} |" if paper_key else ""
        lines.append(f"| {label} | " + " | ".join(cells) + " |" + figure)
    return "\n".join(lines)


def failures_table(evals, envs: tuple[str, ...]) -> str:
    """How the episodes that did not succeed ended: collision % / timeout %, means over seeds."""
    lines = ["| model | " + " | ".join(envs) + " |", "|" + "---|" * (len(envs) + 1)]
    for label in ordered(evals):
        cells = []
        for e in envs:
            rs = evals[label].get(e, [])
            c, t = mean_sd(rs, "collision_rate", 100), mean_sd(rs, "timeout_rate", 100)
            cells.append("-" if c is None or t is None else f"{c[0]:.0f} / {t[0]:.0f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def mean_success(evals, model: str, env: str) -> float:
    """A model's success % in env on the mean over the seeds (nan where it was not evaluated)."""
    return (mean_sd(evals[model].get(env, []), "success_rate", 100) or (float("nan"), 0))[0]


def ordering(evals, envs: tuple[str, ...]) -> list[str]:
    """Whether the paper's ordering (FGRL > FL-TD3 > every TD3 model) holds in each of envs (the
    unfamiliar scenarios)."""
    lines = []
    for env in envs:
        mean = {m: mean_success(evals, m, env) for m in evals}
        td3 = [v for m, v in mean.items() if m.startswith("TD3")]
        fgrl, fl = mean.get("FGRL", float("nan")), mean.get("FL-TD3", float("nan"))
        if td3:
            holds, best = fgrl > fl > max(td3), f", best TD3 {max(td3):.0f}%"
        else:  # a record of the federated trainings alone (--federated-only)
            holds, best = fgrl > fl, " (no TD3 alone in this record: FGRL above FL-TD3)"
        lines.append(f"- {env}: FGRL {fgrl:.0f}%, FL-TD3 {fl:.0f}%{best}: the paper's ordering "
                     f"{'holds' if holds else 'does NOT hold'}.")  # fmt: skip
    return lines


PAPER_BAR = 95  # % greedy success the federated models must reach in each familiar scenario (the paper: 99-100)


def bar_lines(evals, envs: tuple[str, ...]) -> list[str]:
    """Whether FL-TD3's and FGRL's global models reach PAPER_BAR in each of envs (the familiar
    scenarios) on the mean over the evaluated seeds."""
    lines = []
    for model in ("FL-TD3", "FGRL"):
        if model not in evals:
            continue
        means = {env: mean_success(evals, model, env) for env in envs}
        short = [env for env, m in means.items() if not m >= PAPER_BAR]
        cells = ", ".join(f"{env} {m:.0f}%" for env, m in means.items())
        verdict = "reached in every one" if not short else f"NOT reached in {', '.join(short)}"
        lines.append(f"- {model}: {cells}: the bar of {PAPER_BAR}% is {verdict}.")
    return lines
