"""What the CMP network reads: cache arrays turned into scaled input features.

:func:`history_features`, :func:`route_features` and :func:`plan_features` (the plan in the
AV frame, as the paper encodes it) feed the scene and plan encoders. :func:`agent_frame_plan`
is the AV's plan as each other agent sees it, the input of the per-agent plan encoding
(``model.plan_frame=agent``).

The paper encodes the plan once, in the AV frame, and lets each agent's token cross-attend to
it. To respond, the network must then work out where the plan runs *relative to that agent*
(ahead of a follower, across an oncoming car's path), which training on a CPU budget never
reached (DESIGN, "facts measured"). Peers that make conditioning work express the ego's
future relative to each predicted agent first (Trajectron++, PiP, M2I); so does this module.

For every agent ``n`` and future step ``t``, with the agent's current pose and velocity in
the AV frame, :func:`agent_frame_plan` gives ``PLAN_FEATURES`` numbers (``AgentPlanChannel``):

- the plan point relative to the agent, rotated into its heading;
- the plan point relative to the agent's own constant-velocity extrapolation at ``t`` (what
  the agent would run into if it did not react), in its heading;
- the plan's heading relative to the agent's (cos, sin);
- the plan's speed, the agent's speed, and the plan's velocity along the agent's heading
  minus the agent's speed (closing speed);
- the time of the step as a share of the horizon.
"""

from __future__ import annotations

from enum import IntEnum

import torch
from torch import Tensor, nn

from womd_tools.behaviour.frenet import PlanChannel
from womd_tools.cache.layout import AgentChannel, RouteChannel

POSITION_SCALE = 20.0  # metres per unit of network input
SPEED_SCALE = 10.0  # metres per second per unit
NUM_SIGNAL_STATES = 9  # WOMD's TrafficSignalLaneState values, one-hot
HISTORY_FEATURES = 7
AGENT_FRAME_HISTORY_FEATURES = 7
ROUTE_FEATURES = 8 + NUM_SIGNAL_STATES
AV_PLAN_FEATURES = 5


def history_features(history: Tensor, valid: Tensor) -> Tensor:
    """``(..., T, 5)`` x, y, heading, vx, vy -> ``(..., T, 7)`` scaled, with a valid flag."""
    history = history.float()
    x, y, h = (history[..., c] for c in (AgentChannel.X, AgentChannel.Y, AgentChannel.HEADING))
    vx, vy = history[..., AgentChannel.VX], history[..., AgentChannel.VY]
    feats = torch.stack(
        [
            x / POSITION_SCALE,
            y / POSITION_SCALE,
            torch.cos(h),
            torch.sin(h),
            vx / SPEED_SCALE,
            vy / SPEED_SCALE,
            valid.float(),
        ],
        dim=-1,
    )
    return feats * valid[..., None]


def agent_frame_history(history: Tensor, valid: Tensor) -> Tensor:
    """``(..., T, 5)`` AV-frame history -> ``(..., T, 7)`` the same in the agent's own frame
    at its current (last) step: position relative to it, heading relative to it (cos,
    sin), velocity along and across its heading, speed; zeros where invalid.

    Motion is the same wherever on the map and whichever way an agent drives; in the AV
    frame the network must learn that separately for every pose (HiVT rotates each agent
    into its own frame for this reason). The speeds make acceleration one difference."""
    history = history.float()
    c = AgentChannel
    now = history[..., -1:, :]
    cos, sin = torch.cos(now[..., c.HEADING]), torch.sin(now[..., c.HEADING])
    dx, dy = history[..., c.X] - now[..., c.X], history[..., c.Y] - now[..., c.Y]
    vx, vy = history[..., c.VX], history[..., c.VY]
    turned = history[..., c.HEADING] - now[..., c.HEADING]
    feats = _seen_from(cos, sin, dx, dy, turned, vx, vy, torch.hypot(vx, vy) / SPEED_SCALE)
    return feats * valid[..., None]


def _seen_from(
    cos: Tensor,
    sin: Tensor,
    dx: Tensor,
    dy: Tensor,
    turned: Tensor,
    vx: Tensor,
    vy: Tensor,
    last: Tensor,
) -> Tensor:
    """An offset (dx, dy), a heading change and a velocity (vx, vy), AV frame, as seen from a
    pose of heading (cos, sin): ahead and left, scaled, with ``last`` appended -> ``(..., 7)``."""
    return torch.stack(
        [
            (cos * dx + sin * dy) / POSITION_SCALE,
            (-sin * dx + cos * dy) / POSITION_SCALE,
            torch.cos(turned),
            torch.sin(turned),
            (cos * vx + sin * vy) / SPEED_SCALE,
            (-sin * vx + cos * vy) / SPEED_SCALE,
            last,
        ],
        dim=-1,
    )


PAIR_FEATURES = 7


