"""The reaction headroom of a synthetic world: how much a planner can win at most by
predicting how the other agents react to each of its proposals.

At every decision the world stores each proposal's features three times
(``av_decisions.parquet``), and ranking the proposals by the planted cost each way gives the
ends of every planning table:

- ``world``: each proposal against the traffic's rollout under that proposal (the reactive
  truth, what the AV draws from): the conditional ceiling, the best any prediction of the
  other agents can do;
- ``logged``: every proposal against the rollout under the proposal the AV chose
  (``features_logged``): what the logged futures give a planner whatever it proposes, the
  oracle of the planning tables (``prediction=oracle``). It is not a non-conditional
  prediction: the logged futures are the reaction *to the drawn plan*, so they fit the
  drawn proposal better than any other (its logged features are its own);
- ``reference``: every proposal against the rollout under the proposal that carries on,
  keeping the lane at the target speed nearest the AV's speed (``features_reference``): the
  world as if nobody reacted to a change of plan, with nothing of the draw in it: the best a
  prediction that ignores the plan can aim for.

Per decision and ranking: whether the drawn proposal is among its three cheapest (top-3
hit: the planning report's top-3 accuracy on the world's own proposals), the truth's
probability mass on those three (expected top-3 accuracy, free of the draw's noise) and
whether its cheapest proposal is the truth's. A headroom is world minus another ranking;
intervals are percentile bootstraps over scenarios, of the difference (the rankings share
the draws).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from womd_tools.behaviour.features import maxent_probabilities, weights_in_order
from womd_tools.errors import InputError
from womd_tools.stats import bootstrap_interval

TOP = 3
BOOTSTRAP_DRAWS = 1000
RANKINGS = ("world", "logged", "reference")
_COLUMNS = ("features", "features_logged", "features_reference")


@dataclass(frozen=True)
class Rankings:
    """One row per decision: the scenario, the layout and, for each of :data:`RANKINGS`,
    the top-3 hit, the truth's top-3 mass and whether the cheapest is the truth's."""

    scenario: np.ndarray  # (D,) scenario number
    layout: np.ndarray  # (D,) str
    hit: np.ndarray  # (D, 3) bool
    mass: np.ndarray  # (D, 3)
    same_cheapest: np.ndarray  # (D, 3) bool

    @classmethod
    def read(cls, world: Path) -> Rankings:
        """The decisions of ``world`` (a ``womd-prep synth`` folder) at the windows' current
        steps, ranked by its planted cost each way."""
        from womd_tools.synth.files import DECISIONS_FILE, WORLD_FILE

        try:
            document = json.loads((world / WORLD_FILE).read_text())
            settings = document["settings"]["world"]
            weights = weights_in_order(document["planted_weights"], f"{world / WORLD_FILE}")
            temperature = float(settings["temperature"])
            first = int(settings["first_decision_step"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputError(f"{world}: not a womd-prep synth world ({err})") from err
        path = world / DECISIONS_FILE
        try:
            table = pq.read_table(path)
        except (OSError, ValueError) as err:
            raise InputError(f"{path}: cannot read the AV decisions ({err})") from err
        if missing := [c for c in _COLUMNS if c not in table.column_names]:
            raise InputError(
                f"{path}: no {', '.join(missing)} (features against the logged futures and "
                "the reference rollout: a world of format version < 6); make it again "
                "with womd-prep synth"
            )
        table = table.filter(np.asarray(table.column("step").to_numpy()) >= first)
        _, scenario = np.unique(table.column("scenario_id").to_numpy(), return_inverse=True)
        costs = [
            [np.asarray(f, np.float64) @ weights for f in table.column(c).to_pylist()]
            for c in _COLUMNS
        ]
        valid = table.column("valid").to_pylist()
        choice = table.column("choice").to_pylist()
        rows = [
            rank(np.stack(each), np.asarray(ok), c, temperature)
            for *each, ok, c in zip(*costs, valid, choice, strict=True)
        ]
        return cls(
            scenario=np.asarray(scenario),
            layout=np.asarray(table.column("layout").to_pylist(), dtype=object),
            hit=np.array([r[0] for r in rows], bool).reshape(-1, len(RANKINGS)),
            mass=np.array([r[1] for r in rows]).reshape(-1, len(RANKINGS)),
            same_cheapest=np.array([r[2] for r in rows], bool).reshape(-1, len(RANKINGS)),
        )


def rank(
    costs: np.ndarray, valid: np.ndarray, choice: int, temperature: float
) -> tuple[list[bool], list[float], list[bool]]:
    """One decision: ``costs`` ``(R, M)`` of the proposals, the truth's first; the truth's
    choice distribution is the max-ent rule on it (the cheapest at temperature 0)."""
    own = costs[0]
    if temperature > 0:
        truth = maxent_probabilities(own[None] / temperature, valid[None])[0]
    else:
        truth = np.where(valid & (own == own[valid].min()), 1.0, 0.0)
        truth /= truth.sum()
    hits, masses, same = [], [], []
    for cost in costs:
        order = np.argsort(np.where(valid, cost, np.inf), kind="stable")
        top = order[: min(TOP, int(valid.sum()))]
        hits.append(bool(choice in top))
        masses.append(float(truth[top].sum()))
        same.append(bool(truth[order[0]] == truth[valid].max()))
    return hits, masses, same


@dataclass(frozen=True)
class Headroom:
    """A group's figures per ranking (:data:`RANKINGS` order) and the world's lead over
    the logged and the reference ranking, each ``(difference, low, high)`` at 95 %."""

    group: str
    decisions: int
    scenarios: int
    hit: tuple[float, ...]
    mass: tuple[float, ...]
    same_cheapest: tuple[float, ...]
    hit_over_logged: tuple[float, float, float]
    hit_over_reference: tuple[float, float, float]
    mass_over_logged: tuple[float, float, float]
    mass_over_reference: tuple[float, float, float]


def _with_interval(values: np.ndarray, scenario: np.ndarray) -> tuple[float, float, float]:
    """The mean of ``values`` and its scenario-bootstrap interval (none from one scenario)."""
    if len(np.unique(scenario)) < 2:
        return float(values.mean()), float("nan"), float("nan")
    low, high = bootstrap_interval(values, scenario, draws=BOOTSTRAP_DRAWS)
    return float(values.mean()), low, high


def summarise(rankings: Rankings, group: str, rows: np.ndarray) -> Headroom:
    hit, mass = rankings.hit[rows].astype(np.float64), rankings.mass[rows]
    scenario = rankings.scenario[rows]

    def lead(values: np.ndarray, other: int) -> tuple[float, float, float]:
        return _with_interval(values[:, 0] - values[:, other], scenario)

    return Headroom(
        group=group,
        decisions=len(scenario),
        scenarios=len(np.unique(scenario)),
        hit=tuple(hit.mean(axis=0).tolist()),
        mass=tuple(mass.mean(axis=0).tolist()),
        same_cheapest=tuple(rankings.same_cheapest[rows].mean(axis=0).tolist()),
        hit_over_logged=lead(hit, 1),
        hit_over_reference=lead(hit, 2),
        mass_over_logged=lead(mass, 1),
        mass_over_reference=lead(mass, 2),
    )


def report(rankings: Rankings) -> list[Headroom]:
    """All decisions, then each layout."""
    groups = [("all", np.ones(len(rankings.layout), bool))]
    groups += [(f"layout {name}", rankings.layout == name) for name in sorted(set(rankings.layout))]
    return [summarise(rankings, name, rows) for name, rows in groups if rows.any()]


def markdown(rows: list[Headroom]) -> str:
    lines = [
        "| group | decisions | top-3 hit: world / logged / reference "
        "| world - logged, points [95 % CI] | world - reference | top-3 mass: world / logged "
        "/ reference | world - logged | world - reference |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def points(d: tuple[float, float, float]) -> str:
        return f"{100 * d[0]:+.1f} [{100 * d[1]:+.1f}, {100 * d[2]:+.1f}]"

    def shares(values: tuple[float, ...]) -> str:
        return " / ".join(f"{v:.1%}" for v in values)

    for h in rows:
        lines.append(
            f"| {h.group} | {h.decisions} | {shares(h.hit)} | {points(h.hit_over_logged)} "
            f"| {points(h.hit_over_reference)} | {shares(h.mass)} "
            f"| {points(h.mass_over_logged)} | {points(h.mass_over_reference)} |"
        )
    return "\n".join(lines) + "\n"
