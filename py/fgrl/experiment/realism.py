"""fgrl-experiment realism: the shipped models on a simulated TurtleBot3 (fgrl-sim --realism lds01)
beside the simulator they trained in, on the same episodes, as one resumable command.

Every model of models/ is evaluated in the set's scenarios (fgrl-eval, --episodes per scenario,
layout seed 0 of the eval stream) with --realism ideal, with lds01, and with lds01 less each of its
parts in turn (--realism-without PART: what that part costs); the two-robot field trial
(fgrl-field-trial --sim, --trials) runs FGRL and FL-TD3 under ideal and lds01. Each step writes its
own file (eval-NAME.json, trial-MODEL-NAME/summary.json) and is skipped when that file is there;
DIR/report.md pairs every model's episodes under each realism with its ideal ones (a sign test on
the episodes one of them succeeded in and the other did not), and provenance.json keeps each
step's command, code and date. A model that loses more than LOSS_POINTS points in a scenario is
evaluated there again on CHECK_SEEDS' layouts (both realisms), so that the report can tell a loss
from the chance of 100 episodes: it gives both the first figure and the pooled one.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from fgrl.experiment.comparisons import paired_counts, sign_test_p
from fgrl.experiment.steps import Steps
from fgrl.files import atomic_write_text
from fgrl.paths import SHIPPED_MODELS
from fgrl.sim.process import REALISM_PARTS, realism_name

MODELS = ("fgrl", "fl-td3", "td3-env1", "td3-env2", "td3-env3", "td3-env4")
"""The shipped models (models/card.json), by their file's stem as fgrl-eval names them."""
TRIAL_MODELS = ("fgrl", "fl-td3")
CHECK_SEEDS = (1, 2)
"""The layout seeds of the eval stream a loss over LOSS_POINTS at seed 0 is checked on."""
LOSS_POINTS = 5
"""A model that loses more than this many points of success in a scenario with realism on fails the
check: it would have to be trained with realism on (the issue that asked for this record)."""


def variants() -> list[tuple[str, tuple[str, ...]]]:
    """(realism, parts left out) of every evaluation: ideal, lds01, lds01 less each part."""
    return [("ideal", ()), ("lds01", ()), *(("lds01", (part,)) for part in REALISM_PARTS)]


def _eval_argv(models: list[str], envs: str, episodes: int, seed: int, realism: str, without: tuple[str, ...],
               target: Path) -> list[str]:  # fmt: skip
    argv = [sys.executable, "-m", "fgrl.evaluation.cli", *(str(SHIPPED_MODELS / f"{m}.pt") for m in models),
            "--envs", envs, "--episodes", str(episodes), "--seed", str(seed), "--realism", realism,
            "--json", str(target), "--quiet"]  # fmt: skip
    return argv + (["--realism-without", ",".join(without)] if without else [])


def evaluate(out: Path, episodes: int, envs: str, steps: Steps) -> list[str]:
    """The evaluations not yet in `out`; returns what failed."""
    failed = []
    for realism, without in variants():
        name = realism_name(realism, without)
        target = out / f"eval-{name}.json"
        if not target.is_file():
            argv = _eval_argv(list(MODELS), envs, episodes, 0, realism, without, target)
            failed += steps.run(argv, out / f"eval-{name}.txt", f"eval-{name}", f"evaluating with {name}",
                                result=target)  # fmt: skip
    return failed


def points(before: float, after: float) -> float:
    """The change of a success rate in points (rounded off float noise: 95% - 100% is -5, not less)."""
    return round((after - before) * 100, 6)


def first_losses(out: Path) -> list[tuple[str, str]]:
    """(model, scenario) where lds01 at seed 0 loses more than LOSS_POINTS points of success."""
    try:
        ideal, real = (json.loads((out / f"eval-{n}.json").read_text()) for n in ("ideal", "lds01"))
    except OSError:
        return []
    return [(m, env) for m in ideal for env, r in ideal[m].items()
            if points(r["success_rate"], real[m][env]["success_rate"]) < -LOSS_POINTS]  # fmt: skip


