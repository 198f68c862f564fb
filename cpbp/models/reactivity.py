"""What a predictor does with the AV's plan, measured against the world's counterfactuals
(:mod:`cpbp.data.counterfactual`): how far the AV's followers travel under its fastest and
its slowest stored plan, predicted and true (:func:`follower_response`); and how much worse
a CMP network predicts when each window gets another window's plan
(:func:`plan_shuffle_gap`). A network that ignores the plan scores 0 on both, whatever its
name: the reactivity monitor logs them while training, the prediction report at the end."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from cpbp.data.counterfactual import Counterfactuals
from cpbp.models.cmp import CMP, Prediction
from cpbp.models.objectives import loss, training_targets
from womd_tools.behaviour.frenet import PlanChannel


@dataclass(frozen=True)
class FollowerResponse:
    """For each follower of the AV at a decision window (an agent behind it in its lane,
    moving), how far it travels along the AV's heading within the horizon under the
    slowest and the fastest stored plan: as predicted (the most likely mode) and as the
    world rolled it out."""

    predicted_slow: np.ndarray
    predicted_fast: np.ndarray
    true_slow: np.ndarray
    true_fast: np.ndarray

    def __len__(self) -> int:
        return len(self.true_slow)

    @property
    def predicted_gap_m(self) -> float:
        """Mean extra distance under the fastest plan, predicted."""
        return float(np.mean(self.predicted_fast - self.predicted_slow))

    @property
    def true_gap_m(self) -> float:
        """Mean extra distance under the fastest plan, as the world rolled it out."""
        return float(np.mean(self.true_fast - self.true_slow))


def slowest_and_fastest(cf: Counterfactuals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per decision window ``(W,)``: the stored plans with the lowest and the highest final
    speed, and how far apart those speeds are (m/s)."""
    if not len(cf):
        empty = np.zeros(0, np.int64)
        return empty, empty, np.zeros(0)
    final_speed = np.where(cf.plan_valid, cf.plan[:, :, -1, PlanChannel.SPEED], np.nan)
    slow, fast = np.nanargmin(final_speed, axis=1), np.nanargmax(final_speed, axis=1)
    rows = np.arange(len(cf))
    return slow, fast, final_speed[rows, fast] - final_speed[rows, slow]


def followers(batch: dict[str, Any]) -> np.ndarray:
    """``(B, N)`` other agents valid now 3-40 m behind the AV within half a lane of its
    line, heading its way at more than 2 m/s."""
    now = np.asarray(batch["agent_history"][:, 1:, -1], np.float64)
    alive = np.asarray(batch["agent_history_valid"][:, 1:, -1], bool)
    x, y, heading = now[..., 0], now[..., 1], now[..., 2]
    speed = np.hypot(now[..., 3], now[..., 4])
    out: np.ndarray = (
        alive & (x < -3) & (x > -40) & (np.abs(y) < 1.75) & (np.cos(heading) > 0.9) & (speed > 2)
    )
    return out


