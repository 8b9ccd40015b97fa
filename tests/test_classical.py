"""The classical controllers (fgrl.classical) in fgrl-sim, through the evaluator's decision loop:
a U-trap Tangent Bug must leave, a wall it must follow round, a straight run neither may waste;
and both as models of fgrl-eval and fgrl-drive."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from sim_trial import sim_trial

from fgrl.classical import ClassicalError, load_classical
from fgrl.classical.dwa import arcs
from fgrl.classical.scan import read_scan
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.scenarios.generator import Layout, PlacedObstacle
from fgrl.sim.world import Arena
from fgrl.task.config import TaskConfig
from fgrl.task.observation import observation

TASK = TaskConfig()


def wall(x0: float, y0: float, x1: float, y1: float) -> PlacedObstacle:
    """An axis-aligned box from (x0, y0) to (x1, y1) [m]."""
    ring = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], dtype=float)
    return PlacedObstacle("box", (x0 + x1) / 2, (y0 + y1) / 2, 0.0, x1 - x0, y1 - y0, (ring,), None)


def layout(start, goal, *obstacles: PlacedObstacle, name: str = "test") -> Layout:
    return Layout(name, 0, 0, 1, start, goal, tuple(obstacles), Arena(0.0, 0.0, 10.0, 10.0), 1)


# Inside a U whose mouth faces away from the goal: the robot faces the closed end, the goal behind it.
U_TRAP = layout((4.3, 5.0, 0.0), (8.5, 5.0), wall(3.0, 3.7, 5.3, 3.8), wall(3.0, 6.2, 5.3, 6.3),
                wall(5.2, 3.7, 5.3, 6.3), name="u-trap")  # fmt: skip
# A long wall across the way: round its upper end (its lower end leaves too narrow a gap).
LONG_WALL = layout((2.0, 5.0, 0.0), (8.0, 5.0), wall(4.95, 0.9, 5.05, 7.5), name="long-wall")
STRAIGHT = layout((2.0, 5.0, 0.0), (8.0, 5.0), name="straight")


class Recording:
    """A controller whose memories are kept, to see what it did between decisions."""

    def __init__(self, model) -> None:
        self.model, self.task, self.meta = model, model.task, model.meta
        self.memories: list[list] = []  # per episode, in the order they began: (following, side) per decision
        self._of: dict[int, list] = {}

    def begin(self):
        state = self.model.begin()
        self.memories.append([])
        self._of[id(state)] = self.memories[-1]
        return state

    def decide(self, percepts, states):
        for state in states:
            self._of[id(state)].append((state.following, state.side))
        return self.model.decide(percepts, states)


def test_tangent_bug_follows_a_u_trap_out_and_rounds_a_long_wall(evaluator):
    bug = Recording(load_classical("classical:tangent-bug"))
    trapped, walled = evaluator.run_layouts(bug, [U_TRAP, LONG_WALL], record=True)
    assert trapped.outcome == "success", trapped.steps
    assert walled.outcome == "success", walled.steps
    assert any(following for following, _ in bug.memories[0])  # out of the U along its outline
    # Round the wall's upper end: the track passes above it, and beside it kept clear of it.
    xs, ys = np.array([p[0] for p in walled.poses]), np.array([p[1] for p in walled.poses])
    crossing = np.abs(xs - 5.0) < 0.1
    assert crossing.any() and ys[crossing].min() > 7.5
    beside = (np.abs(xs - 5.0) < 1.0) & (ys < 7.5)
    assert (np.abs(xs[beside] - 5.0) > TASK.collision_distance).all()


def test_dwa_and_tangent_bug_take_a_straight_run_at_full_speed(evaluator):
    # 5.5 m to cover (6 m less the 0.5 m arrival distance) at v_max 1 m/s: 165 steps of 1/30 s.
    for name in ("classical:dwa", "classical:tangent-bug"):
        (run,) = evaluator.run_layouts(load_classical(name), [STRAIGHT])
        assert run.outcome == "success" and run.steps <= 200, (name, run.steps)


def test_dwa_is_memoryless_in_a_u_trap_it_neither_leaves_nor_hits(evaluator):
    """DWA is memoryless: in the U-trap it turns back to the goal behind the wall each time it
    could leave (what the Bug family's memory is for); it must never hit the wall for that."""
    (run,) = evaluator.run_layouts(load_classical("classical:dwa"), [U_TRAP])
    assert run.outcome == "timeout"


def test_fgrl_eval_and_the_field_trial_take_classical_controllers_as_models(lcm_bus, tmp_path):
    out = tmp_path / "eval.json"
    done = subprocess.run([sys.executable, "-m", "fgrl.evaluation.cli", "classical:dwa", "classical:tangent-bug",
                           "--envs", "env1", "--episodes", "4", "--worlds", "2", "--json", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    results = json.loads(out.read_text())
    assert set(results) == {"classical:dwa", "classical:tangent-bug"}
    assert all(len(r["env1"]["outcomes"]) == 4 for r in results.values())
    wrong = subprocess.run([sys.executable, "-m", "fgrl.evaluation.cli", "classical:astar", "--envs", "env1"],
                           capture_output=True, text=True)  # fmt: skip
    assert wrong.returncode == 2 and "no such controller" in wrong.stderr and "classical:dwa" in wrong.stderr
    # two fgrl-drive processes, one per robot
    summary = sim_trial(tmp_path / "trial", lcm_bus, "--trials", "1", "--policy", "classical:tangent-bug")
    assert summary["policy"] == "classical:tangent-bug" and summary["robot_runs"] == 2
    assert summary["layout"]["name"] == "paper"  # the trial's record keeps the layout it ran on


def test_a_controller_reads_only_the_policys_observation():
    obs = observation(np.full(TASK.beams, 2.0), 0.0, 0.0, 0.0, 0.5, -0.25, (3.0, 4.0), TASK)
    scan = read_scan(obs, TASK)
    assert np.allclose(scan.ranges, 2.0) and math.isclose(scan.goal_distance, 5.0, rel_tol=1e-6)
    assert math.isclose(scan.goal_heading, math.atan2(4.0, 3.0), rel_tol=1e-6)
    assert math.isclose(scan.v, 0.5, rel_tol=1e-6) and math.isclose(scan.w, -0.25, rel_tol=1e-6)
    assert np.allclose(scan.goal, (3.0, 4.0), atol=1e-5)


def test_dwa_arcs_are_circles_and_a_boxed_in_robot_turns_on_the_spot():
    (path,) = arcs(np.array([1.0]), np.array([1.0]), np.array([math.pi]))  # half a circle of radius 1
    assert np.allclose(path[0], (0.0, 2.0, math.pi), atol=1e-9)
    dwa = load_classical("classical:dwa")
    boxed = observation(np.full(TASK.beams, 0.56), 0, 0, 0, 0, 0, (5.0, 0.0), TASK)
    from fgrl.task.episode import Percept

    (action,) = dwa.decide([Percept(boxed, (0.0, 0.0, 0.0))], [dwa.begin()])
    assert action[0] == -1.0 and abs(action[1]) == 1.0  # v = 0, w = +-w_max


def test_an_unknown_controller_is_refused_by_name():
    with pytest.raises(ClassicalError, match="classical:tangent-bug"):
        load_classical("classical:bug3")
    with pytest.raises(PolicyError, match="no such controller"):
        load_policy("classical:bug3")
