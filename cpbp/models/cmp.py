"""The conditional motion prediction (CMP) network of the paper.

Scene encoding (plan-independent): per-type two-layer LSTMs over each agent's history; MLP
encoders of each agent's route waypoints and crosswalk points as map tokens, one per point
(every ``route_stride``-th waypoint; ``map_tokens=points``, so that the plan-conditioned
query can pick out *where* along a route the interaction happens, as DIPP's Agent2Map) or
one max-pooled token per route and crosswalk (``map_tokens=pooled``, for the ablation); two
layers of agent-agent attention, reading each pair's relative pose (``interaction=
relative``) or a Transformer over AV-frame tokens (``absolute``, the paper's), after which
the AV is dropped, giving (N, D).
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
as displacements from the agent's current position, (K, N, T_f, 4) (``decoder=
displacement``, the paper's), or along each agent's candidate routes, a speed and a lateral
offset per step departing from a physics prior (``decoder=route``, the default:
:mod:`cpbp.models.routes`); mode scores come from max-pooling over agents, (K,). The
plan-conditioned encoding ((K, N, 2D) or (K, N, 3D)) goes through a *reaction head* whose
output layer starts at zero, and its output is added
to the decoder's and the scorer's (``plan_offset``, after tbsim's ego-conditioned
decoder): a fresh conditional network is the non-conditional one, and the plan's effect is
learned as an offset, never drowned by the scene path. ``plan_offset=false`` decodes the
conditioned encoding directly, as the paper draws it (the ablation).

Everything plan-independent is computed once per scene (:meth:`CMP.encode_scene`), and the
map memory is projected once, so predictions for M plans of one scene broadcast the scene
over the plans instead of repeating it (:meth:`CMP.predict_plans`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor, nn

if TYPE_CHECKING:
    from womd_tools.cache.store import Layout

from cpbp.models.fusion import Fusion, fusion_class
from cpbp.models.inputs import (
    AGENT_FRAME_HISTORY_FEATURES,
    HISTORY_FEATURES,
    PAIR_FEATURES,
    POSITION_SCALE,
    ROUTE_FEATURES,
    agent_frame_history,
    history_features,
    pairwise_relation,
    route_features,
)
from cpbp.models.layers import CrossAttentionBlock, RelativeAttentionLayer, masked_max, mlp
from cpbp.models.plan_path import (
    PLAN_FRAMES,
    AgentFramePlanEncoder,
    AVFramePlanEncoder,
    PlanEncoder,
    ReactionHead,
)
from cpbp.models.routes import (
    LATERAL_DECAY_S,
    Candidates,
    along,
    candidate_routes,
    own_lane,
    prior_speed,
    recent_acceleration,
)
from womd_tools.cache.layout import AgentChannel
from womd_tools.configs import check_ranges, within
from womd_tools.errors import ConfigError
from womd_tools.scenario.enums import ObjectType
from womd_tools.timing import STEP_S

OUTPUT_SCALE = 5.0  # metres per unit of decoder output
LANE_WIDTH_M = 3.5  # the unit of a route's lateral offset as the network reads it
OWN_LANE_LOGIT = 1.0  # the route scores' head start for the lane the agent sits on
SPEED_SCALE_OUT = 1.0  # decoder=route: m/s per unit of the speed output
LATERAL_SCALE_OUT = 0.5  # decoder=route: metres per unit of the lateral output
DECODERS = ("route", "displacement")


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
    # route: speed and lateral offset along each agent's candidate routes (routes.py) |
    # displacement: AV-frame displacements from constant velocity (the paper's decoder)
    decoder: str = "route"
    route_spacing_m: float = within(0, 100, default=1.0, low_open=True)  # the cache's
    max_routes: int = within(1, 32, default=4)  # the cache's routes per agent
    agent_frame_history: bool = True  # each agent's history also in its own frame (inputs.py)
    # relative: agent-agent attention reads each pair's relative pose (layers.py) |
    # absolute: a Transformer over the AV-frame agent tokens (the paper's)
    interaction: str = "relative"
    # decoder=route, its zero output: acceleration, the recent acceleration decaying along
    # the route | constant_speed, constant speed along it (routes.py)
    prior: str = "acceleration"
    # agent: every agent scores its own modes, and the K joint modes are each agent's modes
    # by rank (Prediction.ranked) | joint: one score per mode of the window (the paper's)
    mode_scores: str = "agent"

    def shaped_by(self, layout: Layout) -> CMPConfig:
        """This network shaped by the cache it learns from (its ``layout.json``): the
        windows' future and time step, the routes' spacing and count (nothing to reconcile
        with the prep job's settings)."""
        routes = layout.settings.maps.routes
        try:
            return replace(
                self,
                future_steps=layout.future_steps,
                time_step_s=layout.time_step_s,
                route_spacing_m=routes.spacing_m,
                max_routes=routes.max_routes,
            )
        except ValueError as err:  # a rule between the model's settings and the cache's
            where = "future_steps: the cache's windows.future_steps"
            raise ConfigError(f"model: {err} ({where})") from None

    def cache_requirements(self) -> dict[str, Any]:
        """What a cache must hold for this network (``Layout.require``'s arguments)."""
        needs: dict[str, Any] = {"future_steps": self.future_steps, "time_step_s": self.time_step_s}
        if self.decoder == "route":
            needs |= {"route_spacing_m": self.route_spacing_m, "max_routes": self.max_routes}
        return needs

    def __post_init__(self) -> None:
        check_ranges(self)
        fusion_class(self.fusion)  # refuses an unknown fusion when the config is made
        if self.map_tokens not in ("points", "pooled"):
            raise ValueError(f"map_tokens must be points or pooled, got {self.map_tokens!r}")
        if self.dim % self.heads:
            raise ValueError(f"dim {self.dim} must be a multiple of heads {self.heads}")
        if self.interaction not in ("relative", "absolute"):
            raise ValueError(f"interaction must be relative or absolute, got {self.interaction!r}")
        if self.mode_scores not in ("agent", "joint"):
            raise ValueError(f"mode_scores must be agent or joint, got {self.mode_scores!r}")
        if self.prior not in ("acceleration", "constant_speed"):
            raise ValueError(f"prior must be acceleration or constant_speed, got {self.prior!r}")
        if self.decoder not in DECODERS:
            raise ValueError(f"decoder must be one of {DECODERS}, got {self.decoder!r}")
        if self.plan_frame not in PLAN_FRAMES:
            raise ValueError(f"plan_frame must be one of {PLAN_FRAMES}, got {self.plan_frame!r}")
        if self.future_steps % self.plan_stride:
            raise ValueError(
                f"plan_stride {self.plan_stride} must divide future_steps {self.future_steps}"
            )


@dataclass
class Prediction:
    """``(..., K, N, T_f, 2)`` mean displacements and scales; ``(..., K)`` mode logits.

    ``decoder=route`` adds ``axes``, the unit route tangent at every mean (the scales are
    along and across it, not along x and y); ``route_logits`` ``(..., N, C)``, each agent's
    score of its candidate routes; and every candidate's decoding, ``(..., K, N, C, T_f,
    2)`` (``by_route_*``): the mean and scales are those of each agent's most likely route,
    training reads the route nearest the truth."""

    mean: Tensor
    scale: Tensor
    logits: Tensor
    axes: Tensor | None = None
    agent_logits: Tensor | None = None  # (..., K, N) mode_scores=agent: each agent's
    route_logits: Tensor | None = None
    by_route_mean: Tensor | None = None
    by_route_scale: Tensor | None = None
    by_route_axes: Tensor | None = None

    def map(self, fn: Callable[[Tensor], Tensor]) -> Prediction:
        """``fn`` applied to every tensor the prediction holds."""
        held = {f.name: getattr(self, f.name) for f in fields(self)}
        return replace(self, **{k: fn(v) for k, v in held.items() if v is not None})

    @staticmethod
    def concatenated(parts: list[Prediction]) -> Prediction:
        """The predictions of ``parts`` (of one kind) one after another on the first axis."""
        names = [f.name for f in fields(parts[0]) if getattr(parts[0], f.name) is not None]
        return replace(parts[0], **{k: torch.cat([getattr(p, k) for p in parts]) for k in names})

    def along_routes(self, route: Tensor) -> Prediction:
        """The prediction along ``route`` ``(..., N)`` (a candidate index per agent)."""
        assert self.by_route_mean is not None
        assert self.by_route_scale is not None
        assert self.by_route_axes is not None

        def pick(x: Tensor) -> Tensor:  # (..., K, N, C, T, 2) -> (..., K, N, T, 2)
            index = route[..., None, :, None, None, None].expand(*x.shape[:-3], 1, *x.shape[-2:])
            return x.gather(-3, index)[..., 0, :, :]

        return replace(
            self,
            mean=pick(self.by_route_mean),
            scale=pick(self.by_route_scale),
            axes=pick(self.by_route_axes),
            by_route_mean=None,
            by_route_scale=None,
            by_route_axes=None,
        )

    def ranked(self, agent_valid: Tensor) -> Prediction:
        """``mode_scores=agent``: every agent's modes sorted by its own scores, so that
        joint mode j is each agent's j-th most likely, with the log of the mean over the
        ``agent_valid`` ``(B, N)`` agents of their j-th probability as its score (mode 0,
        each agent's most likely, is the most likely joint mode). Planning weighs joint
        futures (``Traffic.probability``); agents' route and speed choices are nearly
        independent here, and ranking keeps each agent's likely futures together."""
        if self.agent_logits is None:
            return self
        order = self.agent_logits.argsort(dim=-2, descending=True)  # (..., K, N)

        def sort(x: Tensor, tail: int) -> Tensor:  # (..., K, N, *tail) by order
            index = order.reshape(*order.shape, *([1] * tail))
            return x.gather(-2 - tail, index.expand(*order.shape, *x.shape[-tail:]))

        # the fields with a mode axis, and how many axes follow the agents' in each
        tails = {"mean": 2, "scale": 2, "axes": 2}
        tails |= {"by_route_mean": 3, "by_route_scale": 3, "by_route_axes": 3}
        held = {name: getattr(self, name) for name in tails}
        ranked = {name: sort(x, tails[name]) for name, x in held.items() if x is not None}
        agent_logits = self.agent_logits.gather(-2, order)
        probability = agent_logits.softmax(-2)
        valid = agent_valid[:, None].float()  # (B, 1, N)
        mean_probability = (probability * valid).sum(-1) / valid.sum(-1).clamp(min=1)
        logits = torch.log(mean_probability.clamp(min=1e-12))
        return replace(self, **ranked, agent_logits=agent_logits, logits=logits)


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
    candidates: Candidates | None = None  # decoder=route: every agent's candidate routes
    route_encoding: Tensor | None = None  # (B, N, C, W) each candidate's, and how the agent
    # sits on it (route_relation), for the decoder and the route scorer
    route_logits: Tensor | None = None  # (B, N, C) invalid candidates -inf


def _rows_of_type(kind: Tensor, encoder: int) -> Tensor:
    """Encoder 0 takes vehicles and unknown types, 1 pedestrians, 2 cyclists."""
    pedestrian, cyclist = kind == ObjectType.PEDESTRIAN, kind == ObjectType.CYCLIST
    if encoder == 1:
        return pedestrian
    if encoder == 2:
        return cyclist
    return ~pedestrian & ~cyclist


RELATION_FEATURES = 5


def route_relation(cand: Candidates) -> Tensor:
    """``(B, N, C, RELATION_FEATURES + C)``: how each agent sits on each of its candidates
    (lateral offset, its size, heading offset, arc length now) and which candidate it is
    (the map stage ranks own lanes first, then neighbours; the straight line last)."""
    c = cand.d0.shape[-1]
    which = torch.eye(c, device=cand.d0.device).expand(*cand.d0.shape, c)
    return torch.cat(
        [
            torch.stack(
                [
                    cand.d0 / LANE_WIDTH_M,
                    cand.d0.abs() / LANE_WIDTH_M,
                    torch.cos(cand.heading_offset),
                    torch.sin(cand.heading_offset),
                    cand.s0 / POSITION_SCALE,
                ],
                dim=-1,
            ),
            which,
        ],
        dim=-1,
    )


class CMP(nn.Module):
    def __init__(self, cfg: CMPConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d, heads, ff, p = cfg.dim, cfg.heads, cfg.ff, cfg.dropout
        # One history encoder per type: vehicle (and unknown), pedestrian, cyclist.
        history_width = HISTORY_FEATURES + (
            AGENT_FRAME_HISTORY_FEATURES if cfg.agent_frame_history else 0
        )
        self.history = nn.ModuleList(
            nn.LSTM(history_width, d, num_layers=2, batch_first=True) for _ in range(3)
        )
        self.route_mlp = mlp([ROUTE_FEATURES, d, d])
        self.crosswalk_mlp = mlp([2, d, d])
        self.token_kind = nn.Embedding(3, d)  # route, crosswalk, and the always-valid null
        if cfg.interaction == "relative":
            self.relative: list[RelativeAttentionLayer] = nn.ModuleList(  # type: ignore[assignment]
                RelativeAttentionLayer(d, heads, ff, p, PAIR_FEATURES) for _ in range(2)
            )
        else:
            layer = nn.TransformerEncoderLayer(d, heads, ff, p, batch_first=True)
            self.interaction = nn.TransformerEncoder(
                layer, num_layers=2, enable_nested_tensor=False
            )
        self.plan_encoder: PlanEncoder = (
            AgentFramePlanEncoder(d, cfg.plan_stride, cfg.time_step_s)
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
        # decoder=route: the decoder also reads the candidate route it decodes along (its
        # encoding and how the agent sits on it), and a scorer ranks the routes.
        route_width = d + RELATION_FEATURES + cfg.max_routes + 1 if cfg.decoder == "route" else 0
        self.decoder = mlp([blind_width + route_width, d, cfg.future_steps * 4], p)
        self.scorer = mlp([blind_width, d, 1], p)
        if cfg.decoder == "route":
            self.route_scorer = mlp([d + route_width, d, 1], p)
            # Zero-started outputs: a fresh network predicts its prior exactly (along the
            # own lane, routes.own_lane: the physics baseline) and learns the rest.
            for head in (self.decoder, self.route_scorer):
                last = head[-1]
                assert isinstance(last, nn.Linear)
                nn.init.zeros_(last.weight)
                nn.init.zeros_(last.bias)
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
        valid_steps = batch["agent_history_valid"]
        feats = history_features(history, valid_steps)
        if self.cfg.agent_frame_history:
            feats = torch.cat([feats, agent_frame_history(history, valid_steps)], dim=-1)
        feats = feats.reshape(b * s, t, feats.shape[-1])
        kind = batch["agent_type"].long().reshape(b * s)
        encoded = torch.zeros(b * s, self.cfg.dim, device=history.device)
        for k, lstm in enumerate(self.history):
            rows = _rows_of_type(kind, k)
            if rows.any():
                _, (h, _) = lstm(feats[rows])
                encoded[rows] = h[-1]
        agents = encoded.reshape(b, s, -1)
        agent_valid = batch["agent_valid"].bool()
        if self.cfg.interaction == "relative":
            alive = agent_valid & valid_steps[..., -1].bool()
            relation = pairwise_relation(history[:, :, -1] * alive[..., None])
            for layer in self.relative:
                agents = layer(agents, relation, alive)
            agents = agents[:, 1:]
        else:
            agents = self.interaction(agents, src_key_padding_mask=~agent_valid)[:, 1:]

        route_tokens, route_valid, cross_tokens, cross_valid, pooled = self._map_tokens(batch)
        null = self.token_kind.weight[2].expand(b, s, 1, -1)
        tokens = torch.cat([route_tokens, cross_tokens, null], dim=2)[:, 1:]
        valid = torch.cat([route_valid, cross_valid, torch.ones_like(route_valid[..., :1])], dim=2)[
            :, 1:
        ]
        map_kv = [block.project(tokens) for block in self.agent_map]
        modes_kv = self.multimodal.project(tokens)
        now = history[:, 1:, -1].float() * batch["agent_history_valid"][:, 1:, -1, None]
        scene = Scene(
            agents=agents,
            agent_valid=agent_valid[:, 1:],
            map_tokens=tokens,
            map_valid=valid,
            map_kv=map_kv,
            modes_kv=modes_kv,
            now=now,
            blind_modes=self._modes(agents, map_kv, modes_kv, valid),
        )
        if self.cfg.decoder == "route":
            self._score_routes(scene, batch, pooled[:, 1:])
        return scene

    def _score_routes(self, scene: Scene, batch: dict[str, Tensor], pooled: Tensor) -> None:
        """Every agent's candidate routes (its ``pooled`` ``(B, N, R, D)`` cache routes and
        the straight line), their encodings and scores, into ``scene``."""
        alive = scene.agent_valid & batch["agent_history_valid"][:, 1:, -1].bool()
        acceleration = None
        if self.cfg.prior == "acceleration":
            acceleration = recent_acceleration(
                batch["agent_history"][:, 1:],
                batch["agent_history_valid"][:, 1:],
                self.cfg.time_step_s,
            )
        cand = candidate_routes(
            batch["routes"][:, 1:],
            batch["routes_valid"][:, 1:],
            scene.now,
            alive,
            self.cfg.route_spacing_m,
            acceleration,
        )
        stride = self.cfg.route_stride
        straight = self.route_mlp(route_features(cand.features[:, :, -1, ::stride]))
        straight = masked_max(straight, cand.point_valid[:, :, -1, ::stride])
        encoding = torch.cat([pooled, straight[:, :, None]], dim=2)  # (B, N, C, D)
        encoding = torch.cat([encoding, route_relation(cand)], dim=-1)
        agents = scene.agents[:, :, None].expand(-1, -1, encoding.shape[2], -1)
        logits = self.route_scorer(torch.cat([agents, encoding], dim=-1))[..., 0]
        # The own lane's head start: a fresh network follows it, as the physics baseline.
        head_start = nn.functional.one_hot(own_lane(cand), logits.shape[-1])
        logits = logits + OWN_LANE_LOGIT * head_start
        # An agent with no candidate (not there now) keeps the straight line, never NaN.
        usable = cand.valid.clone()
        usable[..., -1] |= ~cand.valid.any(-1)
        scene.candidates, scene.route_encoding = cand, encoding
        scene.route_logits = logits.masked_fill(~usable, float("-inf"))

    def _map_tokens(
        self, batch: dict[str, Tensor]
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Route and crosswalk tokens ``(B, S, L, D)`` of every agent and their validity,
        and each route's max-pooled encoding ``(B, S, R, D)``."""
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
        pooled = masked_max(encoded, route_valid)
        if self.cfg.map_tokens == "pooled":
            route_tokens, route_valid = pooled, route_valid.any(-1)
            cross_tokens, cross_valid = masked_max(cross, point_valid), point_valid.any(-1)
        else:
            route_tokens, route_valid = encoded.flatten(2, 3), route_valid.flatten(2, 3)
            cross_tokens, cross_valid = cross.flatten(2, 3), point_valid.flatten(2, 3)
        return (
            route_tokens + self.token_kind.weight[0],
            route_valid,
            cross_tokens + self.token_kind.weight[1],
            cross_valid,
            pooled,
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
        valid = scene.agent_valid[:, None]  # (B, 1, N): broadcast over plans and modes
        agent_logits = None
        if self.cfg.mode_scores == "agent":
            agent_logits = self.scorer(encoding)[..., 0]  # (P, K, N)
            if reaction is not None:
                agent_logits = agent_logits + reaction[1]
            logits = masked_max(agent_logits[..., None], valid)[..., 0]  # ranked() redoes it
        else:
            logits = self.scorer(masked_max(encoding, valid))[..., 0]
            if reaction is not None:
                logits = logits + masked_max(reaction[1][..., None], valid)[..., 0]
        if self.cfg.decoder == "route":
            prediction = self._along_routes(scene, encoding, reaction, logits)
            prediction.agent_logits = agent_logits
            return prediction
        out = self.decoder(encoding).reshape(*encoding.shape[:-1], steps_out, 4)
        if reaction is not None:
            out = out + reaction[0]
        # The decoder predicts the departure from constant velocity, in units of OUTPUT_SCALE
        # metres: targets are O(1) and training starts from a sensible guess.
        steps = torch.arange(1, steps_out + 1, device=out.device) * self.cfg.time_step_s
        velocity = scene.now[..., AgentChannel.VX : AgentChannel.VY + 1]  # (B, N, 2)
        constant_velocity = velocity[:, None, :, None, :] * steps[:, None]
        mean = constant_velocity + out[..., :2] * OUTPUT_SCALE
        scale = (nn.functional.softplus(out[..., 2:]) + 1e-2) * OUTPUT_SCALE
        return Prediction(mean=mean, scale=scale, logits=logits, agent_logits=agent_logits)

    def _along_routes(
        self,
        scene: Scene,
        encoding: Tensor,
        reaction: tuple[Tensor, Tensor] | None,
        logits: Tensor,
    ) -> Prediction:
        """``decoder=route``: every mode of every agent decoded along each of its candidate
        routes (``encoding`` ``(P, K, N, W)``): a speed and a lateral offset per step,
        departures from the prior of :mod:`cpbp.models.routes` (``model.prior``'s speed
        along the route, the offset decaying onto it), the progress monotone (speeds are
        >= 0)."""
        cand, routes = scene.candidates, scene.route_encoding
        assert cand is not None
        assert routes is not None
        assert scene.route_logits is not None
        p, k, n, width = encoding.shape
        c = routes.shape[2]
        per_route = torch.cat(
            [
                encoding[..., None, :].expand(p, k, n, c, width),
                routes[:, None].expand(p, k, n, c, routes.shape[-1]),
            ],
            dim=-1,
        )
        steps = self.cfg.future_steps
        out = self.decoder(per_route).reshape(p, k, n, c, steps, 4)
        if reaction is not None:
            out = out + reaction[0][..., None, :, :]
        dt = self.cfg.time_step_s
        t = torch.arange(1, steps + 1, device=out.device) * dt
        prior = prior_speed(cand, steps, dt)[:, None]  # (B, 1, N, 1, T)
        speed = torch.relu(prior + out[..., 0] * SPEED_SCALE_OUT)
        s = cand.s0[:, None, ..., None] + torch.cumsum(speed, dim=-1) * dt
        d = cand.d0[:, None, ..., None] * torch.exp(-t / LATERAL_DECAY_S)
        d = d + out[..., 1] * LATERAL_SCALE_OUT
        points, tangent = along(cand.points[:, None], cand.length[:, None], cand.spacing, s, d)
        mean = points - scene.now[:, None, :, None, None, : AgentChannel.Y + 1]
        scale = (nn.functional.softplus(out[..., 2:]) + 1e-2) * OUTPUT_SCALE
        full = Prediction(
            mean[..., 0, :, :],
            scale[..., 0, :, :],
            logits,
            route_logits=scene.route_logits,
            by_route_mean=mean,
            by_route_scale=scale,
            by_route_axes=tangent,
        )
        chosen = full.along_routes(scene.route_logits.argmax(-1))
        full.mean, full.scale, full.axes = chosen.mean, chosen.scale, chosen.axes
        return full

    def forward(
        self, batch: dict[str, Tensor], plan: Tensor | None = None, ranked: bool = True
    ) -> Prediction:
        """Training and evaluation: each window with its own plan (the AV's logged future
        unless ``plan`` is given). ``ranked``: each agent's modes by its own scores
        (:meth:`Prediction.ranked`); training reads them as decoded (``ranked=False``), so
        that a mode index means the same decoder output under either plan of a pair."""
        scene = self.encode_scene(batch)
        tokens = None
        if self.fusion.uses_plan:
            tokens = self.encode_plan(batch["plan_target"] if plan is None else plan, scene)
        out = self.decode(scene, tokens)
        return out.ranked(scene.agent_valid) if ranked else out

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
                m = plans.shape[0]
                single = self.decode(scene, None).ranked(scene.agent_valid)
                return single.map(lambda t: t.expand(m, *t.shape[1:]))
            return self.decode(scene, self.encode_plan(plans, scene)).ranked(scene.agent_valid)
        return Prediction.concatenated([self.forward(window, plan[None]) for plan in plans])