def follower_response(
    predict: Callable[[dict[str, Any], np.ndarray], np.ndarray],
    windows: Callable[[np.ndarray], dict[str, Any]],
    cf: Counterfactuals,
    min_speed_gap: float = 3.0,
) -> FollowerResponse:
    """``predict(batch, plan)`` gives ``(B, N, T, 2)`` predicted displacements of the other
    agents under ``plan`` ``(B, T, 4)``; ``windows(rows)`` the batch of cf's rows. Windows
    whose slowest and fastest stored plans end less than ``min_speed_gap`` m/s apart are
    left out."""
    slow, fast, spread = slowest_and_fastest(cf)
    usable = np.flatnonzero(spread >= min_speed_gap)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in FollowerResponse.__dataclass_fields__}
    for start in range(0, len(usable), 32):
        chunk = usable[start : start + 32]
        batch = windows(cf.rows[chunk])
        current_x = np.asarray(batch["agent_history"][:, 1:, -1, 0], np.float64)
        plans = {"slow": slow[chunk], "fast": fast[chunk]}
        known = followers(batch)  # a follower counts where both of its futures are known
        for k in plans.values():
            known &= cf.future_valid[chunk, k, 1:, -1]
        for name, k in plans.items():
            predicted = predict(batch, cf.plan[chunk, k])[..., -1, 0]  # (B, N) along the AV's x
            truth = cf.future[chunk, k, 1:, -1, 0] - current_x
            parts[f"predicted_{name}"].append(predicted[known])
            parts[f"true_{name}"].append(truth[known])
    return FollowerResponse(
        **{k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    )


@dataclass(frozen=True)
class PlanEffect:
    """Every interacting agent's change of its end point between a decision window's
    slowest and fastest stored plan, predicted and true ``(A, 2)``; the predictor tracks
    the world's reaction as far as :attr:`slope` (1: exactly; 0: not at all)."""

    predicted: np.ndarray
    true: np.ndarray

    def __len__(self) -> int:
        return len(self.true)

    @property
    def slope(self) -> float:
        """Least squares through the origin of the predicted change on the true one."""
        scale = float((self.true**2).sum())
        return float((self.predicted * self.true).sum()) / scale if scale else float("nan")


def plan_effect(
    predict: Callable[[dict[str, Any], np.ndarray], np.ndarray],
    windows: Callable[[np.ndarray], dict[str, Any]],
    cf: Counterfactuals,
    min_speed_gap: float = 3.0,
) -> PlanEffect:
    """:class:`PlanEffect` over every agent that interacts with the AV at a decision window
    (:meth:`Counterfactuals.interacting`) whose end is known under both plans; ``predict``
    and ``windows`` as for :func:`follower_response`."""
    slow, fast, spread = slowest_and_fastest(cf)
    usable = np.flatnonzero(spread >= min_speed_gap)
    interacting = cf.interacting()[:, 1:]
    predicted, true = [], []
    for start in range(0, len(usable), 32):
        chunk = usable[start : start + 32]
        batch = windows(cf.rows[chunk])
        alive = np.asarray(batch["agent_history_valid"][:, 1:, -1], bool)
        known = interacting[chunk] & alive
        for k in (slow[chunk], fast[chunk]):
            known &= cf.future_valid[chunk, k, 1:, -1]
        ends = {}
        for name, k in (("slow", slow[chunk]), ("fast", fast[chunk])):
            ends[name] = predict(batch, cf.plan[chunk, k])[..., -1, :], cf.future[chunk, k, 1:, -1]
        predicted.append((ends["fast"][0] - ends["slow"][0])[known])
        true.append((ends["fast"][1] - ends["slow"][1])[known])
    empty = np.zeros((0, 2))
    return PlanEffect(
        np.concatenate(predicted) if predicted else empty,
        np.concatenate(true) if true else empty,
    )


def most_likely(
    network: Callable[[dict[str, Any], torch.Tensor | None], Prediction],
) -> Callable[[dict[str, Any], np.ndarray], np.ndarray]:
    """``predict(batch, plans)``: the most likely mode's ``(B, N, T, 2)`` displacements
    under ``plans`` ``(B, T, 4)`` of ``network`` (a CMP network, or any predictor called as
    one: ``network(batch, plan)``)."""

    def predict(batch: dict[str, Any], plans: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = network(batch, torch.as_tensor(plans, dtype=torch.float32))
        k = out.logits.argmax(-1)
        mean: np.ndarray = out.mean[torch.arange(len(k)), k].numpy()
        return mean

    return predict


@torch.no_grad()
def plan_shuffle_gap(
    network: CMP, batches: Iterable[dict[str, torch.Tensor]], seed: int = 0
) -> float:
    """The mean over ``batches`` of the loss with every window's plan replaced by the plan
    of another window among them (a seeded permutation of all of them) minus the loss with
    its own plan: 0 for a network that ignores the plan, positive for one that uses it.

    The permutation spans all the batches: a loader's consecutive windows are the same AV
    a second apart, whose plans are nearly alike."""
    windows = list(batches)
    if not windows:
        return float("nan")
    plans = torch.cat([b["plan_target"] for b in windows])
    order = torch.randperm(len(plans), generator=torch.Generator().manual_seed(seed))
    others = plans[order].split([len(b["plan_target"]) for b in windows])
    gaps = []
    for batch, other in zip(windows, others, strict=True):
        target = training_targets(network.cfg, batch)
        own = loss(network(batch, batch["plan_target"]), target)[0]
        shuffled = loss(network(batch, other), target)[0]
        gaps.append(float(shuffled - own))
    return float(np.mean(gaps))
