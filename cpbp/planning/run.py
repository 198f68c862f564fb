"""One planning run: a predictor's features of the IRL windows and the test windows (computed
once), each ranker fitted on the former and scored on the latter.

``train.py model=irl`` runs it with one ranker; ``evaluate.py report=planning`` with every
ranker, once per prediction model. IRL windows are the train split's ``irl_eligible`` rows;
test windows are the test split's ``irl_eligible`` rows too (the paper evaluates on windows
filtered like the training ones: the AV at 3 m/s or more, a share of the windows without a
possible lane change dropped), or all of its rows with ``test_filter="all"``; at most
``max_windows`` of each.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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


def irl_rows(split: CacheSplit, max_windows: int) -> np.ndarray:
    rows: np.ndarray = np.flatnonzero(split.array("irl_eligible"))[:max_windows]
    if len(rows) == 0:
        raise InputError(f"{split.store.folder}: no irl_eligible windows in split {split.split}")
    return rows


def run_planning(
    folder: Path,
    predictor: Predictor,
    rankers: Mapping[str, Ranker],
    max_windows: int,
    test_filter: str = "irl_eligible",
) -> PlanningRun:
    if test_filter not in ("irl_eligible", "all"):
        raise ConfigError(f"test_filter {test_filter!r} is not irl_eligible or all")
    train_split, test_split = CacheSplit(folder, "train"), CacheSplit(folder, "test")
    if test_filter == "all":
        test_rows = np.arange(min(len(test_split), max_windows))
    else:
        test_rows = irl_rows(test_split, max_windows)
    start = time.perf_counter()
    train = score_windows(train_split, irl_rows(train_split, max_windows), predictor)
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
