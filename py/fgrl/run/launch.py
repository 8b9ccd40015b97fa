"""fgrl-launch: start the simulator, the aggregator and K agents, show their progress, and stop
everything it started on exit, on Ctrl-C, and when one of them dies.

--algo fgrl (growth-weighted aggregation, the default), fedavg (FL-TD3) or td3 (agents
alone, no aggregator). Agent k trains in env k (cycling) for M rounds of E episodes.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shlex
import signal
import sys
import time
from pathlib import Path

from fgrl.agent.learner import arguments_problem, learner_flags
from fgrl.agent.learner import build_parser as agent_parser
from fgrl.cli import DefaultsHelpFormatter
from fgrl.federated import GLOBAL_FILE, global_model_wait_s
from fgrl.federated.strategy import FGRL, options_problem
from fgrl.files import atomic_write_text
from fgrl.run.plots import training_curves
from fgrl.run.processes import Child, EventLog, Supervised, start_sim, supervise
from fgrl.run.progress import TrainingProgress
from fgrl.scenarios import ScenarioError, resolve
from fgrl.task.config import MAX_RAYS_PER_BEAM, TaskConfig
from fgrl.transport import channels
from fgrl.transport.auth import KEY_VARIABLE, AuthError, load_key


class RunClock:
    """A run's wall time over all its runs (an interrupted run resumed with --resume goes on
    counting), kept in RUN_DIR/wall.json every progress line and at the end."""

    SAVE_EVERY_S = 30.0  # a terminal's progress line comes every second; the file need not

    def __init__(self, path: Path) -> None:
        self.path, self.started, self.saved_at = path, time.monotonic(), -math.inf
        try:
            saved = json.loads(path.read_text())
            self.before_s, self.runs = float(saved["wall_s"]), int(saved["runs"]) + 1
        except (OSError, ValueError, KeyError, TypeError):  # a first run (or a damaged file: start over)
            self.before_s, self.runs = 0.0, 1

    def elapsed_s(self) -> float:
        return time.monotonic() - self.started

    def total_s(self) -> float:
        return self.before_s + self.elapsed_s()

    def save(self, *, force: bool = False) -> None:
        if not force and time.monotonic() - self.saved_at < self.SAVE_EVERY_S:
            return
        self.saved_at = time.monotonic()
        try:
            atomic_write_text(self.path, json.dumps({"wall_s": round(self.total_s(), 1), "runs": self.runs}) + "\n")
        except OSError:
            pass  # a record of time, not of training: a full disk is reported by the checkpoints


def _new_rounds(run_dir: Path, seen: int, size_seen: list[int]) -> tuple[list[str], int]:
    """Lines for the rounds the aggregator finished since the last call (read only when the file grew)."""
    path = run_dir / "aggregator" / "rounds.csv"
    if not path.exists() or path.stat().st_size == size_seen[0]:
        return [], seen
    size_seen[0] = path.stat().st_size
    with path.open() as f:
        rows = list(csv.DictReader(f))
    lines, by_round = [], {}
    for r in rows[seen:]:
        by_round.setdefault(r["round"], []).append(r)
    for m, rs in by_round.items():
        cells = []
        for r in rs:
            if r["arrived"] != "1":
                cells.append(f"{r['agent']} missing")
                continue
            if not r["zeta"]:  # arrived but refused (a poisoned model)
                cells.append(f"{r['agent']} {r['reason']}")
                continue
            g = f" g {float(r['g']):+.2f}" if r["g"] else ""
            cells.append(
                f"{r['agent']} zeta {float(r['zeta']):.1f} phi {float(r['phi']):.0f}{g} "
                f"eta {float(r['eta']):.2f}{'' if r['kept'] == '1' else ' (left out)'}"
            )
        lines.append(f"round {m}: " + "; ".join(cells))
    return lines, len(rows)


def _next_free(path: Path) -> Path:
    """path, or path with .1, .2, ... before its suffix when a resumed run already logged there."""
    k = 0
    candidate = path
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.stem}.{k}{path.suffix}")
    return candidate


def _saved_config(args, run_dir: Path) -> tuple[dict | None, str]:
    """A resumed run's config.json (None when not resuming or not there yet), or what is wrong with it."""
    if not (args.resume and (run_dir / "config.json").is_file()):
        return None, ""
    try:
        saved = json.loads((run_dir / "config.json").read_text())
    except ValueError as exc:
        return None, f"{run_dir / 'config.json'} is not a run configuration ({exc})"
    if not isinstance(saved, dict):
        return None, f"{run_dir / 'config.json'} is not a run configuration (not an object)"
    return saved, ""


