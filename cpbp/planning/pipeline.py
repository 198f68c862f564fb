"""From cached windows to scored behaviour proposals: generation, predictions, features.

For a batch of windows (the tensor cache, AV frame):

1. :func:`proposals` - the Frenet generator (``womd_tools.behaviour.frenet``) along the AV
   reference route (routes[slot 0, av_reference_route]); 10 target speeds in [0, limit]
   (the limit of the route's first waypoint, at least the current speed) x keep / left /
   right, left and right where the window's lane-change flags allow, at +-3.7 m (the cache
   holds no neighbour offsets). The start state comes from the AV's history only.
2. :func:`predictions` - the other agents' futures under each proposal: ``cmp`` (the
   conditional network, scene encoded once per window), ``noncond`` (a ``fusion=none``
   network: one prediction for all proposals), ``ctrv`` (constant turn rate and velocity
   from the last two history steps) or ``oracle`` (the logged futures).
3. :func:`proposal_features` - the paper's seven features of every proposal against those
   predictions (expectations over modes), ``(B, M, 7)``.
4. :func:`labels` - the proposal whose end point is closest to the logged AV future.

Nothing about the AV's logged future reaches steps 1-3 except through the reference route
(see the maps stage); the label and the metrics are the only users of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cpbp.models.cmp import CMP
from womd_tools.behaviour.features import Traffic, features
from womd_tools.behaviour.frenet import Paths, ProposalConfig, Proposals, generate

LANE_OFFSET_M = 3.7
DT = 0.1
PREDICTIONS = ("cmp", "noncond", "ctrv", "oracle")


def _np(batch: dict[str, torch.Tensor], name: str) -> np.ndarray:
    return batch[name].numpy().astype(np.float64 if batch[name].is_floating_point() else None)


def proposals(batch: dict[str, torch.Tensor], cfg: ProposalConfig | None = None) -> Proposals:
    """Proposals ``(B, M, T)`` for every window of ``batch`` (AV frame)."""
    cfg = cfg or ProposalConfig()
    routes, valid = _np(batch, "routes"), batch["routes_valid"].numpy()
    ref = np.maximum(batch["av_reference_route"].numpy().astype(np.int64), 0)
    b = np.arange(routes.shape[0])
    route = routes[b, 0, ref]  # (B, P, 8)
    route_valid = valid[b, 0, ref] & (batch["av_reference_route"].numpy() >= 0)[:, None]
    fallback = np.stack([np.arange(route.shape[1]), np.zeros(route.shape[1])], -1)
    xy = np.where(route_valid[..., None], route[..., :2], fallback)  # straight ahead if none
    route_valid = route_valid | ~route_valid.any(axis=1, keepdims=True)
    paths = Paths.from_points(xy, route_valid, spacing=1.0)
    s0, d0 = paths.project(np.zeros((len(b), 2)))
    history = _np(batch, "agent_history")[:, 0]  # (B, T_h, 5) the AV
    speed = np.hypot(history[..., 3], history[..., 4])
    accel = (speed[:, -1] - speed[:, -2]) / DT
    path_heading = paths.heading[
        b, np.clip(np.rint(s0).astype(np.int64), 0, paths.heading.shape[1] - 1)
    ]
    d_rate = speed[:, -1] * np.sin(history[:, -1, 2] - path_heading)
    limit = np.maximum(route[:, 0, 4], speed[:, -1])
    limit = np.where(limit > 0.5, limit, np.maximum(speed[:, -1], 5.0))
    lane_change = batch["lane_change"].numpy()
    left = np.where(lane_change[:, 0], LANE_OFFSET_M, np.nan)
    right = np.where(lane_change[:, 1], -LANE_OFFSET_M, np.nan)
    return generate(
        paths,
        s0=s0,
        d0=d0,
        speed0=speed[:, -1],
        accel0=np.clip(accel, -5, 5),
        d_rate0=d_rate,
        speed_limit=limit,
        left_offset=left,
        right_offset=right,
        cfg=cfg,
    )


@dataclass
class Predicted:
    """The other agents under each proposal: ``(B, M, K, N, T, 2)`` positions in the AV
    frame, headings, ``(B, K... )`` validity and ``(B, M, K)`` mode probabilities."""

    xy: np.ndarray
    heading: np.ndarray
    valid: np.ndarray  # (B, N, T)
    probability: np.ndarray


def _headings(xy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Headings along trajectories ``(..., T, 2)`` from their steps (``start`` at rest)."""
    step = np.diff(xy, axis=-2, prepend=xy[..., :1, :])
    heading = np.arctan2(step[..., 1], step[..., 0])
    moving = np.hypot(step[..., 0], step[..., 1]) > 0.05
    return np.where(moving, heading, start[..., None])


