"""Each agent's candidate routes as frames to predict in (``model.decoder=route``).

A vehicle in these worlds follows a lane; predicting its future as free displacements in
the AV frame asks a network to learn, from a few thousand windows, to turn every agent
along its road. Peers predict along the lane instead (DenseTNT and PGP score lanes, QCNet
proposes monotone progress, HiVT rotates each agent into its own frame). Here every agent's
future is a point on one of its candidate routes: the arc length travelled along it, and a
lateral offset from its centreline.

The candidates are the cache's routes (up to ``max_routes`` per agent, waypoints at the
map stage's spacing, in the AV frame) and one more, always there: the straight line along
the agent's current heading (what constant velocity predicts; all a pedestrian or an agent
off the lanes has). :func:`candidate_routes` builds them and projects the agent onto each
(``s0``, ``d0``); :func:`along` turns progress and lateral offset into AV-frame positions
and the route's tangent there (the frame of the prediction's scales);
:func:`nearest_route` is the training label, the candidate nearest the agent's true end
point.

The physics prior is the agent's recent acceleration, decaying (``ACCELERATION_DECAY_S``),
along the route, with the lateral offset decaying onto its centreline
(``LATERAL_DECAY_S``); without an acceleration it is constant speed along the route. A
network whose outputs are zero predicts exactly :func:`prior`: the baseline it has to
beat. (Measured on a 300-scenario world's validation windows, along the own lane: constant
velocity 2.32 m ADE, constant speed along the lane 1.86 m, the decaying acceleration
1.11 m; a 1 s decay 1.31 m, none 1.19 m.)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from womd_tools.cache.layout import AgentChannel, RouteChannel

LATERAL_DECAY_S = 1.5  # the prior's lateral offset onto the route decays with this time
ACCELERATION_LAG_STEPS = 5  # the prior's acceleration: the speed change over the last 0.5 s
ACCELERATION_DECAY_S = 3.0  # ... decaying with this time (IDM drivers ease off)
MIN_HEADING_SPEED = 0.5  # m/s: above it the straight candidate follows the velocity
# The straight line is the label only where it is this much nearer than every lane: on a
# straight road it runs along the own lane, and which of the two is a hair nearer is noise.
STRAIGHT_MARGIN_M = 1.0


@dataclass
class Candidates:
    """Every agent's candidate routes, ``(B, N, C, P, ...)`` with ``C = max_routes + 1``
    (the straight line last), and the agent's place on each."""

    points: Tensor  # (B, N, C, P, 2) AV frame
    features: Tensor  # (B, N, C, P, 8) the cache's route channels (the straight line's too)
    point_valid: Tensor  # (B, N, C, P)
    valid: Tensor  # (B, N, C) a candidate the agent can take
    length: Tensor  # (B, N, C) valid waypoints (a prefix of the P)
    s0: Tensor  # (B, N, C) the agent's arc length along the candidate now, metres
    d0: Tensor  # (B, N, C) its signed lateral offset (left positive), metres
    heading_offset: Tensor  # (B, N, C) the route's heading there minus the agent's, radians
    speed: Tensor  # (B, N) the agent's current speed
    acceleration: Tensor  # (B, N) its recent acceleration along its path (0 where unknown)
    spacing: float  # metres between waypoints


def _straight_line(now: Tensor, points: int, spacing: float) -> Tensor:
    """``(B, N, P, 8)`` route channels of the line from each agent along its heading (its
    velocity's direction when it moves)."""
    vx, vy = now[..., AgentChannel.VX], now[..., AgentChannel.VY]
    moving = torch.hypot(vx, vy) > MIN_HEADING_SPEED
    heading = torch.where(moving, torch.atan2(vy, vx), now[..., AgentChannel.HEADING])
    s = torch.arange(points, device=now.device, dtype=now.dtype) * spacing
    out = torch.zeros(*now.shape[:-1], points, len(RouteChannel), device=now.device)
    out[..., RouteChannel.X] = now[..., None, AgentChannel.X] + torch.cos(heading)[..., None] * s
    out[..., RouteChannel.Y] = now[..., None, AgentChannel.Y] + torch.sin(heading)[..., None] * s
    out[..., RouteChannel.HEADING] = heading[..., None]
    return out


