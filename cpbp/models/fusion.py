"""How the AV plan enters the CMP network: one small module per fusion.

Every fusion computes (or not) the *plan influence*, ``(P, N, D)``: a cross-attention with
each agent's feature as query and its plan tokens ``(P, N or 1, L, D)`` as key/value, what
the agent reads from the plan (no residual of the query)
(:mod:`cpbp.models.plan_path`: the plan as that agent sees it, or the AV-frame plan shared
by all). It then says what the agent-map module is queried with (:meth:`Fusion.map_query`;
``early`` is True where that query depends on the plan) and what is concatenated to each
mode's final encoding (:meth:`Fusion.final_parts`; ``extra_width`` counts those parts in
units of D). A new fusion is one subclass here (or anywhere importable) and one
``conf/fusion/NAME.yaml`` whose ``_target_`` names it.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from hydra.utils import get_class
from torch import Tensor, nn

from cpbp.models.layers import CrossAttentionBlock


class Fusion(nn.Module):
    name: ClassVar[str]
    uses_plan: ClassVar[bool] = True
    early: ClassVar[bool] = False
    extra_width: ClassVar[int] = 0

    def __init__(self, dim: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        if self.uses_plan:
            # No residual of the agent's own feature: the influence is what the agent reads
            # from its plan tokens. With the residual it would be mostly the agent itself,
            # and the plan a ~1 % part of it that training is slow to find (issue 14).
            self.influence = CrossAttentionBlock(dim, heads, ff, dropout, residual=False)

    def plan_influence(self, agents: Tensor, tokens: Tensor | None) -> Tensor | None:
        """``agents`` ``(P, N, D)`` attend to their ``tokens`` ``(P, N or 1, L, D)`` ->
        ``(P, N, D)``."""
        if tokens is None or not self.uses_plan:
            return None
        everywhere = torch.ones(tokens.shape[:-1], dtype=torch.bool, device=tokens.device)
        out: Tensor = self.influence(agents[..., None, :], tokens, everywhere)
        return out[..., 0, :]

    def map_query(self, agents: Tensor, influence: Tensor | None) -> Tensor:
        """The query of the agent-map module, ``(P, N, D)``."""
        return agents

    def final_parts(self, influence: Tensor | None) -> list[Tensor]:
        """``(P, N, D)`` tensors concatenated to every mode's encoding."""
        return []


class NoFusion(Fusion):
    """Non-conditional prediction: the plan is never seen."""

    name = "none"
    uses_plan = False


class EarlyFusion(Fusion):
    """The plan influence is added to the query of the agent-map module."""

    name = "early"
    early = True

    def map_query(self, agents: Tensor, influence: Tensor | None) -> Tensor:
        return agents if influence is None else agents + influence


class LateFusion(Fusion):
    """The plan influence is concatenated to the final encoding."""

    name = "late"
    extra_width = 1

    def final_parts(self, influence: Tensor | None) -> list[Tensor]:
        if influence is None:
            raise ValueError("late fusion needs a plan")
        return [influence]


class EarlyLateFusion(EarlyFusion, LateFusion):
    """Both: added to the agent-map query and concatenated to the final encoding."""

    name = "early_late"


def fusion_class(spec: str) -> type[Fusion]:
    """A fusion by its ``_target_`` path (``cpbp.models.fusion.EarlyFusion``) or by its
    ``name`` among the fusions defined here (``early``)."""
    if "." in spec:
        found = get_class(spec)
        if not (isinstance(found, type) and issubclass(found, Fusion)):
            raise ValueError(f"fusion {spec!r} is not a cpbp.models.fusion.Fusion")
        return found
    known = {cls.name: cls for cls in _subclasses(Fusion)}
    if spec not in known:
        raise ValueError(f"fusion {spec!r} is not one of {sorted(known)} or a class path")
    return known[spec]


def _subclasses(cls: type[Fusion]) -> list[type[Fusion]]:
    out = []
    for sub in cls.__subclasses__():
        out += [sub, *_subclasses(sub)]
    return out
