"""fgrl-experiment ship: an experiment's trained models, chosen and carded, into models/.

For each model of the record (TD3-env1..TD3-envN, FL-TD3, FGRL) the seed whose evaluation is
closest to the mean over the record's seeds (success rates in every scenario, Euclidean) is the
one shipped: a typical model, not the luckiest. Its policy file is copied into --to (models/)
as fgrl.pt, fl-td3.pt, td3-env1.pt, ..., each with its ONNX export beside it (fgrl.onnx, ...: what a
robot without torch runs), and card.json and README.md there say what each is: the
command that trained it, the code's commit, the seed, its evaluation, the LiDAR model, the
decision period, and the check CI runs on it (tests/test_models.py).

The check is a short greedy evaluation that is deterministic: the first CHECK_EPISODES episodes
of the record's own evaluation in CHECK_ENV (the same layouts), whose outcomes the record holds.
The floor lies CHECK_SLACK points under the record's figure on those episodes, one episode of
twenty: room for a processor whose floating point rounds differently, none for a model that no
longer drives.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

from fgrl.classical import is_classical
from fgrl.experiment.record import evaluated_model, experiment_settings, launch_argv, plan
from fgrl.experiment.results import experiment_set, ordered
from fgrl.files import atomic_write_text
from fgrl.rl.policy import load_policy
from fgrl.rl.torch_policy import export_onnx
from fgrl.task.config import EVAL_LAYOUT_SEED

CHECK_ENV = "env1"
CHECK_EPISODES = 20
CHECK_SLACK = 0.05


class ShipError(Exception):
    """The record cannot give shipped models (no evaluated seed, a model file missing)."""


def file_name(label: str) -> str:
    """TD3-env1 -> td3-env1.pt, FL-TD3 -> fl-td3.pt, FGRL -> fgrl.pt."""
    return f"{label.lower()}.pt"


def closest_seed(per_seed: dict[int, dict[str, float]], among: set[int] | None = None) -> tuple[int, float]:
    """The seed of `among` (default: all) whose success rates (scenario -> rate) lie nearest the
    mean over all seeds, and its distance; ties go to the lowest seed."""
    envs = sorted(set.intersection(*(set(r) for r in per_seed.values())))
    mean = {e: sum(r[e] for r in per_seed.values()) / len(per_seed) for e in envs}
    dist = {s: math.sqrt(sum((r[e] - mean[e]) ** 2 for e in envs)) for s, r in per_seed.items()}
    best = min(among if among is not None else dist, key=lambda s: (dist[s], s))
    return best, dist[best]


def seed_evaluations(record: Path) -> dict[int, dict]:
    """seed -> that seed's eval.json, for every evaluated seed."""
    out = {}
    for path in sorted(record.glob("seed-*/eval.json")):
        out[int(path.parent.name.removeprefix("seed-"))] = json.loads(path.read_text())
    return out


def training_command(record: Path, label: str, seed: int, relative_record: str) -> str:
    """The fgrl-launch command the experiment ran for this model (without --resume)."""
    args = experiment_settings(record)
    training = next(t for t in plan(seed + 1, args.scenarios) if t.seed == seed and t.label == label)
    argv = [a for a in launch_argv(training, record, args)[3:] if a != "--resume"]
    run_dir = argv.index("--run-dir") + 1
    argv[run_dir] = f"{relative_record}/seed-{seed}/{training.name}"
    return "fgrl-launch " + " ".join(argv)


