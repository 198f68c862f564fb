"""Does the cost learned through the pipeline recover the synthetic world's planted cost?

Three stages, each closer to what a user runs, each against the planted weights (a truth the
fits never see):

a. **world** - the world's own records (``av_decisions.parquet``): the features the AV
   computed against its reactive rollouts, and the proposal it drew. Tests the estimator
   and the identifiability of the planted cost.
b. **oracle** - the pipeline: proposals from the cache, the other agents' logged futures
   as predictions (non-reactive), features, end-point labels of the decision windows.
c. **cmp** - the same with a trained early-fusion CMP network's predictions.

Each stage reports the learned weights, their cosine to the planted ones, whether every sign
is right, and the top-3 accuracy of the learned and of the planted weights on the same test
decisions (with scenario-bootstrap intervals). :func:`label_is_draw` measures how often the
pipeline's end-point label is the proposal the world's AV actually drew.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import polars as pl

from cpbp.data.cache import CacheSplit
from cpbp.planning.predictors import Predictor
from cpbp.planning.rankers import MaxEntCost, PlantedCost
from cpbp.planning.run import run_planning
from cpbp.planning.scored import ScoredWindows, per_window_metrics
from womd_tools.behaviour.features import feature_names, weights_in_order
from womd_tools.errors import InputError
from womd_tools.stats import bootstrap_interval
from womd_tools.synth.files import DECISIONS_FILE, WORLD_FILE


@dataclass
class StageResult:
    stage: str
    fit_decisions: int
    test_decisions: int
    weights: dict[str, float]
    cosine: float
    cosine_merged: float  # acceleration and jerk weights summed (see merged_cosine)
    signs_right: bool
    top3_learned: float
    top3_planted: float
    top3_learned_interval: tuple[float, float]
    top3_planted_interval: tuple[float, float]
    extra: dict[str, float] = field(default_factory=dict)


def planted_weights_of(world: Path) -> np.ndarray:
    path = world / WORLD_FILE
    if not path.is_file():
        raise InputError(f"{path}: missing; expected a womd-prep synth output folder")
    planted = json.loads(path.read_text())["planted_weights"]
    return weights_in_order(planted, f"{path}: planted_weights")


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def merged_cosine(a: np.ndarray, b: np.ndarray) -> float:
    """The cosine with the acceleration and jerk weights summed: their features correlate
    about 0.86 within a decision (both follow the speed change), so a few hundred decisions
    fix their sum far better than their split."""
    names = feature_names()
    acc, jerk = names.index("max_acceleration"), names.index("max_jerk")

    def merge(w: np.ndarray) -> np.ndarray:
        out = np.delete(w, jerk)
        out[acc] = w[acc] + w[jerk]
        return out

    return cosine(merge(a), merge(b))


def _top3(
    weights: np.ndarray, features: np.ndarray, valid: np.ndarray, label: np.ndarray
) -> np.ndarray:
    cost = np.where(valid, features @ weights, np.inf)
    top3 = np.argsort(cost, axis=1, kind="stable")[:, :3]
    hit: np.ndarray = (top3 == label[:, None]).any(axis=1).astype(float)
    return hit


def _result(
    stage: str,
    learned: np.ndarray,
    planted: np.ndarray,
    hits: tuple[np.ndarray, np.ndarray],
    groups: np.ndarray,
    fit_decisions: int,
) -> StageResult:
    learned_hits, planted_hits = hits
    return StageResult(
        stage=stage,
        fit_decisions=fit_decisions,
        test_decisions=len(learned_hits),
        weights=dict(zip(feature_names(), learned.round(4).tolist(), strict=True)),
        cosine=cosine(learned, planted),
        cosine_merged=merged_cosine(learned, planted),
        signs_right=bool((np.sign(learned) == np.sign(planted)).all()),
        top3_learned=float(learned_hits.mean()),
        top3_planted=float(planted_hits.mean()),
        top3_learned_interval=bootstrap_interval(learned_hits, groups),
        top3_planted_interval=bootstrap_interval(planted_hits, groups),
    )


def world_stage(world: Path, ranker: MaxEntCost, test_share: float = 0.2) -> StageResult:
    """Stage a: the ranker fitted on the world's own decisions at the windows' current
    steps (not the start-up decision at step 0); a share of the scenarios is held out for
    the top-3 accuracies."""
    path = world / DECISIONS_FILE
    if not path.is_file():
        raise InputError(f"{path}: missing; expected a womd-prep synth output folder")
    table = pl.read_parquet(path).filter(pl.col("step") > 0)
    features = np.asarray(table.get_column("features").to_list(), dtype=np.float64)
    valid = np.asarray(table.get_column("valid").to_list(), dtype=bool)
    choice = table.get_column("choice").to_numpy().astype(np.int64)
    scenario = table.get_column("scenario_id").to_numpy()
    # Held-out scenarios by a hash of their id: the same split whatever the world's size.
    held = np.array([int(s[:8], 16) / 16**8 < test_share for s in scenario])
    if held.all() or not held.any():
        raise InputError(f"{path}: too few scenarios to hold {test_share:.0%} of them out")
    planted = planted_weights_of(world)
    learned = ranker.fit_arrays(features[~held], valid[~held], choice[~held])
    test = features[held], valid[held], choice[held]
    hits = (_top3(learned, *test), _top3(planted, *test))
    return _result("a", learned, planted, hits, scenario[held], int((~held).sum()))


def pipeline_stage(
    name: str,
    folder: Path,
    world: Path,
    predictor: Predictor,
    ranker: MaxEntCost,
    max_windows: int,
) -> StageResult:
    """Stage b or c: a planning run (cache -> proposals -> ``predictor`` -> features ->
    end-point labels) on the decision windows; the learned cost against the planted one on
    the same scored test windows."""
    planted = planted_weights_of(world)
    run = run_planning(
        folder, predictor, {ranker.name: ranker}, max_windows, decisions=world / DECISIONS_FILE
    )
    test = run.test
    learned_scores = ranker.scores(test)
    planted_ranker = PlantedCost(dict(zip(feature_names(), planted.tolist(), strict=True)))
    hits = (
        per_window_metrics(learned_scores, test)["top3_accuracy"],
        per_window_metrics(planted_ranker.scores(test), test)["top3_accuracy"],
    )
    result = _result(name, ranker.weights, planted, hits, test.scenario, len(run.train))
    result.extra["label_is_draw"] = label_is_draw(run.train, folder, world)
    return result


def label_is_draw(scored: ScoredWindows, folder: Path, world: Path) -> float:
    """Share of scored train decision windows whose end-point label is the proposal the
    world's AV drew at that window's current step."""
    split = CacheSplit(folder, "train")
    keys, layout = split.store.keys(), split.layout
    table = pl.read_parquet(world / DECISIONS_FILE).select("scenario_id", "step", "choice")
    drawn = {(r["scenario_id"], r["step"]): r["choice"] for r in table.iter_rows(named=True)}
    same = [
        drawn[key] == label
        for row, label in zip(scored.rows.tolist(), scored.label.tolist(), strict=True)
        if (key := (keys[row][0], layout.current_step(keys[row][1]))) in drawn
    ]
    if not same:
        raise InputError(f"{folder}: no scored window matches a decision of {world}")
    return float(np.mean(same))