def predictions(
    batch: dict[str, torch.Tensor], plans: Proposals, kind: str, network: CMP | None = None
) -> Predicted:
    if kind not in PREDICTIONS:
        raise ValueError(f"prediction {kind!r} is not one of {PREDICTIONS}")
    history = _np(batch, "agent_history")[:, 1:]  # (B, N, T_h, 5)
    current, heading0 = history[:, :, -1, :2], history[:, :, -1, 2]
    b, m = plans.xy.shape[:2]
    t = plans.xy.shape[2]
    alive = batch["agent_valid"].numpy()[:, 1:] & batch["agent_history_valid"].numpy()[:, 1:, -1]
    valid = np.repeat(alive[:, :, None], t, axis=2)
    if kind == "oracle":
        future = _np(batch, "agent_future")[:, 1:]
        xy = future[..., :2][:, None, None]
        valid = valid & batch["agent_future_valid"].numpy()[:, 1:]
        heading = future[..., 2][:, None, None]
        probability = np.ones((b, 1, 1))
    elif kind == "ctrv":
        speed = np.hypot(history[:, :, -1, 3], history[:, :, -1, 4])
        turn = np.angle(np.exp(1j * (history[:, :, -1, 2] - history[:, :, -2, 2]))) / DT
        steps = np.arange(1, t + 1) * DT
        heading = heading0[..., None] + turn[..., None] * steps
        dx = np.cumsum(speed[..., None] * np.cos(heading) * DT, axis=-1)
        dy = np.cumsum(speed[..., None] * np.sin(heading) * DT, axis=-1)
        xy = (current[:, :, None, :] + np.stack([dx, dy], -1))[:, None, None]
        heading = heading[:, None, None]
        probability = np.ones((b, 1, 1))
    else:
        if network is None:
            raise ValueError(f"prediction {kind!r} needs a trained CMP network")
        means, probs = [], []
        plan = torch.as_tensor(plans.plan, dtype=torch.float32)
        with torch.no_grad():
            for k in range(b):
                window = {name: value[k : k + 1] for name, value in batch.items()}
                out = network.predict_plans(window, plan[k])
                means.append(out.mean.numpy())
                probs.append(torch.softmax(out.logits, -1).numpy())
        displacement = np.stack(means)  # (B, M, K, N, T, 2)
        xy = current[:, None, None, :, None, :] + displacement
        heading = _headings(xy, heading0[:, None, None])
        probability = np.stack(probs)
    xy = np.broadcast_to(xy, (b, m, *xy.shape[2:]))
    heading = np.broadcast_to(heading, (b, m, *heading.shape[2:]))
    probability = np.broadcast_to(probability, (b, m, probability.shape[-1]))
    return Predicted(xy=xy, heading=heading, valid=valid, probability=probability)


def proposal_features(
    batch: dict[str, torch.Tensor], plans: Proposals, predicted: Predicted
) -> np.ndarray:
    """``(B, M, 7)`` features; windows are scored one at a time (their proposals batched)."""
    size = _np(batch, "agent_size")
    out = []
    for k in range(plans.xy.shape[0]):
        m = plans.xy.shape[1]
        kk = predicted.xy.shape[2]
        traffic = Traffic(
            xy=predicted.xy[k],  # (M, K, N, T, 2): each proposal its own batch row
            heading=predicted.heading[k],
            valid=np.broadcast_to(
                predicted.valid[k][None, None], (m, kk, *predicted.valid.shape[1:])
            ),
            size=np.broadcast_to(size[k, 1:, :2][None], (m, size.shape[1] - 1, 2)),
            probability=predicted.probability[k],
        )
        f = features(
            plans.xy[k][:, None],
            plans.heading[k][:, None],
            plans.speed[k][:, None],
            plans.accel[k][:, None],
            plans.jerk[k][:, None],
            plans.lateral_accel[k][:, None],
            np.full(m, plans.target_speed[k].max()),
            np.repeat(size[k, :1, :2], m, axis=0),
            traffic,
        )
        out.append(f[:, 0])
    return np.stack(out)


def labels(batch: dict[str, torch.Tensor], plans: Proposals) -> np.ndarray:
    """Per window, the valid proposal whose end point is closest to the logged AV future's
    last valid point."""
    future = _np(batch, "plan_target")[..., :2]
    ok = batch["agent_future_valid"].numpy()[:, 0]
    last = np.where(ok.any(-1), ok.shape[1] - 1 - np.argmax(ok[:, ::-1], axis=-1), ok.shape[1] - 1)
    end = future[np.arange(len(last)), last]  # (B, 2)
    distance = np.linalg.norm(plans.xy[:, :, -1] - end[:, None], axis=-1)
    distance[~plans.valid] = np.inf
    chosen: np.ndarray = np.argmin(distance, axis=-1)
    return chosen
