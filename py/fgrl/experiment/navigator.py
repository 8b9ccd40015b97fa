"""fgrl-experiment navigator: the paper's federated models alone and sent along the navigator's way
(fgrl.navigator), on the convex and the concave sets, on the same episodes, as one resumable command.

The models are those of a paper experiment's record (--models-from, default experiments/paper-convex:
FGRL and FL-TD3 of each of its seeds, trained as the paper trains them); navigator:X is that seed's
model with the planner, no training added. Per seed S, one fgrl-eval of X and navigator:X for both
models in all nine scenarios, on the layouts of seed EVAL_LAYOUT_SEED + S (the paper experiment's own
evaluation episodes, which no training and no tuning of the planner drew from); for each seed that
the record of --trained-from has finished (`fgrl-experiment paper --waypoints --federated-only`: FGRL
and FL-TD3 trained federated along the navigator's way), its two models as X-waypoints on the same
episodes, and their learned policies alone (alone:X-waypoints, the planner left out), joined into the
seed's eval.json; at seed 0 also:
  - the turn and the brake alone (the navigator without its way: PlannerConfig.planning off), to
    tell what the way does from what they do;
  - X and navigator:X on a simulated TurtleBot3 (--realism lds01);
  - the two-robot field trial of navigator:FGRL in the simulator, ideal and lds01;
  - pictures of failed navigator episodes (fgrl-eval --render).
Each step writes its own file and is skipped when that file is there; report.md is written from
what is there, and provenance.json keeps each step's command, code and date. A second process on the
same record takes the steps the first has not claimed (two cores: run it twice).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

from fgrl.experiment.comparisons import detour_lines, paired_lines, seed_detours
from fgrl.experiment.figures import bars
from fgrl.experiment.record import evaluated_model
from fgrl.experiment.results import failures_table, load_evaluations, mean_success, table
from fgrl.experiment.steps import Steps
from fgrl.files import atomic_write_text
from fgrl.navigator import ALONE, PREFIX
from fgrl.navigator.config import PlannerConfig
from fgrl.paths import in_repository
from fgrl.rl.torch_policy import load_torch_policy, save_navigator
from fgrl.scenarios import scenario_sets
from fgrl.scenarios.detour import DETOUR_BINS, detour_bin, success_by_class
from fgrl.task.config import EVAL_LAYOUT_SEED

MODELS = ("FGRL", "FL-TD3")
CONVEX = tuple(scenario_sets()["convex"].scenarios)
CONCAVE = tuple(s for s in scenario_sets()["concave"].scenarios if s not in CONVEX)
ENVS = CONVEX + CONCAVE
TURN_ONLY = "+turn"
"""The suffix of the turn-alone variant's label."""
ALONG_WAY = "-waypoints"
"""The suffix of the label of a model trained along the navigator's way (TaskConfig.waypoints), which
drives as the navigator."""
GOALS = {"concave": 95, "detour-1.5": 80, "detour-1.2": 90, "convex": 95, "env6": 90}
"""The issue's goals [% success]: each concave scenario; the concave layouts with a detour of 1.5 or
more, and of 1.2-1.5; each of env1-env5; env6."""
GOAL_SEEDS = 3
"""The goals hold on three training seeds."""
RENDERED = 2
"""Failed episodes pictured per concave scenario and navigator."""


def _eval_argv(models: list[str], seed: int, episodes: int, target: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "fgrl.evaluation.cli", *models, "--envs", ",".join(ENVS), "--episodes",
            str(episodes), "--seed", str(EVAL_LAYOUT_SEED + seed), "--stream", "train", "--json", str(target),
            "--quiet", *extra]  # fmt: skip


def model_paths(source: Path, seed: int) -> list[str]:
    return [str(source / f"seed-{seed}" / "models" / f"{m}.pt") for m in MODELS]


def alone_and_navigated(paths: list[str]) -> list[str]:
    """The models, then each as navigator:MODEL."""
    return [*paths, *(PREFIX + p for p in paths)]


