#!/usr/bin/env python3
"""The navigator's tuning set: the concave layouts with a long detour, drawn where no record looks.

The navigator record (experiments/navigator) scores on the train stream's layouts of seeds
10000-10002. Tuning on those would make its figures a fit; this draws the layouts of the *eval*
stream at seeds 20000 + S instead, keeps those among the first --layouts of each concave scenario
whose detour (fgrl.scenarios.detour, as `fgrl-scenario detours` measures it) is --min-detour or
more, and runs MODEL of seed S on them, greedily, one episode each. Layouts and their detours are
cached in --cache. With --against, the episodes each side won that the other lost (the comparison
that counts on one set of episodes: most of a change's effect is which episodes flip).

    scripts/navigator-tuning.py 'navigator:experiments/paper-convex/seed-{s}/models/FL-TD3.pt' \\
        --json /tmp/base.json
    scripts/navigator-tuning.py 'navigator:experiments/paper-convex/seed-{s}/models/FL-TD3.pt' \\
        --set brake_from=1.0 --json /tmp/brake.json --against /tmp/base.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from fgrl.evaluation.runner import EVAL_PREFIX, Evaluator
from fgrl.experiment.comparisons import NO_WAY, cached_detours
from fgrl.files import atomic_write_text
from fgrl.navigator import Navigator
from fgrl.rl.policy import load_policy
from fgrl.scenarios import LayoutGenerator, resolve
from fgrl.sim.process import start_sim
from fgrl.task.config import simulator_flags
from fgrl.transport.buslock import claim
from fgrl.transport.netns import private_network_or_default

SCENARIOS = ("concave-walls", "concave-crosses", "concave-bays")
LAYOUT_SEED = 20000
STREAM = "eval"


def settings(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        out[key] = json.loads(value)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="a policy file or navigator:FILE; {s} stands for the seed")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--layouts", type=int, default=400, help="the first N layouts of each scenario and seed")
    parser.add_argument("--min-detour", type=float, default=1.5)
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a PlannerConfig setting for a navigator model (JSON value), repeatable")  # fmt: skip
    parser.add_argument("--cache", type=Path, default=Path("/tmp/fgrl-navigator-tuning"))
    parser.add_argument("--json", type=Path, help="every episode's outcome, here")
    parser.add_argument("--against", type=Path, help="another run's --json: the episodes that flipped")
    args = parser.parse_args()
    overrides = settings(args.set)
    results, started = [], time.monotonic()
    with private_network_or_default() as url:
        prefix, _lock = claim(EVAL_PREFIX, url, may_choose=True, holder="navigator-tuning")
        for s in (int(x) for x in args.seeds.split(",")):
            policy = load_policy(args.model.format(s=s))
            if overrides:
                if not isinstance(policy, Navigator):
                    parser.error("--set needs a navigator model")
                policy.config = replace(policy.config, **overrides)
            sim = start_sim(lcm_url=url, prefix=prefix, stderr=subprocess.DEVNULL,
                            extra_args=simulator_flags(policy.task))  # fmt: skip
            evaluator = Evaluator(worlds=16, lcm_url=url, prefix=prefix)
            try:
                every = cached_detours(args.cache / f"{STREAM}-{LAYOUT_SEED + s}.json", SCENARIOS, args.layouts,
                                       layout_seed=LAYOUT_SEED + s, stream=STREAM)  # fmt: skip
                for env in SCENARIOS:
                    ratios = every[env]
                    chosen = [i for i, r in enumerate(ratios) if args.min_detour <= r < NO_WAY]
                    gen = LayoutGenerator(resolve(env), seed=LAYOUT_SEED + s, stream=STREAM)
                    done = evaluator.run_layouts(policy, [gen.layout(i) for i in chosen])
                    results += [{"seed": s, "env": env, "layout": i, "detour": ratios[i], "outcome": e.outcome,
                                 "steps": e.steps} for i, e in zip(chosen, done, strict=True)]  # fmt: skip
            finally:
                evaluator.close()
                sim.stop()
    won = sum(r["outcome"] == "success" for r in results)
    count = {o: sum(r["outcome"] == o for r in results) for o in ("collision", "timeout")}
    wall, label = time.monotonic() - started, f"{args.model} {overrides}" if overrides else args.model
    print(f"{label}: {won}/{len(results)} won ({100 * won / len(results):.0f}%), "
          f"{count['collision']} collisions, {count['timeout']} timeouts, in {wall:.0f} s")  # fmt: skip
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=1) + "\n")
    if args.against:
        key = lambda r: (r["seed"], r["env"], r["layout"])  # noqa: E731
        other = {key(r): r["outcome"] == "success" for r in json.loads(args.against.read_text())}
        mine = {key(r): r["outcome"] == "success" for r in results}
        shared = mine.keys() & other.keys()
        print(f"against {args.against}: {sum(mine[k] and not other[k] for k in shared)} won here and lost there, "
              f"{sum(other[k] and not mine[k] for k in shared)} the other way, of {len(shared)} episodes")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
