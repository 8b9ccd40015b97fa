"""TD3: clipped double-Q targets, target policy smoothing, delayed actor updates."""

from __future__ import annotations

import copy

import numpy as np
import torch

from fgrl.nav.config import TD3Config
from fgrl.nav.gradients import actor_layers, actor_loss_and_grads, critic_loss_and_grads
from fgrl.nav.networks import Actor, TwinCritic, heading_features, heading_features_numpy


def _adam(params, lr: float) -> torch.optim.Optimizer:
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # fused Adam is not built for every device
        return torch.optim.Adam(params, lr=lr, foreach=True)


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
        heading_index: int | None = None,
    ):
        """seed: the target-smoothing noise; init_seed (default: seed): the initial weights;
        heading_index: where the observation holds the goal's heading offset, which the
        networks then take as its sine and cosine (networks.heading_features); None: as is."""
        self.config = config
        self.device = torch.device(device)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        torch.manual_seed(seed if init_seed is None else init_seed)
        self.actor = Actor(obs_dim, act_dim, config.hidden, heading_index).to(self.device)
        self.critic = TwinCritic(
            obs_dim, act_dim, config.hidden, heading_index, layer_norm=config.critic_layer_norm
        ).to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = _adam(self.actor.parameters(), config.learning_rate)
        self.critic_opt = _adam(self.critic.parameters(), config.learning_rate)
        self.updates = 0

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The actor's action for one observation. On the CPU in numpy, on views of the actor's
        own weights (no copy; the optimiser updates them in place): a matrix-vector product
        there is one BLAS call, where torch pays its dispatch for each of the ~8 operations,
        and acting runs once per decision right after an update has evicted the weights from
        the cache (fgrl-bench train: env_step_overhead; about half the time of the torch path)."""
        layers = actor_layers(self.actor)  # looked up each time: a loaded state may bring new tensors
        last = len(layers) - 1
        if self.device.type == "cpu":
            x = heading_features_numpy(np.asarray(obs, dtype=np.float32), self.actor.heading_index)
            for i, (w, b) in enumerate(layers):
                x = w.detach().numpy() @ x
                x += b.detach().numpy()
                if i < last:
                    np.maximum(x, 0.0, out=x)
                else:
                    np.tanh(x, out=x)
            return x
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
        x = heading_features(x, self.actor.heading_index)
        for i, (w, b) in enumerate(layers):
            x = torch.addmm(b, x, w.t())
            x = x.relu_() if i < last else x.tanh_()
        return x[0].cpu().numpy()

    def update(self, obs, action, reward, next_obs, discount) -> dict[str, float]:
        """One critic update (and every policy_delay-th an actor and target update). The
        gradients are written out by hand (fgrl.nav.gradients: what autograd computes, for
        a third less time on one CPU thread)."""
        c = self.config
        with torch.no_grad():
            noise = torch.randn(action.shape, generator=self.generator, device=self.device)
            noise = (noise * c.policy_noise).clamp_(-c.noise_clip, c.noise_clip)
            next_action = (self.actor_target(next_obs) + noise).clamp_(-1.0, 1.0)
            y = reward + discount * self.critic_target(next_obs, next_action).amin(dim=0)
        critic_loss = critic_loss_and_grads(self.critic, self.critic.input(obs, action), y)
        self.critic_opt.step()
        self.updates += 1
        out = {"critic_loss": float(critic_loss)} if self.updates % 100 == 0 else {}
        if self.updates % c.policy_delay == 0:
            actor_loss_and_grads(self.actor, self.critic, obs, c.preactivation_penalty)
            self.actor_opt.step()
            self.soft_update_targets()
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
