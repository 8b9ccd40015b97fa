"""TD3's settings, with the paper's learning rate and discount (Table 1)."""

from __future__ import annotations

from dataclasses import dataclass

from fgrl.cli import check_bounds
from fgrl.task.config import REWARD_SCALE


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
    """Scans of warm-up before the policy acts and the first update: actions a correlated random walk
    (std 0.6) around the middle of the range (with noise_correlation 0, uniform random ones)."""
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
    reversed, heading offset and w negated; fgrl.rl.augment), which the symmetric robot,
    LiDAR and reward make exactly as true (greedy success in env1 88/82/77% -> 92/84/82% for
    seeds 0/1/2 when it came). 0: off."""
    updates_per_step: int = 1
    """Gradient updates per policy decision."""
    preactivation_penalty: float = 0.1
    """Weight of the mean squared pre-tanh output in the actor's loss. An actor whose output
    sits on tanh's flat tail (v pinned at 0, say) gets almost no gradient from the critic
    and stays there; the penalty keeps outputs off the tails (greedy success in env1 96/91/87%
    -> 98/97/92% for seeds 0/1/2 when it came). 0: off (plain TD3)."""
    reward_scale: float = REWARD_SCALE
    """The reward the learner learns from is eq. 4-9's times this (the environment's
    reward_scale, fgrl.task.config.REWARD_SCALE): the paper's rewards reach hundreds per step,
    and critics that must output thousands learn slowly from a zero start. The returns logged
    and every reported number stay the paper's."""

    def __post_init__(self) -> None:
        at_least_one = ("batch_size", "policy_delay", "buffer_size", "n_step", "updates_per_step")
        fractions = ("gamma", "tau", "noise_correlation", "velocity_augmentation", "mirror_augmentation")
        check_bounds(
            self,
            {n: (1, None) for n in at_least_one}
            | {n: (0.0, 1.0) for n in fractions}
            | {n: (0.0, None) for n in ("learning_rate", "policy_noise", "noise_clip", "exploration_noise")}
            | {n: (0, None) for n in ("warmup_steps", "preactivation_penalty", "reward_scale")},
        )
