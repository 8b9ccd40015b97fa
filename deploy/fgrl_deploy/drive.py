"""fgrl-drive: one trained policy driving one robot to one goal, over LCM.

Two clocks. Lockstep (fgrl-sim's default): wait for the robot's next observation, act,
send the command that answers it. Realtime (`--clock realtime`: a real robot behind
fgrl-bridge, or fgrl-sim --clock realtime): decide at the period the policy was trained
with (its file records it: 0.1 s for 3 steps of 1/30 s), each time on the newest
observation, whatever the LiDAR's own rate (an LDS turns at 5 Hz); an observation that
arrived more than --max-scan-age ago (two LDS turns) is never acted on: the command is
zero until a fresh one comes (the bridge refuses commands on its own too). The goal is given
in the robot's start frame (metres forward, metres to the left of where it stands when
the drive begins), so odometry that did not start at zero does not matter. The drive
ends on arrival, collision or timeout and prints one JSON line with the outcome (after a
first line {"ready": true} once it listens); with
--hold it then keeps answering with zero velocity (a lockstep world with other robots
must keep stepping) until SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from dataclasses import replace

from fgrl.paths import shipped_model
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.sim.client import SimClient, SimulatorSilent
from fgrl.task.episode import Episode
from fgrl.task.observation import SensorMismatch, action_to_velocity, goal_polar
from fgrl.transport import channels
from fgrl.transport.auth import KEY_VARIABLE, AuthError, key_from_environment

RESEND_S = 0.5  # lockstep: seconds before an unanswered command is sent again (UDP may lose it)


def start_frame_goal(start: tuple[float, float, float], local: tuple[float, float]) -> tuple[float, float]:
    """A goal given in the start frame (forward, left) in the odometry frame."""
    x0, y0, yaw0 = start
    c, s = math.cos(yaw0), math.sin(yaw0)
    return x0 + c * local[0] - s * local[1], y0 + s * local[0] + c * local[1]


def decide(policy, episode: Episode, obs, memory):
    """The policy's action for this robot now (its memory carried from the episode's begin())."""
    return policy.decide([episode.percept(obs)], [memory])[0]


def drive_lockstep(client, policy, task, goal, o, args, stopping):
    """One command per observation, a decision every `decision_steps` of them (as in training)."""
    started, outcome = time.monotonic(), None
    every = args.decision_steps or task.decision_steps
    episode = Episode(goal, task)  # the policy's input (with its past decisions), and the outcome
    obs, held, memory = episode.begin(o), 0, policy.begin()
    while not stopping() and outcome is None:
        if held == 0:
            command, held = action_to_velocity(decide(policy, episode, obs, memory), task), every
        o = client.step(*command)  # re-sends a command the bus lost: the world waits for every robot's
        held -= 1
        step = episode.advance(o, command, stepped=1, decision_ends=held == 0)
        obs, outcome = step.obs, step.outcome
        if outcome is None and args.max_seconds and time.monotonic() - started > args.max_seconds:
            outcome = "timeout"
    return o, episode.steps, outcome


def drive_realtime(client, policy, task, goal, o, args, stopping):
    """A decision every decision period on the newest observation; none on a stale one (zero instead)."""
    period = (args.decision_steps or task.decision_steps) * task.step_s  # the policy's decision period
    started = arrived = next_decision = time.monotonic()
    episode, outcome, memory = Episode(goal, task), None, policy.begin()
    command = None
    while not stopping() and outcome is None:
        try:
            o, arrived = client.observe(timeout_s=max(0.001, next_decision - time.monotonic())), time.monotonic()
        except SimulatorSilent:
            pass
        now = time.monotonic()
        if now < next_decision:
            continue
        next_decision = max(next_decision + period, now)  # a late decision is not made up twice
        if now - arrived > args.observation_timeout:
            raise SimulatorSilent(f"no observation of {client.robot} for {now - arrived:.1f} s")
        if now - arrived > args.max_scan_age:
            client.send_command(0.0, 0.0)  # never act on what the robot saw that long ago
            continue
        if command is None:  # the first decision: the episode begins with the newest observation
            episode.begin(o)
        step = episode.advance(o, command or (0.0, 0.0), stepped=task.decision_steps, decision_ends=True)
        obs, outcome = step.obs, step.outcome  # steps counted in the paper's steps, as in training
        if outcome is None and args.max_seconds and now - started > args.max_seconds:
            outcome = "timeout"
        if outcome is None:
            command = action_to_velocity(decide(policy, episode, obs, memory), task)
            client.send_command(*command)
    return o, episode.steps, outcome


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgrl-drive", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--robot", required=True)
    p.add_argument("--policy", default=str(shipped_model()),
                   help="a policy file (policy.pt, global-policy.pt), a classical controller (classical:dwa, "
                   "classical:tangent-bug) or navigator:POLICY (docs/navigator.md; default: the shipped "
                   f"navigator, {shipped_model()}; {shipped_model('fgrl.pt')} for the paper's FGRL alone)")  # fmt: skip
    p.add_argument("--goal", type=float, nargs=2, required=True, metavar=("FORWARD", "LEFT"), help="[m], start frame")
    p.add_argument("--prefix", default=channels.DEFAULT_PREFIX)
    p.add_argument("--lcm-url", default=None)
    p.add_argument("--max-steps", type=int, default=None, help="timeout in steps (default: the policy's)")
    p.add_argument("--max-seconds", type=float, default=None, help="timeout in wall seconds (real robots)")
    p.add_argument("--observation-timeout", type=float, default=2.0, help="seconds without an observation: error")
    p.add_argument("--start-timeout", type=float, default=30.0, help="seconds to wait for the first observation")
    p.add_argument(
        "--decision-steps",
        type=int,
        default=None,
        help="steps per decision (default: the policy's; with --clock realtime the period is this many of the "
        "policy's steps)",
    )
    p.add_argument(
        "--clock",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="lockstep: one command per observation (fgrl-sim's default); realtime: decide every decision "
        "period of the policy on the newest observation (real robots)",
    )
    p.add_argument(
        "--max-scan-age",
        type=float,
        default=0.4,
        help="realtime: never act on an observation older than this [s] (default: 0.4, two LDS turns)",
    )
    p.add_argument("--hold", action="store_true", help="after the outcome, answer with zero velocity until SIGTERM")
    p.add_argument("--step-s", type=float, default=1 / 30, help="simulated seconds per step (for time to goal)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        policy = load_policy(args.policy)
    except PolicyError as exc:
        print(f"fgrl-drive: error: {exc}", file=sys.stderr)
        return 2
    task = replace(policy.task, max_steps=args.max_steps) if args.max_steps else policy.task
    if args.clock == "realtime" and not args.max_steps:
        task = replace(task, max_steps=2**62)  # a robot's time is wall time: --max-seconds
    stopping = False

    def stop(*_):
        nonlocal stopping
        stopping = True

    try:  # a key file that cannot be used is said in words, before anything listens
        key_from_environment()
    except AuthError as exc:
        print(f"fgrl-drive: error: {KEY_VARIABLE}: {exc}", file=sys.stderr)
        return 2
    for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, stop)  # ends the loop; the finally below sends zero
    # Lockstep: a command the bus lost is sent again every RESEND_S until --observation-timeout.
    client = SimClient(
        args.robot, lcm_url=args.lcm_url, prefix=args.prefix, timeout_s=RESEND_S,
        retries=max(1, math.ceil(args.observation_timeout / RESEND_S)),
    )  # fmt: skip
    print(json.dumps({"robot": args.robot, "ready": True}), flush=True)  # subscribed: a world may start
    try:
        o = client.observe(timeout_s=args.start_timeout)
        goal = start_frame_goal((o.x, o.y, o.yaw), tuple(args.goal))
        started, first_utime = time.monotonic(), o.utime
        loop = drive_realtime if args.clock == "realtime" else drive_lockstep
        o, steps, outcome = loop(client, policy, task, goal, o, args, lambda: stopping)
        if outcome is None:
            return 130
        result = {
            "robot": args.robot, "outcome": outcome, "steps": steps,
            "wall_s": round(time.monotonic() - started, 3),
            "robot_time_s": round((o.utime - first_utime) / 1e6, 3),
            "final_distance": round(goal_polar(o.x, o.y, o.yaw, goal)[0], 3),
        }  # fmt: skip
        print(json.dumps(result), flush=True)
        while args.hold and not stopping:
            client.send_command(0.0, 0.0)
            try:
                client.observe(timeout_s=0.2)
            except SimulatorSilent:
                pass
        return 0
    except SensorMismatch as exc:
        print(f"fgrl-drive: error: {exc}", file=sys.stderr)
        return 2
    except SimulatorSilent as exc:
        print(f"fgrl-drive: error: {exc}", file=sys.stderr)
        return 3
    finally:
        try:
            client.send_command(0.0, 0.0)
        except RuntimeError:
            pass
        client.close()


if __name__ == "__main__":
    sys.exit(main())
