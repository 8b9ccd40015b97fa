"""The navigation task: reward, observation, the Gymnasium environment over LCM,
TD3 training, checkpoints, saved policies, fgrl-agent and fgrl-launch."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from fgrl.agent.config import AgentConfig
from fgrl.agent.learner import Learner, ResumeMismatch
from fgrl.agent.training import train
from fgrl.rl.config import TD3Config
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.rl.td3 import TD3
from fgrl.sim.client import SimulatorSilent
from fgrl.task.config import RewardConfig, TaskConfig
from fgrl.task.env import NavEnv, task_spaces
from fgrl.task.episode import Episode
from fgrl.task.observation import action_to_velocity, goal_polar, observation
from fgrl.task.reward import reward

TASK, CFG = TaskConfig(), RewardConfig()


def r(**kw):
    base = dict(d_min=3.5, previous_distance=4.0, distance=4.0, v=0.5, w=0.0, arrived=False)
    return reward(**{**base, **kw}, task=TASK, config=CFG)


# -- reward: every branch against numbers worked out by hand ------------------------------


def test_collision_at_or_below_d_lim():
    assert r(d_min=0.3).collision == -200.0
    assert r(d_min=0.5).collision == -200.0  # d_min <= d_lim
    assert r(d_min=3.0, in_contact=True).collision == -200.0  # a physical contact


def test_near_obstacle_penalty_between_d_lim_and_twice_d_lim():
    # -exp(-15 (0.75 / 3.5 - 0.5)) = -exp(4.2857143) = -72.6544
    assert r(d_min=0.75).collision == pytest.approx(-72.6544, abs=1e-3)
    # at 2 d_lim exactly, still inside: -exp(-15 (1 / 3.5 - 0.5)) = -exp(3.2142857) = -24.8855
    assert r(d_min=1.0).collision == pytest.approx(-24.8855, abs=1e-3)
    # just above d_lim: -exp(-15 (0.5001 / 3.5 - 0.5)) = -exp(5.3567143) = -212.027
    assert r(d_min=0.5001).collision == pytest.approx(-212.027, abs=1e-2)
    assert r(d_min=1.0001).collision == 0.0


def test_arrival_distance_and_speed_terms():
    assert r(arrived=True).arrive == 200.0
    assert r().arrive == 0.0
    assert r(previous_distance=3.0, distance=2.99).distance == pytest.approx(5.0)  # 500 x 0.01
    assert r(previous_distance=3.0, distance=3.02).distance == pytest.approx(-10.0)
    assert r(v=0.95).speed == -5.0 and r(v=0.949).speed == 0.0
    assert r(w=-0.95).speed == -5.0 and r(w=0.9).speed == 0.0
    assert r(v=1.0, w=1.0).speed == -10.0
    t = r(d_min=0.75, previous_distance=3.0, distance=2.99, v=1.0, arrived=True)
    assert t.total == pytest.approx(-72.6544 + 200 + 5.0 - 5.0, abs=1e-3)


def test_reward_constants_are_the_papers():
    assert (CFG.collision, CFG.delta, CFG.arrive, CFG.mu) == (-200.0, -15.0, 200.0, 500.0)
    assert (TASK.range_max, TASK.collision_distance, TASK.arrival_distance) == (3.5, 0.5, 0.5)
    t = TD3Config()
    assert (t.learning_rate, t.gamma) == (4e-4, 0.99)


# -- observation and action conventions ------------------------------------------------------


def test_observation_layout_and_heading_sign():
    ranges = np.full(24, 1.75, dtype=np.float32)
    obs = observation(ranges, 5.0, 5.0, 0.0, 0.5, -0.25, (5.0, 8.0), TASK)
    assert obs.shape == (28,) and obs.dtype == np.float32
    assert np.allclose(obs[:24], 0.5)
    assert obs[24] == pytest.approx(3.0 / 10.0)
    assert obs[25] == pytest.approx(0.5)  # goal 90 degrees to the left: +pi/2 / pi
    assert (obs[26], obs[27]) == (pytest.approx(0.5), pytest.approx(-0.25))
    assert goal_polar(0, 0, math.pi / 2, (1, 0))[1] == pytest.approx(-math.pi / 2)  # to the right
    with pytest.raises(ValueError, match="24"):
        observation(np.ones(10), 0, 0, 0, 0, 0, (1, 1), TASK)


def test_action_scaling():
    assert action_to_velocity(np.array([-1.0, 0.0]), TASK) == (0.0, 0.0)
    assert action_to_velocity(np.array([1.0, -1.0]), TASK) == (1.0, -1.0)
    assert action_to_velocity(np.array([0.0, 0.5]), TASK) == (0.5, 0.5)
    assert action_to_velocity(np.array([7.0, -3.0]), TASK) == (1.0, -1.0)  # clipped


# -- the environment over LCM -----------------------------------------------------------------


def test_env_passes_gymnasium_check_env(sim, lcm_bus):
    env = NavEnv("env1", robot="r0", lcm_url=lcm_bus)
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_env_episode_ends_with_an_outcome(sim, lcm_bus):
    env = NavEnv("env2", robot="r0", lcm_url=lcm_bus, task=TaskConfig(max_steps=40))
    obs, info = env.reset(options={"layout": 3})
    assert env.observation_space.contains(obs) and info["layout"] == 3
    for _ in range(40):
        obs, rew, terminated, truncated, info = env.step(np.array([0.0, 0.3], dtype=np.float32))
        if terminated or truncated:
            break
    assert info["outcome"] in ("success", "collision", "timeout")
    env.close()


def test_env_raises_on_a_silent_simulator(lcm_bus):
    env = NavEnv("env1", lcm_url=lcm_bus, timeout_s=0.1, retries=2)
    with pytest.raises(SimulatorSilent, match="no reset"):
        env.reset()
    env.close()


# -- learning, checkpoints, policies ---------------------------------------------------------


def small_config(**td3):
    return AgentConfig(
        episodes=4,
        seed=3,
        td3=dataclasses.replace(TD3Config(), warmup_steps=50, batch_size=32, buffer_size=5000, **td3),
    )


def test_training_checkpoints_and_resumes(sim, lcm_bus, tmp_path):
    task = TaskConfig(max_steps=60)
    env = NavEnv("env1", robot="r0", lcm_url=lcm_bus, task=task, layout_seed=3)
    learner = Learner(env, small_config(), tmp_path)
    train(learner, episodes=2, eval_episodes=0, quiet=True)
    first_updates = learner.td3.updates
    assert first_updates > 0
    weights = {k: v.clone() for k, v in learner.td3.actor.state_dict().items()}
    # A new process: it reads the checkpoint and goes on from episode 2.
    again = Learner(env, small_config(), tmp_path)
    assert again.load()
    assert (again.episode, again.td3.updates, again.buffer.size) == (2, first_updates, learner.buffer.size)
    for k, v in again.td3.actor.state_dict().items():
        assert torch.equal(v, weights[k])
    np.testing.assert_array_equal(
        again.buffer.data["obs"][: again.buffer.size], learner.buffer.data["obs"][: learner.buffer.size]
    )
    summary = train(again, episodes=4, eval_episodes=2, quiet=True)
    rows = list(csv.DictReader((tmp_path / "episodes.csv").open()))
    assert [int(x["episode"]) for x in rows] == [0, 1, 2, 3]
    assert set(summary["evaluation"]) >= {
        "success_rate",
        "collision_rate",
        "timeout_rate",
        "avg_success_steps",
    }
    policy = load_policy(tmp_path / "policy.pt")
    assert policy.act(np.zeros(28, dtype=np.float32)).shape == (2,)
    assert policy.task.beams == 24 and policy.meta["episodes"] == 4
    assert policy.task.max_steps == 60  # the env's task, not the default, in the policy and the checkpoint
    assert load_policy(tmp_path / "checkpoint.pt").task == task
    # A checkpoint resumes only with the LiDAR model it learned from.
    rays = task.rays_per_beam
    other = NavEnv("env1", robot="r0", lcm_url=lcm_bus, task=dataclasses.replace(task, rays_per_beam=rays + 1))
    with pytest.raises(ResumeMismatch, match=f"--rays-per-beam {rays}, not {rays + 1}"):
        Learner(other, small_config(), tmp_path).load()
    other.close()
    env.close()


def a_training(lcm_bus, seed: int) -> tuple[list, dict]:
    """Three short episodes from scratch: each episode's (outcome, steps, return), and the actor."""
    env = NavEnv("env1", robot="r0", lcm_url=lcm_bus, task=TaskConfig(max_steps=90), layout_seed=seed)
    learner = Learner(env, dataclasses.replace(small_config(), seed=seed), None)
    episodes = [learner.run_episode() for _ in range(3)]
    env.close()
    assert learner.td3.updates > 50  # it learned, not only acted
    return [(e["outcome"], e["steps"], e["return"]) for e in episodes], learner.td3.actor.state_dict()


