"""fgrl/Navigation-v0 as any RL library takes it: registered, starting its own simulator, seeded
as Gymnasium says, checked by Gymnasium's and Stable-Baselines3's checkers, single and vector.

The environments here host their simulator the way a user's process would: in a private network
namespace of their own (the tests run as root), so nothing reaches a real interface.
"""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fgrl
from fgrl.sim.hosted import HostedSimulator
from fgrl.task.config import TaskConfig, simulator_flags
from fgrl.transport.netns import private_network


def _sb3():
    """Stable-Baselines3, or a skip that says how to get it."""
    return pytest.importorskip(
        "stable_baselines3", reason="Stable-Baselines3 is the [peer] extra: pip install -e '.[peer]' (make sim does)"
    )


def test_the_registered_environment_starts_its_simulator_and_passes_gymnasiums_checker():
    assert fgrl.ENV_ID in gym.registry
    env = gym.make(fgrl.ENV_ID, scenario="env2")
    try:
        hosted = env.unwrapped.hosted
        assert hosted is not None and hosted.child.alive()
        assert hosted.network is not None  # root here: a private namespace, not even the host's loopback
        check_env(env.unwrapped, skip_render_check=True)
        obs, info = env.reset(seed=1)
        assert env.observation_space.contains(obs) and info["scenario"] == "env2"
    finally:
        env.close()
    assert not hosted.child.alive()  # the last environment stopped it


def test_environments_of_one_process_share_one_simulator_until_the_last_closes():
    a = gym.make(fgrl.ENV_ID, scenario="env1")
    b = gym.make(fgrl.ENV_ID, scenario="env3")
    hosted = a.unwrapped.hosted
    try:
        assert b.unwrapped.hosted is hosted and hosted.users == 2
        assert a.unwrapped.client.robot != b.unwrapped.client.robot
        a.reset(seed=0)
        b.reset(seed=0)
        for _ in range(5):  # both robots step in the one simulator
            a.step(np.array([0.5, 0.0], dtype=np.float32))
            b.step(np.array([0.5, 0.0], dtype=np.float32))
        a.close()
        assert hosted.child.alive() and hosted.users == 1
    finally:
        b.close()
    assert not hosted.child.alive()
    again = gym.make(fgrl.ENV_ID)  # a new one starts a fresh simulator
    try:
        assert again.unwrapped.hosted is not hosted and again.unwrapped.hosted.child.alive()
    finally:
        again.close()


def test_a_step_is_a_decision_and_its_period_and_reward_scale_are_options():
    default = gym.make(fgrl.ENV_ID, scenario="env1")
    paper_scale = gym.make(fgrl.ENV_ID, scenario="env1", reward_scale=1.0)
    every_scan = gym.make(fgrl.ENV_ID, scenario="env1", decision_steps=1)
    action = np.array([0.6, 0.2], dtype=np.float32)
    try:
        for env in (default, paper_scale, every_scan):
            env.reset(seed=4)
        for _ in range(6):
            _, r, *_, info = default.step(action)
            _, r_paper, *_, info_paper = paper_scale.step(action)
            assert [s for _, s in info["scans"]] == [1, 1, 1]  # three scans held: the protocol's 10 Hz
            assert info["steps"] == info_paper["steps"]
            assert r_paper == pytest.approx(sum(x for x, _ in info_paper["scans"]))
            assert r == pytest.approx(0.01 * r_paper, rel=1e-6)  # the same world, rewards at 1/100
        _, _, *_, info = every_scan.step(action)
        assert len(info["scans"]) == 1 and info["steps"] == 1
    finally:
        for env in (default, paper_scale, every_scan):
            env.close()
    with pytest.raises(ValueError, match="reward_scale must be > 0"):
        gym.make(fgrl.ENV_ID, reward_scale=0.0)