def check_path(out: Path, model: str, env: str, realism: str, seed: int) -> Path:
    return out / f"check-{model}-{env}-{realism}-seed{seed}.json"


def check_losses(out: Path, episodes: int, steps: Steps) -> list[str]:
    """Each first loss evaluated again on CHECK_SEEDS' layouts, ideal and lds01."""
    failed = []
    for model, env in first_losses(out):
        for seed in CHECK_SEEDS:
            for realism in ("ideal", "lds01"):
                target = check_path(out, model, env, realism, seed)
                if not target.is_file():
                    argv = _eval_argv([model], env, episodes, seed, realism, (), target)
                    what = f"checking {model} in {env}, seed {seed}, {realism}"
                    failed += steps.run(argv, target.with_suffix(".txt"), target.stem, what, result=target)
    return failed


def check_lines(out: Path) -> list[str]:
    """The first losses, pooled with their checks."""
    lines = []
    for model, env in first_losses(out):
        outcomes = {"ideal": "", "lds01": ""}
        for realism in outcomes:
            outcomes[realism] = json.loads((out / f"eval-{realism}.json").read_text())[model][env]["outcomes"]
            for seed in CHECK_SEEDS:
                path = check_path(out, model, env, realism, seed)
                if path.is_file():
                    outcomes[realism] += json.loads(path.read_text())[model][env]["outcomes"]
        n = min(len(o) for o in outcomes.values())
        a, b = (outcomes[r][:n] for r in ("ideal", "lds01"))
        a_only, b_only = paired_counts(a, b)
        delta = (b.count("s") - a.count("s")) / n * 100
        lines.append(f"| {model} | {env} | {n} | {_pct(a.count('s') / n)} | {_pct(b.count('s') / n)} | "
                     f"{delta:+.1f} | {sign_test_p(a_only, b_only):.2f} |")  # fmt: skip
    if not lines:
        return []
    return ["## The losses over 5 points, on more episodes", "",
            f"Each loss over {LOSS_POINTS} points above, evaluated again on the layouts of seeds "
            f"{', '.join(map(str, CHECK_SEEDS))} (the same number of episodes each), pooled with seed 0's:", "",
            "| model | scenario | episodes | ideal | lds01 | points | p |", "|---|---|---|---|---|---|---|",
            *lines, ""]  # fmt: skip


def trials(out: Path, count: int, steps: Steps) -> list[str]:
    failed = []
    for model in TRIAL_MODELS:
        for realism in ("ideal", "lds01"):
            target = out / f"trial-{model}-{realism}"
            if not (target / "summary.json").is_file():
                argv = [sys.executable, "-m", "fgrl_deploy.field_trial", "--sim", "--realism", realism, "--trials",
                        str(count), "--policy", str(SHIPPED_MODELS / f"{model}.pt"), "--out", str(target)]  # fmt: skip
                what = f"the field trial of {model} with {realism}"
                failed += steps.run(argv, out / f"{target.name}.txt", target.name, what, result=target / "summary.json")
    return failed


def _pct(x: float) -> str:
    return f"{x * 100:.0f}%"


def comparison_rows(ideal: dict, other: dict) -> tuple[list[str], list[str]]:
    """(table rows: model, then per scenario 'ideal -> other (delta, p)'; the cells losing more than
    LOSS_POINTS points)."""
    rows, losses = [], []
    for model in ideal:
        cells = []
        for env, base in ideal[model].items():
            then = other[model][env]
            a_only, b_only = paired_counts(base["outcomes"], then["outcomes"])
            delta = points(base["success_rate"], then["success_rate"])
            cells.append(f"{_pct(base['success_rate'])} -> {_pct(then['success_rate'])} ({delta:+.0f}, "
                         f"p {sign_test_p(a_only, b_only):.2f})")  # fmt: skip
            if delta < -LOSS_POINTS:
                losses.append(f"{model} in {env}: {delta:+.0f} points (p {sign_test_p(a_only, b_only):.2f})")
        rows.append(f"| {model} | " + " | ".join(cells) + " |")
    return rows, losses


