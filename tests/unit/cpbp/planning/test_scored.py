"""The planning metrics on hand-made windows whose answers are known, and the rankers'
behaviour that a wrong implementation would break."""

from __future__ import annotations

import numpy as np
import pytest

from cpbp.planning.scored import (
    ScoredWindows,
    longitudinal_intention,
    per_window_metrics,
    ranking_metrics,
)
from womd_tools.behaviour.features import feature_names
from womd_tools.stats import bootstrap_interval


def _windows() -> ScoredWindows:
    """Two windows of four proposals ending at x = 0, 10, 20, 30 (y = 0); the AV at 10 m/s;
    target speeds 0, 5, 10, 15 (decelerate, decelerate, keep, accelerate); proposal 3 of
    window 1 is a left lane change. The human ends at x = 19 (label 2) and x = 31 (label 3)."""
    ends = np.zeros((2, 4, 2))
    ends[..., 0] = [0, 10, 20, 30]
    lateral = np.zeros((2, 4), np.int64)
    lateral[1, 3] = 1
    return ScoredWindows(
        features=np.zeros((2, 4, len(feature_names()))),
        valid=np.ones((2, 4), bool),
        target_speed=np.tile([0.0, 5.0, 10.0, 15.0], (2, 1)),
        lateral=lateral,
        ends=ends,
        av_speed=np.array([10.0, 10.0]),
        av_length=np.full(2, 4.5),
        others=np.zeros((2, 1, 4)),
        others_alive=np.zeros((2, 1), bool),
        label=np.array([2, 3]),
        human_end=np.array([[19.0, 0.0], [31.0, 0.0]]),
        rows=np.arange(2),
        scenario=np.array(["a", "b"]),
    )


def test_intentions_use_the_keep_band():
    got = longitudinal_intention(np.array([[0.0, 9.5, 10.0, 10.9, 12.0]]), np.array([10.0]))
    np.testing.assert_array_equal(got, [[-1, 0, 0, 0, 1]])


def test_metrics_of_a_known_ranking():
    data = _windows()
    # Window 0 ranks 3, 1, 0 first (label 2 missed; nearest of those to x = 19 is x = 10 or
    # 30: 9 m... 30 is 11 m, 10 is 9 m); window 1 ranks 3 first (hit, 1 m).
    scores = np.array([[2.0, 3.0, 0.0, 4.0], [0.0, 1.0, 2.0, 3.0]])
    m = per_window_metrics(scores, data)
    np.testing.assert_allclose(m["top3_min_fde"], [9.0, 1.0])
    np.testing.assert_array_equal(m["top3_accuracy"], [0.0, 1.0])
    # Top of window 0 accelerates (15 m/s) where the label keeps speed: wrong; window 1 right.
    np.testing.assert_array_equal(m["longitudinal_accuracy"], [0.0, 1.0])
    # Both keep their lane in window 0; window 1's top is the lane change the label is.
    np.testing.assert_array_equal(m["lateral_accuracy"], [1.0, 1.0])
    np.testing.assert_array_equal(m["speed_bin_accuracy"], [0.0, 1.0])
    summary = ranking_metrics(scores, data)
    assert summary["top3_min_fde"] == pytest.approx(5.0)
    assert summary["top3_min_fde_low"] <= 5.0 <= summary["top3_min_fde_high"]


def test_the_bootstrap_resamples_whole_scenarios():
    # One scenario of many identical windows and one of a single different window: the
    # interval is that of two groups, not of 101 independent windows.
    values = np.array([0.0] * 100 + [1.0])
    groups = np.array(["a"] * 100 + ["b"])
    low, high = bootstrap_interval(values, groups, draws=2000)
    assert low == 0.0
    assert high > 0.009  # a draw of only "b" gives 1.0; of both about 0.0099
    _, high_same = bootstrap_interval(values, np.arange(101), draws=2000)
    assert high_same < 0.05
