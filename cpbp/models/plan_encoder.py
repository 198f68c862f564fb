"""Plan tokens: the AV's candidate plan encoded for the fusion to attend to.

Both encoders give ``(P, N or 1, L, D)`` tokens, per agent or shared by all agents, that an
agent's token cross-attends to (:class:`cpbp.models.fusion.Fusion`):

- :class:`AgentFramePlanEncoder` (``model.plan_frame=agent``, the default): per agent, the
  plan as that agent sees it (:func:`cpbp.models.inputs.agent_frame_plan`) at every
  ``plan_stride``-th future step, through a per-step MLP: ``L = T_f / plan_stride`` tokens
  per agent, time-aligned with the prediction horizon. The step's time is one of the
  features, so there is no positional encoding: added to the MLP's output at unit scale it
  made two plans' tokens differ by ~10 % (measured), the plan drowned in its clock. No
  attention across time either: each token already says where the plan is relative to the
  agent at its step, and the agent's query attends over them.
- :class:`AVFramePlanEncoder` (``model.plan_frame=av``, the paper's and the ablation's): the
  plan in the AV frame, MLP + positional encoding + one self-attention layer, ``(P, 1,
  T_f, D)``, the same for every agent.
"""

from __future__ import annotations

from typing import ClassVar

from torch import Tensor, nn

from cpbp.models.inputs import AV_PLAN_FEATURES, PLAN_FEATURES, agent_frame_plan, plan_features
from cpbp.models.layers import mlp, sinusoidal

PLAN_FRAMES = ("agent", "av")


class PlanEncoder(nn.Module):
    frame: ClassVar[str]

    def forward(self, plan: Tensor, now: Tensor) -> Tensor:
        """``plan`` ``(P, T_f, 4)`` (AV frame), ``now`` ``(B, N, 5)`` the agents' current
        states -> ``(P', N or 1, L, D)`` tokens."""
        raise NotImplementedError


class AgentFramePlanEncoder(PlanEncoder):
    frame = "agent"

    def __init__(self, dim: int, future_steps: int, stride: int, time_step_s: float) -> None:
        super().__init__()
        if stride < 1 or future_steps % stride:
            raise ValueError(f"plan_stride {stride} must divide future_steps {future_steps}")
        self.stride, self.time_step_s = stride, time_step_s
        self.mlp = mlp([PLAN_FEATURES, dim, dim])
        self.register_buffer("position", sinusoidal(future_steps // stride, dim), persistent=False)

    def forward(self, plan: Tensor, now: Tensor) -> Tensor:
        feats = agent_frame_plan(plan, now, self.time_step_s)  # (P', N, T_f, F)
        # Steps stride-1, 2 * stride-1, ...: the last token is the horizon's end.
        picked = feats[..., self.stride - 1 :: self.stride, :]
        out: Tensor = self.mlp(picked)
        return out


class AVFramePlanEncoder(PlanEncoder):
    frame = "av"

    def __init__(self, dim: int, heads: int, ff: int, dropout: float, future_steps: int) -> None:
        super().__init__()
        self.mlp = mlp([AV_PLAN_FEATURES, dim, dim])
        self.register_buffer("position", sinusoidal(future_steps, dim), persistent=False)
        self.attention = nn.TransformerEncoderLayer(dim, heads, ff, dropout, batch_first=True)

    def forward(self, plan: Tensor, now: Tensor) -> Tensor:
        x = self.mlp(plan_features(plan)) + self.position
        out: Tensor = self.attention(x)
        return out[:, None]  # (P, 1, T_f, D): every agent attends to the same tokens