def recent_acceleration(history: Tensor, valid: Tensor, time_step_s: float) -> Tensor:
    """``(B, N)`` each agent's speed change over its last ``ACCELERATION_LAG_STEPS`` history
    steps per second (``history`` ``(B, N, T_h, 5)``, ``valid`` ``(B, N, T_h)``); 0 where
    either end is missing."""
    speed = torch.hypot(history[..., AgentChannel.VX], history[..., AgentChannel.VY]).float()
    lag = ACCELERATION_LAG_STEPS
    known = valid[..., -1].bool() & valid[..., -1 - lag].bool()
    change = (speed[..., -1] - speed[..., -1 - lag]) / (lag * time_step_s)
    return torch.where(known, change, torch.zeros_like(change))


def candidate_routes(
    routes: Tensor,
    routes_valid: Tensor,
    now: Tensor,
    alive: Tensor,
    spacing: float,
    acceleration: Tensor | None = None,
) -> Candidates:
    """``routes`` ``(B, N, R, P, 8)``, ``routes_valid`` ``(B, N, R, P)`` (the cache's, AV
    frame), ``now`` ``(B, N, 5)`` the agents' current states, ``alive`` ``(B, N)`` and
    their ``acceleration`` (:func:`recent_acceleration`; none: 0) -> the candidates with
    the straight line appended."""
    now = now.float()
    p = routes.shape[-2]
    features = torch.cat([routes.float(), _straight_line(now, p, spacing)[:, :, None]], dim=2)
    point_valid = torch.cat(
        [routes_valid.bool(), alive[..., None, None].expand(*alive.shape, 1, p)], dim=2
    )
    length = point_valid.sum(-1)
    valid = length >= 2
    points = features[..., : RouteChannel.Y + 1]
    # The agent's place on each candidate: its nearest waypoint's segment, projected.
    position = now[..., None, None, : AgentChannel.Y + 1]  # (B, N, 1, 1, 2)
    distance = torch.linalg.norm(points - position, dim=-1).masked_fill(~point_valid, torch.inf)
    last_segment = (length - 2).clamp(min=0)
    start = torch.minimum(distance.argmin(-1), last_segment)  # (B, N, C)
    a = points.gather(3, start[..., None, None].expand(*start.shape, 1, 2))[..., 0, :]
    b = points.gather(3, (start + 1)[..., None, None].expand(*start.shape, 1, 2))[..., 0, :]
    tangent = _unit(b - a)
    offset = position[..., 0, :] - a
    s0 = start * spacing + (offset * tangent).sum(-1)
    d0 = tangent[..., 0] * offset[..., 1] - tangent[..., 1] * offset[..., 0]
    speed = torch.hypot(now[..., AgentChannel.VX], now[..., AgentChannel.VY])
    route_heading = torch.atan2(tangent[..., 1], tangent[..., 0])
    heading_offset = route_heading - now[..., None, AgentChannel.HEADING]
    heading_offset = torch.atan2(torch.sin(heading_offset), torch.cos(heading_offset))
    zero = torch.zeros_like(s0)
    return Candidates(
        points=points,
        features=features,
        point_valid=point_valid,
        valid=valid,
        length=length,
        s0=torch.where(valid, s0, zero),
        d0=torch.where(valid, d0, zero),
        heading_offset=torch.where(valid, heading_offset, zero),
        speed=speed * alive,
        acceleration=torch.zeros_like(speed) if acceleration is None else acceleration * alive,
        spacing=spacing,
    )


def _unit(v: Tensor) -> Tensor:
    length: Tensor = torch.linalg.norm(v, dim=-1, keepdim=True)
    return v / length.clamp(min=1e-6)


