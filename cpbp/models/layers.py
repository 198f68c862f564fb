"""Attention blocks whose memory can be projected once and shared by many queries.

Planning asks the CMP network for predictions under M candidate plans of one scene. The
scene's map tokens are the same for all of them, so :class:`CrossAttentionBlock` projects
its memory (keys and values) once and attends to it from queries with extra leading
dimensions by broadcasting (``einsum``), instead of repeating the context M times.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor, nn


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(dim, hidden), nn.ReLU(), nn.Dropout(dropout), nn.Linear(hidden, dim)
        )

    def forward(self, x: Tensor) -> Tensor:
        out: Tensor = self.net(x)
        return out


class CrossAttentionBlock(nn.Module):
    """Post-norm cross-attention + feed-forward, as in the Transformer.

    ``memory`` is ``(*batch, L, D)`` and ``query`` ``(*extra, *batch, Q, D)``: the query may
    carry leading dimensions the memory does not (broadcast, never copied). Without
    ``residual`` the query only chooses what to read: the output is what was read from the
    memory, not the query plus it.
    """

    def __init__(
        self, dim: int, heads: int, ff: int, dropout: float, residual: bool = True
    ) -> None:
        super().__init__()
        self.residual = residual
        if dim % heads:
            raise ValueError(f"dim {dim} is not a multiple of heads {heads}")
        self.heads, self.head_dim = heads, dim // heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.ff = FeedForward(dim, ff, dropout)
        self.drop = nn.Dropout(dropout)

    def project(self, memory: Tensor) -> tuple[Tensor, Tensor]:
        """Keys and values ``(*batch, L, H, d)``, to pass to :meth:`attend` (reusable)."""
        k, v = self.kv(memory).chunk(2, dim=-1)
        shape = (*memory.shape[:-1], self.heads, self.head_dim)
        return k.reshape(shape), v.reshape(shape)

    def attend(self, query: Tensor, kv: tuple[Tensor, Tensor], mask: Tensor) -> Tensor:
        """``mask`` ``(*batch, L)``: True where the memory token is valid."""
        k, v = kv
        q = self.q(query).reshape(*query.shape[:-1], self.heads, self.head_dim)
        scores = torch.einsum("...qhd,...lhd->...hql", q, k) / math.sqrt(self.head_dim)
        scores = scores.masked_fill(~mask[..., None, None, :], float("-inf"))
        weights = self.drop(torch.softmax(scores, dim=-1))
        mixed = torch.einsum("...hql,...lhd->...qhd", weights, v).flatten(-2)
        read = self.drop(self.out(mixed))
        x = self.norm1(query + read if self.residual else read)
        out: Tensor = self.norm2(x + self.drop(self.ff(x)))
        return out

    def forward(self, query: Tensor, memory: Tensor, mask: Tensor) -> Tensor:
        return self.attend(query, self.project(memory), mask)


def masked_max(x: Tensor, valid: Tensor) -> Tensor:
    """``x`` ``(..., L, W)`` -> ``(..., W)``: the max over the valid entries of axis -2
    (``valid`` broadcastable to ``(..., L)``), zeros where none is valid."""
    filled = x.masked_fill(~valid[..., None], float("-inf"))
    pooled = filled.max(dim=-2).values
    return torch.where(valid.any(-1, keepdim=True), pooled, torch.zeros_like(pooled))


def sinusoidal(steps: int, dim: int) -> Tensor:
    """``(steps, dim)`` positional encoding."""
    position = torch.arange(steps, dtype=torch.float32)[:, None]
    rate = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(steps, dim)
    table[:, 0::2] = torch.sin(position * rate)
    table[:, 1::2] = torch.cos(position * rate)
    return table


def mlp(sizes: list[int], dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers += [nn.ReLU(), nn.Dropout(dropout)]
    return nn.Sequential(*layers)


class RelativeAttentionLayer(nn.Module):
    """Agent-agent self-attention that reads each pair's relative pose: the keys and values
    agent i attends to are agent j's token plus an encoding of where j is *as i sees it*
    (``relation`` ``(B, S, S, F)``, :func:`cpbp.models.inputs.pairwise_relation`), then
    post-norm residual and feed-forward, as in the Transformer (HiVT's local encoder).

    Absolute AV-frame tokens make every pairwise gap a difference the network must learn
    to take for every pose; a follower's braking depends on its gap to its leader and their
    speed difference, which this layer is given directly."""

    def __init__(self, dim: int, heads: int, ff: int, dropout: float, features: int) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim {dim} is not a multiple of heads {heads}")
        self.heads, self.head_dim = heads, dim // heads
        self.q, self.k, self.v = (nn.Linear(dim, dim) for _ in range(3))
        self.relation = mlp([features, dim, dim])
        self.out = nn.Linear(dim, dim)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.ff = FeedForward(dim, ff, dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor, relation: Tensor, valid: Tensor) -> Tensor:
        """``x`` ``(B, S, D)``, ``valid`` ``(B, S)``: the agents that may be attended to."""
        b, s, _ = x.shape
        h, d = self.heads, self.head_dim
        pair = self.relation(relation)  # (B, S, S, D)
        q = self.q(x).reshape(b, s, h, d)
        k = (self.k(x)[:, None] + pair).reshape(b, s, s, h, d)
        v = (self.v(x)[:, None] + pair).reshape(b, s, s, h, d)
        scores = torch.einsum("bihd,bijhd->bhij", q, k) / math.sqrt(d)
        scores = scores.masked_fill(~valid[:, None, None, :], float("-inf"))
        weights = self.drop(torch.softmax(scores, dim=-1))
        mixed = torch.einsum("bhij,bijhd->bihd", weights, v).reshape(b, s, h * d)
        x = self.norm1(x + self.drop(self.out(mixed)))
        out: Tensor = self.norm2(x + self.drop(self.ff(x)))
        return out