def parse_agent_args(text: str) -> tuple[list[str], str]:
    """fgrl-agent learner flags given as one string (--agent-args), split and checked as
    fgrl-agent itself would check them; or what is wrong with them."""

    try:
        flags = shlex.split(text)
    except ValueError as exc:
        return [], f"--agent-args: {exc}"
    parser = agent_parser()
    allowed = learner_flags(parser)
    for token in flags:
        if token.startswith("-") and token.split("=", 1)[0] not in allowed:
            return (
                [],
                f"--agent-args: {token} is not a learner flag of fgrl-agent (those of fgrl-agent --help "
                "that set TD3, and --history, --history-stride; the launcher sets the rest itself)",
            )
    parser.exit_on_error = False
    try:
        parsed, extra = parser.parse_known_args(flags)
    except argparse.ArgumentError as exc:
        return [], f"--agent-args: {exc}"
    if extra:
        return [], f"--agent-args: cannot read {shlex.join(extra)!r}"
    problem = arguments_problem(parsed)
    return (flags, "") if not problem else ([], f"--agent-args: {problem}")


def history_of(agent_args: list[str]) -> dict:
    """The TaskConfig history fields that checked --agent-args set (fgrl-agent's --history, --history-stride)."""

    parsed, _ = agent_parser().parse_known_args(agent_args)
    return {"history": parsed.history, "history_stride": parsed.history_stride}


def _agent_args(args, saved: dict | None, run_dir: Path) -> tuple[list[str], str]:
    """The learner flags every agent gets: a resumed run's own (saved: its config.json), else
    --agent-args' (parse_agent_args), before anything starts; or what is wrong with them."""
    kept = saved.get("agent_args") if saved else None
    if kept is None:
        return parse_agent_args(args.agent_args or "")
    if args.agent_args is not None:
        flags, problem = parse_agent_args(args.agent_args)
        if problem or flags != kept:
            return [], problem or f"{run_dir} was trained with --agent-args {shlex.join(kept)!r}: resume it with that"
    return parse_agent_args(shlex.join(kept))