def card_entry(record: Path, label: str, evals: dict[int, dict], relative_record: str) -> dict:
    success = {s: {e: r["success_rate"] for e, r in ev[label].items()} for s, ev in evals.items() if label in ev}
    kept = {s for s in success if evaluated_model(record, s, label).is_file()}
    if not kept:
        raise ShipError(f"{record}: no seed's {label} model file is here ({evaluated_model(record, '*', label)})")
    seed, distance = closest_seed(success, among=kept)
    chosen = evals[seed][label]
    task = load_policy(evaluated_model(record, seed, label)).task
    provenance = json.loads((record / f"seed-{seed}" / "provenance.json").read_text())
    outcomes = chosen[CHECK_ENV]["outcomes"][:CHECK_EPISODES]
    figure = outcomes.count("s") / len(outcomes)
    return {
        "file": file_name(label),
        "onnx_file": str(Path(file_name(label)).with_suffix(".onnx")),
        "model": label,
        "seed": seed,
        "seeds_in_record": sorted(success),
        "seeds_without_model": sorted(set(success) - kept),
        "distance_to_mean": round(distance, 4),
        "record": relative_record,
        "command": training_command(record, label, seed, relative_record),
        "commit": provenance.get("commit"),
        "evaluation": {
            e: {k: r[k] for k in ("success_rate", "collision_rate", "timeout_rate", "avg_success_steps", "episodes")}
            for e, r in chosen.items()
        },
        "mean_success_over_seeds": {e: round(sum(r[e] for r in success.values()) / len(success), 4) for e in chosen},
        "layout_seed": chosen[CHECK_ENV].get("layout_seed", EVAL_LAYOUT_SEED + seed),
        "lidar": {"beams": task.beams, "rays_per_beam": task.rays_per_beam, "range_max_m": task.range_max},
        "decision_period_s": round(task.decision_steps * task.step_s, 6),
        "check": {
            "env": CHECK_ENV,
            "episodes": len(outcomes),
            "layout_seed": chosen[CHECK_ENV].get("layout_seed", EVAL_LAYOUT_SEED + seed),
            "layout_stream": chosen[CHECK_ENV].get("layout_stream", "train"),  # before streams: train
            "record_success_rate": figure,
            "floor": round(figure - CHECK_SLACK, 4),
        },
    }


def ship(record: Path, to: Path, relative_record: str | None = None) -> dict:
    """Chooses, copies and cards the record's models into `to`; returns the card."""
    evals = seed_evaluations(record)
    if not evals:
        raise ShipError(f"{record}: no evaluated seed (seed-*/eval.json)")
    # The trained models; the classical baselines beside them in the record have no file to ship.
    labels = ordered(label for ev in evals.values() for label in ev if not is_classical(label))
    relative_record = relative_record or str(record)
    entries = [card_entry(record, label, evals, relative_record) for label in labels]
    to.mkdir(parents=True, exist_ok=True)
    for entry in entries:
        shutil.copyfile(evaluated_model(record, entry["seed"], entry["model"]), to / entry["file"])
        entry["onnx_max_difference"] = export_onnx(load_policy(to / entry["file"]), to / entry["onnx_file"])
    group = experiment_set(record)
    settings = experiment_settings(record)
    card = {"record": relative_record, "scenarios": group.name, "envs": list(group.scenarios),
            "familiar": list(group.familiar), "rounds": settings.rounds,
            "episodes_per_round": settings.episodes_per_round, "lam": settings.lam, "models": entries}  # fmt: skip
    atomic_write_text(to / "card.json", json.dumps(card, indent=2) + "\n")
    atomic_write_text(to / "README.md", card_markdown(card))
    return card


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}%"


def _missing_models(models: list[dict]) -> str:
    """The card's words for seeds that were evaluated but whose model files the record lacks."""
    missing = sorted({s for m in models for s in m.get("seeds_without_model", [])})
    if not missing:
        return ""
    seeds = f"seed{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))}"
    return (f", among the seeds whose model files the record kept ({seeds}: evaluated, but trained before records "
            "kept their models, and lost since; counted in the mean)")  # fmt: skip


def _robot_and_check_lines(models: list[dict]) -> list[str]:
    """The card's sections on the ONNX exports and on the check CI runs."""
    first = models[0]
    checks = [f"| `{m['file']}` | {round(m['check']['record_success_rate'] * m['check']['episodes'])}/"
              f"{m['check']['episodes']} | {_pct(m['check']['floor'])} |" for m in models]  # fmt: skip
    return [
        "## On a robot without torch",
        "",
        "Each `.pt` file has its ONNX export beside it (`fgrl.onnx`, ...; `fgrl-policy export MODEL --out MODEL.onnx` "
        "writes one), which fgrl-drive runs with onnxruntime where torch is not installed (`make robot`; "
        "deploy/README.md). An export is kept only when its actions are those of the torch policy to 1e-5 "
        "(`onnx_max_difference` in `card.json`; tests/test_onnx.py checks the files here on observations recorded in "
        "fgrl-sim).",
        "",
        "## The check CI runs",
        "",
        f"`tests/test_models.py` loads every file here and runs the first {first['check']['episodes']} episodes of the "
        f"record's evaluation in {first['check']['env']} (the same layouts, greedy); each must reach its floor, "
        f"{CHECK_SLACK * 100:.0f} points under what the record saw on those episodes:",
        "",
        "| file | record | floor |",
        "|---|---|---|",
        *checks,
        "",
    ]  # fmt: skip


