"""How the AV plan enters the CMP network: one small module per fusion.

Every fusion computes (or not) the *plan influence*, ``(P, N, D)``: a cross-attention with
the agent features as query and the plan encoding ``(P, T_f, D)`` as key/value. It then says
what the agent-map module is queried with (:meth:`Fusion.map_query`) and what is concatenated
to each mode's final encoding (:meth:`Fusion.final_parts`; ``extra_width`` counts those parts
in units of D). A new fusion is one subclass here (or anywhere importable) and one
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
    extra_width: ClassVar[int] = 0

    def __init__(self, dim: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        if self.uses_plan:
            self.influence = CrossAttentionBlock(dim, heads, ff, dropout)

    def plan_influence(self, agents: Tensor, plan: Tensor | None) -> Tensor | None:
        """``agents`` ``(P, N, D)`` attend to ``plan`` ``(P, T_f, D)`` -> ``(P, N, D)``."""
        if plan is None or not self.uses_plan:
            return None
        everywhere = torch.ones(plan.shape[:2], dtype=torch.bool, device=plan.device)
        out: Tensor = self.influence(agents, plan, everywhere)
        return out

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
