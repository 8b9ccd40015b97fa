"""fgrl-field-trial: the paper's two-robot trial (section 4.5), on real TurtleBot3s or in the simulator.

Two robots start facing each other at opposite ends of the arena; robot A's goal is the
upper-right corner, robot B's the lower-left one; four obstacles stand between them
(`--print-layout`: every position, to tape out on the floor; every record keeps it). One
fgrl-drive process per robot runs the trained policy; the goals
are handed to it in each robot's start frame (odometry frame of the trial's start).
Each trial writes OUT/trial-NN.json (per robot: outcome, steps, the final odometry distance to
the goal, time to goal on both clocks) and OUT/trial-NN.lcmlog (the whole bus); OUT/summary.json
holds the success, collision, timeout and error rates (an error: a drive that ended without an
outcome, its reason in the trial's record), the mean time to goal on both clocks, the speed
scale k, how success was judged and, with --confirm, the verdicts a person gave.

Two clocks: the robot's seconds (on robots the wall clock, at the bridge's speed scale k: a
Burger runs the policy's paths k = 0.22 times as fast) and the policy's (the simulator's
seconds at the speed it trained at; on robots wall seconds x k). The paper's 11.89 s is the
robot's clock on real robots. Between trials the robots are put back at their starts: a person
presses Enter, or with --yes the next trial waits --reset-wait seconds, counted down.

  fgrl-field-trial --sim --trials 3 --out trial-sim/
      (both robots in one simulated world, each a moving obstacle for the other; the shipped
      navigator, models/navigator.pt, unless --policy names another: --policy models/fgrl.pt is
      the paper's FGRL alone)
  fgrl-field-trial --sim --realism lds01 --trials 20 --out trial-lds01/
      (the simulated robots are Burgers with an LDS-01: turning scan, range error, command delay,
      wheel speeds, odometry rate, drawn anew for each trial; fgrl-sim --help)
  fgrl-field-trial --policy runs/x/aggregator/global-policy.pt --robots tb3_0 tb3_1 --out trial/
      (with an fgrl-bridge running for each robot; you are asked to reset the robots between trials)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fgrl.files import atomic_write_text
from fgrl.paths import shipped_model
from fgrl.process import Child
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.sim.client import SimClient
from fgrl.sim.process import REALISMS, realism_flags, start_sim
from fgrl.sim.world import Arena, RobotStart, WorldSpec, reset_message
from fgrl.task.config import simulator_flags
from fgrl.transport import channels
from fgrl.transport.auth import KEY_VARIABLE, run_key
from fgrl_deploy.bridge import beam_model
from fgrl_deploy.conventions import PAPER, PROFILES, time_scale
from fgrl_deploy.trial_layout import LAYOUTS, TrialLayout

# Seconds a simulated drive waits for its next observation before it gives up (fgrl-drive's default
# of 2 s is for a real robot, whose scans stop only when something is wrong).
SIM_OBSERVATION_TIMEOUT_S = 60.0


def in_start_frame(start: tuple[float, float, float], goal: tuple[float, float]) -> tuple[float, float]:
    """The goal as (forward, left) metres from the start pose."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    c, s = math.cos(start[2]), math.sin(start[2])
    return c * dx + s * dy, -s * dx + c * dy


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgrl-field-trial", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--policy",
        default=str(shipped_model()),
        help="the trained (global) policy file, a classical controller (classical:dwa, classical:tangent-bug), "
        "or navigator:POLICY (the policy sent along the navigator's planned way; docs/navigator.md) "
        f"(default: the shipped navigator, {shipped_model()}; {shipped_model('fgrl.pt')} for the paper's FGRL alone)",
    )
    p.add_argument("--robots", nargs=2, default=["tb3_0", "tb3_1"], metavar=("A", "B"), help="robot names on the bus")
    p.add_argument("--trials", type=int, default=20, help="number of trials (default: 20, as the paper)")
    p.add_argument("--out", type=Path, default=None, help="directory for the trial records and bus logs (required "
                   "unless --print-layout)")  # fmt: skip
    p.add_argument("--sim", action="store_true", help="run the trial in fgrl-sim instead of on robots")
    p.add_argument("--realism", choices=REALISMS, default="ideal",
                   help="with --sim: the simulated robots, ideal (the simulator the policies trained in) or lds01 "
                   "(Burgers with an LDS-01: turning scan, range error, command delay, wheel speeds, odometry "
                   "rate; fgrl-sim --help; each trial draws its own; default: ideal)")  # fmt: skip
    p.add_argument("--layout", choices=sorted(LAYOUTS), default="paper",
                   help="the arena, starts, goals and obstacles (fgrl_deploy.trial_layout; --print-layout shows them): "
                   "paper, a 6 m square with four obstacles on the ways, or wide, the 10 m arena the trial had before "
                   "(default: paper)")  # fmt: skip
    p.add_argument(
        "--print-layout",
        action="store_true",
        help="print the layout as a table to tape out on the floor (with --json, as JSON) and exit",
    )
    p.add_argument("--json", action="store_true", help="with --print-layout: JSON instead of the table")
    p.add_argument("--max-steps", type=int, default=None, help="sim: steps before a timeout (default: the policy's)")
    p.add_argument("--max-seconds", type=float, default=None,
                   help="robots: seconds before a timeout (default: the policy's step limit on the robot's clock, "
                   "max_steps x step_s / k: 151.5 s for the shipped model on a Burger)")  # fmt: skip
    p.add_argument(
        "--model",
        choices=sorted(PROFILES),
        default="burger",
        help="the robots' TurtleBot3 model, as their fgrl-bridge --model (its speed scale k; default: burger)",
    )
    p.add_argument(
        "--yes",
        action="store_true",
        help="robots: do not wait for Enter between trials; the reset is --reset-wait seconds instead",
    )
    p.add_argument("--reset-wait", type=float, default=20.0,
                   help="robots, with --yes: seconds counted down before each trial after the first, to put the "
                   "robots back at their starts (default: 20)")  # fmt: skip
    p.add_argument("--confirm", action="store_true",
                   help="robots: after each trial, ask whether each robot stands within its marked goal (the "
                   "verdict a paper would report, beside odometry's)")  # fmt: skip
    p.add_argument("--prefix", default=channels.DEFAULT_PREFIX)
    p.add_argument("--lcm-url", default=None)
    p.add_argument("--no-auth", action="store_const", const=True, default=False,
                   help="run on an --lcm-url that leaves this host (ttl > 0) without the run's key "
                   f"(${KEY_VARIABLE}): for an isolated network only; refused otherwise")  # fmt: skip
    return p


