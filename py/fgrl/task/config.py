"""The task's constants (sensor, limits, termination, reward), with the paper's values.

Paper: Tian et al. 2024, sections 3.1.2-3.1.4 and Table 1; the contract where
the paper is silent is docs/contract.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fgrl.cli import ConfigError, check_bounds
from fgrl.task.frame import FrameLayout

EVAL_LAYOUT_SEED = 10_000
"""Models trained with seed S are evaluated on the layouts of seed EVAL_LAYOUT_SEED + S: the
experiments on the train stream (their records were drawn before the streams existed, and the
experiments' training seeds are multiples of 1000), an agent's own evaluation on the eval stream
(fgrl.scenarios.generator.STREAMS), which no training draws from."""

REWARD_SCALE = 0.01
"""What the environment multiplies eq. 4-9's reward by before a learner sees it: the paper's
rewards reach hundreds per step, and critics that must output thousands learn slowly from a zero
start. Episode returns logged and every reported number stay at the paper's scale."""

MAX_RAYS_PER_BEAM = 64
"""The most rays per LiDAR beam fgrl-sim accepts (cpp/sim/robot_profile.hpp, kMaxRaysPerBeam)."""

FIELD_OF_VIEW = math.pi
"""The arc the policy's beams span, centred on the robot's heading, beam 0 on its right [rad].
This module is the sensor's one description: fgrl-sim's LiDAR defaults (cpp/sim/robot_profile.hpp)
and fgrl_deploy.conventions.policy_beams' defaults are held to TaskConfig's by
tests/test_sensor_contract.py."""


@dataclass(frozen=True)
class RewardConfig:
    """Reward of eq. 4-9."""

    collision: float = -200.0
    """r_collision when d_min <= d_lim (eq. 5)."""
    delta: float = -15.0
    """Collision adjustment coefficient in -exp(delta * (d_min / d_s - 0.5)) (eq. 5)."""
    arrive: float = 200.0
    """r_arrive on reaching the goal (eq. 6)."""
    mu: float = 500.0
    """Distance reward coefficient: r_distance = mu * (previous - current distance) (eq. 7)."""
    speed_penalty: float = -5.0
    """r_v and r_w each, when the speed reaches its permitted maximum (eq. 8-9)."""
    v_max_fraction: float = 0.95
    """v_max of eq. 8 as a fraction of the robot's top speed (the paper gives no value)."""
    w_max_fraction: float = 0.95
    """w_max of eq. 9 as a fraction of the robot's top turn rate (the paper gives no value)."""


@dataclass(frozen=True)
class TaskConfig:
    """What the robot senses, may do, and when an episode ends."""

    range_max: float = 3.5
    """d_s: the LiDAR's range, and what a beam with no return reads [m]."""
    beams: int = 24
    """LiDAR beams in the observation (front 180 degrees)."""
    rays_per_beam: int = 8
    """Rays the simulator casts across each beam's sector (its angle +- half the beam spacing),
    the beam reading the nearest hit (`fgrl-sim --rays-per-beam`, whose default this must
    equal; the bridge's `--beam-model sector` does the same with a real scan's 1-degree
    readings). 1: one ray at the beam's angle, blind to a shelf leg between two beams (env6:
    60-67% success, 83% with 8; docs/findings.md). A policy file records it; files from before
    it existed mean 1."""
    collision_distance: float = 0.5
    """d_lim: a reading at or below this is a collision [m]."""
    arrival_distance: float = 0.5
    """The goal is reached when the robot's centre is this close [m]."""
    max_steps: int = 1000
    """Timeout: steps per episode (the paper does not say)."""
    v_max: float = 1.0
    """Top linear speed; actions map to [0, v_max] [m/s]."""
    w_max: float = 1.0
    """Top turn rate; actions map to [-w_max, w_max] [rad/s]."""
    distance_scale: float = 10.0
    """The goal distance enters the observation divided by this [m]."""
    decision_steps: int = 3
    """Scans per policy decision: the action holds for this many steps (1/30 s each), so the
    policy decides at 10 Hz. Steps, timeouts and every reported count stay in scans (the
    paper's steps). At 30 decisions per second one action changes the state so little that
    the critics cannot tell actions apart (advantages shrink with the control period); see
    docs/agents.md."""
    step_s: float = 1 / 30
    """The simulator's step in training [s] (fgrl-sim --rate 30). A policy file records it, so
    `decision_period_s` tells a real robot how often the policy expects to decide."""
    reward_per_decision: bool = True
    """Evaluate eq. 4-9 once per decision, at its last scan (and at the scan that ends an
    episode), with the distance progress since the previous decision; 0 in between. The
    agent's step is then the decision, as for a 10 Hz robot: eq. 5's penalty near
    obstacles counts once per 0.1 s instead of three times, while progress, arrival and
    collision add up the same (greedy success in env1 71-79% -> 82-88% when it came).
    Off: the reward of every scan."""

    history: int = 1
    """Decisions the policy sees: the current one's observation followed by those of `history - 1`
    decisions before it, history_stride decisions apart, the newest first
    (fgrl.task.observation.DecisionHistory). The paper's policy sees the current scan alone (1): it
    remembers nothing, so a way round an obstacle that first turns from the goal must be chosen
    again at every decision from scans that no longer show what it was for. Tried with stride 5
    (docs/findings.md): TD3-env4 5 points up on the mean of env1-env6 in each of three
    seeds, the federated models level; not a default (the input is no longer the paper's 28
    numbers). A policy file records it; files from before it existed mean 1."""
    history_stride: int = 1
    """Decisions between two observations of the history (with decision_steps 3 and stride 5, the
    policy of history 4 sees now, 0.5, 1 and 1.5 s ago)."""
    memory_sectors: int = 0
    """Sectors of the memory of the way so far around the robot (fgrl.task.memory.PointMemory: the
    nearest remembered obstacle point and the nearest point of its own trail in each of them, after
    the frames of the observation); 0: none, the paper's policy. Even, so that it mirrors. A policy
    file records it; files from before it existed mean 0."""
    memory_decisions: int = 300
    """Decisions the memory keeps (300: the last 30 s at 10 Hz)."""
    waypoints: bool = False
    """Train along the navigator's way (fgrl.navigator, its default PlannerConfig): the goal the
    policy sees is the planner's waypoint, the turn on the spot and the brake act as they do when it
    drives, and eq. 7's progress counts towards the waypoint it was shown instead of the goal
    (fgrl.navigator.waypoint_progress). Beyond the paper, whose policy is sent straight at the goal:
    a policy that learns what the planner asks of it (a passage the planner takes, a goal behind).
    Its policy files load as the navigator. A policy file records it; files from before it existed
    mean off."""

    def __post_init__(self) -> None:
        at_least_one = ("beams", "max_steps", "decision_steps", "history", "history_stride", "memory_decisions")
        check_bounds(
            self,
            {"rays_per_beam": (1, MAX_RAYS_PER_BEAM), "memory_sectors": (0, 360)}
            | {n: (1, None) for n in at_least_one},
        )
        if self.memory_sectors % 2:
            raise ConfigError(f"memory_sectors must be even (it mirrors about the heading), not {self.memory_sectors}")

    @property
    def angle_min(self) -> float:
        """The angle of beam 0 [rad]: the robot's right."""
        return -FIELD_OF_VIEW / 2

    @property
    def angle_increment(self) -> float:
        """The angle between neighbouring beams, counter-clockwise [rad]."""
        return FIELD_OF_VIEW / (self.beams - 1) if self.beams > 1 else 0.0

    @property
    def decision_period_s(self) -> float:
        """How long one decision holds in training [s] (0.1 s: 3 steps of 1/30 s)."""
        return self.decision_steps * self.step_s

    @property
    def frame(self) -> FrameLayout:
        """Where each number of one decision's observation sits (fgrl.task.frame)."""
        return FrameLayout(self.beams)

    @property
    def frame_size(self) -> int:
        """Numbers in one decision's observation (fgrl.task.observation: ranges, goal, velocity)."""
        return self.frame.size

    @property
    def memory_size(self) -> int:
        """Numbers of the memory, after the frames (fgrl.task.memory)."""
        return 2 * self.memory_sectors

    @property
    def observation_size(self) -> int:
        """Numbers in the policy's input: one frame per decision of the history, then the memory."""
        return self.frame_size * self.history + self.memory_size

    def observation_mirror(self) -> tuple[list[int], list[float]]:
        """Index and sign of each number of the policy's input in its mirror image: each frame's
        (FrameLayout.mirror), then each half of the memory's sectors reversed."""
        index, sign = self.frame.mirror()
        size = self.frame_size
        out_index = [f * size + i for f in range(self.history) for i in index]
        out_sign = sign * self.history
        base, n = size * self.history, self.memory_sectors
        for half in range(2):
            out_index += [base + half * n + (n - 1 - j) for j in range(n)]
            out_sign += [1.0] * n
        return out_index, out_sign

    @property
    def heading_index(self) -> int:
        """Where the observation holds the goal's heading offset / pi."""
        return self.frame.heading


def wrap_angle(a: float) -> float:
    """a in (-pi, pi]."""
    a = math.remainder(a, 2 * math.pi)
    return a + 2 * math.pi if a <= -math.pi else a


def simulator_flags(task: TaskConfig) -> tuple[str, ...]:
    """fgrl-sim's LiDAR flags for the sensor a policy of `task` was trained with (its beams, field of
    view, range and rays per beam): every simulator this project starts for a policy gets these."""
    return (
        "--beams", str(task.beams), "--fov", f"{math.degrees(FIELD_OF_VIEW):g}",
        "--range-max", f"{task.range_max:g}", "--rays-per-beam", str(task.rays_per_beam),
    )  # fmt: skip
