"""fgrl-bench train: how fast TD3 learns per second, and where a training step's time goes.

updates_per_s: TD3 updates per second (batch 256, 256-256 networks, one thread).
gemm_fraction: the update's FLOP rate over the rate of a large single-thread float32
  matrix product measured in the same run (the products' FLOPs counted from the layer
  sizes, only those the update computes: see update_flops).
gemm_ceiling: the same FLOPs over the time of the update's matrix products alone (recorded
  from a real update, replayed back to back): what gemm_fraction would be if everything
  between the products (Adam, ReLU masks, bias sums, Python) took no time.
optimiser_ms, gemm_bound: the two Adam steps and the targets' soft update of one update,
  timed alone on warm caches (a lower bound of what they cost inside an update), and the
  gemm_fraction of an update that were its products and those steps and nothing else.
env_step_overhead: the fraction of a training step (act, LCM round trip to fgrl-sim,
  observation, reward, replay insert, sample, update) spent outside the TD3 update,
  measured on a real training loop in env1. sample_fraction: the share of it that is the
  learner's drawing (and augmenting) of the replay batch, which is learning, not the
  environment; env_overhead_without_sampling leaves it out.
"""

from __future__ import annotations

import subprocess
import time

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from fgrl.agent.config import AgentConfig
from fgrl.agent.learner import Learner
from fgrl.rl.config import TD3Config
from fgrl.rl.td3 import TD3
from fgrl.sim.process import start_sim
from fgrl.task.config import TaskConfig
from fgrl.task.env import NavEnv
from fgrl.transport.netns import private_network_or_default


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


_PRODUCTS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default,
             torch.ops.aten.baddbmm.default}  # fmt: skip


class _RecordProducts(TorchDispatchMode):
    """Every matrix product that runs inside it, with its arguments (to replay them)."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func in _PRODUCTS:
            self.calls.append((func, args, kwargs or {}))
        return func(*args, **(kwargs or {}))


def _bench_td3(config: TD3Config) -> tuple[TD3, tuple]:
    task = TaskConfig()
    td3 = TD3(task.observation_size, 2, config)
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
    return td3, batch


def measure_updates(config: TD3Config, seconds: float) -> float:
    """Updates per second at the machine's best pace: the best of one-second stretches (this
    VM's pace changes from one second to the next; the GEMM and products figures are bests too)."""
    td3, batch = _bench_td3(config)
    best, start = 0.0, time.perf_counter()
    while time.perf_counter() - start < seconds or best == 0.0:
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < min(1.0, seconds):
            td3.update(*batch)
            n += 1
        best = max(best, n / (time.perf_counter() - t0))
    return best


def measure_products(config: TD3Config, repeats: int = 100) -> float:
    """Seconds per update of the update's matrix products alone: the products of policy_delay
    updates (one with the actor's step), recorded and replayed back to back."""
    td3, batch = _bench_td3(config)
    with _RecordProducts() as record:
        for _ in range(config.policy_delay):
            td3.update(*batch)
    calls = record.calls

    def replay(n: int) -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            for func, args, kwargs in calls:
                func(*args, **kwargs)
        return (time.perf_counter() - t0) / (n * config.policy_delay)

    replay(10)
    return min(replay(repeats) for _ in range(3))


def measure_optimiser(config: TD3Config, repeats: int = 300) -> float:
    """Seconds per update of the memory-bound steps every TD3 update must take besides its
    products: the critics' Adam step, and every policy_delay-th the actor's and the targets'
    soft update, each timed alone and back to back (warm caches: their least cost)."""
    td3, _ = _bench_td3(config)

    def critic() -> None:
        td3.critic_opt.step()

    def actor_and_targets() -> None:
        td3.actor_opt.step()
        td3.soft_update_targets()  # the update's own code, not a copy of it

    def best(f) -> float:
        for _ in range(20):
            f()
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(repeats):
                f()
            times.append((time.perf_counter() - t0) / repeats)
        return min(times)

    return best(critic) + best(actor_and_targets) / config.policy_delay


def measure_overhead(steps: int, lcm_url: str | None) -> dict:

    sim = start_sim(lcm_url=lcm_url, stderr=subprocess.DEVNULL)
    try:
        env = NavEnv("env1", robot="bench", lcm_url=lcm_url, layout_seed=0)
        config = AgentConfig(td3=TD3Config(warmup_steps=256))
        learner = Learner(env, config, None)
        td3 = learner.td3
        spent = {"update": 0.0, "sample": 0.0}

        def timed(name, f):
            def run(*a):
                t = time.perf_counter()
                out = f(*a)
                spent[name] += time.perf_counter() - t
                return out

            return run

        # Warm up past the random phase and into updating (the buffer must hold a batch of
        # decisions first), then time whole episodes.
        while learner.td3.updates < 100:
            learner.run_episode()
        td3.update = timed("update", td3.update)
        learner.sample = timed("sample", learner.sample)
        start_steps, t0 = learner.total_steps, time.perf_counter()
        while learner.total_steps - start_steps < steps:
            learner.run_episode()
        total = time.perf_counter() - t0
        n = learner.total_steps - start_steps
        env.close()
    finally:
        sim.stop()
    return {
        "env_step_overhead": round(1.0 - spent["update"] / total, 4),
        "sample_fraction": round(spent["sample"] / total, 4),
        "env_overhead_without_sampling": round(1.0 - (spent["update"] + spent["sample"]) / total, 4),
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
    products_s = measure_products(config)
    optimiser_s = measure_optimiser(config)
    gemm = max(gemm, gemm_rate())  # the machine may change pace: take the better of two
    out = {
        "updates_per_s": round(ups, 1),
        "update_ms": round(1e3 / ups, 3),
        "update_gflop": round(flops / 1e9, 4),
        "update_gflops": round(flops * ups / 1e9, 1),
        "gemm_gflops": round(gemm / 1e9, 1),
        "gemm_fraction": round(flops * ups / gemm, 3),
        "products_ms": round(products_s * 1e3, 3),
        "gemm_ceiling": round(flops / products_s / gemm, 3),
        "optimiser_ms": round(optimiser_s * 1e3, 3),
        "gemm_bound": round(flops / (products_s + optimiser_s) / gemm, 3),
        "threads": torch.get_num_threads(),
    }
    with private_network_or_default() as url:
        out.update(measure_overhead(args.steps, url))
    return out


def report(r: dict) -> list[str]:
    return [
        f"TD3 update (batch 256, 256-256, 1 thread): {r['updates_per_s']:.0f} updates/s ({r['update_ms']:.2f} ms), "
        f"{r['update_gflops']:.0f} GFLOP/s = {r['gemm_fraction']:.2f} of a large GEMM ({r['gemm_gflops']:.0f} GFLOP/s)",
        f"the update's matrix products alone: {r['products_ms']:.2f} ms = {r['gemm_ceiling']:.2f} of the large GEMM "
        f"(the most gemm_fraction could be); with the Adam steps and the targets' update "
        f"({r['optimiser_ms']:.2f} ms) {r['gemm_bound']:.2f}",
        f"training loop in env1: {r['training_steps_per_s']:.0f} steps/s, "
        f"{r['env_step_overhead']:.1%} of the time outside the update "
        f"({r['env_overhead_without_sampling']:.1%} without drawing the replay batch)",
    ]
