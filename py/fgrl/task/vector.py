"""fgrl/Navigation-v0 as a Gymnasium vector environment: N robots of one simulator, stepped together.

`gymnasium.make_vec("fgrl/Navigation-v0", num_envs=8)` gives one of these: every robot has its
own world (its own layout stream) in the one fgrl-sim this process hosts, and a step sends all
N commands before it waits for any scan, so the simulator steps the robots while the others'
observations come in (a SyncVectorEnv of N single environments would step them one by one).
An episode that ends is reset on the next step, whose action for that robot is ignored
(Gymnasium's NEXT_STEP autoreset); reset(seed=s) gives robot k the layout stream s + k.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from fgrl.task.env import NavEnv


class NavVectorEnv(gym.vector.VectorEnv):
    """N NavEnv robots sharing one simulator (start_simulator, as gymnasium.make gives)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 4, scenario: str = "env1", **env_kwargs: Any) -> None:
        """num_envs robots of `scenario`; env_kwargs as NavEnv takes them (start_simulator
        defaults to True here)."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        env_kwargs.setdefault("start_simulator", True)
        self.envs: list[NavEnv] = []
        try:
            for _ in range(num_envs):
                self.envs.append(NavEnv(scenario, **env_kwargs))
        except BaseException:
            self.close_extras()
            raise
        self.num_envs = num_envs
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + k for k in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        infos: dict[str, Any] = {}
        observations = []
        for k, (env, s) in enumerate(zip(self.envs, seeds, strict=True)):
            obs, info = env.reset(seed=s, options=options)
            observations.append(obs)
            infos = self._add_info(infos, info, k)
        self._autoreset[:] = False
        return np.stack(observations), infos

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float32)
        for k, env in enumerate(self.envs):
            if not self._autoreset[k]:
                env.step_async(actions[k])  # all commands out before any scan is awaited
        observations, rewards = [], np.zeros(self.num_envs, dtype=np.float64)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for k, env in enumerate(self.envs):
            if self._autoreset[k]:
                obs, info = env.reset()
            else:
                obs, rewards[k], terminated[k], truncated[k], info = env.step_wait()
            observations.append(obs)
            infos = self._add_info(infos, info, k)
        self._autoreset = terminated | truncated
        return np.stack(observations), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        for env in self.envs:
            env.close()
        self.envs = []