def turn_only_models(out: Path, source: Path) -> list[str]:
    """Seed 0's models with the navigator's turn and brake and without its way, as policy files whose metadata
    holds those settings (fgrl-eval names them FGRL+turn, FL-TD3+turn)."""
    paths = []
    for m, path in zip(MODELS, model_paths(source, 0), strict=True):
        target = out / "seed-0" / "turn-only" / f"{m}{TURN_ONLY}.pt"
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            save_navigator(target, load_torch_policy(Path(path)), PlannerConfig(planning=False))
        paths.append(str(target))
    return paths


def trained_models(out: Path, trained: Path, seed: int) -> list[str]:
    """The seed's FGRL and FL-TD3 trained along the navigator's way (the paper experiment in `trained`,
    --waypoints), copied to their labels (MODEL + ALONG_WAY: fgrl-eval names a model after its file)."""
    paths = []
    for m, path in zip(MODELS, model_paths(trained, seed), strict=True):
        target = evaluated_model(out, seed, m + ALONG_WAY)
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, target)
        paths.append(str(target))
    return paths


def merge_into_eval(out: Path, seed: int, path: Path) -> None:
    """A later evaluation of a seed's episodes (more models, the same layouts) into its eval.json, where the
    tables, the paired tests and the detour classes read every model; the models already there stay."""
    target = out / f"seed-{seed}" / "eval.json"
    if not (path.is_file() and target.is_file()):
        return
    done, later = json.loads(target.read_text()), json.loads(path.read_text())
    if not set(later) <= set(done):
        atomic_write_text(target, json.dumps(done | later, indent=2) + "\n")


def evaluate(out: Path, source: Path, trained: Path, seeds: list[int], episodes: int, trials: int,
             steps: Steps) -> list[str]:  # fmt: skip
    failed = []
    for seed in seeds:
        target = out / f"seed-{seed}" / "eval.json"
        if not target.is_file():
            argv = _eval_argv(alone_and_navigated(model_paths(source, seed)), seed, episodes, target)
            failed += steps.run(argv, target.with_suffix(".txt"), f"seed-{seed}/eval", f"seed {seed}: the models "
                                "alone and with the navigator", result=target)  # fmt: skip
    along_the_way = (("eval-waypoints", "", "the models trained along the navigator's way"),
                     ("eval-waypoints-alone", ALONE, "the policies trained along the way, alone"))  # fmt: skip
    for step, prefix, what in along_the_way:  # the second: what they do without the planner
        for seed in seeds:
            later = out / f"seed-{seed}" / f"{step}.json"
            if not later.is_file() and all(Path(p).is_file() for p in model_paths(trained, seed)):
                argv = _eval_argv([prefix + p for p in trained_models(out, trained, seed)], seed, episodes, later)
                failed += steps.run(argv, later.with_suffix(".txt"), f"seed-{seed}/{step}", f"seed {seed}: {what}",
                                    result=later)  # fmt: skip
            merge_into_eval(out, seed, later)
    first = out / "seed-0"
    if 0 not in seeds:
        return failed
    seed_0_only = [
        ("eval-turn-only.json", lambda: turn_only_models(out, source), (), "seed 0: the turn and the brake alone"),
        ("eval-lds01.json", lambda: alone_and_navigated(model_paths(source, 0)), ("--realism", "lds01"),
         "seed 0: on a simulated TurtleBot3 (lds01)"),
    ]  # fmt: skip
    for name, models, extra, what in seed_0_only:
        target = first / name
        if not target.is_file():
            argv = _eval_argv(models(), 0, episodes, target, *extra)
            failed += steps.run(argv, target.with_suffix(".txt"), f"seed-0/{target.stem}", what, result=target)
    for realism in ("ideal", "lds01"):
        target = out / f"trial-navigator-FGRL-{realism}"
        if not (target / "summary.json").is_file():
            argv = [sys.executable, "-m", "fgrl_deploy.field_trial", "--sim", "--realism", realism, "--trials",
                    str(trials), "--policy", PREFIX + model_paths(source, 0)[0], "--out", str(target)]  # fmt: skip
            failed += steps.run(argv, out / f"{target.name}.txt", target.name, f"the field trial, {realism}",
                                result=target / "summary.json")  # fmt: skip
    return failed + render_failures(out, source, steps)


