"""One entry in the cost-feature registry is all a new feature takes: the world's AV, the
rankers, IRL, the stored decisions and the reports pick it up."""

from __future__ import annotations

import numpy as np
import pytest

from cpbp.evaluation.recovery import _per_seed
from cpbp.planning.irl import MaxEntIRL
from cpbp.planning.rankers import ManualCost, PlantedCost
from cpbp.planning.recovery import StageResult
from womd_tools.behaviour.features import (
    CostFeature,
    Interaction,
    Plans,
    Traffic,
    feature_names,
    features,
    registered,
)
from womd_tools.synth.world import WorldConfig, simulate


def final_speed(c: Interaction) -> np.ndarray:
    end: np.ndarray = c.plans.speed[..., -1] / 10.0
    return end


EXTRA = CostFeature("final_speed", final_speed, "vT", manual_weight=0.25, planted_weight=-0.5)


def _one_plan(speed: float) -> tuple[Plans, Traffic]:
    t = np.arange(1, 51) * 0.1
    xy = np.stack([speed * t, np.zeros_like(t)], -1)[None, None]
    plans = Plans.driven(
        xy, np.zeros((1, 1, 50)), np.full((1, 1, 50), speed), np.array([[4.0, 2.0]])
    )
    nobody = Traffic(
        xy=np.zeros((1, 1, 0, 50, 2)),
        heading=np.zeros((1, 1, 0, 50)),
        valid=np.zeros((1, 1, 0, 50), bool),
        size=np.zeros((1, 0, 2)),
        probability=np.ones((1, 1)),
    )
    return plans, nobody


def test_a_registered_feature_reaches_every_reader():
    before = feature_names()
    with registered(EXTRA):
        assert feature_names() == (*before, "final_speed")
        plans, nobody = _one_plan(7.0)
        f = features(plans, nobody)
        assert f.shape == (1, 1, len(before) + 1)
        assert f[0, 0, -1] == pytest.approx(0.7)
        assert features(plans, nobody, names=["final_speed"])[0, 0, 0] == pytest.approx(0.7)

        assert WorldConfig().weights["final_speed"] == -0.5
        assert ManualCost().named_weights()["final_speed"] == 0.25
        assert MaxEntIRL().weights.shape == (len(before) + 1,)

        recording = simulate(0, "registry", "straight", 3, WorldConfig(duration_s=9.1))
        assert recording.decisions
        assert all(np.shape(d["features"])[-1] == len(before) + 1 for d in recording.decisions)

        planted = WorldConfig().weight_vector
        result = StageResult(
            stage="a",
            fit_decisions=1,
            test_decisions=1,
            weights=dict(zip(feature_names(), planted.tolist(), strict=True)),
            cosine=1.0,
            cosine_merged=1.0,
            signs_right=True,
            top3_learned=1.0,
            top3_planted=1.0,
            top3_learned_interval=(1.0, 1.0),
            top3_planted_interval=(1.0, 1.0),
        )
        header = _per_seed({0: [result]}, planted)[0]
        assert "| vT |" in header
    assert feature_names() == before


def test_a_feature_is_registered_once():
    with registered(EXTRA), pytest.raises(ValueError, match="exists already"), registered(EXTRA):
        pass


def test_weights_name_every_feature_and_nothing_else():
    with pytest.raises(ValueError, match="unknown"):
        ManualCost({"speed_bonus": 1.0})
    with pytest.raises(ValueError, match="planted weights: unknown"):
        PlantedCost({"speed_bonus": 1.0})
    # The planted cost is the world's: its default weights are the world's default weights.
    assert PlantedCost().named_weights() == WorldConfig().weights
    assert PlantedCost({"safety": 5.0}).named_weights()["safety"] == 5.0
    with pytest.raises(ValueError, match="missing"):
        WorldConfig(weights={"safety": 1.0})
