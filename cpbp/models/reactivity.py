"""What a predictor does with the AV's plan, measured against the world's counterfactuals
(:mod:`cpbp.data.counterfactual`): how far the AV's followers travel under its fastest and
its slowest stored plan, predicted and true (:func:`follower_response`); and how much worse
a CMP network predicts when each window gets another window's plan
(:func:`plan_shuffle_gap`). A network that ignores the plan scores 0 on both, whatever its
name: the reactivity monitor logs them while training, the prediction report at the end."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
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


@dataclass(frozen=True)
class _Ends:
    """One chunk of decision windows under their slowest and fastest stored plan: the
    predicted end displacements and the true end positions ``(B, N, 2)`` by plan
    (``slow``, ``fast``), and where both true ends are known ``(B, N)``."""

    rows: np.ndarray  # the chunk's rows of cf
    batch: dict[str, Any]
    predicted: dict[str, np.ndarray]
    true: dict[str, np.ndarray]
    known: np.ndarray


def _slowest_and_fastest_ends(
    predict: Callable[[dict[str, Any], np.ndarray], np.ndarray],
    windows: Callable[[np.ndarray], dict[str, Any]],
    cf: Counterfactuals,
    min_speed_gap: float,
) -> Iterator[_Ends]:
    """The decision windows whose slowest and fastest stored plans end at least
    ``min_speed_gap`` m/s apart, 32 at a time, each predicted once under both plans."""
    slow, fast, spread = slowest_and_fastest(cf)
    usable = np.flatnonzero(spread >= min_speed_gap)
    for start in range(0, len(usable), 32):
        chunk = usable[start : start + 32]
        batch = windows(cf.rows[chunk])
        plans = {"slow": slow[chunk], "fast": fast[chunk]}
        known = np.ones(cf.future_valid[chunk, 0, 1:, -1].shape, bool)
        for k in plans.values():
            known &= cf.future_valid[chunk, k, 1:, -1]
        yield _Ends(
            rows=chunk,
            batch=batch,
            predicted={n: predict(batch, cf.plan[chunk, k])[..., -1, :] for n, k in plans.items()},
            true={n: cf.future[chunk, k, 1:, -1] for n, k in plans.items()},
            known=known,
        )


def _followers_of(ends: _Ends) -> dict[str, np.ndarray]:
    """:class:`FollowerResponse`'s fields over one chunk (a follower counts where both of
    its futures are known); distances along the AV's x."""
    current_x = np.asarray(ends.batch["agent_history"][:, 1:, -1, 0], np.float64)
    known = followers(ends.batch) & ends.known
    out = {}
    for name in ("slow", "fast"):
        out[f"predicted_{name}"] = ends.predicted[name][..., 0][known]
        out[f"true_{name}"] = (ends.true[name][..., 0] - current_x)[known]
    return out


def _effect_of(ends: _Ends, interacting: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:class:`PlanEffect`'s predicted and true end-point changes over one chunk."""
    alive = np.asarray(ends.batch["agent_history_valid"][:, 1:, -1], bool)
    known = interacting[ends.rows] & alive & ends.known
    predicted = ends.predicted["fast"] - ends.predicted["slow"]
    return predicted[known], (ends.true["fast"] - ends.true["slow"])[known]


def _responses(
    chunks: Iterator[_Ends], cf: Counterfactuals, want_effect: bool
) -> tuple[FollowerResponse, PlanEffect | None]:
    parts: dict[str, list[np.ndarray]] = {k: [] for k in FollowerResponse.__dataclass_fields__}
    interacting = cf.interacting()[:, 1:] if want_effect else None
    predicted, true = [], []
    for ends in chunks:
        for k, v in _followers_of(ends).items():
            parts[k].append(v)
        if interacting is not None:
            p, t = _effect_of(ends, interacting)
            predicted.append(p)
            true.append(t)
    response = FollowerResponse(
        **{k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    )
    if interacting is None:
        return response, None
    empty = np.zeros((0, 2))
    effect = PlanEffect(
        np.concatenate(predicted) if predicted else empty,
        np.concatenate(true) if true else empty,
    )
    return response, effect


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
    chunks = _slowest_and_fastest_ends(predict, windows, cf, min_speed_gap)
    return _responses(chunks, cf, want_effect=False)[0]


def plan_effect(
    predict: Callable[[dict[str, Any], np.ndarray], np.ndarray],
    windows: Callable[[np.ndarray], dict[str, Any]],
    cf: Counterfactuals,
    min_speed_gap: float = 3.0,
) -> PlanEffect:
    """:class:`PlanEffect` over every agent that interacts with the AV at a decision window
    (:meth:`Counterfactuals.interacting`) whose end is known under both plans; ``predict``
    and ``windows`` as for :func:`follower_response`."""
    return plan_responses(predict, windows, cf, min_speed_gap)[1]


def plan_responses(
    predict: Callable[[dict[str, Any], np.ndarray], np.ndarray],
    windows: Callable[[np.ndarray], dict[str, Any]],
    cf: Counterfactuals,
    min_speed_gap: float = 3.0,
) -> tuple[FollowerResponse, PlanEffect]:
    """:func:`follower_response` and :func:`plan_effect` from one prediction of every window
    under both plans."""
    chunks = _slowest_and_fastest_ends(predict, windows, cf, min_speed_gap)
    response, effect = _responses(chunks, cf, want_effect=True)
    assert effect is not None
    return response, effect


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
