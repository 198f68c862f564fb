"""The conditional motion prediction (CMP) network of the paper.

Scene encoding (plan-independent): per-type two-layer LSTMs over each agent's history; MLP
encoders of each agent's route waypoints and crosswalk points as map tokens, one per point
(every ``route_stride``-th waypoint; ``map_tokens=points``, so that the plan-conditioned
query can pick out *where* along a route the interaction happens, as DIPP's Agent2Map) or
one max-pooled token per route and crosswalk (``map_tokens=pooled``, for the ablation); a
two-layer agent-agent Transformer, after which the AV is dropped, giving (N, D).
Plan encoding (:mod:`cpbp.models.plan_path`): by default the plan as each agent sees it
(relative to its pose and to its own constant-velocity extrapolation), one token every
``plan_stride`` future steps, (N, T_f / plan_stride, D); ``plan_frame=av`` is the paper's
AV-frame encoding, MLP + positional encoding + one self-attention layer, (T_f, D). Fusion
(:mod:`cpbp.models.fusion`): the plan influence is a cross-attention with each agent's
feature as query and its plan tokens as key/value, (N, D); ``early`` adds it to the query of
the agent-map module, ``late`` concatenates it to the final encoding, ``early_late`` does
both, ``none`` omits the plan.
Per agent the agent-map module is two cross-attention layers over its map tokens and a
multi-modal attention layer with K learned mode queries, (K, D). The decoder maps each
mode's plan-blind encoding (K, N, 2D) to Gaussians (mu_x, mu_y, sigma_x, sigma_y) per step
as displacements from the agent's current position, (K, N, T_f, 4); mode scores come from
max-pooling over agents, (K,). The plan-conditioned encoding ((K, N, 2D) or (K, N, 3D))
goes through a *reaction head* whose output layer starts at zero, and its output is added
to the decoder's and the scorer's (``plan_offset``, after tbsim's ego-conditioned
decoder): a fresh conditional network is the non-conditional one, and the plan's effect is
learned as an offset, never drowned by the scene path. ``plan_offset=false`` decodes the
conditioned encoding directly, as the paper draws it (the ablation).

Everything plan-independent is computed once per scene (:meth:`CMP.encode_scene`), and the
map memory is projected once, so predictions for M plans of one scene broadcast the scene
over the plans instead of repeating it (:meth:`CMP.predict_plans`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from cpbp.models.fusion import Fusion, fusion_class
from cpbp.models.inputs import (
    HISTORY_FEATURES,
    POSITION_SCALE,
    ROUTE_FEATURES,
    history_features,
    route_features,
)
from cpbp.models.layers import CrossAttentionBlock, masked_max, mlp
from cpbp.models.plan_path import (
    PLAN_FRAMES,
    AgentFramePlanEncoder,
    AVFramePlanEncoder,
    PlanEncoder,
    ReactionHead,
)
from womd_tools.cache.layout import AgentChannel
from womd_tools.configs import check_ranges, within
from womd_tools.scenario.enums import ObjectType
from womd_tools.timing import STEP_S

OUTPUT_SCALE = 5.0  # metres per unit of decoder output


@dataclass(frozen=True)
class CMPConfig:
    dim: int = within(1, 4096, default=256)
    modes: int = within(1, 64, default=3)
    heads: int = within(1, 64, default=8)
    ff: int = within(1, 16_384, default=1024)
    dropout: float = within(0, 0.9, default=0.1)
    future_steps: int = within(1, 199, default=50)
    fusion: str = "early"  # a fusion's name or its class path (conf/fusion/*.yaml _target_)
    time_step_s: float = within(0, 1, default=STEP_S, low_open=True)
    map_tokens: str = "points"  # points | pooled
    route_stride: int = within(1, 10_000, default=5)
    plan_frame: str = "agent"  # agent: the plan as each agent sees it | av: the paper's
    # plan_frame=agent: a plan token every this many future steps
    plan_stride: int = within(1, 199, default=5)
    plan_offset: bool = True  # the plan adds a zero-started offset to the plan-blind output

    def __post_init__(self) -> None:
        check_ranges(self)
        fusion_class(self.fusion)  # refuses an unknown fusion when the config is made
        if self.map_tokens not in ("points", "pooled"):
            raise ValueError(f"map_tokens must be points or pooled, got {self.map_tokens!r}")
        if self.dim % self.heads:
            raise ValueError(f"dim {self.dim} must be a multiple of heads {self.heads}")
        if self.plan_frame not in PLAN_FRAMES:
            raise ValueError(f"plan_frame must be one of {PLAN_FRAMES}, got {self.plan_frame!r}")
        if self.future_steps % self.plan_stride:
            raise ValueError(
                f"plan_stride {self.plan_stride} must divide future_steps {self.future_steps}"
            )


@dataclass
class Prediction:
    """``(..., K, N, T_f, 2)`` mean displacements and scales; ``(..., K)`` mode logits."""

    mean: Tensor
    scale: Tensor
    logits: Tensor


@dataclass
class Scene:
    """The plan-independent encoding of a batch of windows."""

    agents: Tensor  # (B, N, D) after the agent-agent Transformer, AV dropped
    agent_valid: Tensor  # (B, N)
    map_tokens: Tensor  # (B, N, L, D)
    map_valid: Tensor  # (B, N, L)
    map_kv: list[tuple[Tensor, Tensor]]  # projected once per agent-map layer
    modes_kv: tuple[Tensor, Tensor]
    now: Tensor  # (B, N, 5) the agents' current states (AgentChannel), AV frame; 0 if invalid
    blind_modes: Tensor  # (B, N, K, D) the agent-map modes queried without the plan


def _rows_of_type(kind: Tensor, encoder: int) -> Tensor:
    """Encoder 0 takes vehicles and unknown types, 1 pedestrians, 2 cyclists."""
    pedestrian, cyclist = kind == ObjectType.PEDESTRIAN, kind == ObjectType.CYCLIST
    if encoder == 1:
        return pedestrian
    if encoder == 2:
        return cyclist
    return ~pedestrian & ~cyclist


class CMP(nn.Module):
    def __init__(self, cfg: CMPConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d, heads, ff, p = cfg.dim, cfg.heads, cfg.ff, cfg.dropout
        # One history encoder per type: vehicle (and unknown), pedestrian, cyclist.
        self.history = nn.ModuleList(
            nn.LSTM(HISTORY_FEATURES, d, num_layers=2, batch_first=True) for _ in range(3)
        )
        self.route_mlp = mlp([ROUTE_FEATURES, d, d])
        self.crosswalk_mlp = mlp([2, d, d])
        self.token_kind = nn.Embedding(3, d)  # route, crosswalk, and the always-valid null
        layer = nn.TransformerEncoderLayer(d, heads, ff, p, batch_first=True)
        self.interaction = nn.TransformerEncoder(layer, num_layers=2, enable_nested_tensor=False)
        self.plan_encoder: PlanEncoder = (
            AgentFramePlanEncoder(d, cfg.future_steps, cfg.plan_stride, cfg.time_step_s)
            if cfg.plan_frame == "agent"
            else AVFramePlanEncoder(d, heads, ff, p, cfg.future_steps)
        )
        self.fusion: Fusion = fusion_class(cfg.fusion)(d, heads, ff, p)
        self.agent_map: list[CrossAttentionBlock] = nn.ModuleList(  # type: ignore[assignment]
            CrossAttentionBlock(d, heads, ff, p) for _ in range(2)
        )
        # Unit-scale mode queries: small ones start every mode alike and they stay alike.
        self.mode_queries = nn.Parameter(torch.randn(cfg.modes, d))
        self.multimodal = CrossAttentionBlock(d, heads, ff, p)
        width = d * (2 + self.fusion.extra_width)
        # With plan_offset the decoder and scorer read the plan-blind encoding (2D) and the
        # plan adds the reaction head's output; without, they read the conditioned encoding.
        blind_width = 2 * d if cfg.plan_offset else width
        self.decoder = mlp([blind_width, d, cfg.future_steps * 4], p)
        self.scorer = mlp([blind_width, d, 1], p)
        if cfg.plan_offset and self.fusion.uses_plan:
            self.reaction = ReactionHead(d, width, cfg.future_steps, p)

    def plan_parameters(self) -> list[nn.Parameter]:
        """The plan path's parameters: the plan encoder, the fusion's influence and the
        reaction head (none under ``none``)."""
        if not self.fusion.uses_plan:
            return []
        parts: list[nn.Module] = [self.plan_encoder, self.fusion]
        if self.cfg.plan_offset:
            parts.append(self.reaction)
        return [p for part in parts for p in part.parameters()]

    # -- scene ----------------------------------------------------------------------------
    def encode_scene(self, batch: dict[str, Tensor]) -> Scene:
        history = batch["agent_history"]
        b, s, t, _ = history.shape
        feats = history_features(history, batch["agent_history_valid"])
        feats = feats.reshape(b * s, t, HISTORY_FEATURES)
        kind = batch["agent_type"].long().reshape(b * s)
        encoded = torch.zeros(b * s, self.cfg.dim, device=history.device)
        for k, lstm in enumerate(self.history):
            rows = _rows_of_type(kind, k)
            if rows.any():
                _, (h, _) = lstm(feats[rows])
                encoded[rows] = h[-1]
        agents = encoded.reshape(b, s, -1)
        agent_valid = batch["agent_valid"].bool()
        agents = self.interaction(agents, src_key_padding_mask=~agent_valid)[:, 1:]

        route_tokens, route_valid, cross_tokens, cross_valid = self._map_tokens(batch)
        null = self.token_kind.weight[2].expand(b, s, 1, -1)
        tokens = torch.cat([route_tokens, cross_tokens, null], dim=2)[:, 1:]
        valid = torch.cat([route_valid, cross_valid, torch.ones_like(route_valid[..., :1])], dim=2)[
            :, 1:
        ]
        map_kv = [block.project(tokens) for block in self.agent_map]
        modes_kv = self.multimodal.project(tokens)
        now = history[:, 1:, -1].float() * batch["agent_history_valid"][:, 1:, -1, None]
        return Scene(
            agents=agents,
            agent_valid=agent_valid[:, 1:],
            map_tokens=tokens,
            map_valid=valid,
            map_kv=map_kv,
            modes_kv=modes_kv,
            now=now,
            blind_modes=self._modes(agents, map_kv, modes_kv, valid),
        )

    def _map_tokens(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Route and crosswalk tokens ``(B, S, L, D)`` of every agent and their validity."""
        if self.cfg.map_tokens == "pooled":
            routes, route_valid = batch["routes"], batch["routes_valid"].bool()
        else:
            stride = self.cfg.route_stride
            routes, route_valid = (
                batch["routes"][..., ::stride, :],
                batch["routes_valid"][..., ::stride].bool(),
            )
        encoded = self.route_mlp(route_features(routes))  # (B, S, R, P, D)
        cross = self.crosswalk_mlp(batch["crosswalks"].float() / POSITION_SCALE)
        point_valid = batch["crosswalks_valid"].bool()[..., None].expand(cross.shape[:-1])
        if self.cfg.map_tokens == "pooled":
            route_tokens, route_valid = masked_max(encoded, route_valid), route_valid.any(-1)
            cross_tokens, cross_valid = masked_max(cross, point_valid), point_valid.any(-1)
        else:
            route_tokens, route_valid = encoded.flatten(2, 3), route_valid.flatten(2, 3)
            cross_tokens, cross_valid = cross.flatten(2, 3), point_valid.flatten(2, 3)
        return (
            route_tokens + self.token_kind.weight[0],
            route_valid,
            cross_tokens + self.token_kind.weight[1],
            cross_valid,
        )

    def _modes(
        self,
        query: Tensor,
        map_kv: list[tuple[Tensor, Tensor]],
        modes_kv: tuple[Tensor, Tensor],
        map_valid: Tensor,
    ) -> Tensor:
        """The agent-map module: ``query`` ``(P, N, D)`` -> ``(P, N, K, D)`` modes."""
        x = query[..., None, :]  # one query per agent: (P, N, 1, D)
        for block, kv in zip(self.agent_map, map_kv, strict=True):
            x = block.attend(x, kv, map_valid)
        return self.multimodal.attend(x + self.mode_queries, modes_kv, map_valid)

    # -- plan -----------------------------------------------------------------------------
    def encode_plan(self, plan: Tensor, scene: Scene) -> Tensor:
        """``(P, T_f, 4)`` plans in the AV frame -> ``(P', N or 1, L, D)`` plan tokens."""
        tokens: Tensor = self.plan_encoder(plan, scene.now)
        return tokens

    # -- prediction -----------------------------------------------------------------------
    def decode(self, scene: Scene, tokens: Tensor | None) -> Prediction:
        """Predictions under plan ``tokens`` ``(P, N or 1, L, D)``: P equals the scene batch
        B (one plan per window), or B is 1 and the scene is shared by P plans.

        With ``plan_offset`` the output is the plan-blind decoding of the scene plus the
        reaction head's offset, a function of the plan-conditioned encoding: under
        ``none`` (or a fresh network) it is the plan-blind decoding alone."""
        agents = scene.agents  # (B, N, D)
        batch = agents.shape[0] if tokens is None else max(agents.shape[0], tokens.shape[0])
        query = agents.expand(batch, *agents.shape[1:])
        blind = torch.cat(
            [agents[..., None, :].expand_as(scene.blind_modes), scene.blind_modes], -1
        )
        influence = self.fusion.plan_influence(query, tokens)  # (P, N, D) or None
        if influence is None:
            return self._output(scene, blind, None)
        modes = scene.blind_modes.expand(batch, *scene.blind_modes.shape[1:])
        if self.fusion.early:
            query_map = self.fusion.map_query(query, influence)
            modes = self._modes(query_map, scene.map_kv, scene.modes_kv, scene.map_valid)
        parts = [query[..., None, :].expand_as(modes), modes]
        parts += [p[..., None, :].expand_as(modes) for p in self.fusion.final_parts(influence)]
        conditioned = torch.cat(parts, dim=-1)  # (P, N, K, width)
        if not self.cfg.plan_offset:
            return self._output(scene, conditioned, None)
        blind = blind.expand(batch, *blind.shape[1:])
        # What the plan changed: early, the modes' departure from the plan-blind ones; late,
        # the influence itself.
        change = conditioned - nn.functional.pad(
            blind, (0, conditioned.shape[-1] - blind.shape[-1])
        )
        return self._output(scene, blind, self.reaction(tokens, change, scene.agent_valid))

    def _output(
        self, scene: Scene, encoding: Tensor, reaction: tuple[Tensor, Tensor] | None
    ) -> Prediction:
        """Gaussians and mode logits from ``encoding`` ``(P, N, K, W)``, plus the reaction
        head's offsets where given."""
        steps_out = self.cfg.future_steps
        encoding = encoding.transpose(-3, -2)  # (P, K, N, W)
        out = self.decoder(encoding).reshape(*encoding.shape[:-1], steps_out, 4)
        valid = scene.agent_valid[:, None]  # (B, 1, N): broadcast over plans and modes
        logits = self.scorer(masked_max(encoding, valid))[..., 0]
        if reaction is not None:
            out, logits = out + reaction[0], logits + reaction[1]
        # The decoder predicts the departure from constant velocity, in units of OUTPUT_SCALE
        # metres: targets are O(1) and training starts from a sensible guess.
        steps = torch.arange(1, steps_out + 1, device=out.device) * self.cfg.time_step_s
        velocity = scene.now[..., AgentChannel.VX : AgentChannel.VY + 1]  # (B, N, 2)
        constant_velocity = velocity[:, None, :, None, :] * steps[:, None]
        mean = constant_velocity + out[..., :2] * OUTPUT_SCALE
        scale = (nn.functional.softplus(out[..., 2:]) + 1e-2) * OUTPUT_SCALE
        return Prediction(mean=mean, scale=scale, logits=logits)

    def forward(self, batch: dict[str, Tensor], plan: Tensor | None = None) -> Prediction:
        """Training and evaluation: each window with its own plan (the AV's logged future
        unless ``plan`` is given)."""
        scene = self.encode_scene(batch)
        if not self.fusion.uses_plan:
            return self.decode(scene, None)
        plan = batch["plan_target"] if plan is None else plan
        return self.decode(scene, self.encode_plan(plan, scene))

    @torch.no_grad()
    def predict_plans(
        self, window: dict[str, Tensor], plans: Tensor, *, batched: bool = True
    ) -> Prediction:
        """Predictions for ``plans`` ``(M, T_f, 4)`` of one window (batch of one): the scene
        is encoded once and broadcast over the plans (``batched``), or the whole network
        runs once per plan (for comparison)."""
        if batched:
            scene = self.encode_scene(window)
            if not self.fusion.uses_plan:
                single = self.decode(scene, None)
                return Prediction(
                    *(
                        t.expand(plans.shape[0], *t.shape[1:])
                        for t in (single.mean, single.scale, single.logits)
                    )
                )
            return self.decode(scene, self.encode_plan(plans, scene))
        outputs = [self.forward(window, plan[None]) for plan in plans]
        return Prediction(
            *(torch.cat([getattr(o, f) for o in outputs]) for f in ("mean", "scale", "logits"))
        )
