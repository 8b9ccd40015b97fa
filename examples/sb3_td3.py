"""Stable-Baselines3's TD3 on fgrl/Navigation-v0, trained the way the project's TD3 is, then the
project's evaluation of its model.

    pip install -e '.[peer]'            # Stable-Baselines3 (make sim installs it)
    python examples/sb3_td3.py --steps 25000 --out sb3-td3.zip
    python examples/sb3_td3.py --steps 25000 --n-envs 4 --out sb3-td3.zip   # 4 robots of one simulator
    fgrl-eval sb3-td3.zip --envs convex # the same greedy episodes every model meets, none of them trained on

The environment starts the simulator it needs (in a private network namespace when run as
root) and stops it on close(). A step is one decision of three scans (0.1 s), rewards are the
paper's times 0.01: the protocol's defaults, options of gymnasium.make.

SB3's TD3 explores only while it warms up unless given action noise (its default is none). The
project's settings (fgrl.rl.config.TD3Config) that SB3 has are given here, each mapped to its
argument (docs/agents.md lists them all): correlated Gaussian exploration of std 0.3 as SB3's
Ornstein-Uhlenbeck noise with the same correlation per decision and the same spread, its
warm-up in decisions, 5-step returns, the learning rate, batch, targets' smoothing and delay.
SB3 has no equivalent of the mirror and velocity augmentations or the pre-tanh penalty.
"""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise, VectorizedActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv

import fgrl  # registers fgrl/Navigation-v0
from fgrl.rl.config import TD3Config
from fgrl.task.config import TaskConfig


def project_noise(td3: TD3Config, task: TaskConfig) -> OrnsteinUhlenbeckActionNoise:
    """The project's exploration noise, an AR(1) process per scan (std exploration_noise,
    correlation noise_correlation per scan), as SB3's OU noise sampled once per decision: the
    same correlation from decision to decision (rho^decision_steps) and the same stationary std."""
    dt = task.decision_period_s
    rho = td3.noise_correlation**task.decision_steps
    theta = (1.0 - rho) / dt  # x' = x + theta (0 - x) dt + sigma sqrt(dt) N(0, 1)
    sigma = td3.exploration_noise * math.sqrt((1.0 - rho**2) / dt)
    return OrnsteinUhlenbeckActionNoise(np.zeros(2), sigma * np.ones(2), theta=theta, dt=dt)


def project_settings(td3: TD3Config, task: TaskConfig) -> dict:
    """SB3 TD3's arguments that mean what the project's settings mean."""
    return {
        "learning_rate": td3.learning_rate, "batch_size": td3.batch_size, "gamma": td3.gamma, "tau": td3.tau,
        "policy_delay": td3.policy_delay, "target_policy_noise": td3.policy_noise,
        "target_noise_clip": td3.noise_clip, "n_steps": td3.n_step,
        "learning_starts": td3.warmup_steps // task.decision_steps,  # the project counts scans, SB3 decisions
        "policy_kwargs": {"net_arch": list(td3.hidden)},
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="env1", help="a shipped scenario or a scenario file (default: env1)")
    parser.add_argument("--steps", type=int, default=25_000, help="decisions to train for, all robots together "
                        "(default: 25000)")  # fmt: skip
    parser.add_argument("--n-envs", type=int, default=1, help="robots trained at once, SB3's make_vec_env with "
                        "DummyVecEnv: one simulator for all (default: 1)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="SB3's seed and the layout stream's (default: 0)")
    parser.add_argument("--out", default="sb3-td3.zip", help="the model file to write (default: sb3-td3.zip)")
    args = parser.parse_args()

    td3, task = TD3Config(), TaskConfig()
    if args.n_envs == 1:
        env = gym.make(fgrl.ENV_ID, scenario=args.scenario)
        env.reset(seed=args.seed)  # seeds the layout stream once; later resets go on along it
        noise = project_noise(td3, task)
    else:  # SB3 refuses gymnasium.make_vec's vector env; its own make_vec_env wraps N Gymnasium envs
        env = make_vec_env(fgrl.ENV_ID, n_envs=args.n_envs, seed=args.seed, vec_env_cls=DummyVecEnv,
                           env_kwargs={"scenario": args.scenario})  # fmt: skip
        noise = VectorizedActionNoise(project_noise(td3, task), args.n_envs)
    model = TD3("MlpPolicy", env, action_noise=noise, seed=args.seed, verbose=1, **project_settings(td3, task))
    model.learn(total_timesteps=args.steps)
    model.save(args.out)
    env.close()
    print(f"wrote {args.out}: fgrl-eval {args.out} evaluates it")


if __name__ == "__main__":
    main()