def render_failures(out: Path, source: Path, steps: Steps) -> list[str]:
    """PNGs of the first RENDERED failed episodes of each navigator (navigator:X, and X-waypoints where
    seed 0 has it) in each concave scenario, seed 0."""
    path = out / "seed-0" / "eval.json"
    if not path.is_file():
        return []
    evaluation = json.loads(path.read_text())
    navigators = [(PREFIX + m, m, PREFIX + inner) for m, inner in zip(MODELS, model_paths(source, 0), strict=True)]
    navigators += [(m + ALONG_WAY, m + ALONG_WAY, str(evaluated_model(out, 0, m + ALONG_WAY)))
                   for m in MODELS if m + ALONG_WAY in evaluation]  # fmt: skip
    failed = []
    for label, name, model in navigators:
        for env in CONCAVE:
            outcomes = evaluation.get(label, {}).get(env, {}).get("outcomes", "")
            chosen = [i for i, o in enumerate(outcomes) if o != "s"][:RENDERED]
            done = out / "failures" / f"{name}-{env}.done"
            if not chosen or done.is_file():
                continue
            argv = [sys.executable, "-m", "fgrl.evaluation.cli", model, "--envs", env, "--episodes",
                    str(max(chosen) + 1), "--seed", str(EVAL_LAYOUT_SEED), "--stream", "train", "--render",
                    str(out / "failures"), "--render-episodes", ",".join(map(str, chosen)), "--quiet"]  # fmt: skip
            what = f"pictures of {label}'s failures in {env}"
            failed += steps.run(argv, done.with_suffix(".txt"), f"failures/{name}-{env}", what, result=done, mark=True)
    return failed


def detour_success(out: Path, model: str) -> dict[int, tuple[int, int]]:
    """(successes, episodes) of `model` in each detour class over the concave scenarios and seeds."""
    counts: dict[int, list[int]] = {}
    for path in sorted(out.glob("seed-*/eval.json")):
        evaluation = json.loads(path.read_text())
        if model not in evaluation:
            continue
        n = len(next(iter(evaluation[model].values()))["outcomes"])
        ratios = seed_detours(path.parent, CONCAVE, n)
        for env in CONCAVE:
            bins = [detour_bin(r) for r in ratios[env]]
            for k, (won, episodes) in enumerate(success_by_class(bins, evaluation[model][env]["outcomes"])):
                c = counts.setdefault(k, [0, 0])
                c[0] += won
                c[1] += episodes
    return {k: (c[0], c[1]) for k, c in counts.items()}


