"""Every constant of the task and of TD3, in one place, with the paper's values.

Paper: Tian et al. 2024, sections 3.1.2-3.1.4 and Table 1; the contract where
the paper is silent is docs/contract.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

MAX_RAYS_PER_BEAM = 64
"""The most rays per LiDAR beam fgrl-sim accepts (cpp/sim/robot_profile.cpp)."""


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
    (fgrl.nav.observation.DecisionHistory). The paper's policy sees the current scan alone (1): it
    remembers nothing, so a way round an obstacle that first turns from the goal must be chosen
    again at every decision from scans that no longer show what it was for. Tried with stride 5
    (docs/findings.md): TD3-env4 5 points up on the mean of env1-env6 in each of three
    seeds, the federated models level; not a default (the input is no longer the paper's 28
    numbers). A policy file records it; files from before it existed mean 1."""
    history_stride: int = 1
    """Decisions between two observations of the history (with decision_steps 3 and stride 5, the
    policy of history 4 sees now, 0.5, 1 and 1.5 s ago)."""

    @property
    def decision_period_s(self) -> float:
        """How long one decision holds in training [s] (0.1 s: 3 steps of 1/30 s)."""
        return self.decision_steps * self.step_s

    @property
    def frame_size(self) -> int:
        """Numbers in one decision's observation (fgrl.nav.observation: ranges, goal, velocity)."""
        return self.beams + 4

    @property
    def observation_size(self) -> int:
        """Numbers in the policy's input: one frame per decision of the history."""
        return self.frame_size * self.history

    @property
    def heading_index(self) -> int:
        """Where the observation holds the goal's heading offset / pi."""
        return self.beams + 1


@dataclass(frozen=True)
class TD3Config:
    """TD3 (Fujimoto et al. 2018) with the paper's learning rate and discount. The variants tried
    and not kept (heading features, critic layer norm, held random actions, noise-free episodes,
    a step cost, heading shaping, a discount-corrected or geodesic progress reward, a detour
    curriculum) left with the redesign; git history and docs/findings.md keep what they gave."""

    learning_rate: float = 4e-4
    """Adam step size of actor and critics (paper Table 1)."""
    gamma: float = 0.99
    """Discount (paper Table 1), per scan, or per decision with discount_per_decision."""
    discount_per_decision: bool = True
    """Apply gamma once per policy decision (the action-repeat convention of DQN's Atari
    agents: the agent's step is the decision) instead of once per scan: with
    decision_steps 3 the horizon triples. Goes with TaskConfig.reward_per_decision."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of actor and critics."""
    batch_size: int = 256
    """Transitions per update."""
    tau: float = 0.005
    """Target networks follow at this rate per update."""
    policy_noise: float = 0.2
    """Std of the target policy smoothing noise (action units, range [-1, 1])."""
    noise_clip: float = 0.5
    """Target smoothing noise is clipped to +-this."""
    policy_delay: int = 2
    """Actor and targets update once every this many critic updates."""
    exploration_noise: float = 0.3
    """Std of the Gaussian noise added to actions while training."""
    noise_correlation: float = 0.95
    """Step-to-step correlation of that noise (a stationary AR(1) Gaussian process, time
    constant about 0.7 s; 0: independent). At 30 steps per second independent noise
    averages out within centimetres; the first probe trainings learned nothing with it."""
    warmup_steps: int = 2000
    """Uniform random actions for this many steps before the policy acts."""
    buffer_size: int = 500_000
    """Replay buffer capacity [transitions]."""
    n_step: int = 5
    """Rewards summed over this many decisions before bootstrapping (n-step returns; 1: plain
    TD3). One decision moves the robot a few centimetres; n of them carry a reward n times
    further back per update (greedy success in env1 50% -> 66% when it came)."""
    velocity_augmentation: float = 1.0
    """Fraction of sampled transitions whose observed v is replaced by a uniform random one.
    The simulator is kinematic: the next state and the reward depend on the action, not on the
    velocity the robot had, so such a transition is as true as the original. Without it,
    correlated exploration teaches the actor to keep doing what it did (the observed
    velocity predicts the action in the data), and a robot at rest stays at rest. The observed
    turn rate w is kept: a policy that sees its last turn keeps turning the way it turned, where
    one that cannot flips left and right between two decisions (greedy success in env1
    92/84/82% -> 98/93/90% for seeds 0/1/2 when w was kept)."""
    mirror_augmentation: float = 0.5
    """Fraction of sampled transitions replayed as their mirror image (left for right: beams
    reversed, heading offset and w negated; fgrl.nav.augment), which the symmetric robot,
    LiDAR and reward make exactly as true (greedy success in env1 88/82/77% -> 92/84/82% for
    seeds 0/1/2 when it came). 0: off."""
    updates_per_step: int = 1
    """Gradient updates per policy decision."""
    preactivation_penalty: float = 0.1
    """Weight of the mean squared pre-tanh output in the actor's loss. An actor whose output
    sits on tanh's flat tail (v pinned at 0, say) gets almost no gradient from the critic
    and stays there; the penalty keeps outputs off the tails (greedy success in env1 96/91/87%
    -> 98/97/92% for seeds 0/1/2 when it came). 0: off (plain TD3)."""
    reward_scale: float = 0.01
    """The learner stores reward x this: the paper's rewards reach hundreds per step, and
    critics that must output thousands learn slowly from a zero start. The reward, the
    returns logged and every reported number stay the paper's."""


@dataclass(frozen=True)
class AgentConfig:
    """One agent process: how long it trains and where it writes."""

    episodes: int = 400
    """Training episodes (paper: 400 per agent)."""
    seed: int = 0
    """Seeds torch, the exploration noise and the scenario's layouts."""
    init_seed: int | None = None
    """Seeds the networks' initial weights (default: seed). Federated agents share one, as
    federated learning's clients start from one global model: weights of networks that
    started apart cannot be averaged meaningfully."""
    device: str = "cpu"
    """torch device: cpu or cuda."""
    threads: int = 1
    """torch threads (one agent per core)."""
    eval_episodes: int = 0
    """Greedy evaluation episodes after training (0: none)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    td3: TD3Config = field(default_factory=TD3Config)


def wrap_angle(a: float) -> float:
    """a in (-pi, pi]."""
    a = math.remainder(a, 2 * math.pi)
    return a + 2 * math.pi if a <= -math.pi else a