def pairwise_relation(now: Tensor) -> Tensor:
    """``now`` ``(B, S, 5)`` the agents' current states (AV frame) -> ``(B, S, S, 7)``: agent
    j as agent i sees it, in i's frame: position, heading (cos, sin), velocity minus i's,
    distance."""
    now = now.float()
    c = AgentChannel
    heading = now[..., c.HEADING]
    cos, sin = torch.cos(heading)[:, :, None], torch.sin(heading)[:, :, None]  # i's
    dx = now[:, None, :, c.X] - now[:, :, None, c.X]
    dy = now[:, None, :, c.Y] - now[:, :, None, c.Y]
    dvx = now[:, None, :, c.VX] - now[:, :, None, c.VX]
    dvy = now[:, None, :, c.VY] - now[:, :, None, c.VY]
    turned = heading[:, None, :] - heading[:, :, None]
    return _seen_from(cos, sin, dx, dy, turned, dvx, dvy, torch.hypot(dx, dy) / POSITION_SCALE)


def route_features(routes: Tensor) -> Tensor:
    """``(..., P, 8)`` cache route channels -> ``(..., P, ROUTE_FEATURES)``."""
    r, c = routes.float(), RouteChannel
    x, y, h, curvature = r[..., c.X], r[..., c.Y], r[..., c.HEADING], r[..., c.CURVATURE]
    limit, signal = r[..., c.SPEED_LIMIT_MPS], r[..., c.SIGNAL_STATE]
    stop_sign, stop_point = r[..., c.STOP_SIGN], r[..., c.STOP_POINT]
    one_hot = nn.functional.one_hot(
        signal.long().clamp(0, NUM_SIGNAL_STATES - 1), NUM_SIGNAL_STATES
    )
    base = torch.stack(
        [
            x / POSITION_SCALE,
            y / POSITION_SCALE,
            torch.cos(h),
            torch.sin(h),
            curvature * 10,
            limit / SPEED_SCALE,
            stop_sign,
            stop_point,
        ],
        dim=-1,
    )
    return torch.cat([base, one_hot.float()], dim=-1)


def plan_features(plan: Tensor) -> Tensor:
    """``(..., T_f, 4)`` x, y, heading, speed in the AV frame -> ``(..., T_f, 5)``."""
    plan, c = plan.float(), PlanChannel
    x, y, h, v = plan[..., c.X], plan[..., c.Y], plan[..., c.HEADING], plan[..., c.SPEED]
    return torch.stack(
        [x / POSITION_SCALE, y / POSITION_SCALE, torch.cos(h), torch.sin(h), v / SPEED_SCALE], -1
    )


class AgentPlanChannel(IntEnum):
    """:func:`agent_frame_plan`'s last axis."""

    X = 0  # plan point ahead of the agent (its heading), / POSITION_SCALE
    Y = 1  # plan point left of the agent
    GAP_X = 2  # plan point minus the agent's constant-velocity position, ahead
    GAP_Y = 3  # the same, left
    COS_HEADING = 4  # plan heading relative to the agent's
    SIN_HEADING = 5
    PLAN_SPEED = 6  # / SPEED_SCALE
    AGENT_SPEED = 7
    CLOSING_SPEED = 8  # plan velocity along the agent's heading minus the agent's speed
    TIME = 9  # step time / horizon


PLAN_FEATURES = len(AgentPlanChannel)


def agent_frame_plan(plan: Tensor, now: Tensor, time_step_s: float) -> Tensor:
    """``plan`` ``(P, T, 4)`` AV-frame plans (``PlanChannel``) and ``now`` ``(B, N, 5)`` the
    agents' current states (``AgentChannel``, AV frame) -> ``(P', N, T, PLAN_FEATURES)``,
    where ``P'`` broadcasts ``P`` and ``B`` (equal, or one of them 1)."""
    plan, now = plan.float(), now.float()
    steps = plan.shape[-2]
    t = torch.arange(1, steps + 1, device=plan.device, dtype=plan.dtype) * time_step_s  # (T,)
    px, py = plan[:, None, :, PlanChannel.X], plan[:, None, :, PlanChannel.Y]  # (P, 1, T)
    ph, pv = plan[:, None, :, PlanChannel.HEADING], plan[:, None, :, PlanChannel.SPEED]
    ax, ay = now[..., None, AgentChannel.X], now[..., None, AgentChannel.Y]  # (B, N, 1)
    ah = now[..., None, AgentChannel.HEADING]
    vx, vy = now[..., None, AgentChannel.VX], now[..., None, AgentChannel.VY]
    cos, sin = torch.cos(ah), torch.sin(ah)

    def ahead_left(dx: Tensor, dy: Tensor) -> tuple[Tensor, Tensor]:
        return cos * dx + sin * dy, -sin * dx + cos * dy

    rel_x, rel_y = ahead_left(px - ax, py - ay)  # (P', N, T)
    gap_x, gap_y = ahead_left(px - (ax + vx * t), py - (ay + vy * t))
    dh = ph - ah
    agent_speed = cos * vx + sin * vy  # along its heading
    closing = pv * torch.cos(dh) - agent_speed
    feats = [
        rel_x / POSITION_SCALE,
        rel_y / POSITION_SCALE,
        gap_x / POSITION_SCALE,
        gap_y / POSITION_SCALE,
        torch.cos(dh),
        torch.sin(dh),
        pv.expand_as(dh) / SPEED_SCALE,
        agent_speed.expand_as(dh) / SPEED_SCALE,
        closing / SPEED_SCALE,
        (t / (steps * time_step_s)).expand_as(dh),
    ]
    return torch.stack(feats, dim=-1)
