"""Candidate routes as prediction frames: the agent's place on them, positions along them,
the constant-speed prior, the route label, and a fresh route-decoding network."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.models import baselines
from cpbp.models.cmp import CMP, CMPConfig, Prediction
from cpbp.models.objectives import MISS_THRESHOLD_M, targets, window_metrics
from cpbp.models.routes import along, candidate_routes, nearest_route, prior
from womd_tools.cache.layout import RouteChannel

TINY = {"dim": 32, "heads": 4, "ff": 64, "dropout": 0.0}


def _scene(agent_xy=(2.3, 0.6), heading=0.0, speed=4.0):
    """One agent beside a lane along y = 0 from x = 0, heading ``heading``."""
    points = 100
    routes = torch.zeros(1, 1, 1, points, len(RouteChannel))
    routes[..., RouteChannel.X] = torch.arange(points, dtype=torch.float32)
    valid = torch.ones(1, 1, 1, points, dtype=torch.bool)
    valid[..., 60:] = False  # the lane ends after 59 m
    now = torch.tensor(
        [[[*agent_xy, heading, speed * math.cos(heading), speed * math.sin(heading)]]]
    )
    return candidate_routes(routes, valid, now, torch.ones(1, 1, dtype=torch.bool), 1.0)


def test_the_agent_is_projected_onto_each_candidate():
    cand = _scene()
    assert cand.valid.tolist() == [[[True, True]]]  # the lane and the straight line
    assert cand.length.tolist() == [[[60, 100]]]
    assert cand.s0[0, 0, 0] == pytest.approx(2.3)
    assert cand.d0[0, 0, 0] == pytest.approx(0.6)  # left of the lane is positive
    assert cand.s0[0, 0, 1] == pytest.approx(0.0, abs=1e-6)
    assert cand.d0[0, 0, 1] == pytest.approx(0.0, abs=1e-6)


def test_positions_along_a_route_interpolate_and_go_on_past_its_end():
    cand = _scene()
    s = torch.tensor([10.5, 70.0])[None, None, None].expand(1, 1, 2, 2)
    d = torch.tensor([1.0, 0.0])[None, None, None].expand(1, 1, 2, 2)
    points, tangent = along(cand.points, cand.length, 1.0, s, d)
    np.testing.assert_allclose(points[0, 0, 0].numpy(), [[10.5, 1.0], [70.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(tangent[0, 0, 0].numpy(), [[1.0, 0.0], [1.0, 0.0]], atol=1e-6)


def test_the_prior_is_constant_speed_with_the_offset_decaying_onto_the_route():
    cand = _scene(speed=4.0)
    s, d = prior(cand, steps=50, time_step_s=0.1)
    assert s[0, 0, 0, -1] == pytest.approx(2.3 + 20.0)
    assert abs(float(d[0, 0, 0, -1])) < 0.6 * math.exp(-3)
    assert (d[0, 0, 1] == 0).all()  # on the straight line from the agent: no offset


def test_the_label_is_the_route_nearest_the_end_the_straight_line_only_clearly():
    cand = _scene(heading=0.3)  # the straight line climbs away from the lane
    on_lane = torch.tensor([[[30.0, 0.4]]])
    off_lane = torch.tensor([[[30.0, 9.0]]])
    yes = torch.ones(1, 1, dtype=torch.bool)
    assert nearest_route(cand, on_lane, yes).tolist() == [[0]]
    assert nearest_route(cand, off_lane, yes).tolist() == [[1]]
    assert nearest_route(cand, off_lane, ~yes).tolist() == [[-1]]


@pytest.fixture(scope="module")
def batch(synth_cache):
    split = CacheSplit(cache_dir(synth_cache), "train")
    return split.batch(np.arange(min(8, len(split))))


@pytest.mark.parametrize("prior", ["acceleration", "constant_speed"])
def test_a_fresh_route_network_is_its_physics_baseline(batch, prior):
    """The decoder's and the route scorer's output layers start at zero and the own lane
    has a head start: a fresh network predicts the baseline of its prior along the own
    lane, in every mode."""
    torch.manual_seed(0)
    net = CMP(CMPConfig(**TINY, fusion="early", prior=prior)).eval()
    with torch.no_grad():
        out = net(batch)
    accelerate = prior == "acceleration"
    expected = baselines.along_own_lane(batch, 50, 0.1, 1.0, accelerate=accelerate).mean
    alive = batch["agent_history_valid"][:, 1:, -1] & batch["agent_valid"][:, 1:]
    mask = alive[:, None, :, None, None].expand_as(out.mean)
    torch.testing.assert_close(
        out.mean[mask], expected.expand_as(out.mean)[mask], atol=2e-3, rtol=0
    )


def test_window_metrics_on_a_known_prediction(batch):
    target = targets(batch)
    truth = target.displacement
    # Mode 0 is the truth, mode 1 the truth shifted 3 m sideways; mode 1 scored higher.
    shifted = truth + torch.tensor([0.0, 3.0])
    mean = torch.stack([truth, shifted], dim=1)
    logits = torch.tensor([[0.0, 1.0]]).expand(len(truth), 2)
    metrics = window_metrics(Prediction(mean, torch.ones_like(mean), logits), target)
    has = ~metrics["ade"].isnan()
    assert has.any()
    torch.testing.assert_close(metrics["ade"][has], torch.full_like(metrics["ade"][has], 3.0))
    assert (metrics["min_ade"][has] == 0).all()
    assert (metrics["marginal_min_fde"][~metrics["marginal_min_fde"].isnan()] == 0).all()
    assert (metrics["miss_rate"][~metrics["miss_rate"].isnan()] == 0).all()
    spread = metrics["mode_spread"][~metrics["mode_spread"].isnan()]
    torch.testing.assert_close(spread, torch.full_like(spread, 3.0))
    assert (metrics["top_is_best"][has] == 0).all()  # the top mode is not the best one
    assert MISS_THRESHOLD_M == 2.0
