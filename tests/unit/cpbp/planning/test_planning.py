"""Proposals from the cache, predictors, features, labels, rankers and the planning report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.models.cmp import CMP, CMPConfig
from cpbp.planning.pipeline import labels, proposal_features, proposals
from cpbp.planning.predictors import CMPPredictor, CTRVPredictor, LoggedFuturePredictor
from cpbp.planning.scored import score_windows
from womd_tools.behaviour.features import feature_names

CONF = Path(__file__).resolve().parents[4] / "conf"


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


def _tiny(fusion: str) -> CMP:
    """A tiny network whose reaction head is not zero, as a trained one's is not (a fresh
    one predicts alike under every plan, by design)."""
    torch.manual_seed(0)
    net = CMP(CMPConfig(dim=32, heads=4, ff=64, fusion=fusion)).eval()
    if net.fusion.uses_plan:
        torch.nn.init.normal_(net.reaction.steps_out.weight, std=0.1)
    return net


@pytest.mark.parametrize(
    "predictor",
    [
        pytest.param(lambda: CMPPredictor(network=_tiny("early")), id="cmp"),
        pytest.param(lambda: CMPPredictor(network=_tiny("none"), conditional=False), id="noncond"),
        pytest.param(CTRVPredictor, id="ctrv"),
        pytest.param(LoggedFuturePredictor, id="oracle"),
    ],
)
def test_features_for_every_predictor(batch, predictor):
    predictor = predictor()
    plans = proposals(batch)
    predicted = predictor.predict(batch, plans)
    f = proposal_features(batch, plans, predicted)
    assert f.shape == (plans.xy.shape[0], 30, len(feature_names()))
    assert np.isfinite(f).all()
    assert (f >= 0).all()
    if predictor.name == "cmp":  # conditional predictions differ between proposals
        assert not np.allclose(predicted.xy[:, 0], predicted.xy[:, -1])


def test_a_cmp_predictor_refuses_a_checkpoint_of_the_other_kind():
    from cpbp.models.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="fusion=none"):
        CMPPredictor(network=_tiny("early"), conditional=False)
    with pytest.raises(CheckpointError, match="plan-conditioned"):
        CMPPredictor(network=_tiny("none"), conditional=True)


def test_ctrv_keeps_a_straight_constant_speed_agent_on_its_line(batch):
    history = batch["agent_history"].clone()
    history[:, 1:, :, 2] = 0.0  # heading along x, no turn
    history[:, 1:, :, 3], history[:, 1:, :, 4] = 5.0, 0.0
    window = dict(batch, agent_history=history)
    predicted = CTRVPredictor().predict(window, proposals(window))
    start = history[:, 1:, -1, :2].numpy()
    np.testing.assert_allclose(predicted.xy[:, 0, 0, :, -1, 0], start[..., 0] + 25.0, atol=1e-6)
    np.testing.assert_allclose(predicted.xy[:, 0, 0, :, -1, 1], start[..., 1], atol=1e-6)


def test_idm_mobil_ranks_valid_proposals_and_changes_lane_only_for_a_gain(synth_cache):
    from cpbp.planning.rankers import IdmMobil

    split = CacheSplit(cache_dir(synth_cache), "train")
    data = score_windows(split, np.arange(min(12, len(split))), CTRVPredictor())
    best = IdmMobil().scores(data).argmax(axis=1)
    assert data.valid[np.arange(len(best)), best].all()
    # With an impossible threshold it never leaves its lane.
    keep = IdmMobil(threshold=1e9).scores(data).argmax(axis=1)
    assert (data.lateral[np.arange(len(keep)), keep] == 0).all()


def _compose(name: str, *overrides: str):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(name, overrides=list(overrides))


@pytest.mark.parametrize(("prediction", "ranker"), [("oracle", "maxent"), ("ctrv", "manual")])
def test_train_py_model_irl_fits_and_reports(synth_cache, tmp_path, prediction, ranker):
    from cpbp.tasks import learn_cost

    cfg = _compose(
        "train",
        "model=irl",
        f"prediction={prediction}",
        f"ranker={ranker}",
        f"data.root={synth_cache}",
        "data.prepare=null",
    )
    result = learn_cost(cfg, tmp_path)
    weights = json.loads((tmp_path / "weights.json").read_text())
    assert len(weights) == len(feature_names())
    assert all(np.isfinite(v) for v in weights.values())
    assert json.loads((tmp_path / "metrics.json").read_text()) == result


def test_the_planning_report_has_every_ranker(synth_cache, tmp_path):
    from cpbp.evaluation.planning import planning_report

    out = tmp_path / "planning"
    cfg = _compose(
        "evaluate",
        "report=planning",
        f"data.root={synth_cache}",
        "data.prepare=null",
        f"out={out}",
        "report.max_windows=8",
        "report.pictures=1",
    )
    report = planning_report(cfg).read_text()
    for row in (
        "| oracle | maxent |",
        "| ctrv | manual |",
        "| (none) | IDM + MOBIL |",
        "| oracle | NN classifier |",
        "| ctrv | NN regressor |",
    ):
        assert row in report
    assert report.count("IDM + MOBIL") == 1
    assert (out / "by_prediction.png").is_file()
    assert (out / "by_ranker.png").is_file()
    # The picture is of the first test window the report scored (filtered like the IRL ones).
    split = CacheSplit(cache_dir(synth_cache), "test")
    first = int(np.flatnonzero(split.array("irl_eligible"))[0])
    assert (out / f"proposals_{first}.png").is_file()


def test_structured_max_margin_learns_a_cost_that_is_not_zero(synth_cache):
    """A margin of 1 against near-duplicate proposals has the optimum w = 0 (it once learned
    |w| < 0.01); the loss-augmented margin must learn weights that rank better than chance."""
    from cpbp.planning.rankers import MaxMarginCost
    from cpbp.planning.scored import ranking_metrics

    split = CacheSplit(cache_dir(synth_cache), "train")
    rows = np.flatnonzero(split.array("irl_eligible"))
    data = score_windows(split, rows, LoggedFuturePredictor())
    ranker = MaxMarginCost(steps=300, weight_decay=1e-3)
    ranker.fit(data)
    assert np.linalg.norm(ranker.weights) > 0.3, ranker.weights
    chance = 3.0 / data.valid.sum(axis=1).mean()
    assert ranking_metrics(ranker.scores(data), data)["top3_accuracy"] > 1.5 * chance
