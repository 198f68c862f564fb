"""Proposals from the cache, predictions per variant, features, labels and the evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.models.cmp import CMP, CMPConfig
from cpbp.planning.evaluate import main as evaluate_main
from cpbp.planning.pipeline import labels, predictions, proposal_features, proposals


@pytest.fixture(scope="module")
def batch(synth_cache):
    split = CacheSplit(cache_dir(synth_cache), "train")
    return split.batch(np.arange(min(6, len(split))))


def test_proposals_start_at_the_av_and_follow_its_route(batch):
    plans = proposals(batch)
    b = batch["agent_history"].shape[0]
    assert plans.xy.shape == (b, 30, 50, 2)
    assert plans.valid[:, :10].all()  # keeping the lane is always possible
    first = np.linalg.norm(plans.xy[:, :, 0], axis=-1)
    speed = np.hypot(*batch["agent_history"][:, 0, -1, 3:5].numpy().T)
    assert (first <= speed[:, None] * 0.1 + 0.5).all()  # one step from the AV at the origin
    lane_change = batch["lane_change"].numpy()
    np.testing.assert_array_equal(plans.valid[:, 10:20].all(axis=1), lane_change[:, 0])


def test_labels_are_the_proposal_nearest_the_logged_end(batch):
    plans = proposals(batch)
    label = labels(batch, plans)
    end = batch["plan_target"].numpy()[:, -1, :2]
    distance = np.linalg.norm(plans.xy[:, :, -1] - end[:, None], axis=-1)
    distance[~plans.valid] = np.inf
    np.testing.assert_array_equal(label, distance.argmin(axis=1))
    assert plans.valid[np.arange(len(label)), label].all()


@pytest.mark.parametrize("kind", ["cmp", "noncond", "ctrv", "oracle"])
def test_features_for_every_prediction_variant(batch, kind):
    torch.manual_seed(0)
    fusion = "none" if kind == "noncond" else "early"
    net = CMP(CMPConfig(dim=32, heads=4, ff=64, fusion=fusion)).eval()
    plans = proposals(batch)
    predicted = predictions(batch, plans, kind, net)
    f = proposal_features(batch, plans, predicted)
    assert f.shape == (plans.xy.shape[0], 30, 7)
    assert np.isfinite(f).all()
    assert (f >= 0).all()
    if kind == "cmp":  # conditional predictions differ between proposals
        assert not np.allclose(predicted.xy[:, 0], predicted.xy[:, -1])


def test_the_evaluation_writes_its_report(synth_cache, tmp_path):
    out = tmp_path / "planning"
    assert evaluate_main(["--data", str(synth_cache), "--out", str(out), "--max-windows", "8"]) == 0
    report = (out / "planning.md").read_text()
    assert "| oracle | maxent |" in report
    assert "| ctrv | manual |" in report
    assert "| (none) | IDM + MOBIL |" in report
    assert "| oracle | NN classifier |" in report
    assert "| oracle | NN regressor |" in report
    assert (out / "by_prediction.png").is_file()
    assert (out / "by_cost.png").is_file()


@pytest.mark.parametrize(("prediction", "cost"), [("oracle", "maxent"), ("ctrv", "maxmargin")])
def test_train_py_model_irl_learns_weights_and_reports_metrics(
    synth_cache, tmp_path, prediction, cost
):
    import json
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from cpbp.training.run import train_irl

    conf = Path(__file__).resolve().parents[3] / "conf"
    with initialize_config_dir(str(conf), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                "model=irl",
                f"prediction={prediction}",
                f"cost={cost}",
                f"data.root={synth_cache}",
                "data.prepare=null",
                "model.steps=50",
            ],
        )
    result = train_irl(cfg, tmp_path)
    weights = json.loads((tmp_path / "weights.json").read_text())
    assert len(weights) == 7
    assert all(np.isfinite(v) for v in weights.values())
    assert 0.0 <= result["top3_accuracy"] <= 1.0
    assert json.loads((tmp_path / "metrics.json").read_text()) == result


def test_idm_mobil_ranks_valid_proposals_and_changes_lane_only_for_a_gain(batch):
    from cpbp.planning.baselines import idm_mobil_scores

    plans = proposals(batch)
    scores = idm_mobil_scores(batch, plans)
    best = scores.argmax(axis=1)
    assert plans.valid[np.arange(len(best)), best].all()
    # With an impossible threshold it never leaves its lane.
    keep = idm_mobil_scores(batch, plans, threshold=1e9).argmax(axis=1)
    assert (np.asarray(plans.lateral)[keep] == 0).all()
