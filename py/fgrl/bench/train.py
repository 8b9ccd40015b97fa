"""fgrl-bench train: how fast TD3 learns per second, and where a training step's time goes.

updates_per_s: TD3 updates per second (batch 256, 256-256 networks, one thread).
gemm_fraction: the update's FLOP rate over the rate of a large single-thread float32
  matrix product measured in the same run (the products' FLOPs counted from the layer
  sizes, only those the update computes: see update_flops).
env_step_overhead: the fraction of a training step (act, LCM round trip to fgrl-sim,
  observation, reward, replay insert, sample, update) spent outside the TD3 update,
  measured on a real training loop in env1.
"""

from __future__ import annotations

import subprocess
import time

import torch

from fgrl.nav.config import AgentConfig, TaskConfig, TD3Config
from fgrl.nav.td3 import TD3
from fgrl.netns import private_network_or_default
from fgrl.processes import start_sim


def mlp_flops(sizes: list[int], batch: int) -> float:
    return 2.0 * batch * sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True))


def update_flops(config: TD3Config, obs_dim: int = 28, act_dim: int = 2) -> float:
    """The matrix-product FLOPs one update computes, averaged over the policy delay: forward
    once; backward twice (weights' and inputs' gradients), except where an input gradient is
    not needed (an observation's) or only in part (Q1's, to the action alone)."""
    b, h = config.batch_size, list(config.hidden)
    actor = mlp_flops([obs_dim, *h, act_dim], b)
    critic = mlp_flops([obs_dim + act_dim, *h, 1], b)  # one of the two
    actor_first = mlp_flops([obs_dim, h[0]], b)
    critic_first = mlp_flops([obs_dim + act_dim, h[0]], b)
    per_update = actor + 2 * critic  # targets: actor and both critics, forward
    per_update += 2 * (3 * critic - critic_first)  # both critics, forward and backward
    # actor step: actor forward and backward; Q1 forward and its gradient to the action only
    q1_action_grad = mlp_flops([act_dim, h[0]], b) + mlp_flops([*h, 1], b)
    per_update += (3 * actor - actor_first + critic + q1_action_grad) / config.policy_delay
    return per_update


def gemm_rate(n: int = 2048, repeats: int = 8) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(2):
        a @ b
    t0 = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2.0 * n**3 * repeats / (time.perf_counter() - t0)


def measure_updates(config: TD3Config, seconds: float) -> float:
    task = TaskConfig()
    td3 = TD3(task.observation_size, 2, config, heading_index=task.heading_index if config.heading_features else None)
    b, n_obs = config.batch_size, task.observation_size
    batch = (
        torch.randn(b, n_obs),
        torch.rand(b, 2) * 2 - 1,
        torch.randn(b, 1),
        torch.randn(b, n_obs),
        torch.full((b, 1), config.gamma),
    )
    for _ in range(20):
        td3.update(*batch)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        td3.update(*batch)
        n += 1
    return n / (time.perf_counter() - t0)


def measure_overhead(steps: int, lcm_url: str | None) -> dict:
    from fgrl.nav.agent import Learner
    from fgrl.nav.env import NavEnv

    sim = start_sim(lcm_url=lcm_url, stderr=subprocess.DEVNULL)
    try:
        env = NavEnv("env1", robot="bench", lcm_url=lcm_url)
        config = AgentConfig(td3=TD3Config(warmup_steps=256))
        learner = Learner(env, config, None)
        td3, c = learner.td3, config.td3
        in_update = 0.0
        original = td3.update

        def timed(*a):
            nonlocal in_update
            t = time.perf_counter()
            out = original(*a)
            in_update += time.perf_counter() - t
            return out

        # Warm up past the random phase, then time whole episodes.
        while learner.total_steps < c.warmup_steps + 200:
            learner.run_episode()
        td3.update = timed
        start_steps, t0 = learner.total_steps, time.perf_counter()
        while learner.total_steps - start_steps < steps:
            learner.run_episode()
        total = time.perf_counter() - t0
        n = learner.total_steps - start_steps
        env.close()
    finally:
        sim.stop()
    return {
        "env_step_overhead": round(1.0 - in_update / total, 4),
        "training_steps_per_s": round(n / total, 1),
        "overhead_steps": n,
    }


def add_arguments(p) -> None:
    p.add_argument("--seconds", type=float, default=10.0, help="length of the update measurement")
    p.add_argument("--steps", type=int, default=2000, help="training steps of the overhead measurement")


def run(args) -> dict:
    torch.set_num_threads(1)
    config = TD3Config()
    flops = update_flops(config)
    gemm = gemm_rate()
    ups = measure_updates(config, args.seconds)
    gemm_after = gemm_rate()  # the machine may change pace: take the better of two
    out = {
        "updates_per_s": round(ups, 1),
        "update_ms": round(1e3 / ups, 3),
        "update_gflop": round(flops / 1e9, 4),
        "update_gflops": round(flops * ups / 1e9, 1),
        "gemm_gflops": round(max(gemm, gemm_after) / 1e9, 1),
        "gemm_fraction": round(flops * ups / max(gemm, gemm_after), 3),
        "threads": torch.get_num_threads(),
    }
    with private_network_or_default() as url:
        out.update(measure_overhead(args.steps, url))
    return out


def report(r: dict) -> list[str]:
    return [
        f"TD3 update (batch 256, 256-256, 1 thread): {r['updates_per_s']:.0f} updates/s ({r['update_ms']:.2f} ms), "
        f"{r['update_gflops']:.0f} GFLOP/s = {r['gemm_fraction']:.2f} of a large GEMM ({r['gemm_gflops']:.0f} GFLOP/s)",
        f"training loop in env1: {r['training_steps_per_s']:.0f} steps/s, "
        f"{r['env_step_overhead']:.1%} of the time outside the update",
    ]
