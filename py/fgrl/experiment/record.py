"""What an experiment is and what its directory holds: the trainings it plans, when one is done,
the files kept under version control, the fgrl-launch command of each, the settings that make
them, and taking finished trainings from another experiment of the same settings."""

from __future__ import annotations

import fnmatch
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

from fgrl.cli import to_argv
from fgrl.federated.strategy import FGRL
from fgrl.files import atomic_write_text
from fgrl.scenarios import DEFAULT_SET, scenario_sets


@dataclass(frozen=True)
class Training:
    seed: int
    name: str  # td3-env1 .. td3-env4, fedavg, fgrl
    algo: str
    envs: tuple[str, ...]

    @property
    def agents(self) -> int:
        return len(self.envs)

    def run_dir(self, out: Path) -> Path:
        return out / f"seed-{self.seed}" / self.name

    def model(self, out: Path) -> Path:
        d = self.run_dir(out)
        return d / "aggregator" / "global-policy.pt" if self.algo != "td3" else d / "agent0" / "policy.pt"

    @property
    def label(self) -> str:
        return {"fgrl": "FGRL", "fedavg": "FL-TD3"}.get(self.algo, f"TD3-{self.envs[0]}")


def plan(seeds: int, scenarios: str = DEFAULT_SET, *, federated_only: bool = False) -> list[Training]:
    """Every training of the experiment, seed by seed: TD3 alone in each familiar scenario of the
    set (unless federated_only), then FL-TD3 and FGRL with one agent in each."""
    familiar = scenario_sets()[scenarios].familiar
    out = []
    for s in range(seeds):
        if not federated_only:
            out += [Training(s, f"td3-{env}", "td3", (env,)) for env in familiar]
        out += [Training(s, "fedavg", "fedavg", familiar)]
        out += [Training(s, "fgrl", "fgrl", familiar)]
    return out


def evaluated(t: Training, out: Path) -> bool:
    """Whether the seed's eval.json holds this training's model."""
    path = out / f"seed-{t.seed}" / "eval.json"
    try:
        return t.label in json.loads(path.read_text())
    except (OSError, ValueError):
        return False


def finished(t: Training, out: Path) -> bool:
    """Trained to the end, with its model, or already evaluated: a seed whose record (summary,
    curves, eval.json) was kept without the models (KEPT_FILES) is not trained again."""
    return (t.run_dir(out) / "summary.json").exists() and (t.model(out).exists() or evaluated(t, out))


# What an experiment directory keeps under version control (its own .gitignore): the record
# that the report is made of and that tells a later session or machine what is done, and the
# models it evaluated (a policy file is 0.3 MB: six per seed), so that a clone can ship, check
# and evaluate them again. Checkpoints and replay buffers are the heavy part, rebuilt by training.
KEPT_FILES = ("experiment.json", "report.md", "figure*.png", "eval.json", "provenance.json", "summary.json",
              "config.json", "episodes.csv", "rounds.csv", "detours.json")  # fmt: skip
EVALUATED_MODELS = "seed-*/models/*.pt"  # the evaluation's copy of each model, named by its label


def evaluated_model(out: Path, seed: int | str, label: str) -> Path:
    """The evaluation's copy of a model of the experiment in `out` (EVALUATED_MODELS)."""
    return out / f"seed-{seed}" / "models" / f"{label}.pt"


def write_gitignore(out: Path) -> None:
    lines = ["# written by fgrl-experiment: keep the record and the evaluated models, not the training state",
             "*", "!*/", "!.gitignore", *(f"!{name}" for name in KEPT_FILES), f"!{EVALUATED_MODELS}"]  # fmt: skip
    atomic_write_text(out / ".gitignore", "\n".join(lines) + "\n")


