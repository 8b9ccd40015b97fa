"""fgrl-launch: start the simulator, the aggregator and K agents, show their progress, and stop
everything it started on exit, on Ctrl-C, and when one of them dies.

--algo fgrl (growth-weighted aggregation, the default), fedavg (FL-TD3) or td3 (agents
alone, no aggregator). Agent k trains in env k (cycling) for M rounds of E episodes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

from fgrl import runconfig
from fgrl.agent.config import LEARNER_TASK_FIELDS
from fgrl.cli import ConfigError, DefaultsHelpFormatter, add_fields, flag, given
from fgrl.federated.flower_keys import keys_problem
from fgrl.files import atomic_write_text, remove_temporaries
from fgrl.process import Child, Orphans, adopt_orphans, end_strays
from fgrl.rl.config import TD3Config
from fgrl.run.config import LaunchConfig
from fgrl.run.flower_engine import flower_processes
from fgrl.run.observers import start_observers
from fgrl.run.plots import training_curves
from fgrl.run.processes import EventLog, Supervised, last_error, supervise
from fgrl.run.progress import RoundLines, RunClock, TrainingProgress
from fgrl.run.resume import MAY_CHANGE, RECORDED, checkpoints_problem, record_of, recorded_settings, resume_changes
from fgrl.run.roles import RoleProgress, SimWatch, role_summary
from fgrl.run.spec import sim_flags
from fgrl.runconfig import RunConfigError
from fgrl.scenarios import ScenarioError, expand
from fgrl.sim.process import start_sim
from fgrl.task.config import TaskConfig
from fgrl.transport.auth import KEY_VARIABLE, run_key
from fgrl.transport.buslock import PrefixTaken, claim


def learning_of(args, run_dir: Path) -> tuple[TD3Config, TaskConfig, str]:
    """The TD3 and task settings every agent learns with: a resumed run's own (its config.json),
    where a learning flag given beside --resume must agree; else the flags'. Or what is wrong."""
    given_td3, given_task = given(args, TD3_FIELDS), given(args, LEARNER_TASK_FIELDS)
    record = run_dir / runconfig.FILE
    try:
        if not (args.resume and record.is_file()):
            td3 = dataclasses.replace(TD3Config(), **given_td3)
            return td3, dataclasses.replace(TaskConfig(), **given_task), ""
        td3, task = runconfig.read_learning(record)
    except ValueError as exc:  # a value out of its range (ConfigError), a damaged record
        return TD3Config(), TaskConfig(), str(exc)
    differ = [f"{flag(k)} {getattr(c, k)!r} (given {v!r})" for c, g in ((td3, given_td3), (task, given_task))
              for k, v in g.items() if getattr(c, k) != v]  # fmt: skip
    if differ:
        return td3, task, f"{run_dir} was trained with {', '.join(differ)}: resume it with its own settings"
    return td3, task, ""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fgrl-launch", description=__doc__, formatter_class=DefaultsHelpFormatter,
                                epilog=RESUMING)  # fmt: skip
    port = {"nargs": "?", "const": 8765, "metavar": "PORT"}
    # --no-auth is a flag of its own: argparse reads a --no- flag as the negation of another
    extra = {
        "foxglove": port,
        "auth_key": {"metavar": "FILE"},
        "flower_keys": {"metavar": "KEYS"},
        "no_auth": {"action": "store_const", "const": True},
    }
    add_fields(p, LaunchConfig, extra=extra, given_only=True)
    learning = "every agent's learning, recorded in config.json; a resumed run keeps its own"
    add_fields(p.add_argument_group(learning), TaskConfig, only=LEARNER_TASK_FIELDS, given_only=True)
    add_fields(p.add_argument_group(learning), TD3Config, given_only=True)
    return p


LAUNCH_FIELDS = tuple(f.name for f in dataclasses.fields(LaunchConfig))
RESUMING = (
    "--resume takes every setting from the run directory's record (config.json and its history); a flag given "
    f"beside it must agree with the record, except {', '.join(flag(n) for n in MAY_CHANGE if n != 'resume')}, "
    "which a resume may set anew, and --rounds, which trains the run on or ends it sooner (recorded in "
    "config-history.jsonl). Any other difference is refused before anything starts."
)
TD3_FIELDS = tuple(f.name for f in dataclasses.fields(TD3Config))


