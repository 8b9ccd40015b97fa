"""The navigator (fgrl.navigator): its grid of what was seen, its planner's ways (straight in the
open, out of a U it has looked into, none to a walled-off goal), the observation it hands the
learned policy, its turn on the spot, its settings and files, and in fgrl-sim the U-trap that the
shipped FGRL policy alone does not leave."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from sim_trial import sim_trial

from fgrl.cli import ConfigError
from fgrl.navigator import Navigator
from fgrl.navigator.config import PlannerConfig
from fgrl.navigator.grid import SeenGrid
from fgrl.navigator.planner import WayPlanner
from fgrl.paths import REPO_ROOT
from fgrl.rl.policy import PolicyError, load_policy
from fgrl.task.config import TaskConfig
from fgrl.task.episode import Percept
from fgrl.task.observation import frame_parts, observation

TASK = TaskConfig()
CONFIG = PlannerConfig()
FGRL = REPO_ROOT / "models" / "fgrl.pt"


def segment_points(x0: float, y0: float, x1: float, y1: float, spacing: float = 0.05) -> np.ndarray:
    n = max(2, int(math.hypot(x1 - x0, y1 - y0) / spacing) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.array([x0, y0]) + t * np.array([x1 - x0, y1 - y0])


def seen(grid: SeenGrid, points: np.ndarray) -> None:
    """Marks points [m] as seen, each a return 0.1 m ahead of a pose just behind it."""
    for x, y in points:
        grid.record(np.array([0.1]), np.array([0.0]), (x - 0.1, y, 0.0), TASK.range_max)


def clearance_of(way: np.ndarray, points: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(way[:, None, :] - points[None, :, :], axis=2)))


# A U seen from inside, its mouth facing away from the goal (tests/test_classical.py's U-trap).
U_WALLS = np.concatenate([segment_points(3.0, 3.75, 5.25, 3.75), segment_points(3.0, 6.25, 5.25, 6.25),
                          segment_points(5.25, 3.75, 5.25, 6.25)])  # fmt: skip


def test_the_grid_marks_each_return_where_it_was_seen_and_counts_what_is_new():
    grid = SeenGrid((1.0, 2.0), reach=5.0, cell=0.1)
    # Facing +y from (1, 2): a return 2 m ahead is at (1, 4); one to the left (+90 deg) at (0, 2).
    grid.record(np.array([2.0, 1.0, TASK.range_max]), np.array([0.0, math.pi / 2, -math.pi / 2]),
                (1.0, 2.0, math.pi / 2), TASK.range_max)  # fmt: skip
    marked = grid.centre(np.argwhere(grid.occupied))
    assert len(marked) == 2  # the reading at range_max saw nothing
    assert np.allclose(sorted(map(tuple, marked)), [(0.05, 2.05), (1.05, 4.05)], atol=0.051)
    assert grid.version == 1
    grid.record(np.array([2.0]), np.array([0.0]), (1.0, 2.0, math.pi / 2), TASK.range_max)
    assert grid.version == 1  # nothing new
    grid.record(np.array([10.0]), np.array([0.0]), (1.0, 2.0, 0.0), 20.0)  # beyond the grid's reach: ignored
    assert grid.version == 1 and grid.occupied.sum() == 2


def test_in_the_open_the_way_is_the_straight_line_and_the_waypoint_on_it():
    grid = SeenGrid((0.0, 0.0), reach=8.0, cell=CONFIG.cell)
    plan = WayPlanner(grid, (5.0, 0.0), CONFIG).plan((0.0, 0.0))
    assert plan is not None
    assert plan.length == pytest.approx(5.0, rel=0.03)
    assert np.abs(plan.way[:, 1]).max() < CONFIG.cell
    assert plan.waypoint[0] == pytest.approx(CONFIG.lookahead, abs=CONFIG.cell) and abs(plan.waypoint[1]) < CONFIG.cell


def test_from_inside_a_seen_u_the_way_leaves_by_its_mouth_and_keeps_clear():
    grid = SeenGrid((4.3, 5.0), reach=9.0, cell=CONFIG.cell)
    seen(grid, U_WALLS)
    plan = WayPlanner(grid, (8.5, 5.0), CONFIG).plan((4.3, 5.0))
    assert plan is not None
    # Out of the mouth (x < 3), round an arm, on to the goal: at least 1.3 + 2.5 + 2 m more than the
    # straight 4.2 m that the closed end blocks.
    assert plan.way[:, 0].min() < 3.0 and plan.length > 8.0
    assert plan.waypoint[0] < 4.3  # the policy is sent away from the goal, towards the mouth
    assert clearance_of(plan.way[1:-1], U_WALLS) >= CONFIG.keep_clear - CONFIG.cell


def test_no_way_to_a_walled_off_goal_or_one_inside_what_was_seen():
    ring = np.concatenate([segment_points(7.0, 4.0, 9.0, 4.0), segment_points(9.0, 4.0, 9.0, 6.0),
                           segment_points(9.0, 6.0, 7.0, 6.0), segment_points(7.0, 6.0, 7.0, 4.0)])  # fmt: skip
    grid = SeenGrid((2.0, 5.0), reach=9.0, cell=CONFIG.cell)
    seen(grid, ring)
    assert WayPlanner(grid, (8.0, 5.0), CONFIG).plan((2.0, 5.0)) is None  # inside the ring
    assert WayPlanner(grid, (7.0, 5.0), CONFIG).plan((2.0, 5.0)) is None  # on its wall


def test_the_shortest_way_tree_is_kept_until_something_new_is_seen():
    grid = SeenGrid((4.3, 5.0), reach=9.0, cell=CONFIG.cell)
    seen(grid, U_WALLS)
    planner = WayPlanner(grid, (8.5, 5.0), CONFIG)
    first = planner.plan((4.3, 5.0))
    tree = planner._tree
    again = planner.plan((4.2, 5.0))
    assert planner._tree is tree and again.length < first.length  # 0.1 m nearer the mouth
    seen(grid, segment_points(3.0, 3.75, 3.0, 6.25))  # the mouth closed: no way out any more
    assert planner.plan((4.2, 5.0)) is None and planner._tree is not tree


def test_a_sighting_away_from_the_way_keeps_the_tree_and_the_way_a_new_tree_would_give():
    grid = SeenGrid((1.0, 5.0), reach=9.0, cell=CONFIG.cell)
    seen(grid, segment_points(4.0, 3.5, 4.0, 8.0))  # a wall across the straight way, its near end below
    planner = WayPlanner(grid, (8.0, 5.0), CONFIG)
    assert planner.plan((1.0, 5.0)).way[:, 1].min() < 3.5  # round the lower end
    tree = planner._tree
    # Sightings by the upper end, which the way does not take (inside the window: one beyond what it
    # holds makes it larger, and the tree again)
    for far in (segment_points(2.0, 7.6, 2.5, 7.9), segment_points(6.0, 7.5, 6.5, 7.9)):
        seen(grid, far)
        kept = planner.plan((1.1, 5.0))
        assert planner._tree is tree
        fresh = WayPlanner(grid, (8.0, 5.0), CONFIG).plan((1.1, 5.0))
        assert kept.waypoint == pytest.approx(fresh.waypoint) and kept.length == pytest.approx(fresh.length)
        assert np.allclose(kept.way, fresh.way)
    seen(grid, segment_points(4.6, 2.2, 5.2, 2.2))  # beside the lower end, where the way goes round
    near = planner.plan((1.1, 5.0))
    assert planner._tree is not tree
    fresh = WayPlanner(grid, (8.0, 5.0), CONFIG).plan((1.1, 5.0))
    assert near.length == pytest.approx(fresh.length) and np.allclose(near.way, fresh.way)


class Stub:
    """A policy that remembers the observations it was handed and always drives straight on."""

    def __init__(self) -> None:
        self.task, self.meta, self.seen = TASK, {}, []

    def begin(self):
        return "inner state"

    def decide(self, percepts, states):
        assert all(s == "inner state" for s in states)  # the learned policy's own state is carried
        self.seen += [p.obs for p in percepts]
        return np.ones((len(percepts), 2), dtype=np.float32)


def percept(pose, goal, ranges=None) -> Percept:
    ranges = np.full(TASK.beams, TASK.range_max) if ranges is None else ranges
    return Percept(observation(ranges, *pose, 0.0, 0.0, goal, TASK), pose)


def test_in_the_open_the_policy_sees_the_goal_where_it_is():
    stub = Stub()
    navigator = Navigator(stub)
    state = navigator.begin()
    pose, goal = (1.0, 1.0, 0.3), (1.0 + 4 * math.cos(0.8), 1.0 + 4 * math.sin(0.8))
    action = navigator.decide([percept(pose, goal)], [state])
    assert np.allclose(action, 1.0)  # the policy drives
    _, distance, heading, _, _ = frame_parts(stub.seen[0], TASK)
    assert distance == pytest.approx(4.0, rel=0.03) and heading == pytest.approx(0.5, abs=math.radians(3))


def test_the_policy_is_never_told_of_a_goal_further_than_it_trained_with():
    # In the open, 8 m away: the heading is the goal's, the distance the longest the policy knows.
    stub = Stub()
    navigator = Navigator(stub)
    navigator.decide([percept((0.0, 0.0, 0.0), (8.0, 0.0))], [navigator.begin()])
    _, distance, heading, _, _ = frame_parts(stub.seen[0], TASK)
    assert distance == pytest.approx(CONFIG.longest_goal) and heading == pytest.approx(0.0, abs=math.radians(3))
    # Round a wall seen across the straight way: the way is longer than the cap, and so is what the
    # policy would be told without it; a wider cap passes the way's length on.
    wall = segment_points(2.0, -3.0, 2.0, 3.0)
    told = {}
    for cap in (CONFIG.longest_goal, 20.0):
        stub = Stub()
        navigator = Navigator(stub, PlannerConfig(longest_goal=cap))
        state = navigator.begin()
        navigator.decide([percept((0.0, 0.0, 0.0), (4.0, 0.0))], [state])
        seen(state.grid, wall)
        navigator.decide([percept((0.0, 0.0, 0.0), (4.0, 0.0))], [state])
        told[cap] = frame_parts(stub.seen[-1], TASK)[1]
        way = state.plan.length
    assert way > 7.0 and told[CONFIG.longest_goal] == pytest.approx(CONFIG.longest_goal)
    assert told[20.0] == pytest.approx(way, rel=1e-5)


def test_a_waypoint_behind_turns_the_robot_on_the_spot_on_its_side_until_it_is_ahead():
    navigator = Navigator(Stub())
    state = navigator.begin()
    goal = (-4.0, 0.5)  # behind and a little to the left of a robot at the origin facing +x
    assert np.allclose(navigator.decide([percept((0.0, 0.0, 0.0), goal)], [state]), [[-1.0, 1.0]])
    # The waypoint now a little right of straight behind (the robot's heading off by 0.2 rad): the
    # turn goes on the same way (nearly behind, the side chosen is kept) rather than back.
    assert np.allclose(navigator.decide([percept((0.0, 0.0, -0.2), goal)], [state]), [[-1.0, 1.0]])
    right = navigator.begin()
    assert np.allclose(navigator.decide([percept((0.0, 0.0, 0.0), (-4.0, -2.5))], [right]), [[-1.0, -1.0]])
    # Within turn_until of the heading: the policy drives again.
    assert np.allclose(navigator.decide([percept((0.0, 0.0, math.pi - 0.4), goal)], [state]), 1.0)
    never = Navigator(Stub(), PlannerConfig(turn_from=180.0, turn_until=45.0))
    assert np.allclose(never.decide([percept((0.0, 0.0, 0.0), goal)], [never.begin()]), 1.0)


def test_a_robot_standing_with_its_waypoint_to_the_side_turns_on_the_spot_towards_it():
    """PlannerConfig.stall_turn: the policy frozen with the waypoint 80 degrees off (it would not turn
    towards a gap) is turned towards it once it has stood that long; a moving robot is left alone."""
    goal = (4.0 * math.cos(math.radians(80)), 4.0 * math.sin(math.radians(80)))  # 80 degrees to the left

    def actions(config: PlannerConfig, v: float, decisions: int) -> list:
        navigator, pose = Navigator(Stub(), config), (0.0, 0.0, 0.0)
        state = navigator.begin()
        seen_at = Percept(observation(np.full(TASK.beams, TASK.range_max), *pose, v, 0.0, goal, TASK), pose)
        return [tuple(navigator.decide([seen_at], [state])[0]) for _ in range(decisions)]

    after = round(1.0 / TASK.decision_period_s)  # decisions in the stall_turn of 1 s
    standing = actions(PlannerConfig(stall_turn=1.0), 0.0, after + 1)
    assert all(np.allclose(a, 1.0) for a in standing[: after - 1])  # the policy drives (the stub's action)
    assert np.allclose(standing[-1], (-1.0, 1.0))  # then it turns left on the spot
    assert all(np.allclose(a, 1.0) for a in actions(PlannerConfig(stall_turn=1.0), 0.3, after + 5))  # moving
    assert all(np.allclose(a, 1.0) for a in actions(PlannerConfig(stall_turn=0.0), 0.0, after + 5))  # off: never
    # A file written before the stall turn existed drives as it did then: without it.
    assert PlannerConfig.from_dict({"stall_turn": 2.0}).stall_turn == 2.0
    assert PlannerConfig.from_dict({}).stall_turn == 0.0


def test_near_what_the_scan_sees_the_brake_caps_the_speed_and_leaves_the_turn():
    from fgrl.task.observation import action_to_velocity

    def speed_and_turn(nearest: float, config: PlannerConfig = CONFIG) -> tuple[float, float]:
        navigator = Navigator(Stub(), config)
        ranges = np.full(TASK.beams, TASK.range_max)
        ranges[3] = nearest  # off to the right: a side-swipe's wall
        action = navigator.decide([percept((0.0, 0.0, 0.0), (4.0, 0.0), ranges)], [navigator.begin()])[0]
        return action_to_velocity(action, TASK)

    top = TASK.v_max
    assert speed_and_turn(CONFIG.brake_from + 0.01) == pytest.approx((top, TASK.w_max))
    v, w = speed_and_turn(TASK.collision_distance)
    assert v == pytest.approx(CONFIG.brake_floor * top, abs=1e-6) and w == pytest.approx(TASK.w_max)
    halfway = (CONFIG.brake_from + TASK.collision_distance) / 2
    assert speed_and_turn(halfway)[0] == pytest.approx((1 + CONFIG.brake_floor) / 2 * top, abs=1e-6)
    assert speed_and_turn(TASK.collision_distance, PlannerConfig(brake_from=0.0))[0] == pytest.approx(top)
    # A file written before the brake existed drives as it did then: no brake.
    before = {k: v for k, v in CONFIG.to_dict().items() if k != "brake_from"}
    assert PlannerConfig.from_dict(before).brake_from == 0.0


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ConfigError, match="cell"):
        PlannerConfig(cell=0.0)
    with pytest.raises(ConfigError, match="keep_clear"):
        PlannerConfig(wall=0.8, keep_clear=0.6)
    with pytest.raises(ConfigError, match="turn_until"):
        PlannerConfig(turn_from=30.0, turn_until=45.0)
    with pytest.raises(ConfigError, match="lookahaed"):
        PlannerConfig.from_dict({"lookahaed": 1.0})
    assert PlannerConfig.from_dict(CONFIG.to_dict()) == CONFIG


def test_navigator_models_and_files_with_planner_settings_load_as_navigators(tmp_path):
    import torch

    from fgrl.rl.torch_policy import export_onnx, hidden_sizes, load_torch_policy, save_policy

    combined = load_policy(f"navigator:{FGRL}")
    assert isinstance(combined, Navigator) and combined.meta["planner"] == CONFIG.to_dict()
    with pytest.raises(PolicyError, match="navigator already"):
        load_policy(f"navigator:navigator:{FGRL}")
    with pytest.raises(PolicyError, match="no-such"):
        load_policy("navigator:no-such.pt")
    inner = load_torch_policy(FGRL)
    settings = PlannerConfig(lookahead=1.0).to_dict()
    save_policy(tmp_path / "nav.pt", inner.actor, inner.task, hidden_sizes(inner.actor), planner=settings)
    loaded = load_policy(tmp_path / "nav.pt")
    assert isinstance(loaded, Navigator) and loaded.config.lookahead == 1.0
    assert export_onnx(loaded.policy, tmp_path / "nav.onnx") <= 1e-5
    exported = load_policy(tmp_path / "nav.onnx")  # the robot's navigator, without torch
    assert isinstance(exported, Navigator) and exported.config == loaded.config
    obs = np.random.default_rng(0).uniform(0, 1, (1, TASK.observation_size)).astype(np.float32)
    assert np.allclose(exported.policy.decide([SimpleNamespace(obs=obs[0])], [None]),
                       loaded.policy.decide([SimpleNamespace(obs=obs[0])], [None]), atol=1e-5)  # fmt: skip
    save_policy(tmp_path / "bad.pt", inner.actor, inner.task, hidden_sizes(inner.actor), planner={"lookahead": -1.0})
    with pytest.raises(PolicyError, match="bad.pt.*planner"):
        load_policy(tmp_path / "bad.pt")
    assert torch.equal(next(loaded.policy.actor.parameters()), next(inner.actor.parameters()))


def test_the_navigator_takes_the_shipped_policy_out_of_the_u_trap_it_cannot_leave_alone(evaluator):
    from tests.test_classical import LONG_WALL, U_TRAP

    alone = evaluator.run_layouts(load_policy(FGRL), [U_TRAP])
    assert alone[0].outcome != "success"
    trapped, walled = evaluator.run_layouts(load_policy(f"navigator:{FGRL}"), [U_TRAP, LONG_WALL], record=True)
    assert trapped.outcome == "success" and walled.outcome == "success", (trapped.steps, walled.steps)
    xs = np.array([p[0] for p in trapped.poses])
    assert xs.min() < 3.0  # out by the mouth


def test_fgrl_eval_and_the_field_trial_take_a_navigator(lcm_bus, tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "fgrl.evaluation.cli", f"navigator:{FGRL}", "--envs", "concave-bays", "--episodes", "2",
         "--worlds", "2", "--quiet", "--json", str(tmp_path / "eval.json")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert list(json.loads((tmp_path / "eval.json").read_text())) == ["navigator:fgrl"]
    summary = sim_trial(tmp_path / "trial", lcm_bus, "--trials", "1", "--policy", f"navigator:{FGRL}")
    assert summary["robot_runs"] == 2 and summary["error_rate"] == 0.0, summary


def test_fgrl_policy_writes_a_navigator_file_and_exports_it(tmp_path):
    from fgrl.rl.policy_cli import main

    assert main(["navigator", str(FGRL), "--out", str(tmp_path / "navigator.pt")]) == 0
    written = load_policy(tmp_path / "navigator.pt")
    assert isinstance(written, Navigator) and written.config == CONFIG
    assert main(["export", str(tmp_path / "navigator.pt"), "--out", str(tmp_path / "navigator.onnx")]) == 0
    assert isinstance(load_policy(tmp_path / "navigator.onnx"), Navigator)
    assert main(["navigator", str(tmp_path / "navigator.pt"), "--out", str(tmp_path / "again.pt")]) == 2
    assert main(["navigator", str(FGRL), "--out", str(tmp_path / "navigator.onnx")]) == 2


def test_alone_gives_the_learned_policy_of_a_navigators_file_without_its_planner(tmp_path):
    """alone:FILE: what the report gives apart from the combination, for a file that drives as the
    navigator (models/navigator.pt); a file that drives alone already is refused, not passed through."""
    from pathlib import Path

    import torch

    from fgrl.evaluation.cli import find_policy, model_name
    from fgrl.rl.onnx_policy import OnnxPolicy
    from fgrl.rl.policy_cli import main
    from fgrl.rl.torch_policy import Policy, load_torch_policy

    assert main(["navigator", str(FGRL), "--out", str(tmp_path / "nav.pt")]) == 0
    assert main(["export", str(tmp_path / "nav.pt"), "--out", str(tmp_path / "nav.onnx")]) == 0
    alone = load_policy(f"alone:{tmp_path / 'nav.pt'}")
    assert isinstance(alone, Policy) and not isinstance(alone, Navigator)
    for mine, theirs in zip(alone.actor.parameters(), load_torch_policy(FGRL).actor.parameters(), strict=True):
        assert torch.equal(mine, theirs)
    assert isinstance(load_policy(f"alone:{tmp_path / 'nav.onnx'}"), OnnxPolicy)
    with pytest.raises(PolicyError, match="does not drive as the navigator"):
        load_policy(f"alone:{FGRL}")
    assert model_name(Path(f"alone:{tmp_path / 'nav.pt'}"), set()) == "alone:nav"
    # a run directory: its policy file is found, the prefix kept
    (tmp_path / "run" / "aggregator").mkdir(parents=True)
    (tmp_path / "nav.pt").rename(tmp_path / "run" / "aggregator" / "global-policy.pt")
    found = find_policy(Path(f"alone:{tmp_path / 'run'}"))
    assert found == Path(f"alone:{tmp_path / 'run' / 'aggregator' / 'global-policy.pt'}")


def test_the_shipped_navigator_is_the_records_fgrl_trained_along_the_way_and_its_export_decides_the_same():
    """models/navigator.pt is seed 1's FGRL of experiments/waypoints (models/navigator.md), bit for bit,
    with the planner's defaults; its ONNX export decides as it does."""
    import hashlib

    from fgrl.paths import SHIPPED_MODELS
    from fgrl.rl.torch_policy import probe_observations

    trained = REPO_ROOT / "experiments" / "waypoints" / "seed-1" / "models" / "FGRL.pt"
    digest = [hashlib.sha256(p.read_bytes()).hexdigest() for p in (SHIPPED_MODELS / "navigator.pt", trained)]
    assert digest[0] == digest[1]
    shipped = load_policy(SHIPPED_MODELS / "navigator.pt")
    assert isinstance(shipped, Navigator) and shipped.config == CONFIG and shipped.policy.task.waypoints
    exported = load_policy(SHIPPED_MODELS / "navigator.onnx")
    assert isinstance(exported, Navigator) and exported.config == CONFIG
    obs = probe_observations(shipped.policy.task, n=200)
    assert np.abs(exported.policy.act(obs) - shipped.policy.act(obs)).max() <= 1e-5


