"""fgrl-experiment paper: the paper's section 4, as one resumable command.

For every seed: TD3 alone in each familiar scenario of the set (--scenarios; the paper's
convex set: env1-env4, four models), FL-TD3 (fedavg) and FGRL with an agent in each; as soon
as a seed's six trainings are done, its models are evaluated greedily in every scenario of
the set (env1-env6) on the same episodes (fgrl-eval), and DIR/report.md gets Tables 2-4 (mean and standard
deviation over seeds, beside the paper's figures), Figure 6 (training curves, mean and
standard deviation over seeds) and Figures 7-9 (bar charts).

Each training is an fgrl-launch run in DIR/seed-S/<name>, in its own private network
namespace when this process may make one (root). Runs start concurrently while their
agents fit in --jobs cores (a four-agent run on a two-core machine runs alone). An
interrupted experiment resumes where it stopped: finished runs (summary.json) are kept,
unfinished ones go on with --resume, finished evaluations are not repeated.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from fgrl.agent.config import LEARNER_TASK_FIELDS
from fgrl.classical import CONTROLLERS, PREFIX
from fgrl.cli import add_fields, given, to_argv
from fgrl.experiment import navigator, realism
from fgrl.experiment.record import (
    TRAINING_SETTINGS,
    Training,
    adopt,
    evaluated_model,
    finished,
    launch_argv,
    plan,
    read_json,
    reuse_problem,
    write_gitignore,
)
from fgrl.experiment.report import write_report
from fgrl.experiment.ship import ShipError, ship
from fgrl.federated.strategy import FGRL, options_problem
from fgrl.files import atomic_write_text
from fgrl.paths import REPO_ROOT, SHIPPED_MODELS, in_repository
from fgrl.process import Child
from fgrl.rl.config import TD3Config
from fgrl.rl.policy import PolicyError
from fgrl.scenarios import DEFAULT_SET, scenario_sets
from fgrl.task.config import EVAL_LAYOUT_SEED, TaskConfig
from fgrl.transport.netns import NamespaceUnavailable, private_network


def changed_besides(status: str, top: Path, record: Path | None) -> bool:
    """Whether `git status --porcelain` (run at the repository's top, top) lists a change
    outside the directory record: a run changes its own committed record as it goes."""
    inside = None
    if record is not None:
        try:
            inside = Path(record).resolve().relative_to(top.resolve()).as_posix() + "/"
        except ValueError:  # the record lies outside the repository
            pass
    # porcelain lines are "XY path", the path from the top
    return any(line and not (inside and line[3:].startswith(inside)) for line in status.splitlines())


def provenance(record: Path | None = None) -> dict:
    """Which code produced a seed's numbers: the git commit (and whether the tree had changes
    other than to the experiment's own record, the directory `record`)."""
    here = Path(__file__).resolve().parent

    def git(*a: str) -> str | None:
        try:
            done = subprocess.run(["git", *a], cwd=here, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        # Not strip(): a porcelain line starts with a space (" M path"), and the first one without it
        # reads as a change outside the record (every step of a tracked record was marked changed).
        return done.stdout.rstrip("\n") if done.returncode == 0 else None

    status = git("status", "--porcelain", "--untracked-files=no")
    top = git("rev-parse", "--show-toplevel")
    return {
        "commit": git("rev-parse", "HEAD"),
        "uncommitted_changes": changed_besides(status, Path(top), record) if status is not None and top else None,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "host": platform.node(),
        "cpus": os.cpu_count(),
    }


def discard_if_stale(t: Training, out: Path) -> None:
    """A run directory that can neither be resumed nor evaluated (its record came without the
    checkpoints and models, from another machine or an earlier session) is trained anew."""
    d = t.run_dir(out)
    if finished(t, out) or not d.exists() or any(d.glob("agent*/checkpoint.pt")) or not any(d.iterdir()):
        return
    print(f"fgrl-experiment: seed {t.seed} {t.name}: no checkpoint or model here (a kept record only): "
          "training it again", flush=True)  # fmt: skip
    shutil.rmtree(d)


def run_trainings(todo: list[Training], out: Path, args, on_seed_done=None) -> list[str]:
    """Runs the trainings, as many at once as their agents fit in args.jobs; returns the failures.
    on_seed_done(seed) is called as each seed's last training finishes (the experiment evaluates
    that seed and rewrites the report then, so an experiment stopped half way has its finished
    seeds' tables). Interrupted (Ctrl-C, SIGTERM), it stops the runs it started (each fgrl-launch
    checkpoints and stops its own processes) before it returns."""
    running: list = []
    try:
        return _run(todo, out, args, running, on_seed_done)
    finally:
        for _, proc in running:
            proc.stop(timeout_s=60.0)  # each fgrl-launch checkpoints and stops its own processes


def _start(t: Training, out: Path, args) -> Child:
    """fgrl-launch of one training, on a bus of its own where this process may make one (a
    private network namespace, which the child inherits), logging to its launch.log."""
    log = (t.run_dir(out) / "launch.log").open("a")
    try:
        with private_network():
            return Child(launch_argv(t, out, args), stdout=log, stderr=subprocess.STDOUT)
    except NamespaceUnavailable:  # its own --prefix still keeps it apart from the others
        return Child(launch_argv(t, out, args), stdout=log, stderr=subprocess.STDOUT)


def _run(todo: list[Training], out: Path, args, running: list, on_seed_done) -> list[str]:
    todo_all = plan(args.seeds, args.scenarios, federated_only=args.federated_only)
    pending, failures = list(todo), []
    while pending or running:
        busy = sum(t.agents for t, _ in running)
        while pending and (busy == 0 or busy + pending[0].agents <= args.jobs):
            t = pending.pop(0)
            discard_if_stale(t, out)
            t.run_dir(out).mkdir(parents=True, exist_ok=True)
            # A training ends with this runner, however it ends (Child): one left behind would train
            # on while a resumed runner started the same training again.
            running.append((t, _start(t, out, args)))
            busy += t.agents
            print(f"started  seed {t.seed} {t.name} ({t.agents} agents)", flush=True)
        time.sleep(1.0)
        for t, proc in list(running):
            if not proc.alive():
                running.remove((t, proc))
                code = proc.popen.returncode
                ok = code == 0 and finished(t, out)
                print(f"{'finished' if ok else 'FAILED  '} seed {t.seed} {t.name} (exit {code})", flush=True)
                if not ok:
                    failures.append(f"seed {t.seed} {t.name}: exit {code}, see {t.run_dir(out)}/launch.log")
                elif on_seed_done and all(finished(u, out) for u in todo_all if u.seed == t.seed):
                    on_seed_done(t.seed)
    return failures


CLASSICAL_BASELINES = tuple(PREFIX + name for name in CONTROLLERS)
"""Evaluated beside each seed's models on its episodes: what a classical planner does on the same sensor."""


def evaluate(trainings: list[Training], out: Path, args) -> None:
    """fgrl-eval of every model of a seed, and of the classical baselines, on that seed's episodes
    (layout seed EVAL_LAYOUT_SEED + seed). A record evaluated before the baselines existed gets
    them added by running the experiment again: nothing is trained anew."""
    for seed in sorted({t.seed for t in trainings}):
        target = out / f"seed-{seed}" / "eval.json"
        done = read_json(target)
        models = [t for t in trainings if t.seed == seed and t.label not in done]
        # rows beside the learned (the record they would be beside has them: federated_only)
        classical = [] if args.federated_only else [name for name in CLASSICAL_BASELINES if name not in done]
        if not models and not classical:
            continue
        paths = [*classical]
        for t in models:  # fgrl-eval names a model after its file: copy each to its label
            p = evaluated_model(out, t.seed, t.label)
            p.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(t.model(out), p)
            paths.append(str(p))
        fresh = out / f"seed-{seed}" / "eval-new.json"
        argv = [sys.executable, "-m", "fgrl.evaluation.cli", *paths, "--episodes", str(args.eval_episodes),
                "--seed", str(EVAL_LAYOUT_SEED + seed), "--stream", "train", "--json", str(fresh), "--quiet",
                "--envs", args.scenarios]  # fmt: skip
        if args.max_steps:
            argv += ["--max-steps", str(args.max_steps)]
        scenarios = ", ".join(scenario_sets()[args.scenarios].scenarios)
        print(f"evaluating seed {seed}: {len(paths)} models in {scenarios}", flush=True)
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
        # the models evaluated before (or taken with --reuse-from) stay as they were
        atomic_write_text(target, json.dumps(done | json.loads(fresh.read_text()), indent=2) + "\n")
        fresh.unlink()
        record_evaluation(out / f"seed-{seed}" / "provenance.json", provenance(out),
                          [t.label for t in models] + classical)  # fmt: skip


def record_evaluation(path: Path, made: dict, labels: list[str]) -> None:
    """provenance.json: which code on which machine evaluated a seed's models. The first evaluation
    is the file itself; models evaluated later (the baselines added to a finished record) are
    appended under "later" with their own provenance, so no earlier one is lost."""
    earlier = read_json(path)
    if "commit" in earlier:
        earlier["later"] = [*earlier.get("later", []), made | {"models": labels}]
        made = earlier
    atomic_write_text(path, json.dumps(made, indent=2) + "\n")


LEARNING_TASK_FIELDS = tuple(f for f in LEARNER_TASK_FIELDS if f != "max_steps")  # --max-steps is the experiment's


def resolve_settings(args, started: Path) -> str | None:
    """Fills args' TRAINING_SETTINGS from the experiment started in `started` (experiment.json) or
    from the defaults; returns why it cannot go on (a setting given that differs from the record's,
    an unreadable record), or None."""
    recorded: dict = {}
    if started.is_file():
        try:
            recorded = json.loads(started.read_text())
            if not isinstance(recorded, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            return f"{started} is not an experiment's configuration ({exc})"
    if recorded.get("agent_args"):
        return f"{started} was started with --agent-args, which this version has not: resume it with that version"
    for name, default in TRAINING_SETTINGS.items():
        given = getattr(args, name)
        if started.is_file():
            kept = recorded.get(name, default)
            if given is not None and given != kept:
                if name == "learning":
                    flag, kept = "the learning flags", " ".join(to_argv(SimpleNamespace(**kept), tuple(kept)))
                else:
                    flag, kept = "--" + name.replace("_", "-"), repr(kept)
                return f"{started.parent} was started with {flag} {kept}: leave {flag} out to go on with that"
            setattr(args, name, kept)
        elif given is None:
            setattr(args, name, default)
    return None


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgrl-experiment", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="experiment", required=True)
    q = sub.add_parser("paper", help="TD3, FL-TD3 and FGRL as in the paper's section 4")
    q.add_argument("--seeds", type=int, default=3, help="independent repetitions (default: 3)")
    q.add_argument("--out", type=Path, default=Path("runs/paper"), help="experiment directory (default: runs/paper)")
    q.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="agents at once (default: the cores)")
    # The settings that shape the trainings have no default here (None): a resumed experiment takes
    # its own from experiment.json, a new one the paper's (TRAINING_SETTINGS).
    q.add_argument("--scenarios", choices=sorted(scenario_sets()),
                   help="the scenario set: TD3 alone in each familiar one, FL-TD3 and FGRL with an agent in "
                   f"each, every model evaluated in all (fgrl-scenario list; default: {DEFAULT_SET}, the "
                   "paper's)")  # fmt: skip
    q.add_argument("--rounds", type=int, help="M (default: the paper's 40)")
    q.add_argument("--episodes-per-round", type=int, help="E (default: the paper's 10)")
    q.add_argument("--max-steps", type=int, help="episode step limit (default: the task's 1000)")
    q.add_argument("--eval-episodes", type=int, help="evaluation episodes per model and environment (default: 100)")
    q.add_argument(
        "--lam",
        type=float,
        help=f"FGRL's soft-update weight lambda of eq. 13, for the FGRL trainings (default: the paper's {FGRL.lam}; "
        "FL-TD3's average replaces the local models)",
    )
    q.add_argument("--reuse-from", metavar="DIR",
                   help="take the trainings that do not depend on --lam (TD3 alone, FL-TD3), with their "
                   "evaluations, from the experiment in DIR where it finished them (its settings but --lam must "
                   "be this one's); FGRL alone is trained")  # fmt: skip
    q.add_argument("--federated-only", action="store_const", const=True,
                   help="train FL-TD3 and FGRL alone, without the TD3 agents and the classical baselines: a variant "
                   "of the federated trainings (the learning flags, e.g. --waypoints) beside a record that has "
                   "them")  # fmt: skip
    q.add_argument("--report-only", action="store_true", help="only write the report from what is there")
    learning = "every agent's learning in every training (fgrl-launch's flags of the same names)"
    add_fields(q.add_argument_group(learning), TaskConfig, only=LEARNING_TASK_FIELDS, given_only=True)
    add_fields(q.add_argument_group(learning), TD3Config, given_only=True)
    r = sub.add_parser(
        "ship",
        help="an experiment's typical models (per model, the seed nearest the mean) into models/ with their card",
        description=sys.modules[ship.__module__].__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    r.add_argument("record", type=Path, metavar="DIR", help="the experiment's directory (fgrl-experiment paper --out)")
    r.add_argument("--to", type=Path, default=SHIPPED_MODELS, help=f"where the models go (default: {SHIPPED_MODELS})")
    t = _record_parser(sub, "realism", realism, "the shipped models on a simulated TurtleBot3 (fgrl-sim --realism "
                       "lds01) beside the ideal simulator", episodes="episodes per model and scenario")  # fmt: skip
    t.add_argument("--envs", default=DEFAULT_SET, help=f"scenarios (fgrl-eval --envs; default: {DEFAULT_SET})")
    t.add_argument("--trials", type=int, default=20, help="field trials per model and realism (default: 20)")
    n = _record_parser(sub, "navigator", navigator, "the paper's federated models alone and with the navigator "
                       "(fgrl.navigator) on both scenario sets",
                       episodes="episodes per model, scenario and seed")  # fmt: skip
    n.add_argument("--models-from", type=Path, default=REPO_ROOT / "experiments" / "paper-convex", metavar="DIR",
                   help="the paper experiment whose seeds' FGRL and FL-TD3 models are taken (default: "
                   "experiments/paper-convex)")  # fmt: skip
    n.add_argument("--trained-from", type=Path, default=REPO_ROOT / "experiments" / "waypoints", metavar="DIR",
                   help="the paper experiment (--waypoints --federated-only) whose seeds' FGRL and FL-TD3 trained "
                   "along the navigator's way are evaluated beside them, as FGRL-waypoints and FL-TD3-waypoints, "
                   "for each seed it has finished (default: experiments/waypoints)")  # fmt: skip
    n.add_argument("--seeds", type=int, default=3, help="its seeds 0..N-1 (default: 3)")
    n.add_argument("--trials", type=int, default=10, help="field trials per realism (default: 10)")
    q.epilog = (
        "An experiment resumed keeps the settings it was started with (--scenarios, --rounds, --episodes-per-round, "
        "--max-steps, --eval-episodes, the learning flags, --lam, --reuse-from, --federated-only; "
        "DIR/experiment.json): leave them out to go on, one given that differs is refused."
    )
    return p


def _record_parser(sub, name: str, module, summary: str, *, episodes: str) -> argparse.ArgumentParser:
    """A record's subcommand (realism, navigator): its module's docstring for a description, and
    the flags every such record has (--out, --episodes, --report-only)."""
    p = sub.add_parser(name, help=summary, description=sys.modules[module.__name__].__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--out", type=Path, default=Path(f"runs/{name}"), help=f"the record (default: runs/{name})")
    p.add_argument("--episodes", type=int, default=100, help=f"{episodes} (default: 100)")
    p.add_argument("--report-only", action="store_true", help="only write the report from what is there")
    return p


def learning_given(args) -> dict | None:
    """The learning flags given, by field, as JSON records them (None: none given); ValueError when
    one is out of range."""
    values = given(args, LEARNING_TASK_FIELDS) | given(args, tuple(f.name for f in dataclasses.fields(TD3Config)))
    TaskConfig(**{k: v for k, v in values.items() if k in LEARNING_TASK_FIELDS})  # checks them
    TD3Config(**{k: v for k, v in values.items() if k not in LEARNING_TASK_FIELDS})
    return json.loads(json.dumps(values)) if values else None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.experiment == "ship":
        return ship_main(args)
    if args.experiment == "navigator":
        if args.episodes < 1 or args.trials < 1 or args.seeds < 1:
            print("fgrl-experiment: error: --seeds, --episodes and --trials must be >= 1", file=sys.stderr)
            return 2
        stamp = lambda argv: {"command": " ".join(argv[1:]), **provenance(args.out)}  # noqa: E731
        return navigator.run(args.out, source=args.models_from, trained=args.trained_from, seeds=args.seeds,
                             episodes=args.episodes, trials=args.trials, report_only=args.report_only,
                             stamp=stamp)  # fmt: skip
    if args.experiment == "realism":
        if args.episodes < 1 or args.trials < 1:
            print("fgrl-experiment: error: --episodes and --trials must be >= 1", file=sys.stderr)
            return 2
        stamp = lambda argv: {"command": " ".join(argv[1:]), **provenance(args.out)}  # noqa: E731
        return realism.run(args.out, episodes=args.episodes, envs=args.envs, trial_count=args.trials,
                           report_only=args.report_only, stamp=stamp)  # fmt: skip
    out = args.out
    try:
        args.learning = learning_given(args)
    except ValueError as exc:
        print(f"fgrl-experiment: error: {exc}", file=sys.stderr)
        return 2
    problem = resolve_settings(args, out / "experiment.json")
    if problem:
        print(f"fgrl-experiment: error: {problem}", file=sys.stderr)
        return 2
    if args.seeds < 1 or args.jobs < 1 or args.rounds < 1 or args.episodes_per_round < 1 or args.eval_episodes < 1:
        print("fgrl-experiment: error: --seeds, --jobs, --rounds, --episodes-per-round, --eval-episodes must be >= 1",
              file=sys.stderr)  # fmt: skip
        return 2
    problem = options_problem(lam=args.lam, psi=FGRL.psi, omega=FGRL.omega)
    if not problem and args.reuse_from:
        problem = reuse_problem(args)
    if problem:
        print(f"fgrl-experiment: error: {problem}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    write_gitignore(out)
    kept = ("experiment", "seeds", "out", "jobs", *TRAINING_SETTINGS)
    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k in kept}
    atomic_write_text(out / "experiment.json", json.dumps(config, indent=2) + "\n")
    trainings = plan(args.seeds, args.scenarios, federated_only=args.federated_only)
    failures: list[str] = []

    def evaluate_and_report(seed: int) -> None:
        evaluate([t for t in trainings if t.seed == seed], out, args)
        write_report(out, trainings)
        print(f"fgrl-experiment: seed {seed} evaluated: {out / 'report.md'}", flush=True)

    if args.reuse_from and not args.report_only:
        for t in adopt(trainings, out, Path(args.reuse_from)):
            print(f"taken    seed {t.seed} {t.name} from {args.reuse_from}", flush=True)
    if not args.report_only:
        todo = [t for t in trainings if not finished(t, out)]
        print(f"fgrl-experiment: {len(trainings) - len(todo)} of {len(trainings)} trainings done; {len(todo)} to run",
              flush=True)  # fmt: skip
        signal.signal(signal.SIGTERM, _interrupt)
        try:
            failures = run_trainings(todo, out, args, on_seed_done=evaluate_and_report)
        except KeyboardInterrupt:
            print("\nfgrl-experiment: interrupted; run it again to resume", file=sys.stderr)
            return 130
        done = [t for t in trainings if finished(t, out)]
        evaluate(done, out, args)
    write_report(out, trainings)
    print(f"fgrl-experiment: {out / 'report.md'}")
    for f in failures:
        print(f"fgrl-experiment: failed: {f}", file=sys.stderr)
    return 1 if failures else 0


def ship_main(args) -> int:
    try:
        card = ship(args.record, args.to, relative_record=in_repository(args.record))
    except (ShipError, PolicyError, OSError, ValueError) as exc:
        print(f"fgrl-experiment ship: error: {exc}", file=sys.stderr)
        return 2
    for m in card["models"]:
        print(f"{args.to / m['file']}: {m['model']} of seed {m['seed']} (of {len(m['seeds_in_record'])} seeds)")
    print(f"fgrl-experiment ship: {args.to / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