def test_a_training_is_reproduced_to_the_bit_by_its_seed_and_not_by_another(sim, lcm_bus):
    """Layouts, exploration noise, replay draws, target noise and the simulator's steps all
    follow the seed: the same seed gives the same episodes and weights, another seed others."""
    episodes, actor = a_training(lcm_bus, seed=5)
    again_episodes, again_actor = a_training(lcm_bus, seed=5)
    assert episodes == again_episodes
    assert all(torch.equal(actor[k], again_actor[k]) for k in actor)
    other_episodes, other_actor = a_training(lcm_bus, seed=6)
    assert other_episodes != episodes and not torch.equal(other_actor["net.0.weight"], actor["net.0.weight"])


def test_a_resumed_training_keeps_its_own_td3_settings(sim, lcm_bus, tmp_path, capfd):
    """A default that changed between the runs (or a flag) does not change a training halfway."""
    env = NavEnv("env1", robot="r0", lcm_url=lcm_bus, task=TaskConfig(max_steps=60), layout_seed=3)
    first = Learner(env, small_config(preactivation_penalty=0.0, n_step=3), tmp_path)
    train(first, episodes=1, eval_episodes=0, quiet=True)
    again = Learner(env, small_config(), tmp_path)  # the defaults: penalty 0.1, n-step 5
    assert again.load()
    assert again.config.td3 == first.config.td3 and again.td3.config == first.config.td3
    assert "settings: n_step 3, preactivation_penalty 0.0" in capfd.readouterr().err
    env.close()


def test_a_policy_file_from_before_the_lidar_model_means_one_ray_per_beam(tmp_path):
    from fgrl.rl.networks import Actor
    from fgrl.rl.torch_policy import save_policy

    save_policy(tmp_path / "p.pt", Actor(28, 2, (8,)), TaskConfig(rays_per_beam=8), (8,))
    assert load_policy(tmp_path / "p.pt").task.rays_per_beam == 8
    blob = torch.load(tmp_path / "p.pt")
    del blob["task"]["rays_per_beam"]  # what files written before the field hold
    torch.save(blob, tmp_path / "old.pt")
    assert load_policy(tmp_path / "old.pt").task.rays_per_beam == 1


def test_a_policy_written_again_after_more_training_keeps_the_earlier_one(tmp_path):
    from fgrl.rl.networks import Actor
    from fgrl.rl.torch_policy import save_policy

    path, task = tmp_path / "policy.pt", TaskConfig()

    def write(episodes: int) -> None:
        save_policy(path, Actor(28, 2, (8,)), task, (8,), keep_earlier="episodes", episodes=episodes)

    write(400)
    write(400)  # the same training written again (a restart after the write): nothing to keep
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.pt"]
    write(800)
    assert load_policy(tmp_path / "policy-episodes400.pt").meta["episodes"] == 400
    assert load_policy(path).meta["episodes"] == 800
    (tmp_path / "policy-episodes800.pt").write_bytes(b"the user's")
    write(1200)  # a name already taken is not written over: the earlier policy takes the next one
    assert (tmp_path / "policy-episodes800.pt").read_bytes() == b"the user's"
    assert load_policy(tmp_path / "policy-episodes800-2.pt").meta["episodes"] == 800
    assert load_policy(path).meta["episodes"] == 1200
    path.write_bytes(b"not a policy")  # what is not a policy file of ours is written over, as before
    write(1600)
    assert load_policy(path).meta["episodes"] == 1600 and len(list(tmp_path.iterdir())) == 4


