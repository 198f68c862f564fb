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
from cpbp.planning.predictors import Predictor, _np
from womd_tools.behaviour.frenet import Lateral, ProposalConfig
from womd_tools.cache.layout import AgentChannel, PlanChannel, SizeChannel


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


def score_windows(
    split: CacheSplit,
    rows: np.ndarray,
    predictor: Predictor,
    batch_size: int = 32,
    proposal_config: ProposalConfig | None = None,
) -> ScoredWindows:
    cfg = proposal_config or ProposalConfig()
    split.layout.require(future_steps=cfg.num_steps, time_step_s=cfg.dt)
    parts = []
    for start in range(0, len(rows), batch_size):
        chunk = rows[start : start + batch_size]
        batch = split.batch(chunk)
        plans = proposals(batch, cfg)
        history = _np(batch, "agent_history")[:, :, -1]  # (B, S, 5) now
        speed = np.hypot(history[..., AgentChannel.VX], history[..., AgentChannel.VY])
        length = _np(batch, "agent_size")[..., SizeChannel.LENGTH]
        alive = batch["agent_valid"].numpy() & batch["agent_history_valid"].numpy()[:, :, -1]
        c = AgentChannel
        parts.append(
            ScoredWindows(
                features=proposal_features(batch, plans, predictor.predict(batch, plans)),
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
                rows=np.asarray(chunk),
            )
        )
    if not parts:
        raise ValueError(f"split {split.split}: no windows to score")
    return ScoredWindows.concat(parts)


def ranking_metrics(scores: np.ndarray, data: ScoredWindows) -> dict[str, float]:
    """The planning metrics of any ranking ``scores`` ``(W, M)`` (higher first)."""
    top3 = np.argsort(-scores, axis=1, kind="stable")[:, :3]
    w = np.arange(len(scores))[:, None]
    fde = np.linalg.norm(data.ends[w, top3] - data.human_end[:, None], axis=-1).min(axis=1)
    rows = np.arange(len(scores))
    best, label = top3[:, 0], data.label
    return {
        "top3_min_fde": float(fde.mean()),
        "top3_accuracy": float((top3 == label[:, None]).any(axis=1).mean()),
        "speed_accuracy": float(
            (data.target_speed[rows, best] == data.target_speed[rows, label]).mean()
        ),
        "lane_accuracy": float((data.lateral[rows, best] == data.lateral[rows, label]).mean()),
    }
