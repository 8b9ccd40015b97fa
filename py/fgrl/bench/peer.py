"""fgrl-bench peer: the project's TD3 training against Stable-Baselines3's, on the same work.

Both train on fgrl/Navigation-v0 in env1 (one NavEnv each, robots of one simulator: decisions
of three scans, rewards x 0.01) with the same networks (256-256), batch 256, Adam at 4e-4, gamma
0.99, tau 0.005, policy delay 2, target smoothing 0.2 clipped at 0.5, exploration std 0.3, one
update per decision, one torch thread, after the same warm-up (the project's 2,000 scans of
random actions: as many decisions for SB3's learning_starts). The project trains as fgrl-agent
does (its Learner, with its n-step returns and augmentation); SB3 as its TD3 does by default
otherwise. Measured alternating, chunk by chunk, so both meet the machine in the same state:
training_decisions_per_s: decisions per second of each training, warm-up excluded (an update
each); updates_per_s: gradient steps per second on a filled replay buffer, batch draw included
(SB3's train() draws its own). The ratios are the project's over SB3's (medians over rounds).

Stable-Baselines3 is the [peer] extra (pip install -e '.[peer]'); without it this exits 2.
"""

from __future__ import annotations

import statistics
import time

import gymnasium as gym
import numpy as np
import torch

import fgrl
from fgrl.agent.config import AgentConfig
from fgrl.agent.learner import Learner
from fgrl.bench import Unavailable
from fgrl.rl.config import TD3Config


def _sb3():
    try:
        import stable_baselines3
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError as exc:
        raise Unavailable(f"needs Stable-Baselines3, the [peer] extra: pip install -e '.[peer]' ({exc})") from None
    return stable_baselines3, NormalActionNoise


def add_arguments(p) -> None:
    p.add_argument("--decisions", type=int, default=1500, help="decisions per training chunk (default: 1500)")
    p.add_argument("--updates", type=int, default=300, help="gradient steps per update chunk (default: 300)")
    p.add_argument("--rounds", type=int, default=3, help="chunks of each side, alternating (default: 3)")


def _project(env, config: TD3Config) -> Learner:
    return Learner(env, AgentConfig(td3=config, seed=0, threads=1), None)


def _peer(env, config: TD3Config, warmup_decisions: int):
    sb3, noise = _sb3()
    return sb3.TD3(
        "MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
        learning_starts=warmup_decisions, batch_size=config.batch_size, tau=config.tau, gamma=config.gamma,
        train_freq=1, gradient_steps=1, policy_delay=config.policy_delay, target_policy_noise=config.policy_noise,
        target_noise_clip=config.noise_clip, action_noise=noise(np.zeros(2), np.full(2, config.exploration_noise)),
        policy_kwargs={"net_arch": list(config.hidden)}, device="cpu", seed=0, verbose=0,
    )  # fmt: skip


def _train_project(learner: Learner, decisions: int) -> float:
    """Decisions per second of the project's training for about `decisions` decisions (whole
    episodes: the decisions that ran are counted, one update each)."""
    start, t0 = learner.td3.updates, time.perf_counter()
    while learner.td3.updates - start < decisions:
        learner.run_episode()
    return (learner.td3.updates - start) / (time.perf_counter() - t0)


def _train_peer(model, decisions: int) -> float:
    t0 = time.perf_counter()
    model.learn(total_timesteps=decisions, reset_num_timesteps=False)
    return decisions / (time.perf_counter() - t0)


def _updates_project(learner: Learner, updates: int) -> float:
    c, device = learner.config.td3, learner.td3.device
    t0 = time.perf_counter()
    for _ in range(updates):
        learner.td3.update(*learner.sample(c.batch_size, device))
    return updates / (time.perf_counter() - t0)


def _updates_peer(model, updates: int) -> float:
    t0 = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=model.batch_size)
    return updates / (time.perf_counter() - t0)


def run(args) -> dict:
    _sb3()  # before anything starts: without the extra, say so
    if min(args.decisions, args.updates, args.rounds) < 1:
        raise ValueError("--decisions, --updates and --rounds must be >= 1")
    torch.set_num_threads(1)
    config = TD3Config()
    ours_env = gym.make(fgrl.ENV_ID, scenario="env1", layout_seed=0)
    theirs_env = gym.make(fgrl.ENV_ID, scenario="env1", layout_seed=0)
    try:
        task = ours_env.unwrapped.task
        warmup = -(-config.warmup_steps // task.decision_steps)  # the project's warm-up, in decisions
        learner, model = _project(ours_env.unwrapped, config), _peer(theirs_env, config, warmup)
        # Through the warm-up and a first stretch of learning on both sides before any timing.
        _train_project(learner, args.decisions // 3)
        model.learn(total_timesteps=warmup + args.decisions // 3)
        rates: dict[str, list[float]] = {k: [] for k in ("ours_train", "sb3_train", "ours_updates", "sb3_updates")}
        for _ in range(args.rounds):
            rates["ours_train"].append(_train_project(learner, args.decisions))
            rates["sb3_train"].append(_train_peer(model, args.decisions))
            rates["ours_updates"].append(_updates_project(learner, args.updates))
            rates["sb3_updates"].append(_updates_peer(model, args.updates))
    finally:
        ours_env.close()
        theirs_env.close()
    sb3, _ = _sb3()
    m = {k: statistics.median(v) for k, v in rates.items()}
    return {
        "training_decisions_per_s_ratio": round(m["ours_train"] / m["sb3_train"], 3),
        "updates_per_s_ratio": round(m["ours_updates"] / m["sb3_updates"], 3),
        "project": {"training_decisions_per_s": round(m["ours_train"], 1),
                    "updates_per_s": round(m["ours_updates"], 1)},
        "sb3": {"training_decisions_per_s": round(m["sb3_train"], 1), "updates_per_s": round(m["sb3_updates"], 1),
                "version": sb3.__version__},
        "rounds": {k: [round(x, 1) for x in v] for k, v in rates.items()},
        "decisions_per_chunk": args.decisions, "updates_per_chunk": args.updates, "threads": torch.get_num_threads(),
    }  # fmt: skip


def report(r: dict) -> list[str]:
    p, s = r["project"], r["sb3"]
    return [
        f"training, decisions/s: project {p['training_decisions_per_s']:.0f}, Stable-Baselines3 {s['version']} "
        f"{s['training_decisions_per_s']:.0f}: ratio {r['training_decisions_per_s_ratio']:.2f}",
        f"gradient steps/s (batch draw included): project {p['updates_per_s']:.0f}, SB3 {s['updates_per_s']:.0f}: "
        f"ratio {r['updates_per_s_ratio']:.2f}",
    ]