def card_markdown(card: dict) -> str:
    envs = card["envs"]
    models = card["models"]
    first = models[0]
    lidar = first["lidar"]
    beam = "sector" if lidar["rays_per_beam"] > 1 else "nearest"  # the bridge's names (fgrl_deploy.bridge.beam_model)
    rays = (
        f"each beam is the nearest return over its sector, cast as {lidar['rays_per_beam']} rays, so a slender shelf "
        "leg cannot fall between two beams"
        if lidar["rays_per_beam"] > 1
        else "one ray per beam, as a Gazebo sensor of 24 samples gives"
    )
    head = "| model | file | seed | " + " | ".join(envs) + " |"
    rows = [head, "|" + "---|" * (3 + len(envs))]
    for m in models:
        cells = [f"{_pct(m['evaluation'][e]['success_rate'])} ({_pct(m['mean_success_over_seeds'][e])})" for e in envs]
        rows.append(f"| {m['model']} | `{m['file']}` | {m['seed']} | " + " | ".join(cells) + " |")
    seeds = sorted({s for m in models for s in m["seeds_in_record"]})
    commands = [f"- `{m['file']}` (seed {m['seed']}, commit `{(m['commit'] or '?')[:12]}`):\n  `{m['command']}`"
                for m in models]  # fmt: skip
    return "\n".join([
        "# The shipped models",
        "",
        f"Trained and evaluated by `fgrl-experiment paper` in `{card['record']}` (the paper's protocol on the "
        f"{card['scenarios']} scenarios: {card['rounds'] * card['episodes_per_round']} episodes per agent, "
        f"E = {card['episodes_per_round']}, M = {card['rounds']}, FGRL's lambda {card['lam']:g}); written by "
        f"`fgrl-experiment ship {card['record']} --to models`. Of the record's seeds ({', '.join(map(str, seeds))}), "
        "each model here is the one whose success rates in the scenarios lie nearest the mean over the seeds"
        + _missing_models(models) + ".",
        "",
        "Use them without training:",
        "",
        "```sh",
        "fgrl-eval models/fgrl.pt --episodes 20         # greedy success in env1-env6",
        "fgrl-field-trial --sim --out trial/             # the two-robot trial in fgrl-sim (models/navigator.pt)",
        "fgrl-field-trial --sim --out alone/ --policy models/fgrl.pt   # the same with FGRL alone",
        "fgrl-drive --robot tb3_0 --goal 2 0             # one robot to one goal (fgrl-sim or fgrl-bridge on the bus)",
        "```",
        "",
        "fgrl-drive and fgrl-field-trial take navigator.pt unless told otherwise: FGRL trained along the "
        "navigator's way (experiments/waypoints), not made by `ship` (its card: navigator.md).",
        "",
        "## What they sense and how often they decide",
        "",
        f"- LiDAR: {lidar['beams']} beams over the front 180 degrees, range {lidar['range_max_m']:g} m; {rays} "
        f"(`fgrl-sim --rays-per-beam {lidar['rays_per_beam']}`; on a robot, `fgrl-bridge --beam-model {beam}`, "
        "which fgrl-field-trial names).",
        f"- Decision period: {first['decision_period_s']:g} s (one action held for three 30 Hz scans).",
        "- Input: the 24 ranges over the range, the goal's distance and heading in the robot's frame, and the "
        "previous action; output: linear and angular velocity in [-1, 1], mapped to the task's limits.",
        "",
        "## Evaluation",
        "",
        f"Greedy success in {first['evaluation'][envs[0]]['episodes']} episodes per scenario, the record's episodes "
        "of that seed (in brackets: the mean over "
        "the record's seeds). "
        f"{', '.join(card['familiar'])} are the familiar scenarios; "
        f"{', '.join(e for e in envs if e not in card['familiar'])} were never trained in.",
        "",
        *rows,
        "",
        "Collision and timeout rates and the steps of each are in `card.json`; the whole comparison (paired tests, "
        f"detours, growth weights) in `{card['record']}/report.md`.",
        "",
        *_robot_and_check_lines(models),
        "## How each was trained",
        "",
        *commands,
        "",
    ])  # fmt: skip