def arguments_problem(args) -> str | None:
    """What is wrong with fgrl-launch's flags (values argparse's types let through), or None;
    checked before anything is written or started."""
    try:
        LaunchConfig(**{n: getattr(args, n) for n in LAUNCH_FIELDS})  # its own checks
    except ConfigError as exc:
        return str(exc)
    _, refused = run_key(args.auth_key, args.lcm_url, no_auth=args.no_auth)
    if refused:
        return refused
    if not args.here or not all(0 <= k < args.agents for k in args.here):
        return f"--agent-ids must list agents 0..{args.agents - 1}, got {args.agent_ids!r}"
    if args.flower_keys is not None:
        sites = args.here if args.role in ("all", "agent") else []
        return keys_problem(args.flower_keys, server=args.role in ("all", "aggregator"), sites=sites)
    return None


def _agent_ids(text: str | None, agents: int) -> list[int]:
    try:
        return sorted({int(k) for k in text.split(",")}) if text else list(range(agents))
    except ValueError:
        return []


def run_record(args, td3: TD3Config, task: TaskConfig) -> dict:
    """The run's configuration as config.json records it (fgrl.run.spec reads it): LaunchConfig's recorded
    fields (fgrl.run.resume.RECORDED), each agent's scenario and episodes, and the learning."""
    return {name: getattr(args, name) for name in RECORDED} | {
        "envs": [args.envs[k % len(args.envs)] for k in range(args.agents)],
        # With a decision budget the episodes never bind: each takes at least one decision.
        "episodes": args.total_decisions or args.rounds * args.episodes_per_round, "rays_per_beam": task.rays_per_beam,
        "td3": dataclasses.asdict(td3), "task": {k: getattr(task, k) for k in LEARNER_TASK_FIELDS},
    }  # fmt: skip


def _local_processes(args) -> list[str]:
    """The names of the processes with a checkpoint that this host runs (--role, --agent-ids)."""
    names = ["aggregator"] if args.algo != "td3" and args.role in ("all", "aggregator") else []
    if args.role in ("all", "agent"):
        names += [f"agent{k}" for k in range(args.agents) if k in args.here]
    return names


def _processes(args, run_dir: Path, record: dict) -> list[Supervised]:
    """The run's processes on this host (--role): simulator, aggregator, agents. Each child gets the
    run's record (--config) and its identity; the simulator, flags generated from the record."""
    if args.engine == "flower":
        return flower_processes(args, run_dir, record)
    agents, procs = runconfig.roster(record), []
    config = ["--config", str(run_dir / runconfig.FILE)]
    if args.role in ("all", "sim"):
        robots = [agents[k] for k in args.here] if args.role == "sim" and args.agent_ids else None
        served = sim_flags(record, robots=robots, no_auth=args.no_auth)
        sim_log = open(run_dir / "sim.log", "a")
        procs.append(Supervised("sim", lambda: start_sim(lcm_url=args.lcm_url, prefix=args.prefix, stderr=sim_log,
                                                         extra_args=served), run_dir / "sim.log"))  # fmt: skip
    if args.algo != "td3" and args.role in ("all", "aggregator"):
        agg = [sys.executable, "-m", "fgrl.federated.aggregator", *config, "--quiet"]
        (run_dir / "aggregator").mkdir(exist_ok=True)
        agg_log = open(run_dir / "aggregator" / "aggregator.log", "a")
        procs.append(
            Supervised("aggregator", lambda: Child(agg, stderr=agg_log), run_dir / "aggregator" / "aggregator.log")
        )
    for k, name in enumerate(agents):
        if args.role not in ("all", "agent") or k not in args.here:
            continue
        argv = [sys.executable, "-m", "fgrl.agent.cli", *config, "--agent-id", str(k), "--quiet"]
        (run_dir / name).mkdir(exist_ok=True)
        agent_log = open(run_dir / name / "agent.log", "a")
        procs.append(
            Supervised(name, lambda argv=argv, f=agent_log: Child(argv, stderr=f), run_dir / name / "agent.log")
        )
    return procs


