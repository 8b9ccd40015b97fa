"""The actor and the twin critics.

The two critics are one module: their weights are stacked, shape (2, in, out),
and every layer is one batched matrix product (torch.baddbmm) for both, which
halves the kernel launches and the Python overhead of an update on a CPU.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn


def heading_features(obs: torch.Tensor, heading_index: int | None) -> torch.Tensor:
    """The networks' input: the observation, with the heading offset h (obs[:, heading_index],
    the angle / pi) given as sin(pi h) in its place and cos(pi h) appended. An angle is a point
    on a circle; as one number in (-1, 1] it jumps at the goal straight behind, where a goal
    just left of behind and one just right of it look as far apart as they can be. None: the
    observation as it is."""
    if heading_index is None:
        return obs
    angle = obs[..., heading_index : heading_index + 1] * math.pi
    return torch.cat([obs[..., :heading_index], torch.sin(angle), obs[..., heading_index + 1 :], torch.cos(angle)], -1)


def heading_features_numpy(obs: np.ndarray, heading_index: int | None) -> np.ndarray:
    """heading_features of one observation (1-D), in numpy: the agent's acting (TD3.act)."""
    if heading_index is None:
        return obs
    angle = float(obs[heading_index]) * math.pi
    x = np.empty(obs.shape[0] + 1, dtype=np.float32)
    x[:heading_index], x[heading_index + 1 : -1] = obs[:heading_index], obs[heading_index + 1 :]
    x[heading_index], x[-1] = math.sin(angle), math.cos(angle)
    return x


def _uniform_(t: torch.Tensor, fan_in: int) -> torch.Tensor:
    # nn.Linear's default initialisation (Kaiming uniform with a = sqrt(5)).
    bound = 1.0 / math.sqrt(fan_in)
    return t.uniform_(-bound, bound)


class Actor(nn.Module):
    """obs -> action in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], heading_index: int | None = None) -> None:
        super().__init__()
        self.heading_index = heading_index
        layers: list[nn.Module] = []
        size = obs_dim + (heading_index is not None)
        for h in hidden:
            layers += [nn.Linear(size, h), nn.ReLU()]
            size = h
        layers += [nn.Linear(size, act_dim), nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(heading_features(obs, self.heading_index))

    def preactivation(self, obs: torch.Tensor) -> torch.Tensor:
        """The last layer's output before the tanh."""
        return self.net[:-1](heading_features(obs, self.heading_index))


LAYER_NORM_EPS = 1e-5
"""The variance floor of the critics' layer normalisation (torch.nn.LayerNorm's)."""


class Normalised(NamedTuple):
    """What a normalised layer keeps for its backward pass (aten.native_layer_norm_backward's
    arguments): its input, and its rows' means and 1 / standard deviations."""

    input: torch.Tensor
    mean: torch.Tensor
    rstd: torch.Tensor


class TwinCritic(nn.Module):
    """(obs, action) -> (Q1, Q2), shape (2, batch, 1). layer_norm: every hidden layer's
    pre-activation is normalised over its units (LayerNorm without a gain or bias of its own)
    before the ReLU."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        heading_index: int | None = None,
        *,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.heading_index = heading_index
        self.layer_norm = layer_norm
        sizes = [obs_dim + (heading_index is not None) + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            self.weights.append(nn.Parameter(_uniform_(torch.empty(2, fan_in, fan_out), fan_in)))
            self.biases.append(nn.Parameter(_uniform_(torch.empty(2, 1, fan_out), fan_in)))

    def input(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first layer's input, shape (B, in)."""
        return torch.cat([heading_features(obs, self.heading_index), action], dim=-1)

    def layers(
        self, x: torch.Tensor, only: int | None = None
    ) -> tuple[torch.Tensor, list[torch.Tensor], list[Normalised]]:
        """(the output, the hidden activations, the normalised layers' caches: empty without
        layer_norm) on input x: both critics, shape (2, B, 1), or with only = k the k-th alone,
        shape (B, 1). The backward pass needs the activations and the caches."""
        last = len(self.weights) - 1
        h = x.expand(2, -1, -1) if only is None else x
        hidden: list[torch.Tensor] = []
        normed: list[Normalised] = []
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w) if only is None else torch.addmm(b[only], h, w[only])
            if i < last:
                if self.layer_norm:
                    # one kernel, where var_mean, a subtraction and a product are three passes
                    y, mean, rstd = torch.native_layer_norm(h, h.shape[-1:], None, None, LAYER_NORM_EPS)
                    normed.append(Normalised(h, mean, rstd))
                    h = y.relu_()  # in place: the normalisation's backward needs its input, not y
                else:
                    h = h.relu_()  # in place: no product's backward needs its own output
                hidden.append(h)
        return h, hidden, normed

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.layers(self.input(obs, action))[0]

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first critic alone (the actor's objective)."""
        return self.layers(self.input(obs, action), only=0)[0]
