"""The conditional motion prediction (CMP) network of the paper.

Scene encoding (plan-independent): per-type two-layer LSTMs over each agent's history; MLP
encoders of each agent's route waypoints and crosswalk points as map tokens, one per point
(every ``route_stride``-th waypoint; ``map_tokens=points``, so that the plan-conditioned
query can pick out *where* along a route the interaction happens, as DIPP's Agent2Map) or
one max-pooled token per route and crosswalk (``map_tokens=pooled``, for the ablation); a
two-layer agent-agent Transformer, after which the AV is dropped, giving (N, D).
Plan encoding: MLP + positional encoding + one self-attention layer, (T_f, D). Fusion
(:mod:`cpbp.models.fusion`): the plan influence is a cross-attention with agent features as
query and the plan encoding as key/value, (N, D); ``early`` adds it to the query of the
agent-map module, ``late`` concatenates it to the final encoding, ``early_late`` does both,
``none`` omits the plan.
Per agent the agent-map module is two cross-attention layers over its map tokens and a
multi-modal attention layer with K learned mode queries, (K, D). The decoder maps each
mode's encoding ((K, N, 2D) or (K, N, 3D)) to Gaussians (mu_x, mu_y, sigma_x, sigma_y) per
step as displacements from the agent's current position, (K, N, T_f, 4); mode scores come
from max-pooling over agents, (K,).

Everything plan-independent is computed once per scene (:meth:`CMP.encode_scene`), and the
map memory is projected once, so predictions for M plans of one scene broadcast the scene
over the plans instead of repeating it (:meth:`CMP.predict_plans`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from cpbp.models.fusion import Fusion, fusion_class
from cpbp.models.layers import CrossAttentionBlock, mlp, sinusoidal
from womd_tools.cache.layout import (
    TIME_STEP_S,
    AgentChannel,
    PlanChannel,
    RouteChannel,
)
from womd_tools.scenario.enums import ObjectType

NUM_SIGNAL_STATES = 9
POSITION_SCALE = 20.0  # metres per unit of network input
SPEED_SCALE = 10.0
OUTPUT_SCALE = 5.0


@dataclass(frozen=True)
class CMPConfig:
    dim: int = 256
    modes: int = 3
    heads: int = 8
    ff: int = 1024
    dropout: float = 0.1
    future_steps: int = 50
    fusion: str = "early"  # a fusion's name or its class path (conf/fusion/*.yaml _target_)
    time_step_s: float = TIME_STEP_S
    map_tokens: str = "points"  # points | pooled
    route_stride: int = 5

    def __post_init__(self) -> None:
        fusion_class(self.fusion)  # refuses an unknown fusion when the config is made
        if self.map_tokens not in ("points", "pooled") or self.route_stride < 1:
            raise ValueError(
                f"map_tokens must be points or pooled and route_stride at least 1, got "
                f"{self.map_tokens!r}, {self.route_stride}"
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
    velocity: Tensor  # (B, N, 2) at the current step, AV frame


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


def route_features(routes: Tensor) -> Tensor:
    """``(..., P, 8)`` cache route channels -> ``(..., P, 8 + 9)``."""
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
    """``(..., T_f, 4)`` x, y, heading, speed -> ``(..., T_f, 5)``."""
    plan, c = plan.float(), PlanChannel
    x, y, h, v = plan[..., c.X], plan[..., c.Y], plan[..., c.HEADING], plan[..., c.SPEED]
    return torch.stack(
        [x / POSITION_SCALE, y / POSITION_SCALE, torch.cos(h), torch.sin(h), v / SPEED_SCALE], -1
    )


def _pool(tokens: Tensor, valid: Tensor) -> Tensor:
    """Max over the point axis (-2) of valid points; zeros where none is valid."""
    filled = tokens.masked_fill(~valid[..., None], float("-inf"))
    pooled = filled.max(dim=-2).values
    return torch.where(valid.any(-1, keepdim=True), pooled, torch.zeros_like(pooled))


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
            nn.LSTM(7, d, num_layers=2, batch_first=True) for _ in range(3)
        )
        self.route_mlp = mlp([8 + NUM_SIGNAL_STATES, d, d])
        self.crosswalk_mlp = mlp([2, d, d])
        self.token_kind = nn.Embedding(3, d)  # route, crosswalk, and the always-valid null
        layer = nn.TransformerEncoderLayer(d, heads, ff, p, batch_first=True)
        self.interaction = nn.TransformerEncoder(layer, num_layers=2, enable_nested_tensor=False)
        self.plan_mlp = mlp([5, d, d])
        self.register_buffer("position", sinusoidal(cfg.future_steps, d), persistent=False)
        self.plan_attention = nn.TransformerEncoderLayer(d, heads, ff, p, batch_first=True)
        self.fusion: Fusion = fusion_class(cfg.fusion)(d, heads, ff, p)
        self.agent_map: list[CrossAttentionBlock] = nn.ModuleList(  # type: ignore[assignment]
            CrossAttentionBlock(d, heads, ff, p) for _ in range(2)
        )
        # Unit-scale mode queries: small ones start every mode alike and they stay alike.
        self.mode_queries = nn.Parameter(torch.randn(cfg.modes, d))
        self.multimodal = CrossAttentionBlock(d, heads, ff, p)
        width = d * (2 + self.fusion.extra_width)
        self.decoder = mlp([width, d, cfg.future_steps * 4], p)
        self.scorer = mlp([width, d, 1], p)

    # -- scene ----------------------------------------------------------------------------
    def encode_scene(self, batch: dict[str, Tensor]) -> Scene:
        history = batch["agent_history"]
        b, s, t, _ = history.shape
        feats = history_features(history, batch["agent_history_valid"]).reshape(b * s, t, 7)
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
        return Scene(
            agents=agents,
            agent_valid=agent_valid[:, 1:],
            map_tokens=tokens,
            map_valid=valid,
            map_kv=[block.project(tokens) for block in self.agent_map],
            modes_kv=self.multimodal.project(tokens),
            velocity=(
                history[:, 1:, -1, 3:5] * batch["agent_history_valid"][:, 1:, -1, None]
            ).float(),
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
            route_tokens, route_valid = _pool(encoded, route_valid), route_valid.any(-1)
            cross_tokens, cross_valid = _pool(cross, point_valid), point_valid.any(-1)
        else:
            route_tokens, route_valid = encoded.flatten(2, 3), route_valid.flatten(2, 3)
            cross_tokens, cross_valid = cross.flatten(2, 3), point_valid.flatten(2, 3)
        return (
            route_tokens + self.token_kind.weight[0],
            route_valid,
            cross_tokens + self.token_kind.weight[1],
            cross_valid,
        )

    # -- plan -----------------------------------------------------------------------------
    def encode_plan(self, plan: Tensor) -> Tensor:
        """``(P, T_f, 4)`` plans in the AV frame -> ``(P, T_f, D)``."""
        x = self.plan_mlp(plan_features(plan)) + self.position
        out: Tensor = self.plan_attention(x)
        return out

    # -- prediction -----------------------------------------------------------------------
    def decode(self, scene: Scene, plan: Tensor | None) -> Prediction:
        """Predictions for ``plan`` encodings ``(P, T_f, D)``: P equals the scene batch B
        (one plan per window), or B is 1 and the scene is shared by P plans."""
        agents = scene.agents  # (B, N, D)
        batch = agents.shape[0] if plan is None else max(agents.shape[0], plan.shape[0])
        query = agents.expand(batch, *agents.shape[1:])
        influence = self.fusion.plan_influence(query, plan)  # (P, N, D) or None
        x = self.fusion.map_query(query, influence)[..., None, :]  # one per agent: (P, N, 1, D)
        for block, kv in zip(self.agent_map, scene.map_kv, strict=True):
            x = block.attend(x, kv, scene.map_valid)
        modes = x + self.mode_queries  # (P, N, K, D)
        modes = self.multimodal.attend(modes, scene.modes_kv, scene.map_valid)
        parts = [query[..., None, :].expand_as(modes), modes]
        parts += [
            part[..., None, :].expand_as(modes) for part in self.fusion.final_parts(influence)
        ]
        encoding = torch.cat(parts, dim=-1).transpose(-3, -2)  # (P, K, N, width)
        out = self.decoder(encoding).reshape(*encoding.shape[:-1], self.cfg.future_steps, 4)
        # The decoder predicts the departure from constant velocity, in units of OUTPUT_SCALE
        # metres: targets are O(1) and training starts from a sensible guess.
        steps = torch.arange(1, self.cfg.future_steps + 1, device=out.device) * self.cfg.time_step_s
        constant_velocity = scene.velocity[:, None, :, None, :] * steps[:, None]
        mean = constant_velocity + out[..., :2] * OUTPUT_SCALE
        scale = (nn.functional.softplus(out[..., 2:]) + 1e-2) * OUTPUT_SCALE
        valid = scene.agent_valid.expand(batch, -1)[:, None, :, None]  # (P, 1, N, 1)
        pooled = encoding.masked_fill(~valid, float("-inf")).max(dim=-2).values
        pooled = torch.where(torch.isfinite(pooled), pooled, torch.zeros_like(pooled))
        return Prediction(mean=mean, scale=scale, logits=self.scorer(pooled)[..., 0])

    def forward(self, batch: dict[str, Tensor], plan: Tensor | None = None) -> Prediction:
        """Training and evaluation: each window with its own plan (the AV's logged future
        unless ``plan`` is given)."""
        scene = self.encode_scene(batch)
        if not self.fusion.uses_plan:
            return self.decode(scene, None)
        return self.decode(scene, self.encode_plan(batch["plan_target"] if plan is None else plan))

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
            return self.decode(scene, self.encode_plan(plans))
        outputs = [self.forward(window, plan[None]) for plan in plans]
        return Prediction(
            *(torch.cat([getattr(o, f) for o in outputs]) for f in ("mean", "scale", "logits"))
        )