class Watch:
    """The launcher's loop over a running run: supervision, progress, the rounds' lines."""

    def __init__(self, args, run_dir: Path, procs: list[Supervised], clock: RunClock, sim: SimWatch | None,
                 observers: list[Child] = ()) -> None:  # fmt: skip
        self.args, self.run_dir, self.procs, self.clock = args, run_dir, procs, clock
        self.observers, self.orphans = list(observers), Orphans()
        episodes = args.rounds * args.episodes_per_round
        if args.role in ("all", "agent"):  # this host's own agents
            agents = [f"agent{k}" for k in args.here]
            self.progress = TrainingProgress(run_dir, agents, episodes, args.episodes_per_round,
                                             live=sys.stdout.isatty(), decisions=args.total_decisions)  # fmt: skip
        else:
            self.progress = RoleProgress(args.role, run_dir, args.rounds, sim)
        self.events = EventLog(run_dir / "launch.log")
        self.rounds, self.pids = RoundLines(run_dir / "aggregator" / "rounds.csv"), {}
        self.agents_done_at, self.started = None, time.time()

    def _note_pids(self) -> None:
        pids = {p.name: p.child.pid for p in self.procs if p.child is not None and p.child.alive()}
        if pids != self.pids:  # who is who, for a person (or a test) who wants to signal one
            self.pids = pids
            try:
                atomic_write_text(self.run_dir / "processes.json", json.dumps(pids, indent=2) + "\n")
            except OSError:
                pass  # a convenience; a full disk is reported by whoever needs the space

    def _end_orphans(self) -> None:
        """What a process of the run left behind when it died (a SuperNode's SuperExec and ClientApp)."""
        ours = [p.child.pid for p in self.procs if p.child is not None] + [c.pid for c in self.observers]
        for pid, argv in self.orphans.sweep(ours).items():
            self.events(f"ending pid {pid}, left behind by a process of the run that died: {argv[:200]}")

    def _say_rounds(self) -> None:
        for line in self.rounds.new():
            self.progress.say(line)

    def _finished(self) -> bool:
        if self.args.engine == "flower" and self.args.role == "agent":  # a site: done once its agents are
            return all(self._wrote_summary(f"agent{k}") for k in self.args.here)
        workers = [p for p in self.procs if not p.serves]  # none: a simulator host serves until stopped
        local_agents = [p for p in workers if p.name != "aggregator"]
        if not workers or not all(p.done for p in local_agents):
            return False
        # The aggregator writes its last round and the global model after the agents have
        # theirs: let it finish on its own before anything is stopped.
        self.agents_done_at = self.agents_done_at or time.monotonic()
        aggregator = [p for p in workers if p.name == "aggregator"]
        late = bool(local_agents) and time.monotonic() - self.agents_done_at > 60.0
        return not aggregator or aggregator[0].done or late

    def _wrote_summary(self, agent: str) -> bool:
        """The agent wrote its summary.json in this launch (a site's agents do after the last round)."""
        path = self.run_dir / agent / "summary.json"
        return path.exists() and path.stat().st_mtime >= self.started

    def run(self, stopping: Callable[[], bool]) -> int:
        """Until the run is done (0), a process is beyond restarting (1) or stopping() says so (0)."""
        last = 0.0
        while not stopping():
            problem = supervise(self.procs, self.events, max_restarts=self.args.max_restarts,
                                restart_delay_s=self.args.restart_delay)  # fmt: skip
            self._note_pids()
            if problem:
                print(f"\nfgrl-launch: {problem}", file=sys.stderr)
                return 1
            self._say_rounds()
            self.clock.save()  # every SAVE_EVERY_S
            if time.monotonic() - last > 1.0:  # the plain lines of a log file say when they are due
                self.progress.update()
                self._end_orphans()
                last = time.monotonic()
            if self._finished():
                self._say_rounds()
                return 0
            time.sleep(0.2)
        return 0