def test_bad_policy_files_are_refused(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(PolicyError, match="not a policy file"):
        load_policy(tmp_path / "junk.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(PolicyError, match="not a policy file"):
        load_policy(tmp_path / "other.pt")
    with pytest.raises(PolicyError, match="no such file"):
        load_policy(tmp_path / "missing.pt")


def test_twin_critic_is_two_independent_critics():
    from fgrl.rl.networks import TwinCritic

    c = TwinCritic(28, 2, (16, 16))
    obs, act = torch.randn(5, 28), torch.randn(5, 2)
    q = c(obs, act)
    assert q.shape == (2, 5, 1)
    assert torch.allclose(q[0], c.q1(obs, act))
    assert not torch.allclose(q[0], q[1])  # independently initialised
    # each is the plain MLP of its own weights, in value and in gradient
    x = torch.cat([obs, act], dim=-1)
    for k in range(2):
        h = x
        for i, (w, b) in enumerate(zip(c.weights, c.biases, strict=True)):
            h = h @ w[k] + b[k]
            h = h.relu() if i < len(c.weights) - 1 else h
        assert torch.allclose(q[k], h, atol=1e-6)
        (grad_ours,) = torch.autograd.grad(q[k].sum(), c.weights[-1], retain_graph=True)
        (grad_plain,) = torch.autograd.grad(h.sum(), c.weights[-1], retain_graph=True)
        assert torch.allclose(grad_ours, grad_plain, atol=1e-6)


# -- the command lines -------------------------------------------------------------------------


def test_agent_cli_refuses_bad_flags(lcm_bus, tmp_path, capsys):
    from fgrl.agent.cli import main as agent_main

    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "fgrl.agent.cli", *args], capture_output=True, text=True, timeout=60
        )

    assert run("--episodes", "-1").returncode == 2  # the command itself exits 2
    bad_values = (
        ("--mirror-augmentation", "1.5"),
        ("--velocity-augmentation", "-0.1"),
        ("--rays-per-beam", "0"),
        ("--n-step", "0"),
        ("--updates-per-step", "0"),
        ("--history", "0"),
        ("--history-stride", "0"),
    )
    for flag, value in bad_values:  # in this process: each is refused before anything starts
        assert agent_main([flag, value, "--lcm-url", lcm_bus]) == 2 and flag in capsys.readouterr().err
    nowhere = run("--env", "nowhere", "--lcm-url", lcm_bus)
    assert nowhere.returncode == 2 and "nowhere" in nowhere.stderr
    (tmp_path / "checkpoint.pt").write_bytes(b"x")
    done = run("--run-dir", str(tmp_path), "--lcm-url", lcm_bus)
    assert done.returncode == 2 and "--resume" in done.stderr


def launch(lcm_bus, run_dir, *args, timeout=300):
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, *args]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def test_launch_refuses_aggregation_options_out_of_range(tmp_path, capsys):
    from fgrl.run.launch import main as launch_main

    url = "udpm://239.255.76.67:7667?ttl=0"
    never = tmp_path / "never"
    bad = launch(url, never, "--lam", "1.5", timeout=60)  # the command itself exits 2
    assert bad.returncode == 2 and "--lam, --psi and --omega must lie in [0, 1]" in bad.stderr

    def refused(*args, run_dir=never):  # in this process: each is refused before anything starts
        code = launch_main(["--run-dir", str(run_dir), "--lcm-url", url, *args])
        return code == 2, capsys.readouterr().err

    for flag in ("--lam", "--psi", "--omega"):
        ok, err = refused(flag, "1.5")
        assert ok and "--lam, --psi and --omega must lie in [0, 1]" in err
        assert not never.exists()  # refused before anything is written or started
        for algo in ("fedavg", "td3"):  # options that would do nothing are refused, not ignored
            ok, err = refused("--algo", algo, flag, "0.5")
            assert ok and f"{flag}: FGRL's options (--algo fgrl); --algo {algo} would ignore them" in err, err
    ok, err = refused("--rays-per-beam", "0")
    assert ok and "--rays-per-beam must be in [1, 64]" in err and not never.exists()
    wrong_learning = {
        ("--robot", "r9"): "unrecognized arguments: --robot",  # the launcher's to set for each agent
        ("--bogus", "1"): "unrecognized arguments: --bogus",
        ("--n-step", "0"): "--n-step must be >= 1",
        ("--n-step",): "--n-step: expected one argument",
        ("--n-step", "two"): "invalid int value",
        ("--mirror-augmentation", "1.5"): "--mirror-augmentation must be in [0.0, 1.0]",
    }
    for flags, why in wrong_learning.items():
        try:
            ok, err = refused(*flags)
        except SystemExit as exc:  # argparse's own refusals exit 2 from parse_args
            ok, err = exc.code == 2, capsys.readouterr().err
        assert ok and why in err, (flags, err)
        assert not never.exists()
    resumed = tmp_path / "resumed"
    resumed.mkdir()
    (resumed / "config.json").write_text(json.dumps({"rays_per_beam": 8, "td3": {"n_step": 3}}))
    ok, err = refused("--resume", "--n-step", "4", run_dir=resumed)
    assert ok and "was trained with --n-step 3 (given 4)" in err
    (resumed / "config.json").write_text("[1, 2]")
    ok, err = refused("--resume", run_dir=resumed)
    assert ok and "is not a run configuration" in err


def test_launch_runs_two_td3_agents_end_to_end(lcm_bus, tmp_path):
    run_dir = tmp_path / "run"
    done = launch(
        lcm_bus,
        run_dir,
        "--algo",
        "td3",
        "--agents",
        "2",
        "--envs",
        "env1,env2",
        "--rounds",
        "1",
        "--episodes-per-round",
        "2",
        "--log",
        "--updates-per-step",
        "2",
    )
    assert done.returncode == 0, done.stderr
    assert json.loads((run_dir / "config.json").read_text())["td3"]["updates_per_step"] == 2
    checkpoint = torch.load(run_dir / "agent1" / "checkpoint.pt", weights_only=False)
    assert checkpoint["config"]["td3"]["updates_per_step"] == 2  # every agent learned with it
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["algo"] == "td3" and summary["agents"] == 2 and summary["wall_s"] > 0
    # where the time went: each agent's parts add up to its wall clock; the simulator's CPU and
    # all the children's, which hold the agents' own
    agents_cpu = 0.0
    for name, agent in summary["per_agent"].items():
        spent = agent["time_this_run"]
        known = {"acting", "updates", "storage", "checkpoints", "exchange", "other"}
        assert {"storage", "checkpoints", "other"} <= set(spent["parts"]) <= known, name
        assert ("updates" in spent["parts"]) == (agent["updates"] > 0)
        walls = sum(p["wall_s"] for p in spent["parts"].values())
        assert walls == pytest.approx(spent["wall_s"], abs=0.05) and spent["parts"]["other"]["wall_s"] >= 0
        agents_cpu += spent["process_cpu_s"]
    cpu = summary["cpu_s_last_run"]
    assert "sim" in cpu and cpu["all_children"] >= agents_cpu + cpu["sim"] - 0.1
    for k, env in enumerate(["env1", "env2"]):
        rows = list(csv.DictReader((run_dir / f"agent{k}" / "episodes.csv").open()))
        assert len(rows) == 2
        assert (run_dir / f"agent{k}" / "policy.pt").exists()
        assert json.loads((run_dir / "config.json").read_text())["envs"][k] == env
    assert (run_dir / "training.png").read_bytes()[:4] == b"\x89PNG"
    # --log recorded the whole run: both robots' every step, and it converts for Foxglove
    from fgrl.logs.mcap_export import export_mcap, read_log

    logged = {channel for _, channel, _ in read_log(run_dir / "bus.lcmlog")}
    assert {f"fgrl/agent{k}/{kind}" for k in range(2) for kind in ("SCAN", "ODOM", "CMD")} <= logged
    rows = [r for k in range(2) for r in csv.DictReader((run_dir / f"agent{k}" / "episodes.csv").open())]
    hold = TaskConfig().decision_steps  # one command holds for a decision's steps
    summary = export_mcap(run_dir / "bus.lcmlog", tmp_path / "run.mcap")
    # every step and each episode's first observation (and the rest of a hold an episode ended in)
    scans = summary.topics["fgrl/agent0/SCAN"] + summary.topics["fgrl/agent1/SCAN"]
    assert sum(int(r["steps"]) + 1 for r in rows) <= scans < sum(int(r["steps"]) + hold for r in rows)
    decisions = sum(math.ceil(int(r["steps"]) / hold) for r in rows)
    assert summary.topics["fgrl/agent0/CMD"] + summary.topics["fgrl/agent1/CMD"] == decisions