def along(
    points: Tensor, length: Tensor, spacing: float, s: Tensor, d: Tensor
) -> tuple[Tensor, Tensor]:
    """Positions at arc lengths ``s`` and lateral offsets ``d`` ``(..., C, T)`` on routes
    ``points`` ``(..., C, P, 2)`` with ``length`` ``(..., C)`` valid waypoints (leading
    dimensions broadcast) -> AV-frame points ``(..., C, T, 2)`` and the unit tangent there.
    Beyond either end a route goes on straight along its first or last segment."""
    lead = torch.broadcast_shapes(s.shape[:-1], points.shape[:-2], length.shape)
    s, d = s.expand(*lead, s.shape[-1]), d.expand(*lead, d.shape[-1])
    points = points.expand(*lead, *points.shape[-2:])
    last_segment = (length - 2).clamp(min=0).expand(lead)[..., None]
    index = torch.minimum((s / spacing).floor().long().clamp(min=0), last_segment)
    fraction = s / spacing - index
    gather = index[..., None].expand(*index.shape, 2)
    a = points.gather(-2, gather)
    segment = points.gather(-2, gather + 1) - a
    tangent = _unit(segment)
    normal = torch.stack([-tangent[..., 1], tangent[..., 0]], dim=-1)
    return a + fraction[..., None] * segment + d[..., None] * normal, tangent


def prior_speed(route: Candidates, steps: int, time_step_s: float) -> Tensor:
    """``(B, N, 1, T)`` the prior's speed: the current one plus the recent acceleration
    decaying with ``ACCELERATION_DECAY_S`` (never below 0)."""
    t = torch.arange(1, steps + 1, device=route.speed.device) * time_step_s
    gained = ACCELERATION_DECAY_S * (1 - torch.exp(-t / ACCELERATION_DECAY_S))
    speed = route.speed[..., None] + route.acceleration[..., None] * gained
    out: Tensor = torch.relu(speed)[:, :, None]
    return out


def prior(route: Candidates, steps: int, time_step_s: float) -> tuple[Tensor, Tensor]:
    """The prior along each candidate, arc lengths and lateral offsets ``(B, N, C, T)``
    (:func:`along` takes them): :func:`prior_speed` along it (constant speed where the
    candidates carry no acceleration), the lateral offset decaying onto it."""
    t = torch.arange(1, steps + 1, device=route.s0.device, dtype=route.s0.dtype) * time_step_s
    s = route.s0[..., None] + torch.cumsum(prior_speed(route, steps, time_step_s), -1) * time_step_s
    d = route.d0[..., None] * torch.exp(-t / LATERAL_DECAY_S)
    return s, d


OWN_LANE_HEADING_COS = 0.7  # a lane the agent sits on runs within ~45 degrees of it


def own_lane(candidates: Candidates) -> Tensor:
    """``(B, N)`` the candidate lane an agent sits on: the one nearest it laterally among
    those running its way; the straight line where none does."""
    lanes = candidates.valid.clone()
    lanes[..., -1] = False
    lanes &= torch.cos(candidates.heading_offset) > OWN_LANE_HEADING_COS
    offset = candidates.d0.abs().masked_fill(~lanes, torch.inf)
    straight = torch.full_like(offset[..., 0], offset.shape[-1] - 1, dtype=torch.long)
    return torch.where(lanes.any(-1), offset.argmin(-1), straight)


def nearest_route(candidates: Candidates, end: Tensor, end_valid: Tensor) -> Tensor:
    """``(B, N)`` the candidate whose waypoints come nearest the agent's true end point
    ``end`` ``(B, N, 2)`` (AV frame), the straight line only by ``STRAIGHT_MARGIN_M``;
    ``-1`` where ``end_valid`` is False."""
    distance = torch.linalg.norm(candidates.points - end[:, :, None, None], dim=-1)
    nearest = distance.masked_fill(~candidates.point_valid, torch.inf).min(-1).values
    nearest[..., -1] += STRAIGHT_MARGIN_M
    label = nearest.masked_fill(~candidates.valid, torch.inf).argmin(-1)
    return torch.where(end_valid, label, torch.full_like(label, -1))