def cost_rows(evals: dict[str, dict]) -> list[str]:
    """Per part: the mean success over models and scenarios with lds01 less that part, minus lds01's
    (positive: the part costs that much)."""

    def mean(result: dict) -> float:
        values = [r["success_rate"] for per_env in result.values() for r in per_env.values()]
        return sum(values) / len(values)

    full = mean(evals["lds01"])
    rows = [f"| none (ideal) | {(mean(evals['ideal']) - full) * 100:+.1f} |"]
    for part in REALISM_PARTS:
        name = realism_name("lds01", (part,))
        if name in evals:
            rows.append(f"| {part} | {(mean(evals[name]) - full) * 100:+.1f} |")
    return rows


def write_report(out: Path, episodes: int, trial_count: int) -> None:
    evals = {}
    for realism, without in variants():
        name = realism_name(realism, without)
        path = out / f"eval-{name}.json"
        if path.is_file():
            evals[name] = json.loads(path.read_text())
    lines = ["# The shipped models on a simulated TurtleBot3 Burger (fgrl-sim --realism lds01)", "",
             "Written by `fgrl-experiment realism` (fgrl/experiment/realism.py says what it runs); each step's "
             "command, code and date are in provenance.json. Greedy episodes of the eval stream, layout seed 0, "
             f"{episodes} per model and scenario, the same layouts under every realism; docs/simulator.md says "
             "what lds01 imitates and where each number comes from.", ""]  # fmt: skip
    if "ideal" in evals and "lds01" in evals:
        envs = list(next(iter(evals["ideal"].values())))
        rows, losses = comparison_rows(evals["ideal"], evals["lds01"])
        lines += ["## Success, ideal -> lds01 (points, sign test p)", "",
                  "| model | " + " | ".join(envs) + " |", "|---|" + "---|" * len(envs), *rows, ""]  # fmt: skip
        verdict = (f"Every model loses at most {LOSS_POINTS} points in every scenario." if not losses else
                   f"Losing more than {LOSS_POINTS} points: " + "; ".join(losses) + ".")  # fmt: skip
        lines += [verdict, ""]
        lines += check_lines(out)
        lines += ["## What each part costs", "",
                  "Mean success over the models and scenarios with lds01 less one part, minus lds01's own "
                  "(points; positive: the part costs that much; the first row is all of them).", "",
                  "| left out | points |", "|---|---|", *cost_rows(evals), ""]  # fmt: skip
    trial_rows = []
    for model in TRIAL_MODELS:
        for realism in ("ideal", "lds01"):
            path = out / f"trial-{model}-{realism}" / "summary.json"
            if not path.is_file():
                continue
            s = json.loads(path.read_text())
            robot = s["mean_time_to_goal_robot_s"]
            trial_rows.append(f"| {model} | {realism} | {s['robot_runs']} | {_pct(s['success_rate'])} | "
                              f"{_pct(s['collision_rate'])} | {robot if robot is not None else '-'} s |")  # fmt: skip
    if trial_rows:
        lines += ["## The two-robot field trial in the simulator", "",
                  f"`fgrl-field-trial --sim --trials {trial_count}` on the paper's layout; with lds01 each trial "
                  "draws its own robots (LiDAR rate and phase, range bias, wheel speeds, each command's delay). "
                  "Time to goal on the robot's clock (a Burger's, k = 0.22).", "",
                  "| model | realism | robot runs | success | collision | time to goal |", "|---|---|---|---|---|---|",
                  *trial_rows, ""]  # fmt: skip
    atomic_write_text(out / "report.md", "\n".join(lines))


def run(out: Path, *, episodes: int, envs: str, trial_count: int, report_only: bool, stamp) -> int:
    steps = Steps("realism", out, stamp)
    failed = []
    if not report_only:
        failed += evaluate(out, episodes, envs, steps)
        failed += check_losses(out, episodes, steps)
        failed += trials(out, trial_count, steps)
    write_report(out, episodes, trial_count)
    print(f"fgrl-experiment realism: {out / 'report.md'}")
    for f in failed:
        print(f"fgrl-experiment realism: failed: {f}", file=sys.stderr)
    return 1 if failed else 0
