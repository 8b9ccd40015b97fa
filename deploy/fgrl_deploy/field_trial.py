"""fgrl-field-trial: the paper's two-robot trial (section 4.5), on real TurtleBot3s or in the simulator.

Two robots start facing each other at opposite ends of the arena; robot A's goal is the
upper-right corner, robot B's the lower-left one; four obstacles stand between them
(`--print-layout`: every position, to tape out on the floor; every record keeps it). One
fgrl-drive process per robot runs the trained policy; the goals
are handed to it in each robot's start frame (odometry frame of the trial's start).
Each trial writes OUT/trial-NN.json (per robot: outcome, steps, time to goal) and
OUT/trial-NN.lcmlog (the whole bus); OUT/summary.json holds the success, collision, timeout
and error rates (an error: a drive that ended without an outcome, its reason in the trial's
record) and the mean time to goal over all robot runs.

  fgrl-field-trial --sim --trials 3 --out trial-sim/
      (both robots in one simulated world, each a moving obstacle for the other; the shipped
      FGRL model, models/fgrl.pt, unless --policy names another)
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
from fgrl.sim.process import start_sim
from fgrl.sim.world import Arena, RobotStart, WorldSpec, reset_message
from fgrl.task.config import simulator_flags
from fgrl.transport import channels
from fgrl_deploy.bridge import beam_model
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
        help="the trained (global) policy file, or a classical controller (classical:dwa, classical:tangent-bug) "
        f"(default: the shipped FGRL model, {shipped_model()})",
    )
    p.add_argument("--robots", nargs=2, default=["tb3_0", "tb3_1"], metavar=("A", "B"), help="robot names on the bus")
    p.add_argument("--trials", type=int, default=20, help="number of trials (default: 20, as the paper)")
    p.add_argument("--out", type=Path, default=None, help="directory for the trial records and bus logs (required "
                   "unless --print-layout)")  # fmt: skip
    p.add_argument("--sim", action="store_true", help="run the trial in fgrl-sim instead of on robots")
    p.add_argument("--layout", choices=sorted(LAYOUTS), default="wide",
                   help="the arena, starts, goals and obstacles (fgrl_deploy.trial_layout; --print-layout shows them; "
                   "default: wide, the 10 m training arena)")  # fmt: skip
    p.add_argument(
        "--print-layout",
        action="store_true",
        help="print the layout as a table to tape out on the floor (with --json, as JSON) and exit",
    )
    p.add_argument("--json", action="store_true", help="with --print-layout: JSON instead of the table")
    p.add_argument("--max-steps", type=int, default=None, help="sim: steps before a timeout (default: the policy's)")
    p.add_argument("--max-seconds", type=float, default=120.0, help="robots: seconds before a timeout (default: 120)")
    p.add_argument("--yes", action="store_true", help="robots: do not wait for Enter between trials")
    p.add_argument("--prefix", default=channels.DEFAULT_PREFIX)
    p.add_argument("--lcm-url", default=None)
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
            r["time_to_goal_s"] = r["robot_time_s"] if args.sim else r["wall_s"]
    record = {"trial": k, "robots": results, "log": log_path.name, "layout": layout.to_json()}
    atomic_write_text(args.out / f"trial-{k:02d}.json", json.dumps(record, indent=2) + "\n")
    return record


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
    if args.trials < 1 or args.out is None:
        print("fgrl-field-trial: error: --trials must be >= 1, and --out names where the records go", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    bus_args = ["--lcm-url", args.lcm_url] if args.lcm_url else []
    sim = None
    if args.sim:
        sim = start_sim(
            lcm_url=args.lcm_url,
            prefix=args.prefix,
            stderr=subprocess.DEVNULL,
            extra_args=list(simulator_flags(task)),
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
                input(f"trial {k + 1}/{args.trials}: put the robots at their starts, then press Enter ")
            record = run_trial(args, k, layout, bus_args)
            records.append(record)
            outcomes = ", ".join(f"{n} {r['outcome']}" for n, r in record["robots"].items())
            print(f"trial {k + 1}/{args.trials}: {outcomes}", flush=True)
    except KeyboardInterrupt:
        print("\nfgrl-field-trial: interrupted; the trials so far are recorded", file=sys.stderr)
    finally:
        if sim:
            sim.stop()
    runs = [r for rec in records for r in rec["robots"].values()]
    times = [r["time_to_goal_s"] for r in runs if "time_to_goal_s" in r]
    summary = {
        "trials": len(records), "robot_runs": len(runs), "mode": "sim" if args.sim else "robots",
        "success_rate": sum(r["outcome"] == "success" for r in runs) / len(runs) if runs else 0.0,
        "collision_rate": sum(r["outcome"] == "collision" for r in runs) / len(runs) if runs else 0.0,
        "timeout_rate": sum(r["outcome"] == "timeout" for r in runs) / len(runs) if runs else 0.0,
        # A drive that ended without an outcome (no observation, a crash): counted, never hidden.
        "error_rate": sum(r["outcome"] == "error" for r in runs) / len(runs) if runs else 0.0,
        "mean_time_to_goal_s": sum(times) / len(times) if times else None,
        "policy": str(args.policy),
        "layout": layout.to_json(),
    }  # fmt: skip
    atomic_write_text(args.out / "summary.json", json.dumps(summary, indent=2) + "\n")
    mean = f"{summary['mean_time_to_goal_s']:.2f} s" if times else "-"
    print(f"success {summary['success_rate']:.0%} of {len(runs)} robot runs, mean time to goal {mean}")
    if summary["error_rate"]:
        print(f"fgrl-field-trial: {summary['error_rate']:.0%} of the robot runs ended in an error; see the "
              f"trial records in {args.out}", file=sys.stderr)  # fmt: skip
    return 0 if len(records) == args.trials else 130


if __name__ == "__main__":
    sys.exit(main())
