"""The actor and the twin critics.

The two critics are one module: their weights are stacked, shape (2, in, out), and every
layer is one batched matrix product (torch.baddbmm) for both, which halves the kernel
launches and the Python overhead of an update on a CPU. Autograd differentiates it like
any module.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def _uniform_(t: torch.Tensor, fan_in: int) -> torch.Tensor:
    # nn.Linear's default initialisation (Kaiming uniform with a = sqrt(5)).
    bound = 1.0 / math.sqrt(fan_in)
    return t.uniform_(-bound, bound)


class Actor(nn.Module):
    """obs -> action in [-1, 1]^act_dim."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        size = obs_dim
        for h in hidden:
            layers += [nn.Linear(size, h), nn.ReLU()]
            size = h
        layers += [nn.Linear(size, act_dim), nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    def preactivation(self, obs: torch.Tensor) -> torch.Tensor:
        """The last layer's output before the tanh."""
        return self.net[:-1](obs)


class TwinCritic(nn.Module):
    """(obs, action) -> (Q1, Q2), shape (2, batch, 1)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        sizes = [obs_dim + act_dim, *hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            self.weights.append(nn.Parameter(_uniform_(torch.empty(2, fan_in, fan_out), fan_in)))
            self.biases.append(nn.Parameter(_uniform_(torch.empty(2, 1, fan_out), fan_in)))

    def _run(self, x: torch.Tensor, only: int | None) -> torch.Tensor:
        last = len(self.weights) - 1
        h = x.expand(2, -1, -1) if only is None else x
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w) if only is None else torch.addmm(b[only], h, w[only])
            if i < last:
                h = h.relu_()  # in place: no product's backward needs its own output
        return h

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self._run(torch.cat([obs, action], dim=-1), None)

    def q1(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The first critic alone (the actor's objective), shape (batch, 1)."""
        return self._run(torch.cat([obs, action], dim=-1), 0)
