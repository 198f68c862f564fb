"""The CMP training objective and metrics over joint futures.

Targets are each neighbour's future positions as displacements from its current position
(the last history step), in the AV frame. The best mode k-hat is the one closest to the
ground truth jointly (summed over valid agents and steps), shared by all agents; the loss is
the Gaussian negative log-likelihood of k-hat plus the cross-entropy of the mode scores
against k-hat. minADE / minFDE are the joint errors of the best mode, averaged over windows.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from cpbp.models.cmp import Prediction


@dataclass
class Targets:
    displacement: Tensor  # (B, N, T_f, 2)
    valid: Tensor  # (B, N, T_f)


def targets(batch: dict[str, Tensor]) -> Targets:
    history, future = batch["agent_history"][:, 1:], batch["agent_future"][:, 1:]
    current = history[:, :, -1, None, :2].float()
    valid = (
        batch["agent_future_valid"][:, 1:].bool()
        & batch["agent_history_valid"][:, 1:, -1, None].bool()
    )
    return Targets(displacement=(future[..., :2].float() - current), valid=valid)


def mode_errors(prediction: Prediction, target: Targets) -> Tensor:
    """``(B, K, N, T_f)`` L2 error of every mode, zero where the target is invalid."""
    error = torch.linalg.norm(prediction.mean - target.displacement[:, None], dim=-1)
    masked: Tensor = error * target.valid[:, None]
    return masked


def best_mode(errors: Tensor, target: Targets) -> Tensor:
    return errors.sum(dim=(-1, -2)).argmin(dim=-1)


def loss(prediction: Prediction, target: Targets) -> tuple[Tensor, dict[str, Tensor]]:
    errors = mode_errors(prediction, target)
    k = best_mode(errors, target)
    index = k[:, None, None, None, None].expand(-1, 1, *prediction.mean.shape[2:])
    mean = prediction.mean.gather(1, index)[:, 0]
    scale = prediction.scale.gather(1, index)[:, 0]
    z = (mean - target.displacement) / scale
    nll = (torch.log(scale).sum(-1) + 0.5 * (z**2).sum(-1)) * target.valid
    count = target.valid.sum().clamp(min=1)
    nll_mean = nll.sum() / count
    ce = torch.nn.functional.cross_entropy(prediction.logits, k)
    return nll_mean + ce, {"nll": nll_mean.detach(), "ce": ce.detach()}


def min_ade_fde(prediction: Prediction, target: Targets) -> tuple[Tensor, Tensor]:
    """Per window: joint minADE over valid agents and steps, and minFDE over the agents
    valid at the last step (windows with none are NaN)."""
    errors = mode_errors(prediction, target)  # (B, K, N, T)
    valid = target.valid[:, None]
    ade = errors.sum(dim=(-1, -2)) / valid.sum(dim=(-1, -2)).clamp(min=1)
    last = valid[..., -1]
    fde = (errors[..., -1] * last).sum(-1) / last.sum(-1).clamp(min=1)
    has_any, has_last = target.valid.any(-1).any(-1), target.valid[..., -1].any(-1)
    nan = torch.full_like(ade[:, 0], float("nan"))
    return (
        torch.where(has_any, ade.min(dim=1).values, nan),
        torch.where(has_last, fde.min(dim=1).values, nan),
    )