def _rays_per_beam(args, saved: dict | None, run_dir: Path) -> tuple[int, str]:
    """The run's LiDAR model: a resumed run's own (runs from before the option had 1), else the flag's."""
    flag = args.rays_per_beam
    if flag is not None and not 1 <= flag <= MAX_RAYS_PER_BEAM:
        return 0, f"--rays-per-beam must be in [1, {MAX_RAYS_PER_BEAM}], not {flag}"
    kept = None
    if saved is not None:
        try:
            kept = int(saved.get("rays_per_beam", 1))
        except (ValueError, TypeError) as exc:
            return 0, f"{run_dir / 'config.json'} is not a run configuration ({exc})"
    if kept is not None and flag is not None and flag != kept:
        return 0, f"{run_dir} was trained with --rays-per-beam {kept}: resume it with that, not {flag}"
    return (kept or flag or TaskConfig().rays_per_beam), ""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fgrl-launch", description=__doc__, formatter_class=DefaultsHelpFormatter)
    p.add_argument("--algo", choices=["fgrl", "fedavg", "td3"], default="fgrl", help="training algorithm")
    p.add_argument("--agents", type=int, default=4, help="number of agents K")
    p.add_argument("--envs", default="env1,env2,env3,env4", help="scenarios; agent k gets env k (cycling)")
    p.add_argument("--rounds", type=int, default=40, help="M: aggregation rounds")
    p.add_argument("--episodes-per-round", type=int, default=10, help="E: each agent's episodes per round")
    p.add_argument("--round-timeout", type=float, default=600.0, help="seconds the aggregator waits per round")
    p.add_argument(
        "--lam", type=float, default=FGRL.lam, help="eq. 13's soft-update weight lambda (the local model's share)"
    )
    p.add_argument("--psi", type=float, default=FGRL.psi, help="--algo fgrl: eq. 10's weight psi of the success rate")
    p.add_argument("--omega", type=float, default=FGRL.omega, help="--algo fgrl: threshold Omega on eta")
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the task's 1000)")
    p.add_argument(
        "--rays-per-beam",
        type=int,
        default=None,
        help="rays fgrl-sim casts across each LiDAR beam's sector, the beam reading the nearest hit; "
        f"a resumed run keeps its own (default: {TaskConfig().rays_per_beam})",
    )
    p.add_argument(
        "--agent-args",
        default=None,
        metavar="FLAGS",
        help="fgrl-agent's learner flags for every agent, as one string, e.g. '--updates-per-step 2' or, for "
        "one flag alone, --agent-args=--no-discount-per-decision (those of fgrl-agent --help that set TD3, and "
        "--history, --history-stride); "
        "recorded in config.json, and a resumed run keeps its own (default: the TD3 defaults)",
    )
    p.add_argument("--seed", type=int, default=0, help="run seed; agent k uses seed + 1000 k")
    p.add_argument("--run-dir", type=Path, default=None, help="default: runs/<algo>-<time>")
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir")
    p.add_argument("--eval-episodes", type=int, default=0, help="greedy episodes per agent after training")
    p.add_argument("--device", default="cpu", help="torch device of the agents")
    p.add_argument("--lcm-url", default=None, help="LCM provider URL (default: LCM's, host-local)")
    p.add_argument("--prefix", default=channels.DEFAULT_PREFIX, help="channel prefix of this run")
    p.add_argument(
        "--auth-key",
        default=None,
        metavar="FILE",
        help="sign and check commands, resets and models with this key file's HMAC (fgrl.transport.auth); "
        "every process of the run gets it (default: $FGRL_AUTH_KEY_FILE)",
    )
    p.add_argument(
        "--role",
        choices=["all", "sim", "aggregator", "agent"],
        default="all",
        help="start only this part of the run (one host of several on a LAN; docs/multi-host.md)",
    )
    p.add_argument(
        "--agent-ids",
        default=None,
        help="--role agent: which of the K agents run here (e.g. 0,1); --role sim: whose robots this "
        "simulator serves (default: all)",
    )
    p.add_argument(
        "--max-restarts", type=int, default=3, help="restarts of each process that dies before the run stops"
    )
    p.add_argument("--restart-delay", type=float, default=2.0, help="seconds before a dead process is restarted")
    p.add_argument("--log", action="store_true", help="record the whole bus to RUN_DIR/bus.lcmlog (fgrl-log record)")
    p.add_argument(
        "--foxglove", type=int, nargs="?", const=8765, default=None, metavar="PORT",
        help="serve the live bus to Foxglove on ws://127.0.0.1:PORT, 8765 if no PORT is given (default: off)",
    )  # fmt: skip
    p.add_argument(
        "--foxglove-wait",
        action="store_true",
        help="with --foxglove: start nothing else until a viewer has connected (Ctrl-C gives up)",
    )
    return p