def run_trial(args, k: int, layout: TrialLayout, bus_args) -> dict:
    """One trial on the layout: both drives, the bus log, OUT/trial-NN.json."""
    starts, goals = layout.starts(), layout.goals()
    log_path = args.out / f"trial-{k:02d}.lcmlog"
    recorder = Child([sys.executable, "-m", "fgrl.logs.cli", "record", "--quiet", "--force", str(log_path), *bus_args])
    drivers = []
    try:
        time.sleep(0.3)
        for name, start, goal in zip(args.robots, starts, goals, strict=True):
            forward, left = in_start_frame(start, goal)
            argv = [sys.executable, "-m", "fgrl_deploy.drive", "--robot", name, "--policy", str(args.policy),
                    "--goal", f"{forward:.4f}", f"{left:.4f}", "--prefix", args.prefix, "--hold",
                    *bus_args]  # fmt: skip
            argv += ["--max-steps", str(args.max_steps)] if args.max_steps and args.sim else []
            # In lockstep the world waits for both robots, so a slow machine stalls the other driver's
            # observations without any robot being stale: only a dead simulator should end a drive.
            argv += ["--observation-timeout", str(SIM_OBSERVATION_TIMEOUT_S)] if args.sim else []
            # On robots: decisions at the policy's own period on the newest scan (fgrl-drive --clock realtime).
            argv += ["--max-seconds", str(args.max_seconds), "--clock", "realtime"] if not args.sim else []
            errors = tempfile.TemporaryFile("w+")  # a file, not a pipe: a chatty driver cannot block on it
            proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, stderr=errors, text=True)
            drivers.append((name, proc, errors))
        for name, proc, _ in drivers:  # each says when it listens: only then may the world start
            if '"ready"' not in proc.stdout.readline():
                raise RuntimeError(f"fgrl-drive for {name} did not start (exit {proc.poll()})")
        if args.sim:
            spec = WorldSpec(
                robots=[RobotStart(n, *s, goal=g) for n, s, g in zip(args.robots, starts, goals, strict=True)],
                obstacles=layout.sim_obstacles(),
                arena=Arena(0.0, 0.0, *layout.arena),
            )
            with SimClient(args.robots[0], lcm_url=args.lcm_url, prefix=args.prefix) as c:
                c.reset(reset_message(spec, episode_id=(int.from_bytes(os.urandom(3), "big") << 16) + k, seed=k))
        results = {}
        for name, proc, _ in drivers:
            line = proc.stdout.readline()
            try:
                results[name] = json.loads(line)
            except json.JSONDecodeError:
                results[name] = {"robot": name, "outcome": "error"}
    finally:
        for _, proc, _ in drivers:
            proc.terminate()
        for _, proc, _ in drivers:
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
        recorder.stop()
    for name, proc, errors in drivers:
        if results.get(name, {}).get("outcome") == "error":
            errors.seek(0)
            said = [line.strip() for line in errors if line.strip()]
            results[name]["detail"] = f"fgrl-drive exited {proc.returncode}" + (f": {said[-1]}" if said else "")
        errors.close()
    for r in results.values():
        if r.get("outcome") == "success":
            r |= clocks(r, sim=args.sim, k=args.k)
    record = {"trial": k, "robots": results, "log": log_path.name, "layout": layout.to_json()}
    atomic_write_text(args.out / f"trial-{k:02d}.json", json.dumps(record, indent=2) + "\n")
    return record


