"""fgrl-bench sim: the simulator's speed, without and with LCM.

core_steps_per_s: robot-steps per second of Box2D plus a 24-beam scan among
30 obstacles, one thread, no transport (cpp/build/fgrl-sim-bench), with the
default rays per beam; core_steps_per_s_1ray the same with one ray per beam.
core.unculled_scan_us: the same scans with every ray cast through the whole
world (b2World::RayCast), the baseline of the culled scan (core.scan_us);
core.scans_differing must be 0.
lcm_steps_per_s_1: lockstep steps per second seen by one Python client.
lcm_steps_per_s_4: the sum over four clients, one process and one world each.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import subprocess
import time

from fgrl import paths
from fgrl.bench.worlds import thirty_boxes
from fgrl.sim.client import SimClient
from fgrl.sim.process import start_sim
from fgrl.sim.world import reset_message
from fgrl.transport.netns import private_network_or_default

EPISODE_STEPS = 500  # reset every so often, as training does
WARMUP_STEPS = 200


def core(steps: int, *rays_per_beam: int) -> dict:
    argv = [str(paths.sim_bench_binary()), str(steps), *map(str, rays_per_beam)]
    out = subprocess.run(argv, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def drive(robot: str, lcm_url: str | None, duration_s: float, start=None, result=None) -> float:
    """Steps one robot for duration_s; returns steps per second (and puts (steps per second, every
    step it took, warm-up included) on `result`)."""
    with SimClient(robot, lcm_url=lcm_url, timeout_s=2.0) as c:
        episode = 0
        spec = thirty_boxes(robot)

        def reset():
            nonlocal episode
            episode += 1
            return c.reset(reset_message(spec, episode_id=episode, seed=episode))

        reset()
        for _ in range(WARMUP_STEPS):
            c.step(0.6, 0.3)
        if start is not None:
            start.wait()
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < duration_s:
            if steps % EPISODE_STEPS == EPISODE_STEPS - 1:
                reset()
            c.step(0.6, 0.3 if (steps // 60) % 2 else -0.3)
            steps += 1
        rate = steps / (time.perf_counter() - t0)
    if result is not None:
        result.put((robot, rate, WARMUP_STEPS + steps))
    return rate


def many(clients: int, lcm_url: str | None, duration_s: float) -> dict[str, tuple[float, int]]:
    """Robots bench0, bench1, ... each stepped by a process of its own, together for
    duration_s after their warm-up: robot -> (steps per second, every step it took)."""
    ctx = mp.get_context("spawn")
    start, result = ctx.Barrier(clients), ctx.Queue()
    workers = [
        ctx.Process(target=drive, args=(f"bench{k}", lcm_url, duration_s, start, result)) for k in range(clients)
    ]
    for w in workers:
        w.start()
    rates = [result.get(timeout=120 + 10 * clients) for _ in workers]
    for w in workers:
        w.join(30)
    return {robot: (rate, steps) for robot, rate, steps in rates}


def run(args) -> dict:
    results = {"core": core(args.core_steps)}
    results["core_steps_per_s"] = results["core"]["core_steps_per_s"]
    results["core_steps_per_s_1ray"] = core(args.core_steps, 1)["core_steps_per_s"]
    with private_network_or_default() as lcm_url:
        sim = start_sim(lcm_url=lcm_url, prefix="fgrl", stderr=subprocess.DEVNULL)
        try:
            results["lcm_steps_per_s_1"] = round(drive("bench", lcm_url, args.duration))
            results["lcm_steps_per_s_4"] = round(sum(rate for rate, _ in many(4, lcm_url, args.duration).values()))
        finally:
            sim.stop()
    results["private_network"] = lcm_url is not None
    results["duration_s"] = args.duration
    return results


def add_arguments(p) -> None:
    p.add_argument("--duration", type=float, default=5.0, help="seconds each LCM measurement runs (default 5)")
    p.add_argument("--core-steps", type=int, default=200000, help="robot-steps of the core measurement")


def report(r: dict) -> list[str]:
    return [
        f"core (Box2D step + 24-beam scan of {r['core']['rays_per_beam']} rays per beam, 30 obstacles, 1 thread): "
        f"{r['core_steps_per_s']:,.0f} robot-steps/s "
        f"({r['core']['step_and_scan_us']:.2f} us per step; a scan {r['core']['scan_us']:.2f} us, "
        f"{r['core']['unculled_scan_us']:.2f} us unculled, {r['core']['scans_differing']} differing); "
        f"one ray per beam {r['core_steps_per_s_1ray']:,.0f}",
        f"lockstep over LCM, 1 Python client:  {r['lcm_steps_per_s_1']:,} steps/s",
        f"lockstep over LCM, 4 Python clients: {r['lcm_steps_per_s_4']:,} steps/s in all",
    ]