class BusRecorder:
    """Every message of every channel of a run, heard from inside its private network."""

    def __init__(self, url):
        import threading

        import lcm

        self.lc, self.messages, self.stop = lcm.LCM(url), [], False
        self.lc.subscribe(".*", lambda ch, data: self.messages.append((ch, bytes(data)))).set_queue_capacity(100000)
        self.thread = threading.Thread(target=self._run)
        self.thread.start()

    def _run(self):
        while not self.stop:
            self.lc.handle_timeout(50)

    def close(self):
        self.stop = True
        self.thread.join()


@pytest.mark.parametrize("algo", ["fgrl", "fedavg"])
def test_launch_runs_a_two_agent_two_round_federated_training(lcm_bus, tmp_path, algo):
    run_dir = tmp_path / algo
    bus = BusRecorder(lcm_bus)
    done = launch(
        lcm_bus,
        run_dir,
        "--algo",
        algo,
        "--agents",
        "2",
        "--envs",
        "env1,env2",
        "--rounds",
        "2",
        "--episodes-per-round",
        "2",
        "--max-steps",
        "80",
        "--round-timeout",
        "60",
        # fedavg's agents see their last decisions too (--history): the global policy must record it.
        *(["--lam", "0.5"] if algo == "fgrl" else ["--rays-per-beam", "2", "--history", "2", "--history-stride", "3"]),
    )
    assert done.returncode == 0, done.stderr
    assert "round 1: agent0 zeta" in done.stdout and "eta 1.00" in done.stdout  # the live round display
    rounds = list(csv.DictReader((run_dir / "aggregator" / "rounds.csv").open()))
    assert [(r["round"], r["agent"]) for r in rounds] == [
        ("1", "agent0"),
        ("1", "agent1"),
        ("2", "agent0"),
        ("2", "agent1"),
    ]
    assert all(r["arrived"] == "1" for r in rounds)
    assert all(r["eta"] == "1.0" for r in rounds if r["round"] == "1")  # eta_1 = 1
    assert json.loads((run_dir / "config.json").read_text())["lam"] == (0.5 if algo == "fgrl" else 0.9)
    for k in range(2):
        log = (run_dir / f"agent{k}" / "agent.log").read_text()
        assert "round 2:" in log or "global model applied" in log or log == ""
        assert len(list(csv.DictReader((run_dir / f"agent{k}" / "episodes.csv").open()))) == 4
    history = (2, 3) if algo == "fedavg" else (1, 1)
    inputs = 28 * history[0]
    policy = load_policy(run_dir / "aggregator" / "global-policy.pt")
    assert policy.act(np.zeros(inputs, dtype=np.float32)).shape == (2,) and policy.meta["algo"] == algo
    # Every model records the task the agents ran: the LiDAR model fgrl-sim was started with, the step
    # limit, the decisions the policy sees.
    rays = 2 if algo == "fedavg" else TaskConfig().rays_per_beam
    for model in ("aggregator/global-policy.pt", "agent0/policy.pt", "agent1/policy.pt"):
        task = load_policy(run_dir / model).task
        assert (task.rays_per_beam, task.max_steps, task.history, task.history_stride) == (rays, 80, *history), model
    assert json.loads((run_dir / "config.json").read_text())["rays_per_beam"] == rays
    bus.close()
    only_parameters_and_two_scalars_leave_the_agents(bus.messages, inputs)


def only_parameters_and_two_scalars_leave_the_agents(messages, inputs: int = 28):
    """The privacy claim: what agents send beyond their own robot's commands is model
    parameters and (zeta, phi); never transitions, observations or replay data."""
    from fgrl.federated.exchange import unpack_model
    from fgrl.transport import msgs

    channels_seen = {ch for ch, _ in messages}
    allowed = {"fgrl/SIM/RESET", "fgrl/SIM/STATUS", "fgrl/FL/LOCAL", "fgrl/FL/GLOBAL", "fgrl/FL/REQUEST"}
    allowed.add("LCM_SELF_TEST")  # LCM's own loopback probe when an instance opens
    allowed |= {f"fgrl/agent{k}/{kind}" for k in range(2) for kind in ("CMD", "SCAN", "ODOM")}
    assert channels_seen <= allowed, channels_seen - allowed
    transfers = {}
    for ch, data in messages:
        if ch == "fgrl/FL/LOCAL":
            c = msgs.model_chunk_t.decode(data)
            assert c.kind == msgs.model_chunk_t.LOCAL_MODEL and c.sender in {"agent0", "agent1"}
            assert 0.0 <= c.zeta <= 1.0 and 0 < c.phi <= 80
            transfers.setdefault((c.sender, c.transfer_id), {})[c.chunk_index] = (c.num_chunks, bytes(c.data))
        elif ch == "fgrl/FL/REQUEST":
            r = msgs.transfer_request_t.decode(data)  # chunk indices only
            assert all(isinstance(i, int) for i in r.missing)
    reference = TD3(inputs, 2, TD3Config()).model_tensors()
    assert len(transfers) == 4  # two agents, two rounds
    # The recorder is one more UDP listener and may itself miss a chunk that the aggregator
    # re-requested: every transfer it heard whole is checked, and it must hear each agent's.
    whole = {key: c for key, c in transfers.items() if len(c) == next(iter(c.values()))[0]}
    assert {sender for sender, _ in whole} == {"agent0", "agent1"}
    for chunks in whole.values():
        n = next(iter(chunks.values()))[0]
        tensors = unpack_model(b"".join(chunks[i][1] for i in range(n)))
        assert set(tensors) == set(reference)
        assert all(tensors[k].shape == reference[k].shape and tensors[k].dtype == torch.float32 for k in tensors)


