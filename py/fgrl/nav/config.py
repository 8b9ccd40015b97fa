"""Every constant of the task and of TD3, in one place, with the paper's values.

Paper: Tian et al. 2024, sections 3.1.2-3.1.4 and Table 1; the contract where
the paper is silent is shared/reference/fgrl-spec.md.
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
    60-67% success, 83% with 8; docs/results.md). A policy file records it; files from before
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
    docs/results.md."""
    step_s: float = 1 / 30
    """The simulator's step in training [s] (fgrl-sim --rate 30). A policy file records it, so
    `decision_period_s` tells a real robot how often the policy expects to decide."""
    reward_per_decision: bool = True
    """Evaluate eq. 4-9 once per decision, at its last scan (and at the scan that ends an
    episode), with the distance progress since the previous decision; 0 in between. The
    agent's step is then the decision, as for a 10 Hz robot: eq. 5's penalty near
    obstacles counts once per 0.1 s instead of three times, while progress, arrival and
    collision add up the same (greedy success in env1 71-79% -> 82-88%, docs/results.md).
    Off: the reward of every scan."""

    history: int = 1
    """Decisions the policy sees: the current one's observation followed by those of `history - 1`
    decisions before it, history_stride decisions apart, the newest first
    (fgrl.nav.observation.DecisionHistory). The paper's policy sees the current scan alone (1): it
    remembers nothing, so a way round an obstacle that first turns from the goal must be chosen
    again at every decision from scans that no longer show what it was for. Tried with stride 5
    (docs/results.md, session 13): TD3-env4 5 points up on the mean of env1-env6 in each of three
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
    """TD3 (Fujimoto et al. 2018) with the paper's learning rate and discount."""

    learning_rate: float = 4e-4
    """Adam step size of actor and critics (paper Table 1)."""
    gamma: float = 0.99
    """Discount (paper Table 1), per scan, or per decision with discount_per_decision."""
    discount_per_decision: bool = True
    """Apply gamma once per policy decision (the action-repeat convention of DQN's Atari
    agents: the agent's step is the decision) instead of once per scan: with
    decision_steps 3 the horizon triples. Goes with TaskConfig.reward_per_decision."""
    heading_features: bool = False
    """The networks take the goal's heading offset as its sine and cosine (one input more, the
    observation itself unchanged; fgrl.nav.networks.heading_features): a goal just left of
    straight behind and one just right of it are neighbours then, not opposite ends of the
    input range."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of actor and critics."""
    critic_layer_norm: bool = False
    """Normalise each hidden layer of the critics over its units before the ReLU (LayerNorm
    without gain or bias; Ball et al. 2023): a critic's output is then bounded by the norm of
    its last layer, so its values at actions and states it never saw cannot run off. Off:
    TD3's plain critics."""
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
    exploration_noise_final: float | None = None
    """If set, the noise std falls linearly to this over the training episodes (None: constant)."""
    noise_correlation: float = 0.95
    """Step-to-step correlation of that noise (a stationary AR(1) Gaussian process, time
    constant about 0.7 s; 0: independent). At 30 steps per second independent noise
    averages out within centimetres; the first probe trainings learned nothing with it."""
    hold_probability: float = 0.0
    """Per step, the chance to start holding one uniformly random action for a while
    (temporally-extended epsilon-greedy, Dabney et al. 2021). Small Gaussian noise never
    turns a robot around in place. Tried against the greedy freeze (docs/results.md) and
    not kept as a default. 0: off."""
    hold_steps: tuple[int, int] = (10, 60)
    """A held action lasts a uniform number of steps in this range (0.33-2 s at 30 Hz)."""
    greedy_every: int = 0
    """Every this many training episodes, one without exploration noise, learned from like the
    rest: the critic then sees what the greedy policy does (a turn that flips back and forth
    between two decisions, say, which noise breaks and so hides from the replay). 0: never."""
    greedy_patience: int = 0
    """In a noise-free training episode (greedy_every), the decisions without 0.1 m of progress
    toward the goal after which the noise comes back for the rest of the episode (0: never): the
    replay gets the greedy policy's own stalls, briefly, and then a noisy way on, where a whole
    noise-free episode fills it with standing still. 0: off."""
    warmup_steps: int = 2000
    """Uniform random actions for this many steps before the policy acts."""
    buffer_size: int = 500_000
    """Replay buffer capacity [transitions]."""
    n_step: int = 5
    """Rewards summed over this many decisions before bootstrapping (n-step returns; 1: plain
    TD3). One decision moves the robot a few centimetres; n of them carry a reward n times
    further back per update (greedy success 50% -> 66% in env1, docs/results.md)."""
    velocity_augmentation: float = 1.0
    """Fraction of sampled transitions whose observed v (and w, see velocity_augmentation_turn) is
    replaced by a uniform random one.
    The simulator is kinematic: the next state and the reward depend on the action, not on the
    velocity the robot had, so such a transition is as true as the original. Without it,
    correlated exploration teaches the actor to keep doing what it did (the observed
    velocity predicts the action in the data), and a robot at rest stays at rest."""
    velocity_augmentation_turn: bool = False
    """Whether velocity augmentation redraws the observed turn rate w too (default: only v). The
    observed w is the last decision's turn: a policy that sees it keeps turning the way it
    turned, where one that cannot flipped left and right between two decisions, standing at
    its start (the dither; greedy success in env1 92/84/82% -> 98/93/90% for seeds 0/1/2,
    timeouts in env4 27% -> 6%; docs/results.md, session 5)."""
    mirror_augmentation: float = 0.5
    """Fraction of sampled transitions replayed as their mirror image (left for right: beams
    reversed, heading offset and w negated; fgrl.nav.augment), which the symmetric robot,
    LiDAR and reward make exactly as true. Greedy success in env1 88/82/77% -> 92/84/82%
    for seeds 0/1/2 (docs/results.md). 0: off."""
    updates_per_step: int = 1
    """Gradient updates per policy decision."""
    step_cost: float = 0.0
    """Subtracted by the learner from every scan's reward before scaling (the environment's
    reward, the logged returns and every reported number stay the paper's). Under eq. 4-9
    standing still is worth 0; with a cost it is worth less than moving on. 0: off."""
    preactivation_penalty: float = 0.1
    """Weight of the mean squared pre-tanh output in the actor's loss. An actor whose output
    sits on tanh's flat tail (v pinned at 0, say) gets almost no gradient from the critic
    and stays there; the penalty keeps outputs off the tails (greedy success in env1 96/91/87%
    -> 98/97/92% for seeds 0/1/2, timeouts down and collisions up elsewhere; docs/results.md,
    session 8). 0: off (plain TD3)."""
    heading_potential: float = 0.0
    """Potential-based shaping (Ng, Harada and Russell 1999) by the learner: each replayed
    transition's reward gets k (|h| - gamma^n |h'|), h the goal's heading offset / pi (scaled
    units; 0 after a terminal state). Shaping of this form leaves the optimal policy as it is;
    it makes turning toward the goal the short way pay at once, where the plain critic must
    tell the two ways round apart from a discount alone. 0: off."""
    progress_discount_correction: bool = False
    """The learner adds mu (1 - gamma) d' to each decision's reward, d' the goal distance after it:
    eq. 7's progress mu (d - d') becomes mu (d - gamma d'), so the discounted sum of the progress
    rewards over an episode is mu (d_0 - gamma^T d_T) whatever way the robot took. Discounted as it
    is, eq. 7 also charges mu (1 - gamma) d for every decision spent d from the goal (25 per decision
    5 m away): a way round an obstacle that first leads away from the goal costs more than the
    straight line by that alone, and the models fail most where the shortest way is a detour
    (fgrl-scenario detours). The reward reported stays the paper's. Tried in env4 (docs/results.md,
    session 11) and not kept: alone it takes the hurry out of eq. 7 and the robots dawdle
    (timeouts), with --step-cost 10 they crash more; neither solves more detours. Off: plain eq. 7."""
    geodesic_progress: bool = False
    """The learner replaces eq. 7's progress mu (d - d') by mu (D - D'), D the length of the shortest
    way to the goal keeping d_lim from every obstacle (fgrl.scenarios.detour.DistanceField, computed
    from the layout at each training episode's start: a simulator's privilege, as the geodesic
    distance of Habitat's PointNav reward is; the policy still sees the straight distance and
    heading alone, and nothing of it is needed to act). Under eq. 7 a way round an obstacle that
    first leads away from the goal is paid for with negative progress, and the models fail where
    layouts ask for such a way (fgrl-scenario detours); under D it earns as any way does that
    brings the robot nearer along its shortest way. The reward the environment reports, the
    logged returns and every reported number stay the paper's. Tried (docs/results.md, session 12):
    TD3-env4 2-4 points up on the mean of env1-env6 in each of three seeds, the federated models
    level (FGRL two seeds, FL-TD3 one), the detours of 1.5 and more as before; not a default until a three-seed
    federated record says more. Off: plain eq. 7."""
    geodesic_clearance: float = 0.0
    """The clearance [m] the shortest ways of geodesic_progress keep from every obstacle and wall
    (0: d_lim, where a collision begins). The scenario's path clearance (0.7 m: robot radius + d_lim)
    is the one every generated layout has a way at, and eq. 5 charges 90 per decision at 0.7 m."""
    detour_curriculum: float = 0.0
    """Fraction of training episodes played on a layout whose shortest way to the goal is at least
    detour_curriculum_ratio times the straight line (fgrl.scenarios.detour, at the scenario's path
    clearance), drawn from a part of the layout stream no other episode uses; the rest play their
    own layout as always. Such layouts are 3-20% of a scenario's draws, and where the models fail
    (docs/results.md, session 11). Tried at 0.5 with geodesic_progress (session 12): level with it
    alone, the detours as before. 0: off."""
    detour_curriculum_ratio: float = 1.2
    """The least detour of detour_curriculum's layouts."""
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