def test_seeding_as_gymnasium_specifies_and_layouts_by_index():
    env = gym.make(fgrl.ENV_ID, scenario="env3")
    try:
        first = env.reset(seed=11)[1]
        following = [env.reset()[1]["layout"] for _ in range(3)]
        assert (first["layout"], following) == (0, [1, 2, 3])  # later resets go on along the stream
        assert env.reset(seed=11)[1]["goal"] == first["goal"]  # a seed starts its stream again
        other = [env.reset(seed=12)[1]["goal"]] + [env.reset()[1]["goal"] for _ in range(5)]
        again = [env.reset(seed=11)[1]["goal"]] + [env.reset()[1]["goal"] for _ in range(5)]
        assert other != again  # another seed, other layouts
        picked = env.reset(options={"layout": 7})[1]
        assert picked["layout"] == 7 and env.reset()[1]["layout"] == 8
        for bad in (-1, 2.5, "3", True):
            with pytest.raises(ValueError, match="layout index"):
                env.reset(options={"layout": bad})
    finally:
        env.close()


def test_the_vector_environment_steps_robots_together_and_resets_on_the_next_step():
    envs = gym.make_vec(fgrl.ENV_ID, num_envs=3, scenario="env1", task=TaskConfig(max_steps=30))
    try:
        assert envs.observation_space.shape == (3, 28) and envs.action_space.shape == (3, 2)
        robots = {e.client.robot for e in envs.unwrapped.envs}
        assert len(robots) == 3 and len({e.hosted for e in envs.unwrapped.envs}) == 1  # one simulator
        obs, info = envs.reset(seed=5)
        assert obs.shape == (3, 28) and list(info["layout"]) == [0, 0, 0]
        assert len({tuple(g) for g in info["goal"]}) >= 1
        ended = None
        for _ in range(40):  # 30 scans time an episode out within 10 decisions
            obs, reward, terminated, truncated, info = envs.step(np.zeros((3, 2), dtype=np.float32))
            assert obs.shape == (3, 28) and reward.shape == (3,)
            if ended is not None:  # NEXT_STEP autoreset: the step after the end is the reset
                assert reward[ended] == 0.0 and not terminated[ended] and not truncated[ended]
                assert info["layout"][ended] == 1
                break
            done = terminated | truncated
            if done.any():
                ended = int(np.flatnonzero(done)[0])
        assert ended is not None
        for sub in envs.unwrapped.envs:  # each robot is a full environment: the checkers pass on it
            check_env(sub, skip_render_check=True)
    finally:
        envs.close()


def test_stable_baselines3_checks_the_single_and_the_vector_environments():
    sb3 = _sb3()
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = gym.make(fgrl.ENV_ID, scenario="env1")
    envs = gym.make_vec(fgrl.ENV_ID, num_envs=2, scenario="env5")
    try:
        sb3_check(env.unwrapped, warn=True)
        for sub in envs.unwrapped.envs:
            sb3_check(sub, warn=True)
    finally:
        env.close()
        envs.close()
    assert sb3.__version__


