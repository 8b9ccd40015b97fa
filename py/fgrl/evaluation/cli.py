"""fgrl-eval: greedy evaluation of trained policies, as in the paper's section 4.1.

Each MODEL (a policy file, an agent's checkpoint.pt, a Stable-Baselines3 TD3, DDPG or SAC model
zip trained on fgrl/Navigation-v0 with its default options, or a run or agent directory holding
policy.pt or global-policy.pt) runs N episodes in each environment. Episode i of an environment
is the same layout for every model at a given --seed, so models are compared on
identical episodes. Reports success, collision and timeout rates and the average
steps of successful episodes, as a table and, with --json, as
{model: {env: {success_rate, collision_rate, timeout_rate, avg_success_steps, episodes,
success_rate_95ci, outcomes, layout_seed}}}, outcomes being one letter per episode in
episode order (s success, c collision, t timeout): two models' outcomes pair up episode by
episode, and episode i was layout i of layout_seed (fgrl-scenario detours reads them so).

fgrl-eval starts its own simulator (in a private network namespace when it may),
so it never disturbs a training on the same machine, with the LiDAR model each policy
file records (fgrl-sim --rays-per-beam; one simulator per model among the policies).
With --realism lds01 the simulator is a TurtleBot3 Burger with an LDS-01 (fgrl-sim --help):
the episodes are the same layouts, judged as the robot would judge them, from its own scan
and odometry (a contact counts too), so a model's ideal and lds01 figures pair up.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from fgrl.classical import is_classical
from fgrl.evaluation.runner import EVAL_PREFIX, Evaluator, summarize, wilson_interval
from fgrl.files import atomic_write_text
from fgrl.logs.render import Episode, render_png
from fgrl.navigator import wrapping
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.scenarios import DEFAULT_SET, ScenarioError, expand, resolve
from fgrl.scenarios.detour import ratio_of, way_with_refinement
from fgrl.scenarios.generator import STREAMS
from fgrl.sim.process import REALISM_PARTS, REALISMS, realism_flags, realism_name, start_sim
from fgrl.task.config import simulator_flags
from fgrl.task.observation import SensorMismatch
from fgrl.transport.buslock import PrefixTaken, claim
from fgrl.transport.netns import private_network_or_default


def find_policy(path: Path) -> Path:
    """A policy file, or the policy inside a run directory (global first, then an agent's); a
    classical controller's name as it is; navigator:MODEL (alone:MODEL) with MODEL's found."""
    if wrapped := wrapping(path):
        prefix, inner = wrapped
        return Path(prefix + str(find_policy(Path(inner))))
    if path.is_file() or is_classical(path):
        return path
    for candidate in ("global-policy.pt", "aggregator/global-policy.pt", "policy.pt", "agent0/policy.pt"):
        if (path / candidate).is_file():
            return path / candidate
    raise PolicyError(f"{path}: no policy file there (policy.pt, global-policy.pt or aggregator/global-policy.pt)")


def training_overlap(policies: dict, envs: list[str], stream: str, seed: int) -> list[str]:
    """Each model whose file says it trained on the layouts this evaluation would draw: the same
    stream and seed, in one of its scenarios. A file that does not say (a Stable-Baselines3 zip, a
    policy from before files said) cannot be checked."""
    found = []
    for name, policy in policies.items():
        trained = policy.meta.get("training_layouts") or {}
        scenarios = [e for e in envs if e in trained.get("scenarios", [])]
        if trained.get("stream") == stream and seed in trained.get("seeds", []) and scenarios:
            found.append(f"{name} trained on {', '.join(scenarios)} layouts of the {stream} stream's seed {seed}")
    return found


def model_name(path: Path, taken: set[str]) -> str:
    """The file's stem; for the generic names policy.pt and global-policy.pt, with its directory;
    a classical controller's name as it is; navigator:MODEL's (alone:MODEL's), the prefix and MODEL's name."""
    if wrapped := wrapping(path):
        prefix, inner = wrapped
        return _unique(prefix + model_name(Path(inner), set()), taken)
    generic = path.stem in ("policy", "global-policy") and path.parent.name
    name = str(path) if is_classical(path) else f"{path.parent.name}/{path.stem}" if generic else path.stem
    return _unique(name, taken)


def _unique(name: str, taken: set[str]) -> str:
    base, k = name, 1
    while name in taken:
        k += 1
        name = f"{base}#{k}"
    return name


def table(results: dict) -> str:
    envs = list(next(iter(results.values())))
    width = max(10, *(len(m) for m in results))
    lines = []
    for env in envs:
        lines.append(f"\n{env}: {'model':{width}s} {'success':>8s} {'collision':>9s} {'timeout':>8s} {'avg steps':>9s}")
        for model, per_env in results.items():
            r = per_env[env]
            steps = f"{r['avg_success_steps']:.0f}" if r["avg_success_steps"] is not None else "-"
            lines.append(
                f"{'':{len(env) + 1}s} {model:{width}s} {r['success_rate']:8.0%} {r['collision_rate']:9.0%} "
                f"{r['timeout_rate']:8.0%} {steps:>9s}"
            )
    return "\n".join(lines).lstrip("\n")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fgrl-eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("models", nargs="+", type=Path, metavar="MODEL",
                   help="policy files, run directories, classical:dwa, classical:tangent-bug, navigator:MODEL "
                   "(MODEL sent along the navigator's planned way, docs/navigator.md), or alone:MODEL (the "
                   "learned policy of a MODEL that drives as the navigator without it)")  # fmt: skip
    p.add_argument("--envs", default=DEFAULT_SET,
                   help="scenarios, comma-separated: shipped names, files, or a set, all of its scenarios "
                        f"(fgrl-scenario list; default: {DEFAULT_SET}, env1-env6)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=100, help="episodes per model and environment (default: 100)")
    p.add_argument("--seed", type=int, default=0, help="layout seed; the same for every model (default: 0)")
    p.add_argument("--stream", choices=STREAMS, default="eval",
                   help="layout stream: eval, which no training environment draws from, or train, the training "
                   "environments' (to score a model on a training run's own layouts, or a record drawn before "
                   "streams existed; default: eval)")  # fmt: skip
    p.add_argument(
        "--on-training-layouts",
        action="store_true",
        help="evaluate even where a model's file says it trained on these layouts (refused otherwise)",
    )
    p.add_argument("--realism", choices=REALISMS, default="ideal",
                   help="the simulated robot: ideal (the simulator the policies trained in) or lds01 (a "
                   "Burger with an LDS-01: its turning scan, range error, command delay, wheel speeds; "
                   "default: ideal)")  # fmt: skip
    p.add_argument("--realism-without", default="", metavar="PART,...",
                   help=f"leave parts out of --realism, to see what each costs: {', '.join(REALISM_PARTS)} "
                   "(fgrl-sim --help says what each is)")  # fmt: skip
    p.add_argument("--worlds", type=int, default=16, help="episodes run at once (default: 16)")
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the policy's, 1000)")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    p.add_argument("--render", type=Path, default=None, metavar="DIR", help="write PNGs of chosen episodes here")
    p.add_argument("--render-episodes", default="0,1,2", help="episode indices to render (default: 0,1,2)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 1 or args.worlds < 1:
        print("fgrl-eval: error: --episodes and --worlds must be >= 1", file=sys.stderr)
        return 2
    try:
        args.without = tuple(part for part in args.realism_without.split(",") if part)
        realism = realism_flags(args.realism, args.without)
        envs = expand(args.envs, trained=False)
        paths = [find_policy(m) for m in args.models]
        policies, taken = {}, set()
        for path in paths:
            name = model_name(path, taken)
            taken.add(name)
            policies[name] = load_policy(path)
        render = {int(x) for x in args.render_episodes.split(",") if x.strip()} if args.render else set()
        overlap = [] if args.on_training_layouts else training_overlap(policies, envs, args.stream, args.seed)
        if overlap:
            raise ValueError(f"{'; '.join(overlap)}: scores there say how well it remembers, not how well it "
                             "navigates. Evaluate on the eval stream (the default), another --seed, or give "
                             "--on-training-layouts")  # fmt: skip
    except (ScenarioError, PolicyError, ValueError) as exc:
        print(f"fgrl-eval: error: {exc}", file=sys.stderr)
        return 2
    results: dict[str, dict[str, dict]] = {name: {} for name in policies}
    started = time.monotonic()
    # One simulator per LiDAR among the policies: each sees the scans it was trained on.
    by_sensor: dict[tuple[str, ...], list[str]] = {}
    for name, policy in policies.items():
        by_sensor.setdefault(simulator_flags(policy.task), []).append(name)
    with private_network_or_default() as url:
        try:  # another fgrl-eval on this bus must not hear this one's robots
            prefix, _lock = claim(EVAL_PREFIX, url, may_choose=True, holder=f"fgrl-eval (pid {os.getpid()})")
        except PrefixTaken as exc:
            print(f"fgrl-eval: error: {exc}", file=sys.stderr)
            return 2
        for sensor, names in by_sensor.items():
            sim = start_sim(lcm_url=url, prefix=prefix, stderr=subprocess.DEVNULL,
                            extra_args=[*sensor, *realism])  # fmt: skip
            evaluator = Evaluator(worlds=args.worlds, lcm_url=url, prefix=prefix)
            try:
                for name in names:
                    results[name] = _evaluate(evaluator, name, policies[name], envs, args, render, started)
            except SensorMismatch as exc:  # a simulator started for another sensor than the policy's
                print(f"fgrl-eval: error: {exc}", file=sys.stderr)
                return 2
            finally:
                evaluator.close()
                sim.stop()
    print(table(results))
    wall = time.monotonic() - started
    print(f"\n{len(policies)} model(s) x {len(envs)} environment(s) x {args.episodes} episodes in {wall:.0f} s")
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=2) + "\n")
    return 0


def _evaluate(evaluator: Evaluator, name: str, policy, envs: list[str], args, render: set[int], started: float):
    """One model in every environment: {env: summary}."""
    task = policy.task
    if args.max_steps:
        task = replace(task, max_steps=args.max_steps)
    out = {}
    for env in envs:

        def progress(done, total, env=env):
            if not args.quiet and sys.stderr.isatty():
                print(f"\r{name} {env}: {done}/{total}", end="", file=sys.stderr, flush=True)

        episodes = evaluator.run(
            policy,
            env,
            episodes=args.episodes,
            seed=args.seed,
            stream=args.stream,
            task=task,
            record=render,
            progress=progress,
        )
        summary = summarize(episodes)
        low, high = wilson_interval(round(summary["success_rate"] * args.episodes), args.episodes)
        summary["success_rate_95ci"] = [round(low, 3), round(high, 3)]
        summary["layout_seed"] = args.seed  # episode i was layout i of this seed (fgrl-scenario detours)
        summary["layout_stream"] = args.stream
        summary["realism"] = realism_name(args.realism, args.without)
        out[env] = summary
        if not args.quiet:
            print(
                f"\r{name} {env}: success {summary['success_rate']:.0%} [{time.monotonic() - started:.0f} s]          ",
                file=sys.stderr,
                flush=True,
            )
        if args.render:
            _render(args.render, name, env, [e for e in episodes if e.index in render])
    return out


def _render(directory: Path, model: str, env: str, episodes) -> None:
    """Each episode's track over its layout, with the layout's shortest way to the goal dashed
    (fgrl.scenarios.detour): a failure beside the way it missed."""

    clearance = resolve(env).path_clearance
    directory.mkdir(parents=True, exist_ok=True)
    for e in episodes:
        reset = e.layout.reset(robot="eval", episode_id=e.index)
        ep = Episode("eval", reset, e.layout.goal, poses=e.poses, scans=e.scans)
        out = directory / f"{model.replace('/', '_').replace(':', '-')}-{env}-ep{e.index}.png"
        length, way = way_with_refinement(e.layout, clearance)
        detour = f"detour {ratio_of(e.layout, length):.2f}" if way is not None else f"no way at {clearance:g} m"
        title = f"{model}, {env} episode {e.index}: {e.outcome} in {e.steps} steps\n({detour}: shortest way dashed)"
        render_png(ep, out, title=title, way=way)


if __name__ == "__main__":
    sys.exit(main())