def test_a_learner_trained_along_the_way_stores_what_the_policy_was_shown_and_rewards_progress_to_its_waypoint(
    sim, lcm_bus, tmp_path, monkeypatch
):
    """TaskConfig.waypoints: the replay holds the observations the navigator showed the policy (the
    waypoint's goal), each transition's next one the next shown, and eq. 7's progress towards the
    waypoint the decision was sent to instead of the goal; its policy files load as the navigator."""
    import dataclasses

    from fgrl.agent import learner as learner_module
    from fgrl.agent.config import AgentConfig
    from fgrl.agent.learner import Learner, ResumeMismatch
    from fgrl.agent.training import train
    from fgrl.rl.config import TD3Config
    from fgrl.task.env import NavEnv
    from fgrl.task.observation import goal_distance

    seen_decisions = []

    def spying_play(env, policy, **kw):
        assert isinstance(policy, Navigator)
        for d in learner_module_play(env, policy, **kw):
            s = d.state
            seen_decisions.append((s.shown.copy(), s.aim, s.pose, env.current.pose, d))
            yield d

    learner_module_play = learner_module.play
    monkeypatch.setattr(learner_module, "play", spying_play)
    task = TaskConfig(max_steps=150, waypoints=True)
    env = NavEnv("env3", robot="r0", lcm_url=lcm_bus, task=task, layout_seed=1)
    td3 = dataclasses.replace(TD3Config(), n_step=1, warmup_steps=10**6, velocity_augmentation=0.0, buffer_size=5000)
    learner = Learner(env, AgentConfig(episodes=1, seed=3, td3=td3), tmp_path)
    train(learner, episodes=1, eval_episodes=0, quiet=True)
    data, n = learner.buffer.data, learner.buffer.size
    assert n == len(seen_decisions) > 10
    shown = np.stack([s[0] for s in seen_decisions])
    np.testing.assert_array_equal(data["obs"][:n], shown)
    np.testing.assert_array_equal(data["next_obs"][: n - 1], shown[1:])
    raw = np.stack([s[4].obs for s in seen_decisions])
    assert np.any(shown != raw)  # what it was shown is not the goal's straight line
    mu, scale = env.reward_config.mu, env.reward_scale
    for k, (_, aim, before, after, d) in enumerate(seen_decisions):
        to_aim = math.dist(aim, before[:2]) - math.dist(aim, after[:2])
        to_goal = goal_distance(d.obs, task) - goal_distance(d.next_obs, task)
        assert data["reward"][k, 0] == pytest.approx(d.reward + scale * mu * (to_aim - to_goal), abs=1e-5)
    assert isinstance(load_policy(tmp_path / "policy.pt"), Navigator)
    with pytest.raises(ResumeMismatch, match="--waypoints True, not False"):
        Learner(NavEnv("env3", robot="r0", lcm_url=lcm_bus, task=TaskConfig(max_steps=150)), learner.config,
                tmp_path).load()  # fmt: skip
    env.close()