def clocks(result: dict, *, sim: bool, k: float) -> dict:
    """A successful run's time to goal on both clocks [s]: the robot's and the policy's (module doc)."""
    if sim:  # the simulator runs at the policy's speed
        policy_s = result["robot_time_s"]
        return {"time_to_goal_policy_s": round(policy_s, 3), "time_to_goal_robot_s": round(policy_s / k, 3)}
    return {"time_to_goal_robot_s": round(result["wall_s"], 3), "time_to_goal_policy_s": round(result["wall_s"] * k, 3)}


def default_max_seconds(task, k: float) -> float:
    """The policy's step limit as robot seconds: as long as an episode it trained on could last."""
    return round(task.max_steps * task.step_s / k, 1)


def wait_for_reset(k: int, trials: int, seconds: float, *, say=print, sleep=time.sleep) -> None:
    """--yes: the countdown before trial k (from 1) in which the robots are put back at their starts."""
    say(f"trial {k}/{trials}: put the robots at their starts; they move in {seconds:g} s (Ctrl-C stops)")
    left = seconds
    while left > 0:
        step = min(left, 5.0)
        sleep(step)
        left -= step
        if left > 0:
            say(f"  {left:g} s")


def confirmed(record: dict, ask=input) -> None:
    """--confirm: a person's verdict on each robot of a trial, beside odometry's."""
    for name, r in record["robots"].items():
        if r.get("outcome") == "error":
            continue
        answer = ""
        while answer not in ("y", "n"):
            answer = ask(f"{name} ({r['outcome']} by odometry, {r.get('final_distance', '?')} m): does it stand "
                         "within its marked goal? [y/n] ").strip().lower()[:1]  # fmt: skip
        r["confirmed_at_goal"] = answer == "y"


VERDICT = ("odometry: a run succeeds when the robot's odometry puts it within the policy's arrival distance ({d:g} m) "
           "of its goal, given in its start frame; so the start pose must be right: place each robot within "
           "2 cm and 0.5 deg of its marks (a heading off by 1 deg moves the goal {shift:.2f} m on a {way:.2f} m "
           "way). final_distance in each trial record is that odometry distance; with --confirm a person's verdict "
           "is recorded beside it")  # fmt: skip


def key_problem(args) -> str | None:
    """The run's key checked before anything starts: a key file that cannot be used, or a URL that
    leaves this host without one, is refused with its reason. A usable one is handed to the drives
    as an absolute path, so they find it from any directory."""
    _, refused = run_key(None, args.lcm_url, no_auth=args.no_auth)
    if not refused and os.environ.get(KEY_VARIABLE):
        os.environ[KEY_VARIABLE] = str(Path(os.environ[KEY_VARIABLE]).resolve())
    return refused or None


def trial_summary(args, records: list[dict], runs: list[dict], layout: TrialLayout, task) -> dict:
    """summary.json: the rates over every robot run, both clocks, and how success was judged."""

    def mean(key: str) -> float | None:
        values = [r[key] for r in runs if key in r]
        return round(sum(values) / len(values), 3) if values else None

    verdicts = [r["confirmed_at_goal"] for r in runs if "confirmed_at_goal" in r]
    way = max(math.dist(r.start[:2], r.goal) for r in layout.robots)
    summary = {
        "trials": len(records), "robot_runs": len(runs), "mode": "sim" if args.sim else "robots",
        "realism": args.realism if args.sim else None,
        "success_rate": sum(r["outcome"] == "success" for r in runs) / len(runs) if runs else 0.0,
        "collision_rate": sum(r["outcome"] == "collision" for r in runs) / len(runs) if runs else 0.0,
        "timeout_rate": sum(r["outcome"] == "timeout" for r in runs) / len(runs) if runs else 0.0,
        # A drive that ended without an outcome (no observation, a crash): counted, never hidden.
        "error_rate": sum(r["outcome"] == "error" for r in runs) / len(runs) if runs else 0.0,
        "mean_time_to_goal_robot_s": mean("time_to_goal_robot_s"),
        "mean_time_to_goal_policy_s": mean("time_to_goal_policy_s"),
        "speed_scale_k": round(args.k, 4), "robot_model": args.model,
        "max_seconds": None if args.sim else args.max_seconds,
        "success_judged_by": VERDICT.format(d=task.arrival_distance, shift=way * math.pi / 180, way=way),
        "confirmed_success_rate": sum(verdicts) / len(verdicts) if verdicts else None,
        "policy": str(args.policy),
        "layout": layout.to_json(),
    }  # fmt: skip
    return summary


