"""The CMP training objective and metrics over joint futures.

Targets are each neighbour's future positions as displacements from its current position
(the last history step), in the AV frame. The best mode k-hat is the one closest to the
ground truth jointly (summed over valid agents and steps), shared by all agents; the loss is
the Gaussian negative log-likelihood of k-hat plus the cross-entropy of the mode scores
against k-hat. minADE / minFDE are the joint errors of the best mode, averaged over windows.

Rows that come in pairs (one window under two plans, :class:`cpbp.data.module.
PairedCounterfactualBatches`) share their best mode (:func:`shared_best_mode`), and add a
*paired-difference* term: on the agents that interact (their futures differ across the
window's plans), the predicted displacement under plan a minus under plan b in the pair's
mode, against the true difference, Huber in units of ``PAIR_SCALE_M``. The scene is the
same in both rows, so only the plan can move this term. Over all agents it mostly teaches
that agents do not react (most agents' true difference is about 0; issue 26's trial), which
is why it is restricted to the interacting ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from cpbp.models.cmp import Prediction

PAIR_SCALE_M = 5.0  # the paired-difference term's unit, metres (Huber's knee)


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


def shared_best_mode(errors: Tensor, partner: Tensor | None) -> Tensor:
    """``(B,)`` the best mode of every row; a row with a partner (``partner`` ``(B,)``, -1
    where none) takes the mode best for both rows of its pair together.

    A mode is one joint future of the scene, and both rows of a pair are the same scene:
    were each row free to pick its own mode, best-of-K training would fit the two plans'
    futures with two modes and no conditioning at all."""
    total = errors.sum(dim=(-1, -2))  # (B, K)
    if partner is None:
        return total.argmin(dim=-1)
    paired = partner >= 0
    joint = total + total[partner.clamp(min=0)]
    return torch.where(paired, joint.argmin(dim=-1), total.argmin(dim=-1))


def paired_difference(
    prediction: Prediction, target: Targets, partner: Tensor, interacting: Tensor, k: Tensor
) -> Tensor | None:
    """The paired-difference term over rows with a partner (``partner`` ``(B,)``, -1 where
    none) and their ``interacting`` ``(B, N)`` agents, in each pair's shared mode ``k``
    ``(B,)``; None when the batch has no pair."""
    rows = torch.nonzero(partner >= 0).flatten()
    if len(rows) == 0:
        return None
    other, mode = partner[rows], k[rows]
    predicted = prediction.mean[rows, mode] - prediction.mean[other, mode]  # (n, N, T, 2)
    true = target.displacement[rows] - target.displacement[other]
    valid = target.valid[rows] & target.valid[other] & interacting[rows][..., None]
    error = torch.nn.functional.huber_loss(
        predicted / PAIR_SCALE_M, true / PAIR_SCALE_M, reduction="none"
    ).sum(-1)  # (n, N, T)
    return (error * valid).sum() / valid.sum().clamp(min=1)


def loss(
    prediction: Prediction,
    target: Targets,
    batch: dict[str, Tensor] | None = None,
    paired_weight: float = 0.0,
) -> tuple[Tensor, dict[str, Tensor]]:
    """The joint NLL of the best mode plus its cross-entropy (pairs in a ``batch`` share
    their mode); with ``paired_weight``, plus that weight times :func:`paired_difference`."""
    partner = None if batch is None else batch.get("pair_partner")
    errors = mode_errors(prediction, target)
    k = shared_best_mode(errors, partner)
    index = k[:, None, None, None, None].expand(-1, 1, *prediction.mean.shape[2:])
    mean = prediction.mean.gather(1, index)[:, 0]
    scale = prediction.scale.gather(1, index)[:, 0]
    z = (mean - target.displacement) / scale
    nll = (torch.log(scale).sum(-1) + 0.5 * (z**2).sum(-1)) * target.valid
    count = target.valid.sum().clamp(min=1)
    nll_mean = nll.sum() / count
    ce = torch.nn.functional.cross_entropy(prediction.logits, k)
    total, parts = nll_mean + ce, {"nll": nll_mean.detach(), "ce": ce.detach()}
    if batch is not None and partner is not None and paired_weight > 0:
        pair = paired_difference(prediction, target, partner, batch["agent_interacting"][:, 1:], k)
        if pair is not None:
            total = total + paired_weight * pair
            parts["paired"] = pair.detach()
    return total, parts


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
