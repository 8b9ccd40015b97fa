"""The report of fgrl-experiment paper: the paper's Tables 2-4 and Figures 6-9 from what ran."""

from __future__ import annotations

import json
from pathlib import Path

from fgrl.experiment.comparisons import detour_lines, growth_lines, paired_lines
from fgrl.experiment.figures import bars, training_figure
from fgrl.experiment.results import (
    PAPER_BAR,
    PAPER_SET,
    bar_lines,
    experiment_set,
    failures_table,
    load_evaluations,
    ordering,
    table,
)
from fgrl.federated.strategy import FGRL
from fgrl.files import atomic_write_text
from fgrl.paths import in_repository
from fgrl.scenarios import ScenarioSet


def _lidar_models(out: Path) -> list[int]:
    """The rays per beam the experiment's trainings ran with (each run's config.json; runs
    from before the option had 1; docs/simulator.md)."""
    found = set()
    for path in sorted(out.glob("seed-*/*/config.json")):
        try:
            found.add(int(json.loads(path.read_text()).get("rays_per_beam", 1)))
        except (OSError, ValueError, TypeError, AttributeError):
            continue
    return sorted(found)


def result_lines(out: Path, evals, group: ScenarioSet) -> list[str]:
    """Tables 2-4 and Figures 7-9 as the paper has them, for a set's familiar scenarios and each
    of its unfamiliar ones; the paper's column only in the paper's own set."""
    paper = group.name == PAPER_SET
    parts = [
        f"Scenario set: {group.name} ({', '.join(group.scenarios)}): {group.description}",
        "",
        "## Table 2: familiar environments",
        "",
        table(evals, group.familiar, "familiar" if paper else None),
        "",
    ]
    for k, env in enumerate(group.unfamiliar):
        parts += [f"## Table {3 + k}: {env} (unfamiliar)", "", table(evals, (env,), env if paper else None), ""]
    parts += ["## The paper's bar", "",
              f"The federated global models at {PAPER_BAR}% or more in each familiar scenario, on the mean over the "
              "evaluated seeds (the paper has 99-100%).", "", *bar_lines(evals, group.familiar), "",
              "## The paper's ordering", "", *ordering(evals, group.unfamiliar), "",
              "## How the other episodes ended", "",
              "Collision % / timeout % (means over seeds; success is the rest).", "",
              failures_table(evals, group.scenarios), "", *paired_lines(out, group.unfamiliar),
              *detour_lines(out, group.scenarios), *growth_lines(out)]  # fmt: skip
    bars(evals, group.familiar, out / "figure7.png", "Figure 7: familiar environments")
    figures = ["![Figure 7](figure7.png)"]
    for k, env in enumerate(group.unfamiliar):
        bars(evals, (env,), out / f"figure{8 + k}.png", f"Figure {8 + k}: {env}")
        figures.append(f"![Figure {8 + k}](figure{8 + k}.png)")
    return parts + figures + [""]


def write_report(out: Path, trainings) -> None:
    evals = load_evaluations(out)
    seeds = sorted({t.seed for t in trainings})
    config = json.loads((out / "experiment.json").read_text()) if (out / "experiment.json").exists() else {}
    parts = [f"# fgrl-experiment paper: {in_repository(out)}", "",
             f"Configuration: {json.dumps(config)}.", "",
             f"Seeds planned: {len(seeds)}; evaluated: {len(list(out.glob('seed-*/eval.json')))}. "
             "Every cell is the mean "
             f"± standard deviation over the evaluated seeds of {config.get('eval_episodes', '?')} greedy episodes per "
             "model and environment (the same episodes for every model of a seed). The paper's column is its own "
             "figure.", ""]  # fmt: skip
    for path in sorted(out.glob("seed-*/provenance.json")):
        try:
            p = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        dirty = " (with uncommitted changes)" if p.get("uncommitted_changes") else ""
        parts.append(f"- {path.parent.name}: evaluated {p.get('date')} on {p.get('host')} ({p.get('cpus')} CPUs), "
                     f"code {str(p.get('commit'))[:12]}{dirty}")  # fmt: skip
        for later in p.get("later", []):
            dirty = " (with uncommitted changes)" if later.get("uncommitted_changes") else ""
            parts.append(f"  - {', '.join(later.get('models', []))} added {later.get('date')} on {later.get('host')} "
                         f"({later.get('cpus')} CPUs), code {str(later.get('commit'))[:12]}{dirty}")  # fmt: skip
    rays = _lidar_models(out)
    if rays:
        parts.append(f"- LiDAR: {' and '.join(map(str, rays))} ray(s) per beam (`fgrl-sim --rays-per-beam`, "
                     "as each run's config.json records it)")  # fmt: skip
    lam = config.get("lam", FGRL.lam)  # a record from before --lam ran with the paper's value
    parts.append(f"- FGRL's soft-update weight lambda (eq. 13): {lam}" + (" (the paper's)" if lam == FGRL.lam else ""))
    if config.get("learning", {}).get("waypoints"):
        parts.append("- Trained along the navigator's way (`--waypoints`, docs/navigator.md): each model drives as "
                     "the navigator, its planner sending it along a way over what the robot has seen")  # fmt: skip
    if config.get("federated_only"):
        parts.append("- The federated trainings alone (`--federated-only`): no TD3 alone, no classical baseline")
    if config.get("reuse_from"):
        parts.append(f"- TD3 alone and FL-TD3 (which do not depend on lambda): the trainings and evaluations of "
                     f"{config['reuse_from']}, taken with --reuse-from; FGRL trained here")  # fmt: skip
    parts.append("")
    if not evals:
        parts.append("No evaluation yet.")
    else:
        parts += result_lines(out, evals, experiment_set(out))
    training_figure(out, trainings, out / "figure6.png")
    parts += ["## Figure 6: training", "", "![Figure 6](figure6.png)", ""]
    atomic_write_text(out / "report.md", "\n".join(parts))