def launch_argv(t: Training, out: Path, args) -> list[str]:
    d = t.run_dir(out)
    argv = [sys.executable, "-m", "fgrl.run.launch", "--algo", t.algo, "--agents", str(t.agents), "--envs",
            ",".join(t.envs), "--seed", str(1000 * t.seed), "--run-dir", str(d), "--rounds", str(args.rounds),
            "--episodes-per-round", str(args.episodes_per_round), "--prefix", f"fgrl-{t.seed}-{t.name}"]  # fmt: skip
    if args.max_steps:
        argv += ["--max-steps", str(args.max_steps)]
    argv += to_argv(SimpleNamespace(**args.learning), tuple(args.learning))
    if t.algo == "fgrl":  # FL-TD3's average replaces the local models: lambda is FGRL's alone
        argv += ["--lam", repr(args.lam)]
    if d.exists() and any(d.iterdir()):
        argv.append("--resume")
    return argv


TRAINING_SETTINGS = {"scenarios": DEFAULT_SET, "rounds": 40, "episodes_per_round": 10, "max_steps": None,
                     "eval_episodes": 100, "learning": {}, "lam": FGRL.lam, "reuse_from": None,
                     "federated_only": False}  # fmt: skip
"""What makes an experiment's trainings and evaluations, with the defaults (the paper's). A record
from before a setting existed ran with its default (FGRL's lambda was always the paper's 0.9, the
scenarios the convex names).
learning: the TD3 and task settings given (fgrl-launch's learning flags), by field.
federated_only: FL-TD3 and FGRL alone, without the TD3 agents and the classical baselines (a variant of
the federated trainings, such as --waypoints, beside a record that has them).
reuse_from: another experiment's directory whose trainings that do not depend on lambda (TD3
alone, FL-TD3) this one takes instead of training them again."""

# The settings two experiments must share for one to take the other's trainings: all but FGRL's own.
SHARED_SETTINGS = tuple(k for k in TRAINING_SETTINGS if k not in ("lam", "reuse_from"))


def experiment_settings(record: Path) -> SimpleNamespace:
    """The record's experiment.json over the defaults it ran with where a setting was left out."""
    return SimpleNamespace(**{**TRAINING_SETTINGS, **json.loads((record / "experiment.json").read_text())})


def reuse_problem(args) -> str | None:
    """Why args.reuse_from cannot lend its trainings to this experiment, or None."""
    other = Path(args.reuse_from)
    if other.resolve() == Path(args.out).resolve():
        return "--reuse-from names this experiment's own directory"
    try:
        theirs = vars(experiment_settings(other))
    except (OSError, ValueError) as exc:
        return f"--reuse-from {other}: not an experiment's directory ({exc})"
    for name in SHARED_SETTINGS:
        if theirs[name] != getattr(args, name):
            return (f"--reuse-from {other}: it ran with {name} {theirs[name]!r}, this experiment with "
                    f"{getattr(args, name)!r}: its trainings are not this experiment's")  # fmt: skip
    return None


def adopt(trainings: list[Training], out: Path, source: Path) -> list[Training]:
    """Takes each training that does not depend on lambda (all but FGRL's) from the experiment in
    `source` where it finished there and not here: its record, its models, its evaluation (the
    same episodes: a seed's evaluation layouts depend on the seed alone). Returns those taken."""
    taken = []
    for t in trainings:
        if t.algo == "fgrl" or finished(t, out) or not finished(t, source):
            continue
        src, dst = t.run_dir(source), t.run_dir(out)
        for path in src.rglob("*"):
            kept = any(fnmatch.fnmatch(path.name, pattern) for pattern in KEPT_FILES) or path == t.model(source)
            if path.is_file() and kept:
                (dst / path.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(path, dst / path.relative_to(src))
        theirs = read_json(source / f"seed-{t.seed}" / "eval.json")
        their_model, our_model = evaluated_model(source, t.seed, t.label), evaluated_model(out, t.seed, t.label)
        if their_model.is_file():
            our_model.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(their_model, our_model)
        if t.label in theirs:
            target = out / f"seed-{t.seed}" / "eval.json"
            atomic_write_text(target, json.dumps(read_json(target) | {t.label: theirs[t.label]}, indent=2) + "\n")
        taken.append(t)
    return taken


def read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