def test_stable_baselines3_trains_on_it_and_fgrl_eval_runs_its_model(tmp_path):
    _sb3()
    from stable_baselines3 import TD3

    env = gym.make(fgrl.ENV_ID, scenario="env1", layout_seed=0)
    try:
        model = TD3("MlpPolicy", env, learning_starts=100, batch_size=64, policy_kwargs={"net_arch": [64, 64]},
                    seed=0, verbose=0)  # fmt: skip
        model.learn(300)
        model.save(tmp_path / "sb3-td3.zip")
        obs, _ = env.reset(seed=3)
        from fgrl.rl.policy import load_policy

        ours = load_policy(tmp_path / "sb3-td3.zip")  # read from the zip, the same actor
        assert ours.meta["algorithm"] == "TD3/DDPG"
        np.testing.assert_allclose(ours.act(obs), model.predict(obs, deterministic=True)[0], atol=1e-5)
    finally:
        env.close()
    out = tmp_path / "eval.json"
    done = subprocess.run([sys.executable, "-m", "fgrl.evaluation.cli", str(tmp_path / "sb3-td3.zip"), "--envs",
                           "env1", "--episodes", "3", "--json", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())["sb3-td3"]["env1"]
    assert result["episodes"] == 3 and len(result["outcomes"]) == 3


@pytest.mark.parametrize("vec_env", ["DummyVecEnv", "SubprocVecEnv"])
def test_stable_baselines3s_own_vector_envs_train_on_it(vec_env):
    """SB3 refuses gymnasium.make_vec's vector env (it expects its own VecEnv); its make_vec_env
    works: DummyVecEnv's robots share one simulator in this process, SubprocVecEnv's workers
    each start their own."""
    _sb3()
    from stable_baselines3 import TD3
    from stable_baselines3.common import vec_env as sb3_vec
    from stable_baselines3.common.env_util import make_vec_env

    envs = make_vec_env(fgrl.ENV_ID, n_envs=2, seed=0, vec_env_cls=getattr(sb3_vec, vec_env),
                        env_kwargs={"scenario": "env1", "task": TaskConfig(max_steps=30)})  # fmt: skip
    try:
        assert envs.num_envs == 2
        model = TD3("MlpPolicy", envs, learning_starts=20, batch_size=16, policy_kwargs={"net_arch": [16]}, seed=0)
        model.learn(60)
        assert model.num_timesteps == 60
    finally:
        envs.close()
    gymnasiums = gym.make_vec(fgrl.ENV_ID, num_envs=2, scenario="env1")
    try:
        with pytest.raises((TypeError, ValueError, AssertionError, AttributeError)):
            TD3("MlpPolicy", gymnasiums)
    finally:
        gymnasiums.close()


def test_a_file_that_is_not_a_usable_sb3_model_is_refused_with_the_reason(tmp_path):
    import zipfile

    import torch

    from fgrl.rl.policy import PolicyError, load_policy

    path = tmp_path / "odd.zip"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps({"policy_kwargs": {}}))
        buffer = __import__("io").BytesIO()
        torch.save({"q_net.q_net.0.weight": torch.zeros(4, 28)}, buffer)
        z.writestr("policy.pth", buffer.getvalue())
    with pytest.raises(PolicyError, match="neither a TD3/DDPG actor"):
        load_policy(path)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps({"policy_kwargs": {}}))
        buffer = __import__("io").BytesIO()
        torch.save({"actor.mu.0.weight": torch.zeros(8, 30), "actor.mu.0.bias": torch.zeros(8),
                    "actor.mu.2.weight": torch.zeros(2, 8), "actor.mu.2.bias": torch.zeros(2)}, buffer)  # fmt: skip
        z.writestr("policy.pth", buffer.getvalue())
    with pytest.raises(PolicyError, match="takes 30 numbers"):
        load_policy(path)


def test_without_a_namespace_the_bus_stays_on_the_host(monkeypatch):
    """A process that may not make a namespace gets LCM's URL with ttl=0 (packets never leave the
    host) and a prefix no other run on this machine holds. (Here inside a namespace of the test's
    own, as every test that starts processes is.)"""
    import fgrl.sim.hosted as hosted_module
    from fgrl.transport.netns import NamespaceUnavailable

    def refused():
        raise NamespaceUnavailable("not root")

    monkeypatch.setattr(hosted_module, "PrivateNetwork", refused)
    with private_network():
        first, second = (HostedSimulator(simulator_flags(TaskConfig(rays_per_beam=r))) for r in (8, 1))
        try:
            assert first.network is None and first.url.endswith("?ttl=0")
            assert (first.prefix, second.prefix) == ("fgrl-gym", "fgrl-gym-2")  # claimed, never shared
        finally:
            for sim in (first, second):
                sim.users = 1
                sim.release()


@pytest.mark.parametrize(
    "script, args, output",
    [
        ("cleanrl_style.py", ["--robots", "2", "--decisions", "60"], "my-policy.pt"),
        ("sb3_td3.py", ["--steps", "120"], "sb3-td3.zip"),
        ("sb3_td3.py", ["--steps", "120", "--n-envs", "2"], "sb3-td3.zip"),
    ],
)
def test_the_documented_examples_train_and_write_a_model_fgrl_eval_reads(tmp_path, script, args, output):
    if script.startswith("sb3"):
        _sb3()
    from pathlib import Path

    from fgrl.rl.policy import load_policy

    example = Path(__file__).resolve().parents[1] / "examples" / script
    done = subprocess.run([sys.executable, str(example), *args, "--out", str(tmp_path / output)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert load_policy(tmp_path / output).act(np.zeros(28, dtype=np.float32)).shape == (2,)