def goal_lines(out: Path, evals: dict) -> list[str]:
    """Each model's standing against the issue's goals (means over the seeds; detours pooled). The goals
    are for three seeds: a model evaluated on fewer meets them only on those, which its row says."""
    lines = ["| model | seeds | " + " | ".join(CONCAVE) + " | detour 1.2-1.5 | detour >= 1.5 | "
             + " | ".join(CONVEX) + " | every goal |", "|---" * (len(ENVS) + 5) + "|"]  # fmt: skip
    for model in evals:
        seeds = len(next(iter(evals[model].values())))
        ok, cells = True, [str(seeds)]
        for env in CONCAVE:
            m = mean_success(evals, model, env)
            ok &= m >= GOALS["concave"]
            cells.append(f"{m:.0f}%")
        by_class = detour_success(out, model)
        for lo, goal in ((DETOUR_BINS.index(1.2), GOALS["detour-1.2"]), (DETOUR_BINS.index(1.5), None)):
            classes = [lo] if goal is not None else list(range(lo, len(DETOUR_BINS)))
            won = sum(by_class.get(k, (0, 0))[0] for k in classes)
            n = sum(by_class.get(k, (0, 0))[1] for k in classes)
            share = 100 * won / n if n else float("nan")
            ok &= share >= (goal if goal is not None else GOALS["detour-1.5"])
            cells.append(f"{share:.0f}% of {n}")
        for env in CONVEX:
            m = mean_success(evals, model, env)
            ok &= m >= (GOALS["env6"] if env == "env6" else GOALS["convex"])
            cells.append(f"{m:.0f}%")
        met = "no" if not ok else ("yes" if seeds >= GOAL_SEEDS else f"on {seeds} of {GOAL_SEEDS} seeds so far")
        lines.append(f"| {model} | " + " | ".join(cells) + f" | {met} |")
    return lines


def _table_of(path: Path) -> list[str]:
    """A seed-0 side evaluation as a table: success % (collision %) per model and scenario."""
    if not path.is_file():
        return []
    result = json.loads(path.read_text())
    lines = ["| model | " + " | ".join(ENVS) + " |", "|---" * (len(ENVS) + 1) + "|"]
    for model, per_env in result.items():
        cells = [f"{per_env[e]['success_rate'] * 100:.0f}% ({per_env[e]['collision_rate'] * 100:.0f}% c)"
                 if e in per_env else "-" for e in ENVS]  # fmt: skip
        lines.append(f"| {model} | " + " | ".join(cells) + " |")
    return lines + [""]


