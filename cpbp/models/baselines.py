"""The physics baselines a prediction network must beat, as :class:`Prediction` s of one
mode (``(B, 1, N, T_f, 2)`` displacements from each agent's current position, AV frame):
constant velocity, constant turn rate and velocity (CTRV, the turn rate from the last two
history steps), and along the agent's own lane (the candidate route it sits on,
:mod:`cpbp.models.routes`; the straight line where it sits on none) constant speed or the
recent acceleration, decaying (the route decoder's prior). The prediction
report puts them beside every network on the same windows and metrics."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from cpbp.models.cmp import Prediction
from cpbp.models.routes import along, candidate_routes, own_lane, prior, recent_acceleration
from womd_tools.cache.layout import AgentChannel


def _one_mode(mean: Tensor) -> Prediction:
    return Prediction(mean[:, None], torch.ones_like(mean[:, None]), torch.zeros(len(mean), 1))


def _now(batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
    """The other agents' current and previous states ``(B, N, 5)`` and whether they are
    there now ``(B, N)``."""
    alive = batch["agent_valid"][:, 1:].bool() & batch["agent_history_valid"][:, 1:, -1].bool()
    history = batch["agent_history"][:, 1:].float() * alive[..., None, None]
    return history[:, :, -1], history[:, :, -2], alive


def constant_velocity(batch: dict[str, Tensor], steps: int, time_step_s: float) -> Prediction:
    now, _, _ = _now(batch)
    t = torch.arange(1, steps + 1) * time_step_s
    return _one_mode(now[..., None, AgentChannel.VX : AgentChannel.VY + 1] * t[:, None])


def ctrv(batch: dict[str, Tensor], steps: int, time_step_s: float) -> Prediction:
    now, before, _ = _now(batch)
    c = AgentChannel
    speed = torch.hypot(now[..., c.VX], now[..., c.VY])
    turned = now[..., c.HEADING] - before[..., c.HEADING]
    rate = torch.atan2(torch.sin(turned), torch.cos(turned)) / time_step_s
    heading = now[..., c.HEADING, None] + rate[..., None] * torch.arange(1, steps + 1) * time_step_s
    step = torch.stack([torch.cos(heading), torch.sin(heading)], -1) * speed[..., None, None]
    return _one_mode(torch.cumsum(step * time_step_s, dim=-2))


def along_own_lane(
    batch: dict[str, Tensor],
    steps: int,
    time_step_s: float,
    spacing_m: float,
    accelerate: bool = False,
) -> Prediction:
    """The route prior (:func:`cpbp.models.routes.prior`) along the lane the agent sits on:
    constant speed, or with ``accelerate`` its recent acceleration, decaying."""
    now, _, alive = _now(batch)
    acceleration = None
    if accelerate:
        history, valid = batch["agent_history"][:, 1:], batch["agent_history_valid"][:, 1:]
        acceleration = recent_acceleration(history, valid, time_step_s)
    cand = candidate_routes(
        batch["routes"][:, 1:], batch["routes_valid"][:, 1:], now, alive, spacing_m, acceleration
    )
    route = own_lane(cand)  # (B, N)
    s, d = prior(cand, steps, time_step_s)
    points, _ = along(cand.points, cand.length, spacing_m, s, d)  # (B, N, C, T, 2)
    index = route[..., None, None, None].expand(*route.shape, 1, steps, 2)
    chosen = points.gather(2, index)[:, :, 0]
    return _one_mode(chosen - now[..., None, : AgentChannel.Y + 1])


def baselines(
    steps: int, time_step_s: float, spacing_m: float
) -> dict[str, Callable[[dict[str, Tensor], Tensor | None], Prediction]]:
    """Every baseline as ``predict(batch, plan)`` (the plan ignored), by its report name."""
    return {
        "constant velocity": lambda b, _: constant_velocity(b, steps, time_step_s),
        "CTRV": lambda b, _: ctrv(b, steps, time_step_s),
        "constant speed along own lane": lambda b, _: along_own_lane(
            b, steps, time_step_s, spacing_m
        ),
        "decaying acceleration along own lane": lambda b, _: along_own_lane(
            b, steps, time_step_s, spacing_m, accelerate=True
        ),
    }