def test_an_interrupted_federated_run_resumes_to_the_same_number_of_rounds(lcm_bus, tmp_path):
    """Ctrl-C once round 1 is done, then --resume to R rounds: every round 1..R once per agent,
    every episode once; resumed again with R + 1, the finished run trains one round on. The run
    is planned far longer than it is let run, and R is counted from what the first run completed,
    so the test holds however slow or fast the machine is."""
    import signal
    import time

    run_dir = tmp_path / "resumed"

    def argv(rounds: int) -> list[str]:
        return [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", lcm_bus, "--algo",
                "fgrl", "--agents", "2", "--envs", "env1,env2", "--rounds", str(rounds), "--episodes-per-round", "2",
                "--max-steps", "60", "--round-timeout", "60"]  # fmt: skip

    # Ctrl-C as at a terminal: a runner started in the background (nohup, `&`) passes SIGINT on
    # ignored, and Python then never turns it into KeyboardInterrupt (the run went on for 200 rounds).
    def default_sigint() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    first = subprocess.Popen(argv(1000), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                             preexec_fn=default_sigint, start_new_session=True)  # fmt: skip
    rounds_csv = run_dir / "aggregator" / "rounds.csv"
    try:
        deadline = time.monotonic() + 600
        while not (rounds_csv.exists() and "\n1," in rounds_csv.read_text()):
            assert time.monotonic() < deadline and first.poll() is None, "round 1 never finished"
            time.sleep(0.1)
        first.send_signal(signal.SIGINT)
        _, err = first.communicate(timeout=300)  # drains stderr: a full pipe must not hold the launcher up
        assert first.returncode == 130, err
    finally:  # a failure must not leave a 1,000-round run behind: its whole session, by its id
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    completed = max(int(r["round"]) for r in csv.DictReader(rounds_csv.open()))
    total = completed + 2  # two rounds after the interruption
    rays = json.loads((run_dir / "config.json").read_text())["rays_per_beam"]
    other = subprocess.run([*argv(total), "--resume", "--rays-per-beam", str(rays + 1)], capture_output=True,
                           text=True, timeout=60)  # fmt: skip
    assert other.returncode == 2 and f"trained with --rays-per-beam {rays}" in other.stderr
    done = subprocess.run([*argv(total), "--resume"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(rounds_csv.open()))
    assert sorted({int(r["round"]) for r in rows}) == list(range(1, total + 1))
    assert len(rows) == 2 * total  # each round once per agent: nothing repeated, nothing lost
    for k in range(2):
        episodes = [int(r["episode"]) for r in csv.DictReader((run_dir / f"agent{k}" / "episodes.csv").open())]
        assert episodes == list(range(2 * total))
    # The wall time counts both runs (the refused one started nothing and is not counted).
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["runs"] == 2 and summary["wall_s"] > summary["wall_s_last_run"] > 0

    # A finished run resumed with a larger --rounds trains on to the new count (docs/federated.md).
    more = subprocess.run([*argv(total + 1), "--resume"], capture_output=True, text=True, timeout=600)
    assert more.returncode == 0, more.stderr
    rows = list(csv.DictReader(rounds_csv.open()))
    assert sorted({int(r["round"]) for r in rows}) == list(range(1, total + 2)) and len(rows) == 2 * (total + 1)
    for k in range(2):
        episodes = [int(r["episode"]) for r in csv.DictReader((run_dir / f"agent{k}" / "episodes.csv").open())]
        assert episodes == list(range(2 * (total + 1)))
    assert json.loads((run_dir / "summary.json").read_text())["runs"] == 3
    # ... and keeps the models it had finished with beside the new ones: extending loses none.
    assert load_policy(run_dir / "aggregator" / "global-policy.pt").meta["rounds"] == total + 1
    assert load_policy(run_dir / "aggregator" / f"global-policy-rounds{total}.pt").meta["rounds"] == total
    for k in range(2):
        assert load_policy(run_dir / f"agent{k}" / "policy.pt").meta["episodes"] == 2 * (total + 1)
        assert load_policy(run_dir / f"agent{k}" / f"policy-episodes{2 * total}.pt").meta["episodes"] == 2 * total


def test_n_step_transitions_sum_discounted_rewards_and_stop_at_the_episode_end():
    from fgrl.rl.nstep import NStepReturns

    class Buffer:
        def __init__(self):
            self.rows = []

        def add(self, *row, after=None):
            self.rows.append(row)
            return len(self.rows) - 1

    def episode(n, rewards, *, terminal):
        buffer, returns = Buffer(), NStepReturns(n)
        for t, r in enumerate(rewards):
            last = t == len(rewards) - 1
            returns.add(t, None, r, 0.5)
            returns.store(buffer, t + 1, terminal=terminal and last, flush=last)
        return [(obs, ret, nxt, disc) for obs, _, ret, nxt, disc in buffer.rows]

    # n = 3, five steps ending in a terminal state: R_t = r_t + g r_t+1 + g^2 r_t+2, bootstrap g^3
    assert episode(3, [1.0, 2.0, 4.0, 8.0, 16.0], terminal=True) == [
        (0, 1 + 1 + 1, 3, 0.125),
        (1, 2 + 2 + 2, 4, 0.125),
        (2, 4 + 4 + 4, 5, 0.0),  # the terminal state is within reach: no bootstrap
        (3, 8 + 8, 5, 0.0),
        (4, 16, 5, 0.0),
    ]
    # a timeout is not terminal: the short tail bootstraps from the last state
    assert episode(3, [1.0, 1.0], terminal=False) == [(0, 1.5, 2, 0.25), (1, 1.0, 2, 0.5)]
    # n = 1 is plain TD3: (r, gamma) or (r, 0) at the end
    assert episode(1, [1.0, 1.0], terminal=True) == [(0, 1.0, 1, 0.5), (1, 1.0, 2, 0.0)]


def test_velocity_augmentation_redraws_only_the_observed_velocities_of_obs():
    from fgrl.rl.augment import augment_batch
    from fgrl.rl.replay import ReplayBuffer

    buffer = ReplayBuffer(64, 28, 2, seed=0)
    for i in range(64):
        obs = np.full(28, 0.5, dtype=np.float32)
        buffer.add(obs, np.zeros(2, np.float32), float(i), obs + 0.1, 0.99)
    rng, task = np.random.default_rng(0), TaskConfig()

    def sample(config):
        return augment_batch(buffer.sample(32, torch.device("cpu")), task, config, rng)

    obs, _, _, next_obs, _ = sample(TD3Config(velocity_augmentation=1.0, mirror_augmentation=0.0))
    assert torch.all(next_obs == 0.6)  # the next state untouched
    assert torch.all(obs[:, :26] == 0.5) and torch.all(obs[:, 27] == 0.5)  # ranges, goal, the observed turn rate
    assert torch.all((0 <= obs[:, 26]) & (obs[:, 26] <= 1)) and obs[:, 26].std() > 0.1
    obs, *_ = sample(TD3Config(velocity_augmentation=0.0, mirror_augmentation=0.0))
    assert torch.all(obs == 0.5)


class _ScriptedEnv(NavEnv):
    """NavEnv's decisions over scripted scans: every scan pays 1.0; the episode times out after
    `scans` scans (no simulator)."""

    def __init__(self, scans: int, decision_steps: int, lost: frozenset[int] = frozenset(), reward_scale=0.01):
        """lost: the scans whose observation never comes (the next one comes instead)."""
        self.lost = lost
        self.task = TaskConfig(decision_steps=decision_steps, max_steps=scans)
        self.reward_config, self.reward_scale = RewardConfig(), reward_scale
        self.observation_space, self.action_space = task_spaces(self.task)
        self._steps = 0
        self.holds: list[int] = []  # the hold_steps of every command
        self.current = Episode((0.0, 0.0), self.task)  # what play() asks a percept of (its pose: the origin)

    def reset(self, *, seed=None, options=None):
        self._steps = 0
        return np.zeros(28, dtype=np.float32), {"layout": 0}

    def command(self, action, hold_steps: int = 1) -> None:
        self.holds.append(hold_steps)
        self._hold_end = self._steps + hold_steps

    @property
    def holding(self) -> bool:
        return self._steps < self._hold_end

    def scan(self):
        before = self._steps
        self._steps += 1
        while self._steps in self.lost:
            self._steps += 1
        done = self._steps >= self.task.max_steps
        info = {"outcome": "timeout" if done else None, "steps": self._steps, "stepped": self._steps - before}
        return np.full(28, self._steps / 100, dtype=np.float32), 1.0, False, done, info


@pytest.mark.parametrize(
    "per_decision, expected_reward, expected_discount",
    [
        (False, 1.0 + 0.5 + 0.25, 0.125),  # gamma per scan: 1 + g + g^2, bootstrap g^3
        (True, 3.0, 0.5),  # gamma per decision: the three scans add up, bootstrap g
    ],
)
def test_a_decision_of_three_scans_is_one_transition(per_decision, expected_reward, expected_discount):
    td3 = TD3Config(gamma=0.5, n_step=1, reward_scale=1.0, warmup_steps=10**6, velocity_augmentation=0.0,
                    discount_per_decision=per_decision)  # fmt: skip
    learner = Learner(_ScriptedEnv(scans=6, decision_steps=3, reward_scale=1.0), AgentConfig(td3=td3), None)
    record = learner.run_episode()
    assert record["steps"] == 6 and record["outcome"] == "timeout" and learner.buffer.size == 2
    assert learner.env.holds == [3, 3]  # one command per decision, holding for its three scans
    assert learner.buffer.data["reward"][0, 0] == pytest.approx(expected_reward)
    assert learner.buffer.data["discount"][0, 0] == pytest.approx(expected_discount)
    assert learner.buffer.data["next_obs"][0, 0] == pytest.approx(0.03)  # the third scan's observation


def test_a_scan_lost_inside_a_decision_ends_the_decision_on_time_and_counts_its_step():
    td3 = TD3Config(gamma=0.5, n_step=1, reward_scale=1.0, warmup_steps=10**6, velocity_augmentation=0.0,
                    discount_per_decision=False)  # fmt: skip
    scripted = _ScriptedEnv(scans=6, decision_steps=3, lost=frozenset({4}), reward_scale=1.0)
    learner = Learner(scripted, AgentConfig(td3=td3), None)
    record = learner.run_episode()
    assert record["steps"] == 6 and learner.total_steps == 6 and learner.env.holds == [3, 3]
    assert learner.buffer.size == 2  # the second decision ended after two observations, not three
    assert learner.buffer.data["reward"][1, 0] == pytest.approx(1.0 + 0.25)  # scans 5 and 6: gamma^0, gamma^2
    assert learner.buffer.data["discount"][1, 0] == pytest.approx(0.125)  # gamma^3: the lost scan's time passed too


def test_reward_per_decision_is_eq_4_to_9_at_the_decisions_last_scan(sim, lcm_bus):
    task = TaskConfig(decision_steps=3, reward_per_decision=False)
    every_scan = NavEnv("env1", robot="r0", lcm_url=lcm_bus, task=task, layout_seed=0)
    per_decision = NavEnv("env1", robot="r1", lcm_url=lcm_bus, task=dataclasses.replace(task, reward_per_decision=True),
                          layout_seed=0)  # fmt: skip
    action = np.array([0.2, 0.3], dtype=np.float32)
    _, at_reset = every_scan.reset(options={"layout": 3})
    per_decision.reset(options={"layout": 3})
    previous = at_reset["distance"]  # the distance at the reset, unrounded
    v, w = action_to_velocity(action, task)
    for env in (every_scan, per_decision):
        env.command(action, hold_steps=6)  # the scans of two decisions, one by one
    for step in range(1, 7):
        _, r_scan, *_, info = every_scan.scan()
        _, r_decision, *_, info_b = per_decision.scan()
        assert info_b["distance"] == pytest.approx(info["distance"])  # the same world, the same motion
        if step % 3:
            assert r_decision == 0.0
            continue
        expected = reward(d_min=info["d_min"], previous_distance=previous, distance=info["distance"], v=v, w=w,
                          arrived=False, in_contact=False, task=task, config=RewardConfig()).total  # fmt: skip
        assert r_decision == pytest.approx(expected, rel=1e-6)
        previous = info["distance"]
    every_scan.close()
    per_decision.close()


def test_federated_agents_can_start_from_one_model_and_still_explore_apart():
    a = TD3(28, 2, TD3Config(), seed=1000, init_seed=7)
    b = TD3(28, 2, TD3Config(), seed=2000, init_seed=7)
    c = TD3(28, 2, TD3Config(), seed=1000)
    for k, v in a.model_tensors().items():
        assert torch.equal(v, b.model_tensors()[k])
    assert not torch.equal(a.model_tensors()["actor.net.0.weight"], c.model_tensors()["actor.net.0.weight"])
    assert not torch.equal(torch.randn(4, generator=a.generator), torch.randn(4, generator=b.generator))


def test_a_mirrored_world_gives_the_mirrored_transitions(sim, lcm_bus):
    """The mirror augmentation's claim, checked against the physics: reflect a world about a
    line through the robot's heading and drive it with w negated; every observation is the
    mirror image of the original's, and so is every reward."""
    from fgrl.rl.augment import mirror_actions, mirror_observations
    from fgrl.sim.client import SimClient
    from fgrl.sim.world import Arena, Circle, ConvexPolygon, RobotStart, WorldSpec, reset_message

    def world(flip: bool) -> WorldSpec:
        f = (lambda p: (p[0], 10.0 - p[1])) if flip else (lambda p: p)
        box = [(4.0, 5.6), (4.8, 5.4), (5.0, 6.2), (4.1, 6.5)]
        return WorldSpec(
            robots=[RobotStart("r0", 2.0, 5.0, -0.3 if flip else 0.3, goal=f((8.0, 6.5)))],
            obstacles=[
                Circle(f((3.8, 4.2)), 0.4),
                Circle(f((6.0, 5.9)), 0.7),
                ConvexPolygon([f(p) for p in (reversed(box) if flip else box)]),
            ],
            arena=Arena(),
        )

    rng = np.random.default_rng(3)
    actions = np.repeat(rng.uniform(-1, 1, size=(8, 2)), 10, axis=0).astype(np.float32)  # 8 held actions
    runs = []
    with SimClient("r0", lcm_url=lcm_bus) as client:
        for k, flip in enumerate((False, True)):
            spec = world(flip)
            o = client.reset(reset_message(spec, episode_id=100 + k, seed=0))
            obs, rewards, previous = [], [], goal_polar(o.x, o.y, o.yaw, spec.robots[0].goal)[0]
            goal = spec.robots[0].goal
            for a in actions:
                a = mirror_actions(torch.from_numpy(a[None]))[0].numpy() if flip else a
                v, w = action_to_velocity(a, TASK)
                o = client.step(v, w)
                distance = goal_polar(o.x, o.y, o.yaw, goal)[0]
                rewards.append(reward(d_min=float(np.min(o.ranges)), previous_distance=previous, distance=distance,
                                      v=v, w=w, arrived=False, task=TASK, config=CFG).total)  # fmt: skip
                previous = distance
                obs.append(observation(o.ranges, o.x, o.y, o.yaw, o.v, o.w, goal, TASK))
            runs.append((torch.tensor(np.array(obs)), np.array(rewards)))
    (obs, rewards), (obs_m, rewards_m) = runs
    assert obs[:, :24].min() < 0.5  # the robot saw the obstacles (a test among them, not in the open)
    assert np.ptp(obs[:, 25].numpy()) > 0.2  # and turned
    assert torch.allclose(mirror_observations(obs, TaskConfig()), obs_m, atol=1e-4)
    assert np.allclose(rewards, rewards_m, atol=1e-3)


def test_mirror_augmentation_mirrors_the_chosen_rows_only():
    from fgrl.rl.augment import mirror_some

    obs = torch.rand(6, 28)
    next_obs = torch.rand(6, 28)
    action = torch.rand(6, 2) * 2 - 1
    rows = torch.tensor([True, False, True, False, False, True])
    o, a, n = mirror_some(obs, action, next_obs, rows, TaskConfig())
    kept = ~rows
    assert torch.equal(o[kept], obs[kept]) and torch.equal(n[kept], next_obs[kept])
    assert torch.equal(a[kept], action[kept])
    assert torch.equal(o[rows, :24], obs[rows].flip(1)[:, 4:]) and torch.equal(o[rows, 25], -obs[rows, 25])
    assert torch.equal(o[rows, 24], obs[rows, 24]) and torch.equal(o[rows, 26], obs[rows, 26])
    assert torch.equal(o[rows, 27], -obs[rows, 27]) and torch.equal(a[rows, 1], -action[rows, 1])
    assert torch.equal(a[rows, 0], action[rows, 0]) and torch.equal(n[rows, :24], next_obs[rows, :24].flip(1))
    twice = mirror_some(*mirror_some(obs, action, next_obs, rows, TaskConfig()), rows, TaskConfig())
    assert all(torch.equal(x, y) for x, y in zip(twice, (obs, action, next_obs), strict=True))


def test_the_update_fits_a_fixed_batch_and_the_actors_step_leaves_the_critic_alone():
    """Autograd's TD3 update: the critics' loss on a fixed batch falls; the actor's loss (-Q1 of
    its own action) falls; an actor step changes no critic weight and leaves it no gradient."""
    td3 = TD3(28, 2, TD3Config(policy_delay=1, tau=0.0, policy_noise=0.0))
    gen = torch.Generator().manual_seed(5)
    batch = (torch.rand(64, 28, generator=gen), torch.rand(64, 2, generator=gen) * 2 - 1,
             torch.randn(64, 1, generator=gen), torch.rand(64, 28, generator=gen), torch.zeros(64, 1))  # fmt: skip
    obs, action, reward = batch[:3]

    def critic_loss():
        with torch.no_grad():
            return float((td3.critic(obs, action) - reward).pow(2).mean(dim=(1, 2)).sum())

    def actor_loss():
        with torch.no_grad():
            return float(-td3.critic.q1(obs, td3.actor(obs)).mean())

    before = critic_loss()
    for _ in range(50):
        td3.update(*batch)
    assert critic_loss() < 0.5 * before  # y = reward: discount 0, a regression the critics fit
    start = actor_loss()
    # From here on the critic's gradients are counted as they accumulate: the critics' own step
    # gives each one, an actor step must give none (backward(inputs=actor)).
    counts = [0] * len(list(td3.critic.parameters()))
    for k, param in enumerate(td3.critic.parameters()):
        param.register_post_accumulate_grad_hook(lambda _, k=k: counts.__setitem__(k, counts[k] + 1))
    for _ in range(20):
        td3.update(*batch)  # policy_delay 1: a critic step and an actor step each
    assert counts == [20] * len(counts)
    assert actor_loss() < start  # the actor climbed Q1


def test_acting_is_the_actor_and_follows_its_updates():
    """TD3.act: the same action as the actor's forward, before and after an update has changed
    its weights, and after a load."""
    td3 = TD3(28, 2, TD3Config(policy_delay=1))
    obs = np.linspace(-0.9, 0.9, 28, dtype=np.float32)

    def forward():
        with torch.no_grad():
            return td3.actor(torch.from_numpy(obs).unsqueeze(0))[0].numpy()

    before = td3.act(obs)
    assert before.dtype == np.float32 and before.shape == (2,)
    np.testing.assert_allclose(before, forward(), atol=1e-6)
    gen = torch.Generator().manual_seed(1)
    batch = (torch.rand(8, 28, generator=gen), torch.rand(8, 2, generator=gen), torch.randn(8, 1, generator=gen),
             torch.rand(8, 28, generator=gen), torch.full((8, 1), 0.99))  # fmt: skip
    for _ in range(20):
        td3.update(*batch)
    after = td3.act(obs)
    assert np.abs(after - before).max() > 1e-4  # the update moved the actor, and act sees it
    np.testing.assert_allclose(after, forward(), atol=1e-6)
    other = TD3(28, 2, TD3Config(), seed=7)
    other.load_state_dict(td3.state_dict())
    np.testing.assert_allclose(other.act(obs), after, atol=1e-6)


def test_a_learner_holds_numpys_blas_to_its_threads_as_it_does_torch():
    """The replay's augmentation draws run in numpy: without the limit OpenBLAS would spread work
    over every core, beside the other agents' processes."""
    from threadpoolctl import threadpool_info

    Learner(_ScriptedEnv(scans=3, decision_steps=3), AgentConfig(), None)
    blas = [pool for pool in threadpool_info() if pool["user_api"] == "blas"]
    assert blas and all(pool["num_threads"] == 1 for pool in blas)


def test_a_resumed_run_is_the_run_its_record_says(lcm_bus, tmp_path):
    """--resume takes every setting from the record: a finished TD3 run extended by --rounds
    alone stays a one-agent TD3 run of its seed; a flag that differs is refused by name; the
    record is written once and the extension appended to its history."""
    run_dir = tmp_path / "run"
    first = launch(lcm_bus, run_dir, "--algo", "td3", "--agents", "1", "--envs", "env2", "--seed", "3", "--rounds", "1",
                   "--episodes-per-round", "1", "--max-steps", "30", "--n-step", "3")  # fmt: skip
    assert first.returncode == 0, first.stderr
    record = (run_dir / "config.json").read_text()
    differing = {("--seed", "0"): "--seed 3 (given 0)", ("--algo", "fgrl"): "--algo 'td3' (given 'fgrl')",
                 ("--agents", "4"): "--agents 1 (given 4)", ("--n-step", "5"): "--n-step 3 (given 5)"}  # fmt: skip
    for flags, named in differing.items():
        refused = launch(lcm_bus, run_dir, "--resume", *flags, timeout=60)
        assert refused.returncode == 2 and named in refused.stderr, refused.stderr
    more = launch(lcm_bus, run_dir, "--resume", "--rounds", "2")
    assert more.returncode == 0, more.stderr
    assert (run_dir / "config.json").read_text() == record  # written once
    history = [json.loads(line) for line in (run_dir / "config-history.jsonl").read_text().splitlines()]
    assert [(h["rounds"], h["episodes"]) for h in history] == [(2, 2)]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["algo"] == "td3" and summary["agents"] == 1 and not (run_dir / "agent1").exists()
    rows = list(csv.DictReader((run_dir / "agent0" / "episodes.csv").open()))
    assert [int(r["episode"]) for r in rows] == [0, 1]
    checkpoint = torch.load(run_dir / "agent0" / "checkpoint.pt", weights_only=False)
    assert checkpoint["config"]["seed"] == 3 and checkpoint["config"]["td3"]["n_step"] == 3


def test_two_runs_on_one_bus_never_share_a_prefix(lcm_bus, tmp_path):
    """Two runs started at once on one bus (one namespace for both, as a machine without one per
    run) without naming a prefix take two (the first free of fgrl, fgrl-2, ...), and each plays
    the very episodes it plays alone; a run that names a prefix another run holds is refused
    before it starts anything."""
    argv = ["--algo", "td3", "--agents", "1", "--envs", "env1", "--rounds", "1", "--episodes-per-round", "3",
            "--max-steps", "150"]  # fmt: skip
    runs = {name: tmp_path / name for name in ("a", "b")}
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(d), "--lcm-url", lcm_bus, *argv],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for name, d in runs.items()
    }
    try:
        deadline = time.monotonic() + 120
        while not all((d / "config.json").exists() for d in runs.values()):
            assert time.monotonic() < deadline, "the runs never started"
            time.sleep(0.1)
        held = json.loads((runs["a"] / "config.json").read_text())["prefix"]
        refused = launch(lcm_bus, tmp_path / "c", *argv, "--prefix", held, timeout=60)
        assert refused.returncode == 2 and f"prefix {held!r} is held by the run in" in refused.stderr, refused.stderr
        assert not (tmp_path / "c").exists()
        errors = {name: p.communicate(timeout=600)[1] for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    assert all(p.returncode == 0 for p in procs.values()), errors
    prefixes = {json.loads((d / "config.json").read_text())["prefix"] for d in runs.values()}
    assert prefixes == {"fgrl", "fgrl-2"}
    alone = launch(lcm_bus, tmp_path / "alone", *argv)  # the same run with the bus to itself
    assert alone.returncode == 0, alone.stderr

    def played(d):
        keys = ("episode", "layout", "outcome", "steps", "return", "total_steps", "updates")
        return [tuple(r[k] for k in keys) for r in csv.DictReader((d / "agent0" / "episodes.csv").open())]

    assert len(played(tmp_path / "alone")) == 3
    for d in runs.values():  # each run's robot heard its own simulator only
        assert played(d) == played(tmp_path / "alone")


def test_fgrl_agent_resumes_only_with_its_own_settings(sim, lcm_bus, tmp_path, capsys):
    from fgrl.agent.cli import main as agent_main

    base = ["--env", "env1", "--run-dir", str(tmp_path), "--lcm-url", lcm_bus, "--max-steps", "30", "--quiet",
            "--warmup-steps", "10"]  # fmt: skip
    assert agent_main([*base, "--episodes", "1", "--n-step", "3", "--seed", "4"]) == 0
    for flags, named in ((("--n-step", "4"), "--n-step 3 (given 4)"), (("--seed", "9"), "--seed 4 (given 9)"),
                         (("--max-steps", "50"), "--max-steps 30 (given 50)")):  # fmt: skip
        capsys.readouterr()
        assert agent_main([*base, "--resume", "--episodes", "2", *flags]) == 2
        assert named in capsys.readouterr().err
    assert agent_main([*base, "--resume", "--episodes", "2", "--n-step", "3", "--seed", "4"]) == 0  # agrees: goes on
    rows = list(csv.DictReader((tmp_path / "episodes.csv").open()))
    assert [int(r["episode"]) for r in rows] == [0, 1]


def test_the_learner_learns_from_the_environments_reward_and_refuses_another_scale():
    with pytest.raises(ValueError, match="scales rewards by 1.0, the TD3 settings by 0.01"):
        Learner(_ScriptedEnv(scans=3, decision_steps=3, reward_scale=1.0), AgentConfig(), None)


@pytest.mark.slow
def test_sixteen_agents_train_two_federated_rounds_on_one_machine(lcm_bus, tmp_path):
    """Four agents in each of the convex set's four familiar scenarios, one simulator, one bus:
    every agent trains both rounds and the aggregator takes all sixteen models in each."""
    from fgrl.transport.netns import FLEET_LCM_URL

    run_dir = tmp_path / "sixteen"  # on the multi-port bus, where a client hears its own robot only
    argv = [sys.executable, "-m", "fgrl.run.launch", "--run-dir", str(run_dir), "--lcm-url", FLEET_LCM_URL, "--algo",
            "fgrl", "--agents", "16", "--envs", "convex", "--rounds", "2", "--episodes-per-round", "1",
            "--max-steps", "60", "--warmup-steps", "60", "--round-timeout", "300"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    record = json.loads((run_dir / "config.json").read_text())
    assert record["envs"] == ["env1", "env2", "env3", "env4"] * 4
    rows = list(csv.DictReader((run_dir / "aggregator" / "rounds.csv").open()))
    assert sorted((int(r["round"]), r["agent"]) for r in rows) == sorted(
        (k, f"agent{a}") for k in (1, 2) for a in range(16)
    )
    for a in range(16):
        episodes = list(csv.DictReader((run_dir / f"agent{a}" / "episodes.csv").open()))
        assert [int(e["episode"]) for e in episodes] == [0, 1]
    assert (run_dir / "aggregator" / "global-policy.pt").is_file()
