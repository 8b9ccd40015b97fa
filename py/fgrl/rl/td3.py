"""TD3: clipped double-Q targets, target policy smoothing, delayed actor updates."""

from __future__ import annotations

import copy

import numpy as np
import torch

from fgrl.rl.config import TD3Config
from fgrl.rl.networks import Actor, TwinCritic


def _adam(params, lr: float) -> torch.optim.Optimizer:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # fused Adam is not built for every device
        return torch.optim.Adam(params, lr=lr, foreach=True)


LOSS_EVERY = 100
"""update() reports its losses every this many updates: reading a loss waits for the device, and
a few samples per episode show its course as well as all of them."""


class TD3:
    """Networks, targets, optimisers and the update rule."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: TD3Config,
        *,
        device: str = "cpu",
        seed: int = 0,
        init_seed: int | None = None,
    ):
        """seed: the target-smoothing noise; init_seed (default: seed): the initial weights."""
        self.config = config
        self.device = torch.device(device)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        torch.manual_seed(seed if init_seed is None else init_seed)
        self.actor = Actor(obs_dim, act_dim, config.hidden).to(self.device)
        self.critic = TwinCritic(obs_dim, act_dim, config.hidden).to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = _adam(self.actor.parameters(), config.learning_rate)
        self.critic_opt = _adam(self.critic.parameters(), config.learning_rate)
        self._actor_params = list(self.actor.parameters())
        self.updates = 0

    @torch.inference_mode()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The actor's action for one observation."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        return self.actor(x)[0].cpu().numpy()

    def update(self, obs, action, reward, next_obs, discount) -> dict[str, float]:
        """One critic update (and every policy_delay-th an actor and target update). Every LOSS_EVERY-th
        returns what it measured: critic_loss (the two critics' mean squared TD errors, summed),
        q (the first critic's mean Q of the batch) and, when it updated the actor, actor_loss;
        the others return {}."""
        c = self.config
        with torch.no_grad():
            noise = torch.randn(action.shape, generator=self.generator, device=self.device)
            noise = (noise * c.policy_noise).clamp_(-c.noise_clip, c.noise_clip)
            next_action = (self.actor_target(next_obs) + noise).clamp_(-1.0, 1.0)
            y = reward + discount * self.critic_target(next_obs, next_action).amin(dim=0)
        # The two critics' losses summed: each mean over the batch of (Q_k - y)^2.
        q = self.critic(obs, action)
        critic_loss = (q - y).pow(2).mean(dim=(1, 2)).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        measure = self.updates % LOSS_EVERY == 0
        out = {"critic_loss": float(critic_loss.detach()), "q": float(q[0].detach().mean())} if measure else {}
        if self.updates % c.policy_delay == 0:
            pre = self.actor.preactivation(obs)
            actor_loss = -self.critic.q1(obs, torch.tanh(pre)).mean()
            if c.preactivation_penalty > 0.0:
                actor_loss = actor_loss + c.preactivation_penalty * pre.pow(2).mean()
            self.actor_opt.zero_grad(set_to_none=True)
            # Only the actor's gradients: the critic's weights are the objective, not learned here.
            actor_loss.backward(inputs=self._actor_params)
            self.actor_opt.step()
            self.soft_update_targets()
            if measure:
                out["actor_loss"] = float(actor_loss.detach())
        return out

    @torch.no_grad()
    def soft_update_targets(self) -> None:
        """target <- target + tau (online - target), for the actor and both critics."""
        for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
            torch._foreach_lerp_(list(target.parameters()), list(net.parameters()), self.config.tau)

    # -- state ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "updates": self.updates,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.updates = int(state["updates"])
        self.generator.set_state(state["generator"])

    def model_tensors(self) -> dict[str, torch.Tensor]:
        """The model that federated learning shares: actor, critics and their targets."""
        out = {}
        for name in ("actor", "critic", "actor_target", "critic_target"):
            for key, t in getattr(self, name).state_dict().items():
                out[f"{name}.{key}"] = t
        return out
