"""Scored windows: what a ranker may see at W decision steps, and what the metrics compare.

:func:`score_windows` runs the pipeline (proposals -> a predictor's futures -> features ->
labels) over rows of a cache split, once; rankers are then fitted and compared on the
result without rerunning any prediction network.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from cpbp.data.cache import CacheSplit
from cpbp.planning.pipeline import labels, proposal_features, proposals
from cpbp.planning.predictors import Batch, Predicted, Predictor, RowPredictor, _np, alive_now
from womd_tools.behaviour.frenet import Lateral, PlanChannel, ProposalConfig, Proposals
from womd_tools.cache.layout import AgentChannel, SizeChannel
from womd_tools.stats import bootstrap_interval


@dataclass(frozen=True)
class ScoredWindows:
    features: np.ndarray  # (W, M, F) the paper's features of every proposal
    valid: np.ndarray  # (W, M) proposals that exist
    target_speed: np.ndarray  # (W, M)
    lateral: np.ndarray  # (W, M) Lateral
    ends: np.ndarray  # (W, M, 2) end points, AV frame
    av_speed: np.ndarray  # (W,) at the decision step
    av_length: np.ndarray  # (W,)
    others: np.ndarray  # (W, N, 4) x, y, speed, length of the other agents now
    others_alive: np.ndarray  # (W, N)
    label: np.ndarray  # (W,) the proposal nearest the logged end point
    human_end: np.ndarray  # (W, 2) the logged end point
    rows: np.ndarray  # (W,) rows of the split
    scenario: np.ndarray  # (W,) scenario ids: windows of one scenario are not independent

    def __len__(self) -> int:
        return len(self.label)

    def lane_valid(self, side: Lateral) -> np.ndarray:
        """``(W,)`` whether the window has proposals on that side."""
        lane: np.ndarray = (self.valid & (self.lateral == side)).any(axis=1)
        return lane

    @classmethod
    def concat(cls, parts: list[ScoredWindows]) -> ScoredWindows:
        return cls(
            **{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)}
        )


def scored_batch(
    batch: Batch, plans: Proposals, predicted: Predicted, rows: np.ndarray, scenario: np.ndarray
) -> ScoredWindows:
    """What a ranker sees of a batch of windows with their proposals and predictions
    (``rows`` and ``scenario`` label the windows for the metrics)."""
    history = _np(batch, "agent_history")[:, :, -1]  # (B, S, 5) now
    speed = np.hypot(history[..., AgentChannel.VX], history[..., AgentChannel.VY])
    length = _np(batch, "agent_size")[..., SizeChannel.LENGTH]
    alive = alive_now(batch)
    c = AgentChannel
    return ScoredWindows(
        features=proposal_features(batch, plans, predicted),
        valid=plans.valid,
        target_speed=plans.target_speed,
        lateral=np.broadcast_to(plans.lateral, plans.valid.shape),
        ends=plans.xy[:, :, -1],
        av_speed=speed[:, 0],
        av_length=length[:, 0],
        others=np.stack(
            [history[:, 1:, c.X], history[:, 1:, c.Y], speed[:, 1:], length[:, 1:]], -1
        ),
        others_alive=alive[:, 1:],
        label=labels(batch, plans),
        human_end=_np(batch, "plan_target")[:, -1, [PlanChannel.X, PlanChannel.Y]],
        rows=np.asarray(rows),
        scenario=np.asarray(scenario),
    )


def score_windows(
    split: CacheSplit,
    rows: np.ndarray,
    predictor: Predictor,
    batch_size: int = 32,
    proposal_config: ProposalConfig | None = None,
) -> ScoredWindows:
    layout = split.layout
    cfg = proposal_config or ProposalConfig.over(layout.future_steps, layout.time_step_s)
    layout.require(future_steps=cfg.num_steps, time_step_s=cfg.dt)  # a given one
    parts = []
    keys = split.store.keys()
    for start in range(0, len(rows), batch_size):
        chunk = rows[start : start + batch_size]
        batch = split.batch(chunk)
        plans = proposals(batch, cfg)
        scenario = np.array([keys[r][0] for r in chunk.tolist()])
        predicted = (
            predictor.predict_rows(split, chunk, batch, plans)
            if isinstance(predictor, RowPredictor)
            else predictor.predict(batch, plans)
        )
        parts.append(scored_batch(batch, plans, predicted, chunk, scenario))
    if not parts:
        raise ValueError(f"split {split.split}: no windows to score")
    return ScoredWindows.concat(parts)


LONGITUDINAL_KEEP_BAND_MPS = 1.0  # |target - current speed| within this: "keep speed"
METRICS = (
    "top3_min_fde",
    "top3_accuracy",
    "longitudinal_accuracy",
    "lateral_accuracy",
    "speed_bin_accuracy",
)


def longitudinal_intention(target_speed: np.ndarray, av_speed: np.ndarray) -> np.ndarray:
    """-1 decelerate, 0 keep (within the band), +1 accelerate: a proposal's target speed
    against the AV's current speed."""
    change = target_speed - av_speed[:, None]
    intention: np.ndarray = np.where(
        np.abs(change) <= LONGITUDINAL_KEEP_BAND_MPS, 0, np.sign(change)
    ).astype(np.int8)
    return intention


def per_window_metrics(scores: np.ndarray, data: ScoredWindows) -> dict[str, np.ndarray]:
    """``(W,)`` values of each metric for a ranking ``scores`` ``(W, M)`` (higher first).

    top-3 minFDE: the smallest end-point distance to the human end among the three highest
    ranked proposals; top-3 accuracy: the label among them; longitudinal / lateral accuracy:
    the top proposal has the label's intention (accelerate / keep / decelerate by
    :func:`longitudinal_intention`; keep / left / right); speed-bin accuracy: the top proposal
    has the label's exact target speed (one of ten).
    """
    top3 = np.argsort(-scores, axis=1, kind="stable")[:, :3]
    w = np.arange(len(scores))
    fde = np.linalg.norm(data.ends[w[:, None], top3] - data.human_end[:, None], axis=-1)
    best, label = top3[:, 0], data.label
    intention = longitudinal_intention(data.target_speed, data.av_speed)
    return {
        "top3_min_fde": fde.min(axis=1),
        "top3_accuracy": (top3 == label[:, None]).any(axis=1).astype(float),
        "longitudinal_accuracy": (intention[w, best] == intention[w, label]).astype(float),
        "lateral_accuracy": (data.lateral[w, best] == data.lateral[w, label]).astype(float),
        "speed_bin_accuracy": (data.target_speed[w, best] == data.target_speed[w, label]).astype(
            float
        ),
    }


def ranking_metrics(scores: np.ndarray, data: ScoredWindows, seed: int = 0) -> dict[str, float]:
    """Each metric's mean over the windows and its scenario-bootstrap 95 % interval
    (``NAME``, ``NAME_low``, ``NAME_high``)."""
    out: dict[str, float] = {}
    for name, values in per_window_metrics(scores, data).items():
        out[name] = float(values.mean())
        out[f"{name}_low"], out[f"{name}_high"] = bootstrap_interval(
            values, data.scenario, seed=seed
        )
    return out
