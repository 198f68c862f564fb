"""The planted cost comes back, checked against the world's truth the fits never see: the
world's own decisions (stage a) and the whole pipeline with logged futures (stage b) on a
small world; and the end-point label is mostly the AV's draw.

A 40-scenario world holds ~160 decisions, too few for the issue's targets: the acceleration
and jerk weights, whose features correlate 0.86 within a decision, trade places at this
size. The thresholds below are what such a world reaches with margin; ``evaluate.py
report=recovery`` measures the targets on worlds large enough for them (README).
"""

from __future__ import annotations

import numpy as np
import pytest

from cpbp.planning.predictors import LoggedFuturePredictor
from cpbp.planning.rankers import MaxEntCost
from cpbp.planning.recovery import pipeline_stage, planted_weights_of, world_stage
from womd_tools.cache.store import cache_dir
from womd_tools.cli.main import main

SCENARIOS = 40


@pytest.fixture(scope="module")
def world_cache(tmp_path_factory):
    root = tmp_path_factory.mktemp("recovery")
    world = root / "world"
    args = [f"num_scenarios={SCENARIOS}", "duration_s=20", "seed=21", "scenarios_per_shard=20"]
    assert main(["synth", f"out={world}", *args, "progress=false", "executor=process"]) == 0
    stages = "+stages=[windows,maps,cache]"
    prep = ["stage=windows", stages, f"input={world}", f"out={root}", "progress=false"]
    assert main([*prep, "executor=process"]) == 0
    return world, cache_dir(root, None)


def _ranker():
    return MaxEntCost(steps=2000, lr=5e-2, decay_every=400, weight_decay=0.0)


def test_stage_a_recovers_the_planted_weights_from_the_worlds_decisions(world_cache):
    world, _ = world_cache
    result = world_stage(world, _ranker())
    assert result.fit_decisions >= 100
    assert result.cosine >= 0.8, result
    assert result.signs_right, result.weights
    # The learned weights rank the held-out choices about as well as the planted ones.
    assert result.top3_learned >= result.top3_planted - 0.1, result


def test_stage_b_recovers_them_through_the_pipeline_and_labels_are_draws(world_cache):
    world, folder = world_cache
    result = pipeline_stage("b", folder, world, LoggedFuturePredictor(), _ranker(), 5000)
    assert result.extra["label_is_draw"] >= 0.7, result.extra
    assert result.cosine >= 0.6, result
    learned = np.array(list(result.weights.values()))
    planted = planted_weights_of(world)
    # The weights that carry most of the cost come out with the planted signs (travel
    # efficiency came out negative through the pipeline before the observation model).
    big = planted >= 2.0
    assert (np.sign(learned[big]) == 1).all(), result.weights
    assert result.top3_learned >= result.top3_planted - 0.1, result
