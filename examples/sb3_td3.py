"""Stable-Baselines3's TD3 on fgrl/Navigation-v0, then the project's evaluation of its model.

    pip install -e '.[peer]'            # Stable-Baselines3 (make sim installs it)
    python examples/sb3_td3.py --steps 40000 --out sb3-td3.zip
    fgrl-eval sb3-td3.zip --envs convex # the same greedy episodes every model meets

The environment starts the simulator it needs (in a private network namespace when run as
root) and stops it on close(). A step is one decision of three scans (0.1 s), rewards are the
paper's times 0.01: the protocol's defaults, options of gymnasium.make.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
from stable_baselines3 import TD3

import fgrl  # registers fgrl/Navigation-v0

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("--scenario", default="env1", help="a shipped scenario or a scenario file (default: env1)")
parser.add_argument("--steps", type=int, default=40_000, help="decisions to train for (default: 40000)")
parser.add_argument("--seed", type=int, default=0, help="SB3's seed and the layout stream's (default: 0)")
parser.add_argument("--out", default="sb3-td3.zip", help="the model file to write (default: sb3-td3.zip)")
args = parser.parse_args()

env = gym.make(fgrl.ENV_ID, scenario=args.scenario)
env.reset(seed=args.seed)  # seeds the layout stream once; later resets go on along it
model = TD3("MlpPolicy", env, learning_rate=4e-4, batch_size=256, gamma=0.99,
            policy_kwargs={"net_arch": [256, 256]}, seed=args.seed, verbose=1)  # fmt: skip
model.learn(total_timesteps=args.steps)
model.save(args.out)
env.close()
print(f"wrote {args.out}: fgrl-eval {args.out} evaluates it")
