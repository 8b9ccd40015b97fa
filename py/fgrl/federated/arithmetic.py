"""The arithmetic of growth-weighted aggregation (paper eq. 10-13), as pure functions.

Edge cases the paper leaves open are settled in docs/contract.md; each is
an argument here, so it stays configurable, and each has a test.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch

Model = Mapping[str, torch.Tensor]


def average_success_steps(outcomes: Sequence[str], steps: Sequence[int], *, step_limit: int) -> float:
    """phi = sum of the successful episodes' steps / n_success; the step limit when none succeeded."""
    done = [s for o, s in zip(outcomes, steps, strict=True) if o == "success"]
    return sum(done) / len(done) if done else float(step_limit)


def growth(zeta: float, zeta_prev: float, phi: float, phi_prev: float, *, psi: float = 0.5) -> float | None:
    """g_m = psi (zeta_m - zeta_{m-1}) / zeta_m + (psi - 1) (phi_m - phi_{m-1}) / phi_{m-1} (eq. 10).

    The first denominator is zeta_m, exactly as eq. 10 writes it. When zeta_m = 0:
    the success term is 0 if zeta_{m-1} = 0 too; if zeta_{m-1} > 0 the agent degraded
    completely and None is returned (its eta is 0: it is left out).
    """
    if not (0.0 <= zeta <= 1.0 and 0.0 <= zeta_prev <= 1.0):
        raise ValueError(f"success rates must be in [0, 1], got {zeta}, {zeta_prev}")
    if phi_prev <= 0 or phi <= 0:
        raise ValueError(f"average steps must be > 0, got {phi}, {phi_prev}")
    if zeta == 0.0:
        if zeta_prev > 0.0:
            return None
        success_term = 0.0
    else:
        success_term = psi * (zeta - zeta_prev) / zeta
    return success_term + (psi - 1.0) * (phi - phi_prev) / phi_prev


def growth_weight(g: float | None) -> float:
    """eta_m = 1 / (1 + exp(-g_m)) (eq. 11); 0 for an agent that degraded completely."""
    if g is None:
        return 0.0
    if g < -700:  # exp overflows; the limit is 0
        return 0.0
    return 1.0 / (1.0 + math.exp(-g))


def weighted_average(models: Sequence[Model], weights: Sequence[float]) -> dict[str, torch.Tensor]:
    """sum_k w_k / sum(w) * model_k, tensor by tensor (eq. 12)."""
    if not models or len(models) != len(weights):
        raise ValueError("need one weight per model, and at least one model")
    total = float(sum(weights))
    if not total > 0:
        raise ValueError("weights must sum to more than 0")
    keys = sorted(models[0])
    for m in models[1:]:
        if sorted(m) != keys:
            raise ValueError("models do not hold the same tensors")
    out = {}
    for key in keys:
        acc = torch.zeros_like(models[0][key], dtype=torch.float64)
        for m, w in zip(models, weights, strict=True):
            if m[key].shape != acc.shape:
                raise ValueError(f"{key}: shapes differ ({tuple(m[key].shape)} vs {tuple(acc.shape)})")
            acc += (w / total) * m[key].to(torch.float64)
        out[key] = acc.to(models[0][key].dtype)
    return out


def soft_update(local: Model, global_model: Model, *, lam: float = 0.9) -> dict[str, torch.Tensor]:
    """w_k <- lambda w_k + (1 - lambda) w_global (eq. 13)."""
    if not 0.0 <= lam <= 1.0:
        raise ValueError(f"lambda must be in [0, 1], got {lam}")
    return {k: lam * local[k] + (1.0 - lam) * global_model[k] for k in local}


def model_norm(model: Model) -> float:
    """The L2 norm of all of a model's parameters together."""
    return math.sqrt(sum(float(t.to(torch.float64).pow(2).sum()) for t in model.values()))


def model_problem(model: Model, reference: Model | None, *, max_norm: float) -> str | None:
    """Why a local model must not be aggregated (non-finite values, wrong tensors or shapes,
    an absurd norm), or None when it may."""
    if reference is not None:
        if sorted(model) != sorted(reference):
            return "its tensors are not the run's (names differ)"
        for key, t in model.items():
            if tuple(t.shape) != tuple(reference[key].shape):
                return f"{key} has shape {tuple(t.shape)}, expected {tuple(reference[key].shape)}"
    for key, t in model.items():
        if not torch.is_floating_point(t):
            return f"{key} is not floating point"
        if not bool(torch.isfinite(t).all()):
            return f"{key} holds NaN or infinite values"
    norm = model_norm(model)
    if norm > max_norm:
        return f"its norm {norm:.3g} exceeds {max_norm:.3g}"
    return None


def robust_weighted_average(
    models: Sequence[Model], weights: Sequence[float], *, trim: int = 1, clip_factor: float = 3.0
) -> dict[str, torch.Tensor]:
    """Eq. 12 made robust to a few garbage models (beyond the paper): each model's norm is first
    clipped to clip_factor x the median norm, then each coordinate drops its `trim` lowest and
    `trim` highest values across the models and takes the weighted average of the rest."""
    k = len(models)
    if k == 0 or k != len(weights):
        raise ValueError("need one weight per model, and at least one model")
    if k <= 2 * trim:  # nothing would be left: fall back to the plain rule on the clipped models
        trim = 0
    norms = [model_norm(m) for m in models]
    cap = clip_factor * float(sorted(norms)[k // 2]) if clip_factor > 0 else float("inf")
    scales = [min(1.0, cap / n) if n > 0 else 1.0 for n in norms]
    w = torch.tensor(weights, dtype=torch.float64)
    out = {}
    for key in sorted(models[0]):
        stack = torch.stack([m[key].to(torch.float64) * s for m, s in zip(models, scales, strict=True)])
        if trim:
            ranks = stack.argsort(dim=0).argsort(dim=0)
            keep = ((ranks >= trim) & (ranks < k - trim)).to(torch.float64)
        else:
            keep = torch.ones_like(stack)
        ww = w.view(-1, *([1] * (stack.dim() - 1))) * keep
        out[key] = ((ww * stack).sum(dim=0) / ww.sum(dim=0)).to(models[0][key].dtype)
    return out
