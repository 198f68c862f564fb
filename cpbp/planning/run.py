"""One planning run: a predictor's features of the IRL windows and the test windows (computed
once), each ranker fitted on the former and scored on the latter.

``train.py model=irl`` runs it with one ranker; ``evaluate.py report=planning`` with every
ranker, once per prediction model. Both take *decision windows* only: windows whose logged
future is one decision. A human decides continuously, so on WOMD every window is one
(``decisions=None``); the synthetic AV commits to each draw (5 s, or until a safety check
makes it decide afresh), and its ``av_decisions.parquet`` lists the steps it decided at
(``data.decisions``). IRL windows are the train split's decision windows that are
``irl_eligible``; test windows the test split's, filtered the same way (the paper evaluates
on windows filtered like the training ones: the AV at 3 m/s or more, a share of the windows
without a possible lane change dropped), or all of its decision windows with
``test_filter="all"``; at most ``max_windows`` of each.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from cpbp.data.cache import CacheSplit
from cpbp.planning.predictors import Predictor
from cpbp.planning.rankers import Ranker
from cpbp.planning.scored import ScoredWindows, ranking_metrics, score_windows
from womd_tools.errors import ConfigError, InputError


@dataclass
class PlanningRun:
    train: ScoredWindows
    test: ScoredWindows
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)  # by ranker name
    timings_ms: dict[str, float] = field(default_factory=dict)


def decision_steps(decisions: Path) -> set[tuple[str, int]]:
    """``(scenario id, step)`` of every decision in a synthetic world's decisions table.

    All of them, also those a safety check redrew within the horizon (their logged futures
    blend two draws): leaving those out would select decisions by what happened after them,
    and the choices that ran into trouble are not a random share (on a 200-scenario world
    the planted weights' cosine to the max-ent fit fell from 0.997 to 0.915)."""
    if not decisions.is_file():
        raise InputError(f"{decisions}: missing; data.decisions names a world's decisions")
    table = pq.read_table(decisions, columns=["scenario_id", "step"])
    ids, steps = table.column("scenario_id").to_pylist(), table.column("step").to_pylist()
    return set(zip(ids, steps, strict=True))


def decision_rows(split: CacheSplit, decisions: Path | None, eligible_only: bool) -> np.ndarray:
    """Rows of ``split`` that are decision windows (and ``irl_eligible`` if asked)."""
    keep = np.ones(len(split), bool)
    if decisions is not None:
        steps, layout = decision_steps(decisions), split.layout
        keys = split.store.keys()  # (scenario id, window index) per row
        keep = np.array([(sid, layout.current_step(i)) in steps for sid, i in keys], bool)
    if eligible_only:
        keep &= split.array("irl_eligible").astype(bool)
    rows: np.ndarray = np.flatnonzero(keep)
    if len(rows) == 0:
        what = "irl_eligible decision" if eligible_only else "decision"
        raise InputError(f"{split.store.folder}: no {what} windows in split {split.split}")
    return rows


def run_planning(
    folder: Path,
    predictor: Predictor,
    rankers: Mapping[str, Ranker],
    max_windows: int,
    test_filter: str = "irl_eligible",
    decisions: Path | None = None,
) -> PlanningRun:
    if test_filter not in ("irl_eligible", "all"):
        raise ConfigError(f"test_filter {test_filter!r} is not irl_eligible or all")
    train_split, test_split = CacheSplit(folder, "train"), CacheSplit(folder, "test")
    train_rows = decision_rows(train_split, decisions, eligible_only=True)[:max_windows]
    test_rows = decision_rows(test_split, decisions, test_filter == "irl_eligible")
    test_rows = test_rows[:max_windows]
    start = time.perf_counter()
    train = score_windows(train_split, train_rows, predictor)
    test = score_windows(test_split, test_rows, predictor)
    per_window = (time.perf_counter() - start) / (len(train) + len(test)) * 1000
    run = PlanningRun(train, test)
    run.timings_ms[f"features + predictions ({predictor.name}), per window"] = per_window
    for name, ranker in rankers.items():
        start = time.perf_counter()
        ranker.fit(train)
        run.timings_ms[f"fit {name} ({predictor.name})"] = (time.perf_counter() - start) * 1000
        run.metrics[name] = ranking_metrics(ranker.scores(test), test)
    return run