def cpu_spent(procs: list[Supervised]) -> dict:
    """CPU seconds of this run's processes: those still running at the end (the simulator, an
    aggregator that had not ended) by name, and all of this launcher's children together (the
    agents' own figures are in their summaries)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    running = {p.name: round(p.cpu_s_at_stop, 1) for p in procs if p.cpu_s_at_stop is not None}
    return running | {"all_children": round(children.ru_utime + children.ru_stime, 1)}


def write_summary(args, run_dir: Path, record: dict, procs: list[Supervised], clock: RunClock,
                  sim: SimWatch | None) -> dict:  # fmt: skip
    """summary.json (of this host's part: --role) and training.png of a run that ended."""
    summary = {
        "role": args.role, "algo": args.algo, "agents": args.agents,
        "agents_here": [f"agent{k}" for k in args.here] if args.role in ("all", "agent") else [],
        "episodes": record["episodes"],
        "wall_s": round(clock.total_s(), 1), "wall_s_last_run": round(clock.elapsed_s(), 1), "runs": clock.runs,
        "restarts": {p.name: p.restarts for p in procs if p.restarts}, "per_agent": {},
        "cpu_s_last_run": cpu_spent(procs),
    } | role_summary(args.role, run_dir, sim)  # fmt: skip
    curves = {}
    for k in args.here if args.role in ("all", "agent") else []:
        name = f"agent{k}"
        if (run_dir / name / "summary.json").exists():
            summary["per_agent"][name] = json.loads((run_dir / name / "summary.json").read_text())
        if (run_dir / name / "episodes.csv").exists():
            curves[f"{name} ({record['envs'][k]})"] = run_dir / name / "episodes.csv"
    if curves:
        training_curves(curves, run_dir / "training.png", title=f"{args.algo}, seed {args.seed}")
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _settings(args, run_dir: Path) -> tuple[dict | None, dict, str]:
    """Fills args' LaunchConfig fields: a resumed run's from its record, the rest from the flags
    or the defaults; returns (the record or None, the changes a resume makes, what is refused)."""
    flags, problem = given(args, LAUNCH_FIELDS), ""
    record, settings, changes = None, {}, {}
    if flags.get("resume"):
        try:
            record = record_of(run_dir)
        except RunConfigError as exc:
            problem = str(exc)
        if record is not None:
            settings, problem = recorded_settings(record, flags, run_dir)
    defaults = LaunchConfig()
    for name in LAUNCH_FIELDS:
        setattr(args, name, settings.get(name, flags.get(name, getattr(defaults, name))))
    if record is not None:
        changes = resume_changes(record, {n: getattr(args, n) for n in LAUNCH_FIELDS})
    unused = [flag(n) for n in ("lam", "psi", "omega") if n in flags and args.algo != "fgrl"]
    if unused and not problem:  # FedAvg replaces each local model; TD3 alone aggregates nothing
        problem = f"{', '.join(unused)}: FGRL's options (--algo fgrl); --algo {args.algo} would ignore them"
    return record, changes, problem


def _claim_prefix(args, run_dir: Path, *, may_choose: bool) -> str:
    """Holds the run's prefix on this machine's bus for the launcher's lifetime (args.bus_lock);
    a new run that did not name one takes the first free; or what is refused."""
    wanted = args.prefix
    try:
        args.prefix, args.bus_lock = claim(wanted, args.lcm_url, may_choose=may_choose,
                                           holder=f"the run in {run_dir} (fgrl-launch pid {os.getpid()})")  # fmt: skip
    except PrefixTaken as exc:
        return str(exc)
    if args.prefix != wanted:
        print(f"fgrl-launch: prefix {wanted} is held by another run on this bus; this run uses {args.prefix}",
              file=sys.stderr)  # fmt: skip
    return ""


def prepare(argv: list[str] | None) -> tuple[argparse.Namespace, Path, dict]:
    """The checked flags, the run directory and the run's record (written once, when the run is
    created); SystemExit(2) with the reason when something is wrong, before anything starts."""
    args = build_parser().parse_args(argv)
    named_prefix = args.prefix is not None
    run_dir = args.run_dir or Path("runs") / f"{args.algo or LaunchConfig.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
    recorded, changes, problem = _settings(args, run_dir)
    try:  # a set names its familiar scenarios; bad scenarios fail here, before any process starts
        args.envs = expand(args.envs, trained=True)
    except ScenarioError as exc:
        args.envs, problem = [], problem or str(exc)
    args.here = _agent_ids(args.agent_ids, args.agents)
    problem = problem or arguments_problem(args)
    if not problem and run_dir.exists() and not args.resume and any(run_dir.iterdir()):
        problem = f"{run_dir} is not empty: pass --resume or another --run-dir"
    if not problem and recorded is not None:
        problem = checkpoints_problem(run_dir, _local_processes(args))
    td3, task, problem = (None, None, problem) if problem else learning_of(args, run_dir)
    if not problem and args.role == "all":  # a multi-host run's roles share their prefix by design
        problem = _claim_prefix(args, run_dir, may_choose=recorded is None and not named_prefix)
    if problem:
        print(f"fgrl-launch: error: {problem}", file=sys.stderr)
        raise SystemExit(2)
    if recorded is not None and args.role == "all":  # what a killed run left (this launcher holds its prefix)
        remove_temporaries(run_dir)
    if args.auth_key or os.environ.get(KEY_VARIABLE):  # inherited by every child, wherever it runs
        os.environ[KEY_VARIABLE] = str(Path(args.auth_key or os.environ[KEY_VARIABLE]).resolve())
    record = run_record(args, td3, task)
    run_dir.mkdir(parents=True, exist_ok=True)
    if recorded is None:
        atomic_write_text(run_dir / runconfig.FILE, json.dumps(record, indent=2) + "\n")
    elif changes:
        runconfig.append_change(run_dir, changes | {"episodes": record["episodes"]})
    return args, run_dir, record


def main(argv: list[str] | None = None) -> int:
    try:
        args, run_dir, record = prepare(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    adopt_orphans()  # what a child leaves behind when it dies becomes this launcher's to end
    clock, code, watch, sim_watch = RunClock(run_dir / "wall.json"), 0, None, None
    procs: list[Supervised] = []
    observers: list[Child] = []
    try:
        bus_args = ["--lcm-url", args.lcm_url] if args.lcm_url else []
        observers = start_observers(args, run_dir, bus_args)
        procs = _processes(args, run_dir, record)
        try:
            for proc in procs:
                proc.launch()
        except RuntimeError as exc:  # the simulator did not come up
            said = last_error(procs[0].log) if procs else ""
            print(f"fgrl-launch: error: {exc}" + (f": {said}" if said else ""), file=sys.stderr)
            return 1
        print(f"fgrl-launch: {args.algo}, {args.agents} agents, run directory {run_dir}", flush=True)
        if args.role in ("all", "sim"):  # its counters for the progress and summary.json
            served = [f"agent{k}" for k in args.here] if args.role == "sim" and args.agent_ids else []
            sim_watch = SimWatch(args.lcm_url, args.prefix, served)
        watch = Watch(args, run_dir, procs, clock, sim_watch, observers)
        code = watch.run(lambda: stopping)
    except KeyboardInterrupt:
        stopping = True
    finally:
        if watch is not None:
            watch.progress.stop()
        for proc in reversed(procs):
            proc.stop()
        for c in reversed(observers):
            c.stop()
        for pid, argv in end_strays().items():
            EventLog(run_dir / "launch.log")(f"ended pid {pid}, left behind by a stopped process: {argv[:200]}")
        clock.save(force=True)
    if stopping and code == 0 and args.role == "sim":  # a simulator host's normal end
        write_summary(args, run_dir, record, procs, clock, sim_watch)
        print("\nfgrl-launch: simulator stopped", file=sys.stderr)
        return 0
    if stopping and code == 0:
        print("\nfgrl-launch: stopped; --resume continues the run", file=sys.stderr)
        return 130
    print()
    summary = write_summary(args, run_dir, record, procs, clock, sim_watch)
    print(f"fgrl-launch: done in {summary['wall_s']} s; {run_dir / 'summary.json'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
