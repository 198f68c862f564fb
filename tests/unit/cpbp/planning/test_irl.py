"""Max-ent IRL recovers the synthetic world's planted cost from its AV's decisions."""

from __future__ import annotations

import json

import numpy as np
import polars as pl

from cpbp.planning.irl import fit_weights
from womd_tools.behaviour.features import maxent_probabilities


def _decisions(world):
    table = pl.read_parquet(world / "av_decisions.parquet")
    features = np.asarray(table.get_column("features").to_list(), dtype=np.float64)
    valid = np.asarray(table.get_column("valid").to_list(), dtype=bool)
    return features, valid, table.get_column("choice").to_numpy()


def test_irl_recovers_the_planted_weights(synth_cache):
    world = synth_cache / "world"
    planted = np.array(
        list(json.loads((world / "world.json").read_text())["planted_weights"].values())
    )
    features, valid, choice = _decisions(world)
    # The world's own draws, plus more draws by the same rule over the same proposals: the
    # estimator must find the rule's weights from the real feature distribution.
    rng = np.random.default_rng(0)
    probabilities = maxent_probabilities(features @ planted, valid)
    draws = [choice] + [
        np.array([rng.choice(len(p), p=p) for p in probabilities]) for _ in range(40)
    ]
    labels = np.concatenate(draws)
    repeat = len(draws)
    learned = fit_weights(
        np.tile(features, (repeat, 1, 1)),
        np.tile(valid, (repeat, 1)),
        labels,
        steps=500,
        weight_decay=0.0,
    )
    cosine = learned @ planted / (np.linalg.norm(learned) * np.linalg.norm(planted))
    assert cosine > 0.9, (learned.round(2), planted)
    # The features that vary over proposals most (efficiency, accelerations) come out
    # with the planted signs.
    assert (np.sign(learned[:4]) == np.sign(planted[:4])).all(), learned
