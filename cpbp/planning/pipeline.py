"""From cached windows to scored behaviour proposals: generation, predictions, features.

For a batch of windows (the tensor cache, AV frame):

1. :func:`proposals` - the Frenet generator (``womd_tools.behaviour.frenet``) along the AV
   reference route (routes[slot 0, av_reference_route]); 10 target speeds in [0, limit]
   (the limit of the route's first waypoint, at least the current speed) x keep / left /
   right, left and right where the window's lane-change flags allow, at +-3.5 m (the cache
   holds no neighbour offsets). The start state comes from the AV's history only.
2. a predictor (:mod:`cpbp.planning.predictors`) - the other agents' futures under each
   proposal.
3. :func:`proposal_features` - the paper's seven features of every proposal against those
   predictions (expectations over modes) and a red or amber stop line ahead on the
   reference route (:mod:`womd_tools.behaviour.observation`, as the synthetic AV sees it),
   ``(B, M, 7)``.
4. :func:`labels` - the proposal whose end point is closest to the logged AV future.

Nothing about the AV's logged future reaches steps 1-3 except through the reference route
(see the maps stage); the label and the metrics are the only users of it.
"""

from __future__ import annotations

import numpy as np
import torch

from cpbp.planning.predictors import Predicted, _np
from womd_tools.behaviour.features import Plans, Traffic, features, with_obstacles
from womd_tools.behaviour.frenet import (
    Paths,
    PlanChannel,
    ProposalConfig,
    Proposals,
    generate,
    proposal_speed_limit,
)
from womd_tools.behaviour.observation import STOP_LINE_SIZE_M, arc_length, stop_line
from womd_tools.cache.layout import (
    AgentChannel,
    LaneChangeChannel,
    RouteChannel,
    SizeChannel,
)

LANE_OFFSET_M = 3.5  # no neighbour-lane offsets in the cache: a typical lane width (the world's)
STANDSTILL_MPS = 0.2  # an AV slower than this stands (its speed and acceleration: noise)
# Below this forward speed a proposal's lateral motion turns its heading less (a standing
# proposal keeps its lane's heading: womd_tools.behaviour.frenet.generate).
HEADING_MIN_SPEED_MPS = 1.0


def proposals(batch: dict[str, torch.Tensor], cfg: ProposalConfig | None = None) -> Proposals:
    """Proposals ``(B, M, T)`` for every window of ``batch`` (AV frame); by default as long
    as the windows' future."""
    cfg = cfg or ProposalConfig.over(batch["plan_target"].shape[1])
    routes, valid = _np(batch, "routes"), batch["routes_valid"].numpy()
    ref = np.maximum(batch["av_reference_route"].numpy().astype(np.int64), 0)
    b = np.arange(routes.shape[0])
    route = routes[b, 0, ref]  # (B, P, 8)
    route_valid = valid[b, 0, ref] & (batch["av_reference_route"].numpy() >= 0)[:, None]
    fallback = np.stack([np.arange(route.shape[1]), np.zeros(route.shape[1])], -1)
    route_xy = route[..., [RouteChannel.X, RouteChannel.Y]]
    xy = np.where(route_valid[..., None], route_xy, fallback)  # straight ahead if none
    has_route = route_valid.any(axis=1, keepdims=True)
    heading = np.where(has_route, route[..., RouteChannel.HEADING], 0.0)
    curvature = np.where(has_route, route[..., RouteChannel.CURVATURE], 0.0)
    route_valid = route_valid | ~has_route
    paths = Paths.from_points(xy, route_valid, 1.0, heading, curvature)
    s0, d0 = paths.project(np.zeros((len(b), 2)))
    history = _np(batch, "agent_history")[:, 0]  # (B, T_h, 5) the AV
    speed = np.hypot(history[..., AgentChannel.VX], history[..., AgentChannel.VY])
    accel = (speed[:, -1] - speed[:, -2]) / cfg.dt
    # A standing AV's logged speed and its step-to-step change are sensor noise (WOMD's
    # standstills read up to a few tenths of a m/s): taken as motion, they made even the
    # stopping proposal creep forward, a metre over a few replans, over a red stop line.
    standing = speed[:, -1] < STANDSTILL_MPS
    speed[standing, -1], accel[standing] = 0.0, 0.0
    path_heading = paths.heading[
        b, np.clip(np.rint(s0).astype(np.int64), 0, paths.heading.shape[1] - 1)
    ]
    d_rate = speed[:, -1] * np.sin(history[:, -1, AgentChannel.HEADING] - path_heading)
    limit = proposal_speed_limit(route[:, 0, RouteChannel.SPEED_LIMIT_MPS], speed[:, -1])
    lane_change = batch["lane_change"].numpy()
    left = np.where(lane_change[:, LaneChangeChannel.LEFT], LANE_OFFSET_M, np.nan)
    right = np.where(lane_change[:, LaneChangeChannel.RIGHT], -LANE_OFFSET_M, np.nan)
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
        heading_min_speed_mps=HEADING_MIN_SPEED_MPS,
    )