def wait_for_viewer(server: Child, log: Path, offset: int, port: int) -> None:
    """Holds the run until the live view's log says a viewer connected (after offset bytes)."""
    print(f"fgrl-launch: waiting for a Foxglove viewer on ws://127.0.0.1:{port} (Ctrl-C gives up)", flush=True)
    next_note = time.monotonic() + 10
    while True:
        with open(log, "rb") as f:
            f.seek(offset)
            if b"a viewer connected" in f.read():
                print("fgrl-launch: a Foxglove viewer is connected; starting", flush=True)
                return
        if not server.alive():
            raise SystemExit(f"fgrl-launch: error: the live view exited before a viewer connected (see {log})")
        if time.monotonic() >= next_note:
            next_note += 10
            print(f"fgrl-launch: still waiting for a Foxglove viewer on ws://127.0.0.1:{port}", flush=True)
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.agents < 1 or args.rounds < 1 or args.episodes_per_round < 1:
        print("fgrl-launch: error: --agents, --rounds and --episodes-per-round must be >= 1", file=sys.stderr)
        return 2
    if args.max_restarts < 0 or not args.restart_delay >= 0:
        print("fgrl-launch: error: --max-restarts and --restart-delay must be >= 0", file=sys.stderr)
        return 2
    if args.foxglove_wait and args.foxglove is None:
        print("fgrl-launch: error: --foxglove-wait needs --foxglove [PORT]", file=sys.stderr)
        return 2
    problem = options_problem(lam=args.lam, psi=args.psi, omega=args.omega)
    if problem:
        print(f"fgrl-launch: error: {problem}", file=sys.stderr)
        return 2
    args.episodes = args.rounds * args.episodes_per_round
    envs = [e.strip() for e in args.envs.split(",") if e.strip()]
    try:
        for e in envs:
            resolve(e)  # bad scenarios fail here, before any process starts
    except ScenarioError as exc:
        print(f"fgrl-launch: error: {exc}", file=sys.stderr)
        return 2
    if args.auth_key:
        try:
            load_key(args.auth_key)
        except AuthError as exc:
            print(f"fgrl-launch: error: {exc}", file=sys.stderr)
            return 2
        os.environ[KEY_VARIABLE] = str(Path(args.auth_key).resolve())  # inherited by every child
    try:
        here = sorted({int(k) for k in args.agent_ids.split(",")}) if args.agent_ids else list(range(args.agents))
    except ValueError:
        here = [-1]
    if not here or not all(0 <= k < args.agents for k in here):
        print(f"fgrl-launch: error: --agent-ids must list agents 0..{args.agents - 1}, got {args.agent_ids!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.algo == "td3" and args.role == "aggregator":
        print("fgrl-launch: error: --algo td3 has no aggregator", file=sys.stderr)
        return 2
    run_dir = args.run_dir or Path("runs") / f"{args.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
    if run_dir.exists() and not args.resume and any(run_dir.iterdir()):
        print(f"fgrl-launch: error: {run_dir} is not empty: pass --resume or another --run-dir", file=sys.stderr)
        return 2
    saved, problem = _saved_config(args, run_dir)
    rays, problem = (0, problem) if problem else _rays_per_beam(args, saved, run_dir)
    agent_args, problem = ([], problem) if problem else _agent_args(args, saved, run_dir)
    if problem:
        print(f"fgrl-launch: error: {problem}", file=sys.stderr)
        return 2
    run_dir.mkdir(parents=True, exist_ok=True)
    agents = [f"agent{k}" for k in range(args.agents)]
    config = {
        "algo": args.algo,
        "agents": args.agents,
        "envs": [envs[k % len(envs)] for k in range(args.agents)],
        "episodes": args.episodes,
        "rounds": args.rounds,
        "episodes_per_round": args.episodes_per_round,
        "seed": args.seed,
        "lam": args.lam,
        "psi": args.psi,
        "omega": args.omega,
        "prefix": args.prefix,
        "lcm_url": args.lcm_url,
        "rays_per_beam": rays,
        "agent_args": agent_args,
    }
    atomic_write_text(run_dir / "config.json", json.dumps(config, indent=2) + "\n")

    procs: list[Supervised] = []  # simulator, aggregator, agents: restarted when they die
    observers: list[Child] = []  # recorder and live view: first to start, last to stop
    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGTERM, stop)
    clock = RunClock(run_dir / "wall.json")
    code = 0
    progress = None
    try:
        bus_args = ["--lcm-url", args.lcm_url] if args.lcm_url else []
        if args.log:
            observers.append(
                Child(
                    [
                        sys.executable,
                        "-m",
                        "fgrl.logs.cli",
                        "record",
                        str(_next_free(run_dir / "bus.lcmlog")),
                        *bus_args,
                    ],
                    stderr=open(run_dir / "recorder.log", "a"),
                )
            )
        if args.foxglove is not None:
            foxglove_log = run_dir / "foxglove.log"
            seen = foxglove_log.stat().st_size if foxglove_log.exists() else 0
            observers.append(
                Child(
                    [sys.executable, "-m", "fgrl.logs.cli", "foxglove", "--port", str(args.foxglove), *bus_args],
                    stderr=open(foxglove_log, "a"),
                )
            )
            print(f"fgrl-launch: Foxglove live view on ws://127.0.0.1:{args.foxglove}", flush=True)
            if args.foxglove_wait:
                wait_for_viewer(observers[-1], foxglove_log, seen, args.foxglove)
        if observers:
            time.sleep(0.5)  # let them subscribe before the first message
        served = ["--rays-per-beam", str(rays)]
        if args.role == "sim" and args.agent_ids:
            served += ["--robots", ",".join(agents[k] for k in here)]
        if args.role in ("all", "sim"):
            sim_log = open(run_dir / "sim.log", "a")
            procs.append(
                Supervised(
                    "sim",
                    lambda: start_sim(lcm_url=args.lcm_url, prefix=args.prefix, stderr=sim_log, extra_args=served),
                )
            )
        # What the agents' TaskConfig differs in, for the aggregator's global-policy.pt.
        agent_task = {"rays_per_beam": rays, **({"max_steps": args.max_steps} if args.max_steps else {})}
        agent_task |= history_of(agent_args)
        if args.algo != "td3" and args.role in ("all", "aggregator"):
            agg = [
                sys.executable, "-m", "fgrl.federated.aggregator", "--algo", args.algo, "--agents", ",".join(agents),
                "--rounds", str(args.rounds), "--round-timeout", str(args.round_timeout),
                "--lam", repr(args.lam), "--psi", repr(args.psi), "--omega", repr(args.omega),
                "--run-dir", str(run_dir / "aggregator"), "--prefix", args.prefix, "--quiet", *bus_args,
                "--task", json.dumps(agent_task),
            ]  # fmt: skip
            (run_dir / "aggregator").mkdir(exist_ok=True)
            agg_log = open(run_dir / "aggregator" / "aggregator.log", "a")
            procs.append(Supervised("aggregator", lambda: Child(agg, stderr=agg_log)))
        for k, name in enumerate(agents):
            if args.role not in ("all", "agent") or k not in here:
                continue
            argv_k = [
                sys.executable, "-m", "fgrl.agent.learner", "--robot", name, "--env", config["envs"][k],
                "--episodes", str(args.episodes), "--seed", str(args.seed + 1000 * k),
                "--run-dir", str(run_dir / name), "--resume", "--quiet", "--prefix", args.prefix,
                "--device", args.device, "--eval-episodes", str(args.eval_episodes), *bus_args,
            ]  # fmt: skip
            argv_k += ["--rays-per-beam", str(rays), *agent_args]
            if args.max_steps:
                argv_k += ["--max-steps", str(args.max_steps)]
            if args.algo != "td3":
                argv_k += [
                    "--federated", "--episodes-per-round", str(args.episodes_per_round),
                    "--round-timeout", str(global_model_wait_s(args.round_timeout)),
                    "--global-model", str(run_dir / "aggregator" / GLOBAL_FILE),
                    "--init-seed", str(args.seed),  # one initial model for all, as in federated learning
                ]  # fmt: skip
            (run_dir / name).mkdir(exist_ok=True)
            agent_log = open(run_dir / name / "agent.log", "a")
            procs.append(Supervised(name, lambda argv=argv_k, f=agent_log: Child(argv, stderr=f)))
        try:
            for proc in procs:
                proc.launch()
        except RuntimeError as exc:  # the simulator did not come up
            print(f"fgrl-launch: error: {exc}", file=sys.stderr)
            return 1
        print(f"fgrl-launch: {args.algo}, {args.agents} agents, run directory {run_dir}", flush=True)
        progress = TrainingProgress(run_dir, agents, args.episodes, args.episodes_per_round, live=sys.stdout.isatty())
        events = EventLog(run_dir / "launch.log")
        last, rounds_seen, rounds_size = 0.0, 0, [0]
        agents_done_at = None
        pids: dict[str, int] = {}
        while not stopping:
            problem = supervise(procs, events, max_restarts=args.max_restarts, restart_delay_s=args.restart_delay)
            now_pids = {p.name: p.child.pid for p in procs if p.child is not None and p.child.alive()}
            if now_pids != pids:  # who is who, for a person (or a test) who wants to signal one
                pids = now_pids
                try:
                    atomic_write_text(run_dir / "processes.json", json.dumps(pids, indent=2) + "\n")
                except OSError:
                    pass  # a convenience; a full disk is reported by whoever needs the space
            if problem:
                print(f"\nfgrl-launch: {problem}", file=sys.stderr)
                code = 1
                break
            finished_rounds, rounds_seen = _new_rounds(run_dir, rounds_seen, rounds_size)
            for line in finished_rounds:
                progress.say(line)
            if time.monotonic() - last > (1.0 if sys.stdout.isatty() else 30.0):
                clock.save()
                progress.update()
                last = time.monotonic()
            workers = [p for p in procs if p.name != "sim"]  # none: a simulator host serves until stopped
            local_agents = [p for p in workers if p.name != "aggregator"]
            if workers and all(p.done for p in local_agents):
                # The aggregator writes its last round and the global model after the agents
                # have theirs: let it finish on its own before anything is stopped.
                agents_done_at = agents_done_at or time.monotonic()
                aggregator = [p for p in workers if p.name == "aggregator"]
                late = bool(local_agents) and time.monotonic() - agents_done_at > 60.0
                if not aggregator or aggregator[0].done or late:
                    for line in _new_rounds(run_dir, rounds_seen, rounds_size)[0]:
                        progress.say(line)
                    break
            time.sleep(0.2)
    except KeyboardInterrupt:
        stopping = True
    finally:
        if progress is not None:
            progress.stop()
        for proc in reversed(procs):
            proc.stop()
        for c in reversed(observers):
            c.stop()
        clock.save(force=True)
    if stopping and code == 0:
        if args.role == "sim":
            print("\nfgrl-launch: simulator stopped", file=sys.stderr)
            return 0
        print("\nfgrl-launch: stopped; --resume continues the run", file=sys.stderr)
        return 130
    print()
    summary = {
        "algo": args.algo,
        "agents": args.agents,
        "episodes": args.episodes,
        "wall_s": round(clock.total_s(), 1),
        "wall_s_last_run": round(clock.elapsed_s(), 1),
        "runs": clock.runs,
        "restarts": {p.name: p.restarts for p in procs if p.restarts},
        "per_agent": {},
    }

    curves = {}
    for name in agents:
        s = run_dir / name / "summary.json"
        if s.exists():
            summary["per_agent"][name] = json.loads(s.read_text())
        if (run_dir / name / "episodes.csv").exists():
            curves[f"{name} ({config['envs'][agents.index(name)]})"] = run_dir / name / "episodes.csv"
    if curves:
        training_curves(curves, run_dir / "training.png", title=f"{args.algo}, seed {args.seed}")
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    print(f"fgrl-launch: done in {summary['wall_s']} s; {run_dir / 'summary.json'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
