"""TD3's losses and their gradients written out by hand for the networks of fgrl.nav.networks.

Why by hand: a TD3 update of 256-wide networks at batch 256 is some 30 small matrix
products, and on one CPU thread autograd's bookkeeping (graph nodes, saved tensors,
requires_grad toggles, zero_grad) costs a third as much again as the products themselves
(fgrl-bench train, docs/benchmarks.md). The chain rule of a ReLU MLP is short: every
layer's gradient is two matrix products and a mask. These functions compute exactly what
autograd computes for TD3's two losses (tests/test_nav.py checks them against autograd),
with the two critics as one batched product per layer, and leave each parameter's .grad
for the optimiser.

Layouts: Actor's nn.Linear weights are (out, in); TwinCritic's are stacked (2, in, out)
with biases (2, 1, out).
"""

from __future__ import annotations

import torch

from fgrl.nav.networks import Actor, TwinCritic, heading_features

_relu_grad = torch.ops.aten.threshold_backward.default
_layer_norm_grad = torch.ops.aten.native_layer_norm_backward.default


def _hidden_grad(critic: TwinCritic, g: torch.Tensor, layer: int, hidden: list, normed: list) -> torch.Tensor:
    """From the gradient at hidden layer `layer`'s output (after its ReLU) to its pre-activation:
    the ReLU's mask, and with layer_norm the normalisation's Jacobian (the kernel autograd uses)."""
    g = _relu_grad(g, hidden[layer], 0.0)
    if critic.layer_norm:
        x, mean, rstd = normed[layer]
        g = _layer_norm_grad(g, x, x.shape[-1:], mean, rstd, None, None, [True, False, False])[0]
    return g


def actor_layers(actor: Actor) -> list[tuple[torch.Tensor, torch.Tensor]]:
    return [(m.weight, m.bias) for m in actor.net if isinstance(m, torch.nn.Linear)]


@torch.no_grad()
def critic_loss_and_grads(critic: TwinCritic, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """TD3's critic loss, sum over the two critics of mean (Q_k(x) - y)^2, x = critic.input(obs,
    action); sets every critic parameter's .grad to its gradient. y: (B, 1)."""
    q, hidden, normed = critic.layers(x)
    batch = x.shape[0]
    err = q - y
    loss = err.pow(2).mean(dim=(1, 2)).sum()
    g = err.mul_(2.0 / batch)  # dLoss/dQ, (2, B, 1)
    inputs = [x.expand(2, -1, -1), *hidden]
    for i in range(len(critic.weights) - 1, -1, -1):
        w, b = critic.weights[i], critic.biases[i]
        # the first layer's input is one x for both critics: a broadcast product, no copy
        w.grad = torch.matmul(x.t(), g) if i == 0 else torch.bmm(inputs[i].transpose(1, 2), g)
        b.grad = g.sum(dim=1, keepdim=True)
        if i > 0:
            g = _hidden_grad(critic, torch.bmm(g, w.transpose(1, 2)), i - 1, hidden, normed)
    return loss


@torch.no_grad()
def actor_loss_and_grads(actor: Actor, critic: TwinCritic, obs: torch.Tensor, preactivation_penalty: float = 0.0):
    """TD3's actor loss, -mean Q_1(obs, actor(obs)) (+ the optional pre-tanh penalty); sets
    every actor parameter's .grad. The critic's weights get no gradient."""
    layers = actor_layers(actor)
    features = heading_features(obs, actor.heading_index)
    acts = [features]
    x = features
    for i, (w, b) in enumerate(layers):
        x = torch.addmm(b, x, w.t())
        if i < len(layers) - 1:
            x.relu_()
            acts.append(x)
    pre = x
    action = torch.tanh(pre)
    h, c_hidden, c_normed = critic.layers(critic.input(obs, action), only=0)
    c_last = len(critic.weights) - 1
    batch = obs.shape[0]
    loss = -h.mean()
    # back through Q_1 to its input; only the action's part of that gradient matters
    g = torch.full_like(h, -1.0 / batch)
    act_dim = action.shape[1]
    for i in range(c_last, 0, -1):
        g = _hidden_grad(critic, torch.mm(g, critic.weights[i][0].t()), i - 1, c_hidden, c_normed)
    g = torch.mm(g, critic.weights[0][0][-act_dim:].t())  # the first layer's action rows only
    g = g * (1.0 - action * action)  # through the tanh
    if preactivation_penalty > 0.0:
        loss = loss + preactivation_penalty * pre.pow(2).mean()
        g = g + pre * (2.0 * preactivation_penalty / pre.numel())
    for i in range(len(layers) - 1, -1, -1):
        w, b = layers[i]
        w.grad = torch.mm(g.t(), acts[i])
        b.grad = g.sum(dim=0)
        if i > 0:
            g = _relu_grad(torch.mm(g, w), acts[i], 0.0)
    return loss