def stop_lines(batch: dict[str, torch.Tensor]) -> list[tuple[np.ndarray, float] | None]:
    """Per window, the red or amber stop line ahead of the AV's front on its reference route
    (:func:`womd_tools.behaviour.observation.stop_line`): centre and heading, or None."""
    routes, valid = _np(batch, "routes"), batch["routes_valid"].numpy()
    length = _np(batch, "agent_size")[:, 0, SizeChannel.LENGTH]
    out: list[tuple[np.ndarray, float] | None] = []
    for k, ref in enumerate(batch["av_reference_route"].numpy().astype(np.int64).tolist()):
        if ref < 0 or not valid[k, 0, ref].any():
            out.append(None)
            continue
        route, ok = routes[k, 0, ref], valid[k, 0, ref]
        xy = route[:, [RouteChannel.X, RouteChannel.Y]]
        here = int(np.argmin(np.where(ok, np.linalg.norm(xy, axis=-1), np.inf)))
        out.append(
            stop_line(
                xy,
                ok,
                route[:, RouteChannel.SIGNAL_STATE].astype(np.int64),
                route[:, RouteChannel.STOP_POINT] > 0.5,
                arc_length(xy, ok)[here] + length[k] / 2,
            )
        )
    return out


def proposal_features(
    batch: dict[str, torch.Tensor], plans: Proposals, predicted: Predicted
) -> np.ndarray:
    """``(B, M, 7)`` features against the predictions and the red or amber stop line ahead
    (the observation model the synthetic world's AV decides from); windows are scored one at
    a time (their proposals batched)."""
    size = _np(batch, "agent_size")
    footprint = size[..., [SizeChannel.LENGTH, SizeChannel.WIDTH]]  # (B, S, 2)
    lines = stop_lines(batch)
    t = plans.xy.shape[2]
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
            size=np.broadcast_to(footprint[k, 1:][None], (m, size.shape[1] - 1, 2)),
            probability=predicted.probability[k],
        )
        line = lines[k]
        if line is not None:
            centre, heading = line
            # The line as a box lying across the lane (its length the lane's width): the
            # features cover a box with circles along its length, radius half its width, and
            # along the lane they made three discs as wide as the lane, reaching 1.35 m
            # towards an AV standing at the line, "in collision" with it.
            across, along = STOP_LINE_SIZE_M[1], STOP_LINE_SIZE_M[0]
            traffic = with_obstacles(
                traffic,
                np.tile(centre, (1, t, 1)),
                np.full((1, t), heading + np.pi / 2),
                np.ones((1, t), bool),
                np.array([[across, along]]),
            )
        f = features(Plans.each_its_own_row(plans, k, footprint[k, 0]), traffic)
        out.append(f[:, 0])
    return np.stack(out)


def labels(batch: dict[str, torch.Tensor], plans: Proposals) -> np.ndarray:
    """Per window, the valid proposal whose end point is closest to the logged AV future's
    last valid point."""
    future = _np(batch, "plan_target")[..., [PlanChannel.X, PlanChannel.Y]]
    ok = batch["agent_future_valid"].numpy()[:, 0]
    last = np.where(ok.any(-1), ok.shape[1] - 1 - np.argmax(ok[:, ::-1], axis=-1), ok.shape[1] - 1)
    end = future[np.arange(len(last)), last]  # (B, 2)
    distance = np.linalg.norm(plans.xy[:, :, -1] - end[:, None], axis=-1)
    distance[~plans.valid] = np.inf
    chosen: np.ndarray = np.argmin(distance, axis=-1)
    return chosen
