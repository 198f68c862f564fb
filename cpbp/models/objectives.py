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

from cpbp.models.cmp import CMPConfig, Prediction
from cpbp.models.routes import candidate_routes, nearest_route

PAIR_SCALE_M = 5.0  # the paired-difference term's unit, metres (Huber's knee)
DISPLACEMENT_SCALE_M = 1.0  # the displacement term's unit, metres


@dataclass
class Targets:
    displacement: Tensor  # (B, N, T_f, 2)
    valid: Tensor  # (B, N, T_f)
    route: Tensor | None = None  # (B, N) the candidate route nearest the truth, -1 none


def targets(batch: dict[str, Tensor], route_spacing_m: float | None = None) -> Targets:
    """The other agents' true futures; with ``route_spacing_m`` (the cache's waypoint
    spacing) also each one's route label (:func:`cpbp.models.routes.nearest_route`, at its
    last valid future step), which ``decoder=route`` trains on."""
    history, future = batch["agent_history"][:, 1:], batch["agent_future"][:, 1:]
    current = history[:, :, -1, None, :2].float()
    valid = (
        batch["agent_future_valid"][:, 1:].bool()
        & batch["agent_history_valid"][:, 1:, -1, None].bool()
    )
    target = Targets(displacement=(future[..., :2].float() - current), valid=valid)
    if route_spacing_m is not None:
        alive = batch["agent_valid"][:, 1:].bool() & batch["agent_history_valid"][:, 1:, -1].bool()
        now = history[:, :, -1].float() * alive[..., None]
        cand = candidate_routes(
            batch["routes"][:, 1:], batch["routes_valid"][:, 1:], now, alive, route_spacing_m
        )
        steps = torch.arange(valid.shape[-1], device=valid.device)
        last = torch.where(valid, steps, -1).max(-1).values.clamp(min=0)  # (B, N)
        end = future[..., :2].float().gather(2, last[..., None, None].expand(-1, -1, 1, 2))
        target.route = nearest_route(cand, end[:, :, 0], valid.any(-1))
    return target


def training_targets(cfg: CMPConfig, batch: dict[str, Tensor]) -> Targets:
    """The targets a network of ``cfg`` trains on (route labels for ``decoder=route``)."""
    return targets(batch, cfg.route_spacing_m if cfg.decoder == "route" else None)


def mode_errors(prediction: Prediction, target: Targets) -> Tensor:
    """``(B, K, N, T_f)`` L2 error of every mode, zero where the target is invalid."""
    error = torch.linalg.norm(prediction.mean - target.displacement[:, None], dim=-1)
    masked: Tensor = error * target.valid[:, None]
    return masked


def shared_best_mode(errors: Tensor, partner: Tensor | None, per_agent: bool = False) -> Tensor:
    """``(B,)`` the best mode of every row (summed over its agents), or with ``per_agent``
    ``(B, N)`` every agent's own; a row with a partner (``partner`` ``(B,)``, -1 where none)
    takes the mode best for both rows of its pair together.

    A mode is one future of the scene, and both rows of a pair are the same scene: were
    each row free to pick its own mode, best-of-K training would fit the two plans' futures
    with two modes and no conditioning at all."""
    total = errors.sum(dim=-1)  # (B, K, N)
    if not per_agent:
        total = total.sum(dim=-1)  # (B, K)
    if partner is not None:
        paired = partner >= 0
        joint = total + total[partner.clamp(min=0)]
        shape = (-1,) + (1,) * (total.dim() - 1)
        total = torch.where(paired.reshape(shape), joint, total)
    return total.argmin(dim=1)


def paired_difference(
    prediction: Prediction, target: Targets, partner: Tensor, interacting: Tensor, k: Tensor
) -> Tensor | None:
    """The paired-difference term over rows with a partner (``partner`` ``(B,)``, -1 where
    none) and their ``interacting`` ``(B, N)`` agents, in each pair's shared mode ``k``
    (``(B,)``, or ``(B, N)`` one per agent); None when the batch has no pair."""
    rows = torch.nonzero(partner >= 0).flatten()
    if len(rows) == 0:
        return None
    other = partner[rows]
    mode = _per_agent(k, prediction.mean.shape[2])[rows]  # (n, N)
    predicted = _in_mode(prediction.mean[rows], mode) - _in_mode(prediction.mean[other], mode)
    true = target.displacement[rows] - target.displacement[other]
    valid = target.valid[rows] & target.valid[other] & interacting[rows][..., None]
    error = torch.nn.functional.huber_loss(
        predicted / PAIR_SCALE_M, true / PAIR_SCALE_M, reduction="none"
    ).sum(-1)  # (n, N, T)
    return (error * valid).sum() / valid.sum().clamp(min=1)


