"""The plan, an agent's history and the other agents as each agent sees them, on
hand-placed agents whose answers are known."""

from __future__ import annotations

import math

import pytest
import torch

from cpbp.models.inputs import (
    POSITION_SCALE,
    SPEED_SCALE,
    AgentPlanChannel,
    agent_frame_history,
    agent_frame_plan,
    pairwise_relation,
)

DT = 0.1


def _plan(speed: float, steps: int = 50) -> torch.Tensor:
    """The AV drives straight along +x from the origin at ``speed``."""
    t = torch.arange(1, steps + 1) * DT
    return torch.stack(
        [speed * t, torch.zeros(steps), torch.zeros(steps), torch.full((steps,), speed)], -1
    )[None]


def _agent(x: float, y: float, heading: float, speed: float) -> torch.Tensor:
    return torch.tensor([[[x, y, heading, speed * math.cos(heading), speed * math.sin(heading)]]])


def test_a_follower_sees_the_plan_ahead_and_how_much_it_closes():
    # A follower 10 m behind at 10 m/s; the AV brakes to a standstill (speed 0, stays put).
    follower = _agent(-10.0, 0.0, 0.0, 10.0)
    feats = agent_frame_plan(_plan(0.0), follower, DT)[0, 0]  # (T, F)
    c = AgentPlanChannel
    assert feats[:, c.X] * POSITION_SCALE == pytest.approx(torch.full((50,), 10.0))
    assert feats[:, c.Y].abs().max() < 1e-6
    # If the follower kept its speed it would pass the stopped AV after 1 s, 40 m past it at 5 s.
    gap = feats[:, c.GAP_X] * POSITION_SCALE
    assert float(gap[9]) == pytest.approx(0.0, abs=1e-5)
    assert float(gap[-1]) == pytest.approx(-40.0, abs=1e-4)
    assert feats[:, c.CLOSING_SPEED] * SPEED_SCALE == pytest.approx(torch.full((50,), -10.0))
    assert float(feats[-1, c.TIME]) == pytest.approx(1.0)


def test_the_frame_turns_with_the_agent():
    # An agent 20 m ahead and 5 m to the left, heading across the AV's path (towards -y).
    crossing = _agent(20.0, 5.0, -math.pi / 2, 5.0)
    feats = agent_frame_plan(_plan(10.0), crossing, DT)[0, 0]
    c = AgentPlanChannel
    # At 2 s the AV is at (20, 0): 5 m straight ahead of the crossing agent.
    assert float(feats[19, c.X] * POSITION_SCALE) == pytest.approx(5.0, abs=1e-4)
    assert float(feats[19, c.Y] * POSITION_SCALE) == pytest.approx(0.0, abs=1e-4)
    # The AV drives towards the agent's left: relative heading +90 degrees.
    assert float(feats[0, c.SIN_HEADING]) == pytest.approx(1.0, abs=1e-6)
    assert float(feats[0, c.AGENT_SPEED] * SPEED_SCALE) == pytest.approx(5.0, abs=1e-5)


def test_plans_broadcast_over_the_agents_of_one_window():
    agents = torch.cat([_agent(-10, 0, 0, 10), _agent(30, 3.5, math.pi, 8)], dim=1)  # (1, 2, 5)
    plans = torch.cat([_plan(0.0), _plan(10.0), _plan(15.0)])  # (3, T, 4)
    feats = agent_frame_plan(plans, agents, DT)
    assert feats.shape == (3, 2, 50, len(AgentPlanChannel))
    one = agent_frame_plan(plans[1:2], agents[:, 1:], DT)
    torch.testing.assert_close(feats[1:2, 1:], one)


def test_history_and_pairs_in_each_agents_own_frame():
    """An agent driving at 8 m/s on a heading of 30 degrees: in its own frame its past lies
    straight behind it and its velocity straight ahead; another agent 10 m ahead of it
    along that heading, 2 m/s slower, is seen 10 m ahead, closing at 2 m/s."""
    heading = math.radians(30)
    direction = torch.tensor([math.cos(heading), math.sin(heading)])
    t = torch.arange(-4, 1, dtype=torch.float32) * 0.1  # five steps up to now
    xy = torch.tensor([3.0, -1.0]) + 8.0 * t[:, None] * direction
    velocity = (8.0 * direction).expand(5, 2)
    history = torch.cat([xy, torch.full((5, 1), heading), velocity], -1)[None, None]
    feats = agent_frame_history(history, torch.ones(1, 1, 5, dtype=torch.bool))[0, 0]
    torch.testing.assert_close(feats[:, 0], 8.0 * t / POSITION_SCALE)  # behind it
    torch.testing.assert_close(feats[:, 1], torch.zeros(5), atol=1e-6, rtol=0)
    torch.testing.assert_close(feats[:, 4], torch.full((5,), 8.0 / SPEED_SCALE))
    ahead = torch.cat([xy[-1] + 10.0 * direction, torch.tensor([heading]), 6.0 * direction])
    now = torch.stack([history[0, 0, -1], ahead])[None]  # (B=1, S=2, 5)
    pair = pairwise_relation(now)[0, 0, 1]  # agent 1 as agent 0 sees it
    torch.testing.assert_close(
        pair[:2], torch.tensor([10.0 / POSITION_SCALE, 0.0]), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(pair[4], torch.tensor(-2.0 / SPEED_SCALE))
    torch.testing.assert_close(pair[6], torch.tensor(10.0 / POSITION_SCALE))