def flags_problem(args) -> str:
    """Why the flags of a trial cannot run one ("" when they can)."""
    if args.trials < 1 or args.out is None or args.reset_wait < 0:
        return "--trials must be >= 1, --reset-wait >= 0, and --out names where the records go"
    problem = key_problem(args)
    if problem:
        return problem
    if args.realism != "ideal" and not args.sim:
        return "--realism chooses the simulated robots: give --sim (real robots are real)"
    if args.confirm and args.sim:
        return "--confirm asks a person about real robots; in --sim odometry is the truth"
    return ""


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        task = load_policy(args.policy).task
    except PolicyError as exc:
        print(f"fgrl-field-trial: error: {exc}", file=sys.stderr)
        return 2
    layout = LAYOUTS[args.layout]
    if args.print_layout:
        print(json.dumps(layout.to_json(), indent=2) if args.json else layout.table(args.robots))
        return 0
    problem = flags_problem(args)
    if problem:
        print(f"fgrl-field-trial: error: {problem}", file=sys.stderr)
        return 2
    args.k = time_scale(PAPER, PROFILES[args.model])
    if args.max_seconds is None:
        args.max_seconds = default_max_seconds(task, args.k)
    args.out.mkdir(parents=True, exist_ok=True)
    bus_args = ["--lcm-url", args.lcm_url] if args.lcm_url else []
    sim = None
    if args.sim:
        sim = start_sim(
            lcm_url=args.lcm_url,
            prefix=args.prefix,
            stderr=subprocess.DEVNULL,
            extra_args=[*simulator_flags(task), *realism_flags(args.realism)],
        )
    else:
        print(
            f"fgrl-field-trial: the policy learned from fgrl-sim --rays-per-beam {task.rays_per_beam}: "
            f"each fgrl-bridge must run with --beam-model {beam_model(task.rays_per_beam)}",
            flush=True,
        )
    records = []
    try:
        for k in range(args.trials):
            if not args.sim and not args.yes:
                try:
                    input(f"trial {k + 1}/{args.trials}: put the robots at their starts, then press Enter ")
                except EOFError:  # no terminal to press Enter on (a pipe, a unit without stdin)
                    print("\nfgrl-field-trial: error: no one can press Enter here: give --yes (and --reset-wait)",
                          file=sys.stderr)  # fmt: skip
                    break
            elif not args.sim and k > 0:  # unattended, the robots are still where the last trial ended
                wait_for_reset(k + 1, args.trials, args.reset_wait)
            record = run_trial(args, k, layout, bus_args)
            if args.confirm:
                confirmed(record)
                atomic_write_text(args.out / f"trial-{k:02d}.json", json.dumps(record, indent=2) + "\n")
            records.append(record)
            outcomes = ", ".join(f"{n} {r['outcome']}" for n, r in record["robots"].items())
            print(f"trial {k + 1}/{args.trials}: {outcomes}", flush=True)
    except KeyboardInterrupt:
        print("\nfgrl-field-trial: interrupted; the trials so far are recorded", file=sys.stderr)
    finally:
        if sim:
            sim.stop()
    runs = [r for rec in records for r in rec["robots"].values()]
    summary = trial_summary(args, records, runs, layout, task)
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    robot_s, policy_s = summary["mean_time_to_goal_robot_s"], summary["mean_time_to_goal_policy_s"]
    times = (
        f"{robot_s:.2f} s on the robot's clock ({policy_s:.2f} s on the policy's, k {args.k:.2f})" if robot_s else "-"
    )
    print(f"success {summary['success_rate']:.0%} of {len(runs)} robot runs, mean time to goal {times}")
    if summary["error_rate"]:
        print(f"fgrl-field-trial: {summary['error_rate']:.0%} of the robot runs ended in an error; see the "
              f"trial records in {args.out}", file=sys.stderr)  # fmt: skip
    if runs and summary["error_rate"] == 1.0:
        return 1  # nothing was measured
    return 0 if len(records) == args.trials else 130


if __name__ == "__main__":
    sys.exit(main())