def _per_agent(k: Tensor, agents: int) -> Tensor:
    """Modes ``(B,)`` or ``(B, N)`` -> ``(B, N)``."""
    return k[:, None].expand(-1, agents) if k.dim() == 1 else k


def _in_mode(x: Tensor, k: Tensor) -> Tensor:
    """``x`` ``(B, K, N, ...)`` in each agent's mode ``k`` ``(B, N)`` -> ``(B, N, ...)``."""
    index = k[:, None, :].reshape(*k.shape[:1], 1, k.shape[1], *([1] * (x.dim() - 3)))
    return x.gather(1, index.expand(-1, 1, -1, *x.shape[3:]))[:, 0]


def _route_frame(error: Tensor, axes: Tensor | None) -> Tensor:
    """``error`` ``(..., 2)`` along and across the unit tangents ``axes`` (x and y without)."""
    if axes is None:
        return error
    along = (error * axes).sum(-1)
    across = axes[..., 0] * error[..., 1] - axes[..., 1] * error[..., 0]
    return torch.stack([along, across], dim=-1)


def loss(
    prediction: Prediction,
    target: Targets,
    batch: dict[str, Tensor] | None = None,
    paired_weight: float = 0.0,
    route_weight: float = 1.0,
    displacement_weight: float = 0.0,
) -> tuple[Tensor, dict[str, Tensor]]:
    """The Gaussian NLL of the best mode plus the mode scores' cross-entropy against it
    (pairs in a ``batch`` share their modes), plus ``displacement_weight`` times the best
    mode's mean distance to the truth; with ``paired_weight``, plus that weight times
    :func:`paired_difference`. ``prediction`` as decoded (``CMP(..., ranked=False)``).

    With every agent's own mode scores (``mode_scores=agent``: ``prediction.agent_logits``)
    the best mode is every agent's own, and each agent's scores learn it; with one score per
    mode of the window, one best mode for all of its agents (summed over them). A prediction
    along routes (``decoder=route``) is scored along the route nearest the truth
    (``target.route``), and its route scores add ``route_weight`` times their cross-entropy
    against that route."""
    parts: dict[str, Tensor] = {}
    route_ce = None
    if prediction.by_route_mean is not None:
        if target.route is None:
            raise ValueError("a prediction along routes needs targets(batch, route_spacing_m)")
        labelled = target.route >= 0
        prediction = prediction.along_routes(target.route.clamp(min=0))
        assert prediction.route_logits is not None
        route_ce = (
            torch.nn.functional.cross_entropy(
                prediction.route_logits[labelled], target.route[labelled]
            )
            if bool(labelled.any())
            else prediction.route_logits.sum() * 0
        )
        parts["route_ce"] = route_ce.detach()
    partner = None if batch is None else batch.get("pair_partner")
    errors = mode_errors(prediction, target)
    per_agent = prediction.agent_logits is not None
    k = shared_best_mode(errors, partner, per_agent=per_agent)
    agent_k = _per_agent(k, prediction.mean.shape[2])
    mean, scale = _in_mode(prediction.mean, agent_k), _in_mode(prediction.scale, agent_k)
    axes = None if prediction.axes is None else _in_mode(prediction.axes, agent_k)
    z = _route_frame(mean - target.displacement, axes) / scale
    nll = (torch.log(scale).sum(-1) + 0.5 * (z**2).sum(-1)) * target.valid
    count = target.valid.sum().clamp(min=1)
    nll_mean = nll.sum() / count
    if prediction.agent_logits is not None:
        scored = target.valid.any(-1)  # (B, N) agents with a truth to be scored against
        scores = prediction.agent_logits.transpose(1, 2)[scored]  # (A, K)
        ce = (
            torch.nn.functional.cross_entropy(scores, agent_k[scored])
            if len(scores)
            else (prediction.agent_logits.sum() * 0)
        )
    else:
        ce = torch.nn.functional.cross_entropy(prediction.logits, k)
    total = nll_mean + ce
    parts |= {"nll": nll_mean.detach(), "ce": ce.detach()}
    if displacement_weight > 0:
        distance = torch.linalg.norm(mean - target.displacement, dim=-1)
        displacement = (distance * target.valid).sum() / count / DISPLACEMENT_SCALE_M
        total = total + displacement_weight * displacement
        parts["displacement"] = displacement.detach()
    if route_ce is not None:
        total = total + route_weight * route_ce
    if batch is not None and partner is not None and paired_weight > 0:
        pair = paired_difference(prediction, target, partner, batch["agent_interacting"][:, 1:], k)
        if pair is not None:
            total = total + paired_weight * pair
            parts["paired"] = pair.detach()
    return total, parts


