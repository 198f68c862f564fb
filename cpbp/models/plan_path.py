"""The plan path of the CMP network: plan tokens, and the reaction head that decodes them.

The encoders turn the AV's candidate plan into ``(P, N or 1, L, D)`` tokens, per agent or
shared by all agents, that an agent's token cross-attends to
(:class:`cpbp.models.fusion.Fusion`):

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

:class:`ReactionHead` (``model.plan_offset=true``) adds the plan's effect to the plan-blind
decoding, read time-aligned from the tokens.
"""

from __future__ import annotations

from typing import ClassVar

import torch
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

    def __init__(self, dim: int, stride: int, time_step_s: float) -> None:
        super().__init__()  # CMPConfig holds stride to dividing the horizon
        self.stride, self.time_step_s = stride, time_step_s
        self.mlp = mlp([PLAN_FEATURES, dim, dim])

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


class ReactionHead(nn.Module):
    """The plan's offset on the plan-blind decoding, decoded *time-aligned*: the output
    steps of plan token l (the ``T_f / L`` steps it covers) are read from that token,
    modulated per mode by what the fusion's influence changed in the agent's encoding.

    A single vector decoded to the whole horizon learned the plan's effect slowly (the
    follower's braking at t depends on where the plan is at t); a token per 0.5 s is one
    linear layer from its own 0.5 s of output, as in the per-step decoders of
    Predictive-Decision and DTPP. The output layers start at zero: a fresh network is the
    non-conditional one."""

    def __init__(self, dim: int, width: int, future_steps: int, dropout: float) -> None:
        super().__init__()
        self.future_steps = future_steps
        self.token = nn.Linear(dim, dim)
        self.change = nn.Linear(width, dim, bias=False)
        self.drop = nn.Dropout(dropout)
        self.hidden = dim
        # (T_f * 4, D): with L tokens, token l reads the rows of the T_f / L steps it covers.
        self.steps_out = nn.Linear(dim, 4 * future_steps)
        self.logit = nn.Linear(width, 1, bias=False)
        nn.init.zeros_(self.steps_out.weight)
        nn.init.zeros_(self.steps_out.bias)
        nn.init.zeros_(self.logit.weight)

    def forward(self, tokens: Tensor, change: Tensor, agent_valid: Tensor) -> tuple[Tensor, Tensor]:
        """``tokens`` ``(P, N or 1, L, D)``, ``change`` ``(P, N, K, W)`` -> offsets
        ``(P, K, N, T_f, 4)`` (decoder units) and every agent's mode-logit offsets
        ``(P, K, N)``."""
        p, n, k, _ = change.shape
        length = tokens.shape[-2]
        per_token = self.future_steps // length
        context = self.change(change).transpose(1, 2)[..., None, :]  # (P, K, N, 1, D)
        h = self.drop(torch.relu(self.token(tokens)[:, None] + context))  # (P, K, N, L, D)
        # Token l's share of the output layer: the rows of its own steps.
        weight = self.steps_out.weight.reshape(self.future_steps, 4, self.hidden)
        weight = weight.reshape(length, per_token * 4, self.hidden)
        bias = self.steps_out.bias.reshape(length, per_token * 4)
        out = torch.einsum("pknld,lod->pknlo", h, weight) + bias
        offsets = out.reshape(p, k, n, self.future_steps, 4)
        logits = self.logit(change.transpose(1, 2))[..., 0]  # (P, K, N): per agent
        return offsets, logits