def write_report(out: Path, source: Path, trained: Path, episodes: int, trials: int) -> None:
    evals = load_evaluations(out)
    seeds = len(list(out.glob("seed-*/eval.json")))
    lines = ["# The navigator: the paper's federated models sent along a planner's way", "",
             "Written by `fgrl-experiment navigator` (fgrl/experiment/navigator.py says what it runs; each step's "
             f"command, code and date are in provenance.json). Models: FGRL and FL-TD3 of {in_repository(source)}, "
             f"seeds "
             f"0-{seeds - 1}, alone and as `navigator:MODEL` (fgrl.navigator: a hand-designed planner over the "
             "LiDAR returns seen so far, no learning; the learned policy drives towards its waypoint). Greedy "
             f"episodes, {episodes} per model, scenario and seed, seed S on the layouts of seed {EVAL_LAYOUT_SEED} "
             "+ S (the paper experiment's evaluation episodes; the planner's settings were chosen on other "
             "layouts, docs/navigator.md). Means ± std over the seeds.", ""]  # fmt: skip
    along = [m for m in evals if m.endswith(ALONG_WAY) and not m.startswith(ALONE)]
    if along:
        lines += [f"{' and '.join(along)}: FGRL and FL-TD3 trained federated along the navigator's way "
                  f"({in_repository(trained)}: `fgrl-experiment paper --waypoints --federated-only`; the goal the "
                  "policy sees is the waypoint, its progress is rewarded towards it, TaskConfig.waypoints), which "
                  "drive as the navigator; on the seeds whose trainings have finished. `alone:` before one is its "
                  "learned policy without the planner, sent straight at the goal.", ""]  # fmt: skip
    if not evals:
        atomic_write_text(out / "report.md", "\n".join(lines))
        return
    lines += ["## Against the issue's goals", "",
              f"Each concave scenario >= {GOALS['concave']}%; the concave layouts with detour 1.2-1.5 >= "
              f"{GOALS['detour-1.2']}% and >= 1.5 >= {GOALS['detour-1.5']}% (pooled over the seeds); env1-env5 >= "
              f"{GOALS['convex']}%, env6 >= {GOALS['env6']}%.", "", *goal_lines(out, evals), ""]  # fmt: skip
    for name, envs in (("concave", CONCAVE), ("convex", CONVEX)):
        bars(evals, envs, out / f"figure-{name}.png", f"{name}: success and steps, mean ± std over {seeds} seeds")
        lines += [f"## The {name} set", "", table(evals, envs, None), "", f"![{name}](figure-{name}.png)", "",
                  "Collision % / timeout %:", "", failures_table(evals, envs), ""]  # fmt: skip
    pairs = [(PREFIX + m, m) for m in MODELS] + [(PREFIX + MODELS[0], PREFIX + MODELS[1])]
    pairs += [(m + ALONG_WAY, PREFIX + m) for m in MODELS]
    pairs += [pair for m in MODELS for pair in ((m + ALONG_WAY, ALONE + m + ALONG_WAY), (ALONE + m + ALONG_WAY, m))]
    lines += paired_lines(out, ENVS, pairs)
    lines += detour_lines(out, CONCAVE)
    lines += ["## What the turn and the brake do alone (seed 0)", "",
              "The navigator's turn on the spot and its brake without its way (`PlannerConfig(planning=False)`: the "
              "waypoint is the goal itself), beside the models alone and with the whole navigator, same episodes:", "",
              *_table_of(out / "seed-0" / "eval-turn-only.json")]  # fmt: skip
    lines += ["## On a simulated TurtleBot3 (seed 0, --realism lds01)", "",
              "The LDS-01's turning scan and range error, the bridge's delay and the wheels' limits "
              "(docs/simulator.md): the navigator's grid is built from that noisy, turning scan.", "",
              *_table_of(out / "seed-0" / "eval-lds01.json")]  # fmt: skip
    trial_rows = []
    for realism in ("ideal", "lds01"):
        path = out / f"trial-navigator-FGRL-{realism}" / "summary.json"
        if path.is_file():
            s = json.loads(path.read_text())
            robot = s["mean_time_to_goal_robot_s"]
            robot = "-" if robot is None else f"{robot} s"
            trial_rows.append(f"| {realism} | {s['robot_runs']} | {s['success_rate'] * 100:.0f}% | "
                              f"{s['collision_rate'] * 100:.0f}% | {robot} |")  # fmt: skip
    if trial_rows:
        lines += ["## The two-robot field trial in the simulator (navigator:FGRL, seed 0)", "",
                  f"`fgrl-field-trial --sim --trials {trials} --policy navigator:...`: two fgrl-drive processes, "
                  "each with its own navigator.", "", "| realism | robot runs | success | collision | time to goal |",
                  "|---|---|---|---|---|", *trial_rows, ""]  # fmt: skip
    pictures = sorted((out / "failures").glob("*.png"))
    if pictures:
        lines += ["## Failed navigator episodes (seed 0)", "",
                  *(f"![{p.stem}](failures/{p.name})" for p in pictures), ""]  # fmt: skip
    atomic_write_text(out / "report.md", "\n".join(lines))


def run(out: Path, *, source: Path, trained: Path, seeds: int, episodes: int, trials: int, report_only: bool,
        stamp) -> int:  # fmt: skip
    ready = [s for s in range(seeds) if all(Path(p).is_file() for p in model_paths(source, s))]
    for s in sorted(set(range(seeds)) - set(ready)):
        print(f"fgrl-experiment navigator: seed {s}: no models at {source / f'seed-{s}' / 'models'} (FGRL.pt, "
              "FL-TD3.pt); left out, run again once they are there", file=sys.stderr)  # fmt: skip
    steps = Steps("navigator", out, stamp)
    failed = []
    if not report_only:
        failed = evaluate(out, source, trained, ready, episodes, trials, steps)
    write_report(out, source, trained, episodes, trials)
    print(f"fgrl-experiment navigator: {out / 'report.md'}")
    for f in failed:
        print(f"fgrl-experiment navigator: failed: {f}", file=sys.stderr)
    return 1 if failed or len(ready) < seeds else 0
