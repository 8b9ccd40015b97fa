"""One navigator decision's cost on one core, in fgrl-sim's episodes: the planner (its grid of what
was seen, the shortest-way tree, the waypoint) and the learned policy on onnxruntime, what a robot
without torch runs (--policy: models/navigator.onnx, the shipped default; navigator:models/fgrl.onnx
for the figures before it).

The navigator decides in --episodes episodes of each of --envs (layout seed 0 of the eval stream),
one robot at a time, as a drive does; each decide() is timed whole. The planner's cost grows with
what it has seen and with a new sighting (the tree is made again), so the figures are of real
episodes rather than of made-up scans. Target: a decision under 5 ms.
"""

from __future__ import annotations

import subprocess
import time

import numpy as np

from fgrl.evaluation.runner import EVAL_PREFIX, Evaluator
from fgrl.navigator import Navigator, wrapping
from fgrl.paths import in_repository, shipped_model
from fgrl.rl.policy import load_policy
from fgrl.sim.process import start_sim
from fgrl.transport.netns import private_network_or_default


def add_arguments(p) -> None:
    p.add_argument("--envs", default="concave-bays,env6", help="scenarios (default: concave-bays,env6)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per scenario (default: 10)")
    p.add_argument("--policy", default=str(shipped_model("navigator.onnx")),
                   help="a policy that drives as the navigator (default: models/navigator.onnx)")  # fmt: skip


class Timed:
    """A policy whose every decide() is timed."""

    def __init__(self, policy) -> None:
        self.policy, self.task, self.meta = policy, policy.task, policy.meta
        self.seconds: list[float] = []

    def begin(self):
        return self.policy.begin()

    def decide(self, percepts, states):
        t = time.perf_counter()
        actions = self.policy.decide(percepts, states)
        self.seconds.append(time.perf_counter() - t)
        return actions


def run(args) -> dict:
    policy = load_policy(args.policy)
    if not isinstance(policy, Navigator):
        raise ValueError(f"{args.policy} does not drive as the navigator (give navigator:{args.policy})")
    timed = Timed(policy)
    envs = [e for e in args.envs.split(",") if e]
    with private_network_or_default() as url:
        sim = start_sim(lcm_url=url, prefix=EVAL_PREFIX, stderr=subprocess.DEVNULL)
        evaluator = Evaluator(worlds=1, lcm_url=url)
        try:
            outcomes = [r.outcome for env in envs for r in evaluator.run(timed, env, episodes=args.episodes, seed=0)]
        finally:
            evaluator.close()
            sim.stop()
    ms = np.array(timed.seconds) * 1e3
    model = args.policy if wrapping(args.policy) else in_repository(args.policy)
    return {"model": model, "envs": envs, "episodes": len(outcomes),
            "successes": outcomes.count("success"), "decisions": int(ms.size),
            "mean_ms": round(float(ms.mean()), 3), "median_ms": round(float(np.median(ms)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3), "max_ms": round(float(ms.max()), 3)}  # fmt: skip


def report(r: dict) -> list[str]:
    return [
        f"{r['model']}: {r['decisions']} decisions in {r['episodes']} episodes of {', '.join(r['envs'])} "
        f"({r['successes']} reached the goal)",
        f"per decision: mean {r['mean_ms']} ms, median {r['median_ms']} ms, p99 {r['p99_ms']} ms, max {r['max_ms']} ms",
    ]
