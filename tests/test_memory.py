"""The memory of the way so far (fgrl.task.memory): what it remembers and where, that it mirrors
with the world (so the replay's mirror augmentation stays exact), and that a policy with it runs
wherever an Episode does (the evaluator, ONNX) with its input's size."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from sim_trial import sim_trial

from fgrl.cli import ConfigError
from fgrl.rl.augment import mirror_actions, mirror_observations
from fgrl.task.config import TaskConfig
from fgrl.task.episode import Episode
from fgrl.task.memory import TRAIL_GAP, PointMemory
from fgrl.task.observation import action_to_velocity

TASK = TaskConfig(memory_sectors=8)


def test_what_it_remembers_behind_the_robot_and_where_it_has_been():
    memory = PointMemory(TASK)
    ranges = np.full(24, 1.0)
    ranges[[0, 23]] = TASK.range_max  # returns 1 m away, all round the front but straight to the sides
    memory.record(ranges, (0.0, 0.0, 0.0))
    ahead = memory.features((0.0, 0.0, 0.0))
    turned = memory.features((0.0, 0.0, math.pi))  # turned round: the returns are behind now
    near = 1.0 / TASK.range_max
    # Eight sectors of 45 degrees, counter-clockwise from behind: 0, 1 behind and right of it, 2, 3 ahead
    # on the right, 4, 5 ahead on the left, 6, 7 left and behind.
    assert np.allclose(ahead[2:6], near, atol=1e-3) and np.all(ahead[[0, 1, 6, 7]] == 1.0)
    assert np.allclose(turned[[0, 1, 6, 7]], near, atol=1e-3) and np.all(turned[2:6] == 1.0)
    assert np.all(ahead[8:] == 1.0)  # no trail yet: the last TRAIL_GAP decisions are left out

    memory.clear()
    for k in range(TRAIL_GAP + 5):  # driving along +x, 0.1 m a decision, in the open
        memory.record(np.full(24, TASK.range_max), (0.1 * k, 0.0, 0.0))
    here = (0.1 * (TRAIL_GAP + 4), 0.0, 0.0)
    f = memory.features(here)
    assert np.all(f[:8] == 1.0)  # nothing seen
    # The trail's newest point not left out is 0.4 m from the start, 2.0 m straight behind the robot:
    # sector 0 (behind, right), and a trail a hair to the left of that line is in its mirror, sector 7.
    assert f[8 + 0] == pytest.approx(2.0 / TASK.range_max, abs=1e-4) and np.all(f[9:] == 1.0)
    left = PointMemory(TASK)
    for k in range(TRAIL_GAP + 5):
        left.record(np.full(24, TASK.range_max), (0.1 * k, 1e-9, 0.0))
    assert left.features(here)[8 + 7] == pytest.approx(2.0 / TASK.range_max, abs=1e-4)


def test_bad_memories_are_refused():
    with pytest.raises(ConfigError, match="even"):
        TaskConfig(memory_sectors=7)
    with pytest.raises(ConfigError):
        TaskConfig(memory_sectors=8, memory_decisions=0)


def test_a_mirrored_world_gives_the_mirrored_memory(sim, lcm_bus):
    """Reflect a world about the robot's heading line and drive it with w negated: every observation
    of a policy with memory, the memory included, is the mirror image of the original's."""
    from fgrl.sim.client import SimClient
    from fgrl.sim.world import Arena, Circle, ConvexPolygon, RobotStart, WorldSpec, reset_message

    def world(flip: bool) -> WorldSpec:
        f = (lambda p: (p[0], 10.0 - p[1])) if flip else (lambda p: p)
        box = [(4.0, 5.6), (4.8, 5.4), (5.0, 6.2), (4.1, 6.5)]
        return WorldSpec(
            robots=[RobotStart("r0", 2.0, 5.0, 0.0, goal=f((8.0, 6.5)))],
            obstacles=[Circle(f((3.8, 4.2)), 0.4), Circle(f((6.0, 5.9)), 0.7),
                       ConvexPolygon([f(p) for p in (reversed(box) if flip else box)])],
            arena=Arena(),
        )  # fmt: skip

    rng = np.random.default_rng(5)
    actions = np.repeat(rng.uniform(-1, 1, size=(10, 2)), 6, axis=0).astype(np.float32)
    runs = []
    with SimClient("r0", lcm_url=lcm_bus) as client:
        for k, flip in enumerate((False, True)):
            spec = world(flip)
            episode = Episode(spec.robots[0].goal, TASK)
            obs = [episode.begin(client.reset(reset_message(spec, episode_id=200 + k, seed=0)))]
            for a in actions:
                a = mirror_actions(torch.from_numpy(a[None]))[0].numpy() if flip else a
                velocity = action_to_velocity(a, TASK)
                step = episode.advance(client.step(*velocity), velocity, stepped=1, decision_ends=True)
                obs.append(step.obs)
            runs.append(torch.tensor(np.array(obs)))
    original, mirrored = runs
    assert original.shape[1] == 28 + 16
    assert original[:, 28:36].min() < 0.5  # it remembered obstacles near it
    assert torch.allclose(mirror_observations(original, TASK), mirrored, atol=1e-3)


def test_a_policy_with_memory_runs_through_the_evaluator_and_exports(lcm_bus, tmp_path):
    import subprocess

    from fgrl.evaluation.runner import EVAL_PREFIX, Evaluator
    from fgrl.rl.networks import Actor
    from fgrl.rl.policy import load_policy
    from fgrl.rl.torch_policy import Policy, export_onnx
    from fgrl.sim.process import start_sim

    torch.manual_seed(0)
    policy = Policy(Actor(TASK.observation_size, 2, (32, 32)), TaskConfig(memory_sectors=8, max_steps=60), {})
    sim = start_sim(lcm_url=lcm_bus, prefix=EVAL_PREFIX, stderr=subprocess.DEVNULL)
    try:
        evaluator = Evaluator(worlds=2, lcm_url=lcm_bus)
        episodes = evaluator.run(policy, "env1", episodes=2, seed=0)
        evaluator.close()
    finally:
        sim.stop()
    assert len(episodes) == 2
    assert export_onnx(policy, tmp_path / "m.onnx") <= 1e-5
    exported = load_policy(tmp_path / "m.onnx")
    assert exported.task.memory_sectors == 8
    assert exported.decide([SimpleNamespace(obs=np.zeros(44, np.float32))], [None]).shape == (1, 2)


def test_fgrl_drive_runs_a_policy_with_memory(lcm_bus, tmp_path):
    """The field trial in the simulator: two fgrl-drive processes, each its own Episode and memory."""

    from fgrl.rl.networks import Actor
    from fgrl.rl.torch_policy import save_policy

    torch.manual_seed(1)
    task = TaskConfig(memory_sectors=8, max_steps=90)
    save_policy(tmp_path / "m.pt", Actor(task.observation_size, 2, (32, 32)), task, (32, 32))
    summary = sim_trial(tmp_path / "trial", lcm_bus, "--trials", "1", "--policy", str(tmp_path / "m.pt"))
    assert summary["robot_runs"] == 2 and summary["error_rate"] == 0.0, summary
