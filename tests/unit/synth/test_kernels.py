"""The compiled pairwise searches of the traffic step equal, bit for bit, the numpy
expressions they replaced (written out here as the reference), on random batches with ties,
inactive agents, straddled lanes and routes agents are not on."""

from __future__ import annotations

import numpy as np
import pytest

from womd_tools.synth import kernels


def _nearby_reference(xy, heading, d_rate, active, length, width, anticipation_s, lane_width):
    rel = xy[:, None, :, :] - xy[:, :, None, :]
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    lon = rel[..., 0] * c + rel[..., 1] * s
    lat = -rel[..., 0] * s + rel[..., 1] * c
    half = (width[:, None] + width[None, :]) / 2 + 0.5
    gap = lon - (length[:, None] + length[None, :]) / 2
    lat_rate = d_rate[:, None, :] - d_rate[:, :, None]
    coming = np.abs(lat + lat_rate * anticipation_s) < half
    overlapping = (np.abs(lat) < half) | (coming & (np.abs(lat) < half + lane_width))
    not_self = ~np.eye(xy.shape[1], dtype=bool)[None]
    ahead = active[:, None, :] & not_self & (lon > 0) & (gap < 15.0) & overlapping
    gap = np.where(ahead, gap, np.inf)
    j = np.argmin(gap, axis=-1)
    return np.take_along_axis(gap, j[..., None], -1)[..., 0], j


def _leaders_reference(s, length_rows, rows, routes, offset, occ, length, active, lookahead):
    primary, s_p, secondary, s_s = occ
    r = routes[:, :, None]
    pos = offset[r, primary[:, None, :]] + s_p[:, None, :]
    pos_s = offset[r, np.maximum(secondary, 0)[:, None, :]] + s_s[:, None, :]
    pos_s = np.where((secondary >= 0)[:, None, :], pos_s, np.nan)
    pos = np.fmin(pos, pos_s)
    not_self = rows[:, None] != np.arange(length.shape[0])[None, :]
    gap = pos - s[..., None] - (length_rows[:, None] + length[None, :]) / 2
    ahead = active[:, None, :] & not_self & (pos > s[..., None]) & (gap < lookahead)
    gap = np.where(ahead, gap, np.inf)
    j = np.argmin(gap, axis=-1)
    return np.take_along_axis(gap, j[..., None], axis=-1)[..., 0], j, pos


@pytest.mark.parametrize("seed", range(6))
def test_nearby_in_front_equals_numpy(seed):
    rng = np.random.default_rng(seed)
    m, a = 4, 25
    xy = rng.uniform(-30, 30, (m, a, 2)).round(0)  # whole metres: ties in the gaps
    heading = rng.uniform(-np.pi, np.pi, (m, a))
    d_rate = rng.normal(0, 0.5, (m, a))
    active = rng.random((m, a)) < 0.8
    length, width = rng.uniform(1.6, 11, a), rng.uniform(0.6, 2.5, a)
    want = _nearby_reference(xy, heading, d_rate, active, length, width, 1.5, 3.5)
    got = kernels.nearby_in_front(
        xy, np.cos(heading), np.sin(heading), d_rate, active, length, width, 1.5, 3.5
    )
    assert np.array_equal(got[0], want[0])
    assert np.array_equal(got[1], want[1])
    assert np.isfinite(want[0]).any()
    assert np.isinf(want[0]).any()


@pytest.mark.parametrize("seed", range(6))
def test_leaders_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    m, a, routes_count, lanes = 3, 20, 5, 8
    offset = np.where(
        rng.random((routes_count, lanes)) < 0.6,
        rng.uniform(0, 200, (routes_count, lanes)).round(0),
        np.nan,
    )
    primary = rng.integers(0, lanes, (m, a))
    secondary = np.where(rng.random((m, a)) < 0.3, rng.integers(0, lanes, (m, a)), -1)
    s_p, s_s = rng.uniform(0, 60, (m, a)).round(0), rng.uniform(0, 60, (m, a)).round(0)
    occ = (primary, s_p, secondary, s_s)
    length = rng.uniform(1.6, 11, a)
    active = rng.random((m, a)) < 0.8
    for rows in (np.arange(a), np.array([3, 7, 11])):
        routes = rng.integers(0, routes_count, (m, len(rows)))
        s = rng.uniform(0, 200, (m, len(rows))).round(0)
        args = (s, length[rows], rows, routes, offset)
        want = _leaders_reference(*args, occ, length, active, 150.0)
        got = kernels.leaders(*args, *occ, length, active, 150.0)
        assert np.array_equal(got[0], want[0])
        assert np.array_equal(got[1], want[1])
        assert np.array_equal(got[2], want[2], equal_nan=True)