def _per_mode(errors: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """``(B, K)`` every mode's ADE over a window's valid agents and steps and its FDE over
    the agents valid at the last step, from ``errors`` ``(B, K, N, T)`` (NaN for a window
    with none)."""
    counted = valid[:, None]
    ade = errors.sum(dim=(-1, -2)) / counted.sum(dim=(-1, -2)).clamp(min=1)
    last = counted[..., -1]
    fde = (errors[..., -1] * last).sum(-1) / last.sum(-1).clamp(min=1)
    nan = torch.full_like(ade, float("nan"))
    has_any, has_last = valid.any(-1).any(-1)[:, None], valid[..., -1].any(-1)[:, None]
    return torch.where(has_any, ade, nan), torch.where(has_last, fde, nan)


def _most_likely(per_mode: Tensor, logits: Tensor) -> Tensor:
    """``(B,)`` the highest-scored mode's entry of ``per_mode`` ``(B, K)``."""
    k = logits.argmax(-1)
    if k.dim() == 0 or k.shape[0] != per_mode.shape[0]:
        k = k.expand(per_mode.shape[0])
    return per_mode[torch.arange(per_mode.shape[0]), k]


def min_ade_fde(prediction: Prediction, target: Targets) -> tuple[Tensor, Tensor]:
    """Per window: joint minADE over valid agents and steps, and minFDE over the agents
    valid at the last step (windows with none are NaN)."""
    ade, fde = _per_mode(mode_errors(prediction, target), target.valid)
    return ade.min(dim=1).values, fde.min(dim=1).values


def most_likely_ade_fde(prediction: Prediction, target: Targets) -> tuple[Tensor, Tensor]:
    """Per window: the ADE of the highest-scored mode over valid agents and steps, and its
    FDE over the agents valid at the last step (windows with none are NaN)."""
    ade, fde = _per_mode(mode_errors(prediction, target), target.valid)
    return _most_likely(ade, prediction.logits), _most_likely(fde, prediction.logits)


MISS_THRESHOLD_M = 2.0  # an agent's prediction misses when its best mode ends farther off


def window_metrics(prediction: Prediction, target: Targets) -> dict[str, Tensor]:
    """Per window ``(B,)`` (NaN where it has no valid agent): the most likely mode's ADE and
    FDE; joint minADE / minFDE (one mode for all agents); marginal minADE / minFDE (each
    agent its own best mode); the miss rate (agents whose marginal minFDE exceeds
    ``MISS_THRESHOLD_M``); the modes' spread (mean end-point distance between two modes of
    an agent); and the most likely mode's probability and whether it is the jointly best
    (its calibration)."""
    errors = mode_errors(prediction, target)  # (B, K, N, T)
    valid, last = target.valid, target.valid[..., -1]
    steps = valid.sum(-1)  # (B, N)
    b = errors.shape[0]
    probability = prediction.logits.float().softmax(-1).expand(b, -1)
    top = probability.argmax(-1)
    per_agent_ade = errors.sum(-1) / steps[:, None].clamp(min=1)  # (B, K, N)
    final = errors[..., -1]  # (B, K, N)

    def over_agents(x: Tensor, weight: Tensor) -> Tensor:
        return (x * weight).sum(-1) / weight.sum(-1)

    ade, fde = _per_mode(errors, valid)  # (B, K)
    lastf = last.float()
    marginal_fde = final.min(1).values
    end = prediction.mean[..., -1, :]  # (B, K, N, 2)
    k = end.shape[1]
    pairs = torch.linalg.norm(end[:, :, None] - end[:, None], dim=-1).sum((1, 2))  # (B, N)
    spread = pairs / max(k * (k - 1), 1)
    best = errors.sum((-1, -2)).argmin(-1)
    return {
        "ade": _most_likely(ade, prediction.logits),
        "fde": _most_likely(fde, prediction.logits),
        "min_ade": ade.min(dim=1).values,
        "min_fde": fde.min(dim=1).values,
        "marginal_min_ade": (per_agent_ade.min(1).values * steps).sum(-1) / steps.sum(-1),
        "marginal_min_fde": over_agents(marginal_fde, lastf),
        "miss_rate": over_agents((marginal_fde > MISS_THRESHOLD_M).float(), lastf),
        "mode_spread": over_agents(spread, lastf),
        "top_probability": torch.where(
            valid.any(-1).any(-1), probability.max(-1).values, torch.nan
        ),
        "top_is_best": torch.where(valid.any(-1).any(-1), (top == best).float(), torch.nan),
    }
