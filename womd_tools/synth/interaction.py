"""How much the synthetic world's agents react to the AV: the share of their 5 s residual
variance (against constant velocity) that the AV's plan explains.

At each decision the world records, per observed agent, the residual of its position at the
horizon against constant velocity under every valid proposal, summarised as the ``P``-weighted
mean ``r_i`` and variance ``v_i`` over the proposals (``P`` the planted choice probabilities:
the plans the logs contain) and the span of its positions. Over agent-decisions ``i`` and the
plans ``m ~ P`` the residual's total variance splits (law of total variance) into
``mean_i v_i`` (what the plan explains: it varies only with the plan once the situation is
fixed) and ``var_i r_i`` (what the situation explains), so

    explained share = mean(v_i) / (mean(v_i) + mean(|r_i - mean r|^2))

and the RMS spread over proposals is ``sqrt(mean v_i)``. Both for all observed agents and for
the *interacting* ones: those whose positions at the horizon span more than
``INTERACTING_SPAN_M`` across the proposals. The same figures with the valid proposals taken
alike (``any``) say how much the futures depend on the plans a planner scores, the taken and
the untaken. Intervals are percentile bootstraps over scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from womd_tools.behaviour.reaction import INTERACTING_SPAN_M
from womd_tools.errors import InputError
from womd_tools.scenario.enums import ObjectType

BOOTSTRAP_DRAWS = 500


@dataclass(frozen=True)
class Reactions:
    """One row per agent-decision."""

    scenario: np.ndarray  # (R,) scenario number
    layout: np.ndarray  # (R,) str
    kind: np.ndarray  # (R,) ObjectType
    residual: np.ndarray  # (R, 2) P-weighted
    variance: np.ndarray  # (R,)
    span: np.ndarray  # (R,)
    residual_any: np.ndarray  # (R, 2) the valid proposals alike
    variance_any: np.ndarray  # (R,)

    @classmethod
    def read(cls, decisions: Path, first_step: int = 0) -> Reactions:
        """The reactions of every decision at ``first_step`` or later in a world's
        ``av_decisions.parquet``."""
        try:
            table = pq.read_table(decisions)
        except (OSError, ValueError) as err:
            raise InputError(f"{decisions}: cannot read the AV decisions ({err})") from err
        if "reaction_variance" not in table.column_names:
            raise InputError(
                f"{decisions}: no reaction statistics (a world of format version < 3); "
                "make it again with womd-prep synth"
            )
        keep = np.asarray(table.column("step").to_numpy()) >= first_step
        table = table.filter(keep)
        counts = np.array([len(v) for v in table.column("reaction_variance").to_pylist()])
        _, scenario = np.unique(table.column("scenario_id").to_numpy(), return_inverse=True)

        def flat(name: str) -> np.ndarray:
            return np.asarray(table.column(name).combine_chunks().flatten().to_numpy(False))

        def pairs(name: str) -> np.ndarray:
            values = flat(name)
            return np.stack(list(values)).astype(np.float64) if values.size else np.zeros((0, 2))

        return cls(
            scenario=np.repeat(scenario, counts),
            layout=np.repeat(np.asarray(table.column("layout").to_pylist()), counts),
            kind=flat("reaction_kind").astype(np.int64),
            residual=pairs("reaction_residual"),
            variance=flat("reaction_variance").astype(np.float64),
            span=flat("reaction_span").astype(np.float64),
            residual_any=pairs("reaction_residual_any"),
            variance_any=flat("reaction_variance_any").astype(np.float64),
        )

    def subset(self, rows: np.ndarray) -> Reactions:
        return Reactions(*(getattr(self, f)[rows] for f in self.__dataclass_fields__))


def explained_share(variance: np.ndarray, residual: np.ndarray) -> float:
    """The plan's share of the residual variance (module docstring)."""
    if variance.size == 0:
        return float("nan")
    within = variance.mean()
    between = ((residual - residual.mean(axis=0)) ** 2).sum(axis=-1).mean()
    return float(within / (within + between)) if within + between > 0 else 0.0


@dataclass(frozen=True)
class Summary:
    agents: int
    share: float
    share_interval: tuple[float, float]
    spread_m: float
    spread_interval: tuple[float, float]


def summarise(reactions: Reactions, any_plan: bool = False, seed: int = 0) -> Summary:
    """Explained share and RMS spread with 95 % bootstrap intervals over scenarios, over
    the logged plans (P-weighted) or ``any_plan`` (the valid proposals alike)."""
    variance = reactions.variance_any if any_plan else reactions.variance
    residual = reactions.residual_any if any_plan else reactions.residual
    rng = np.random.default_rng(seed)
    scenarios = np.unique(reactions.scenario)
    rows_of = {s: np.flatnonzero(reactions.scenario == s) for s in scenarios.tolist()}
    shares, spreads = [], []
    for _ in range(BOOTSTRAP_DRAWS if len(scenarios) > 1 else 0):
        drawn = rng.choice(scenarios, size=len(scenarios))
        rows = np.concatenate([rows_of[s] for s in drawn.tolist()])
        shares.append(explained_share(variance[rows], residual[rows]))
        spreads.append(np.sqrt(variance[rows].mean()) if rows.size else np.nan)

    def interval(values: list[float]) -> tuple[float, float]:
        if not values:
            return (float("nan"), float("nan"))
        low, high = np.nanpercentile(values, [2.5, 97.5])
        return (float(low), float(high))

    return Summary(
        agents=len(variance),
        share=explained_share(variance, residual),
        share_interval=interval(shares),
        spread_m=float(np.sqrt(variance.mean())) if variance.size else 0.0,
        spread_interval=interval(spreads),
    )


KIND_NAMES = {
    int(ObjectType.VEHICLE): "vehicles",
    int(ObjectType.PEDESTRIAN): "pedestrians",
    int(ObjectType.CYCLIST): "cyclists",
}


Row = tuple[str, str, Summary, Summary]


def report(reactions: Reactions) -> list[Row]:
    """``(group, subset, logged plans, any plan)`` rows: all agents and the interacting
    ones, overall, per layout and per agent type."""
    groups: list[tuple[str, np.ndarray]] = [("all", np.ones(len(reactions.kind), bool))]
    groups += [(f"layout {name}", reactions.layout == name) for name in np.unique(reactions.layout)]
    groups += [(name, reactions.kind == kind) for kind, name in KIND_NAMES.items()]
    rows = []
    for name, member in groups:
        if not member.any():
            continue
        for subset, rows_in in (
            ("all", member),
            ("interacting", member & (reactions.span > INTERACTING_SPAN_M)),
        ):
            part = reactions.subset(np.flatnonzero(rows_in))
            rows.append((name, subset, summarise(part), summarise(part, any_plan=True)))
    return rows


def markdown(rows: list[Row]) -> str:
    lines = [
        "| group | agents | agent-decisions | explained, logged plans [95 % CI] "
        "| RMS spread m | explained, any proposal [95 % CI] | RMS spread m |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]

    def cells(s: Summary) -> str:
        lo, hi = s.share_interval
        return f"{s.share:.1%} [{lo:.1%}, {hi:.1%}] | {s.spread_m:.2f}"

    for name, subset, logged, any_plan in rows:
        row = f"| {name} | {subset} | {logged.agents} | {cells(logged)} | {cells(any_plan)} |"
        lines.append(row)
    return "\n".join(lines) + "\n"
