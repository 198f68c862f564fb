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
    coming = np.abs(lat + lat_rate * anticipation_s[None, :, None]) < half
    overlapping = (np.abs(lat) < half) | (coming & (np.abs(lat) < half + lane_width))
    not_self = ~np.eye(xy.shape[1], dtype=bool)[None]
    ahead = active[:, None, :] & not_self & (lon > 0) & (gap < 15.0) & overlapping
    gap = np.where(ahead, gap, np.inf)
    j = np.argmin(gap, axis=-1)
    return np.take_along_axis(gap, j[..., None], -1)[..., 0], j


def _leaders_reference(
    s, length_rows, rows, routes, offset, occ, length, active, lookahead, lets_in
):
    primary, s_p, secondary, s_s = occ
    r = routes[:, :, None]
    pos = offset[r, primary[:, None, :]] + s_p[:, None, :]
    pos_s = offset[r, np.maximum(secondary, 0)[:, None, :]] + s_s[:, None, :]
    # a straddler counts in its second lane only for rows that let others in
    straddles = (secondary >= 0)[:, None, :] & lets_in[rows][None, :, None]
    pos_s = np.where(straddles, pos_s, np.nan)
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
    anticipation = rng.choice([0.0, 1.5, 2.5], a)  # each driver its own
    want = _nearby_reference(xy, heading, d_rate, active, length, width, anticipation, 3.5)
    got = kernels.nearby_in_front(
        xy, np.cos(heading), np.sin(heading), d_rate, active, length, width, anticipation, 3.5
    )
    assert np.array_equal(got[0], want[0])
    assert np.array_equal(got[1], want[1])
    assert np.isfinite(want[0]).any()
    assert np.isinf(want[0]).any()


def _closing_reference(xy, heading, d_rate, active, lets_in, lane_width):
    rel = xy[:, None, :, :] - xy[:, :, None, :]
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    lon = rel[..., 0] * c + rel[..., 1] * s
    lat = -rel[..., 0] * s + rel[..., 1] * c
    lat_rate = d_rate[:, None, :] - d_rate[:, :, None]
    not_self = ~np.eye(xy.shape[1], dtype=bool)[None]
    beside = (np.abs(lat) >= lane_width / 2) & (np.abs(lat) <= 1.5 * lane_width)
    towards = (lat * lat_rate < 0) & (np.abs(lat_rate) > 0.2)
    ahead = (lon > 0) & (lon < kernels.CLOSING_RANGE_M)
    seen = active[:, None, :] & not_self & ahead & beside & towards
    return seen.any(axis=-1) & active & ~lets_in[None, :]


@pytest.mark.parametrize("seed", range(4))
def test_closing_in_equals_numpy(seed):
    rng = np.random.default_rng(seed)
    m, a = 4, 25
    xy = rng.uniform(-30, 30, (m, a, 2))
    heading = rng.uniform(-np.pi, np.pi, (m, a))
    d_rate = rng.normal(0, 0.5, (m, a))
    active, lets_in = rng.random((m, a)) < 0.8, rng.random(a) < 0.5
    want = _closing_reference(xy, heading, d_rate, active, lets_in, 3.5)
    got = kernels.closing_in(xy, np.cos(heading), np.sin(heading), d_rate, active, lets_in, 3.5)
    assert np.array_equal(got, want)
    assert want.any()
    assert not want.all()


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
    lets_in = rng.random(a) < 0.7
    for rows in (np.arange(a), np.array([3, 7, 11])):
        routes = rng.integers(0, routes_count, (m, len(rows)))
        s = rng.uniform(0, 200, (m, len(rows))).round(0)
        args = (s, rows, routes, offset)
        want = _leaders_reference(
            s, length[rows], rows, routes, offset, occ, length, active, 150.0, lets_in
        )
        got = kernels.leaders(*args, *occ, length, active, 150.0, True, lets_in)
        assert np.array_equal(got[0], want[0])
        assert np.array_equal(got[1], want[1])
        assert np.array_equal(got[2], want[2], equal_nan=True)
        gap, j, none = kernels.leaders(*args, *occ, length, active, 150.0, False, lets_in)
        assert np.array_equal(gap, want[0])
        assert np.array_equal(j, want[1])
        assert none.shape == (*want[2].shape[:2], 0)


def _blocked_reference(
    progress,
    started_at,
    finished_at,
    start,
    end,
    speed,
    walkway,
    point,
    point_walkway,
    radius,
    anticipation,
):
    length = np.linalg.norm(end - start, axis=-1)
    walking = np.isfinite(started_at) & ~np.isfinite(finished_at)
    ahead = np.minimum(progress + speed * anticipation / np.maximum(length, 1e-6), 1.0)
    a = start + progress[..., None] * (end - start)
    b = start + ahead[..., None] * (end - start)
    seg = b - a
    rel = point[None, None] - a[:, :, None]
    along = np.clip(
        (rel * seg[:, :, None]).sum(-1) / np.maximum((seg**2).sum(-1), 1e-9)[..., None], 0.0, 1.0
    )
    nearest = a[:, :, None] + along[..., None] * seg[:, :, None]
    close = np.linalg.norm(nearest - point[None, None], axis=-1) < radius
    same = walkway[:, None] == point_walkway[None, :]
    return (close & same[None] & walking[..., None]).any(axis=1), length


def _threats_reference(s, v, route, active, length, offset, lane, arc, gap_s, decel):
    front = s + length / 2
    at = offset[route][..., lane] + arc
    distance = at - front[..., None]
    speed = np.maximum(v, 0.1)[..., None]
    on_it = (distance < 0) & (distance > -(length[:, None] + 1.0))
    coming = (distance >= 0) & (distance < 60.0) & (distance / speed < gap_s)
    cannot_stop = distance < v[..., None] ** 2 / (2 * decel) + 2.0
    act = active[..., None]
    return (act & (on_it | coming)).any(axis=1), (act & (on_it | (coming & cannot_stop))).any(1)


@pytest.mark.parametrize("seed", range(6))
def test_crossings_blocked_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    m, p, e = 3, 9, 5
    start, end = rng.uniform(-8, 8, (p, 2)), rng.uniform(-8, 8, (p, 2))
    end[0] = start[0]  # a crossing of no length
    progress = rng.uniform(0, 1, (m, p))
    started_at = np.where(rng.random((m, p)) < 0.7, rng.uniform(0, 5, (m, p)), np.inf)
    finished_at = np.where(rng.random((m, p)) < 0.2, 6.0, np.inf)
    speed, walkway = rng.uniform(1.1, 1.6, p), rng.integers(0, 2, p)
    point, point_walkway = rng.uniform(-8, 8, (e, 2)), rng.integers(0, 2, e)
    args = (progress, started_at, finished_at, start, end, speed)
    want, length = _blocked_reference(*args, walkway, point, point_walkway, 3.5, 4.0)
    got = kernels.crossings_blocked(*args, length, walkway, point, point_walkway, 3.5, 4.0)
    assert np.array_equal(got, want)
    assert want.any()
    assert not want.all()


@pytest.mark.parametrize("seed", range(6))
def test_crossing_threats_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    m, a, routes_count, lanes, e = 3, 40, 4, 6, 4  # dense: some crossing has a car due
    offset = np.where(
        rng.random((routes_count, lanes)) < 0.6, rng.uniform(0, 80, (routes_count, lanes)), np.nan
    )
    s, v = rng.uniform(0, 120, (m, a)), rng.uniform(0, 15, (m, a))
    route, active = rng.integers(0, routes_count, (m, a)), rng.random((m, a)) < 0.8
    length = rng.uniform(1.6, 11, a)
    lane, arc = rng.integers(0, lanes, e), rng.uniform(0, 20, e)
    args = (s, v, route, active, length, offset, lane, arc, 3.0, 4.0)
    want, got = _threats_reference(*args), kernels.crossing_threats(*args)
    assert np.array_equal(got[0], want[0])
    assert np.array_equal(got[1], want[1])


def _occupancy_reference(route, s, d, lanes, lane_start, left, right, lane_length, width):
    q = np.maximum((lane_start[route] <= s[..., None]).sum(axis=-1) - 1, 0)
    lane = np.take_along_axis(lanes[route], q[..., None], axis=-1)[..., 0]
    s_in = s - np.take_along_axis(lane_start[route], q[..., None], axis=-1)[..., 0]
    shift = np.rint(d / width).astype(np.int64)
    primary = np.where(shift >= 1, left[lane], lane)
    primary = np.where(shift <= -1, right[lane], primary)
    primary = np.where(primary < 0, lane, primary)
    residual = d - shift * width
    straddle = np.abs(residual) > width / 2 - 1.0
    secondary = np.where(straddle, np.where(residual > 0, left[primary], right[primary]), -1)
    ratio_p = lane_length[primary] / np.maximum(lane_length[lane], 1e-6)
    ratio_s = lane_length[np.maximum(secondary, 0)] / np.maximum(lane_length[lane], 1e-6)
    return primary, s_in * ratio_p, secondary, s_in * ratio_s


@pytest.mark.parametrize("seed", range(6))
def test_occupancy_equals_numpy(seed):
    rng = np.random.default_rng(seed)
    m, a, routes_count, q_max, lanes_count = 3, 20, 4, 3, 7
    lanes = rng.integers(0, lanes_count, (routes_count, q_max))
    lane_start = np.sort(rng.uniform(0, 100, (routes_count, q_max)), axis=1)
    lane_start[:, 0] = 0.0
    lane_start[0, -1] = np.inf  # a route of fewer lanes
    left = np.where(rng.random(lanes_count) < 0.6, rng.integers(0, lanes_count, lanes_count), -1)
    right = np.where(rng.random(lanes_count) < 0.6, rng.integers(0, lanes_count, lanes_count), -1)
    lane_length = rng.uniform(20, 120, lanes_count)
    route, s = rng.integers(0, routes_count, (m, a)), rng.uniform(0, 150, (m, a))
    d = rng.uniform(-5, 5, (m, a))
    d[0, :3] = [1.75, -1.75, 5.25]  # halfway between lanes: rint rounds half to even
    args = (route, s, d, lanes, lane_start, left, right, lane_length, 3.5)
    for got, want in zip(kernels.occupancy(*args), _occupancy_reference(*args), strict=True):
        assert np.array_equal(got, want)


def _conflicts_reference(route, s, v, active, front, length, max_accel, offset, conflicts, gap_s):
    lane_y, arc_y, lane_p, arc_p = conflicts
    off = offset[route]
    dist_i = off[..., lane_y] + arc_y - front[..., None]
    approaching = (dist_i > 0.5) & (dist_i < 80.0) & active[..., None]
    mm, ii, cc = np.nonzero(approaching)
    dist_j = off[mm, :, lane_p[cc]] + arc_p[cc, None] - s[mm]
    t_j = dist_j / np.maximum(v[mm], 1.0)
    v_i, a_i = v[mm, ii], max_accel[ii]
    clear = dist_i[mm, ii, cc] + length[ii] + 2.0
    t_i = (np.sqrt(v_i**2 + 2 * a_i * clear) - v_i) / a_i
    threat = (
        active[mm]
        & (dist_j > -(length[None, :] / 2 + 2.0))
        & (dist_j < 150.0)
        & (t_j < t_i[:, None] + gap_s[ii][:, None])
    )
    threat[np.arange(mm.size), ii] = False
    waiting = threat.any(axis=1)
    stop_at = np.full(dist_i.shape, np.inf)
    stop_at[mm[waiting], ii[waiting], cc[waiting]] = (
        dist_i[mm[waiting], ii[waiting], cc[waiting]] - 1.0
    )
    return stop_at, bool(mm.size)


@pytest.mark.parametrize("seed", range(6))
def test_conflict_stops_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    m, a, routes_count, lanes, c = 3, 30, 4, 6, 3
    offset = np.where(
        rng.random((routes_count, lanes)) < 0.7, rng.uniform(0, 60, (routes_count, lanes)), np.nan
    )
    route, active = rng.integers(0, routes_count, (m, a)), rng.random((m, a)) < 0.8
    s, v = rng.uniform(0, 80, (m, a)), rng.uniform(0, 15, (m, a))
    length, max_accel = rng.uniform(1.6, 11, a), rng.uniform(1.0, 2.0, a)
    front = s + length / 2
    conflicts = (
        rng.integers(0, lanes, c),
        rng.uniform(0, 30, c),
        rng.integers(0, lanes, c),
        rng.uniform(0, 30, c),
    )
    args = (route, s, v, active, front, length, max_accel, offset)
    gap_s = rng.choice([1.5, 3.0, 4.5], a)  # each driver its own
    want = _conflicts_reference(*args, conflicts, gap_s)
    got = kernels.conflict_stops(*args, *conflicts, gap_s, 150.0)
    assert np.array_equal(got[0], want[0])
    assert got[1] == want[1]
    assert np.isfinite(want[0]).any()


@pytest.mark.parametrize("seed", range(4))
def test_poses_equal_numpy(seed):
    rng = np.random.default_rng(seed)
    xy = np.cumsum(rng.uniform(0, 0.5, (3, 40, 2)), axis=1)
    heading = rng.uniform(-np.pi, np.pi, (3, 40))
    route, s = rng.integers(0, 3, (2, 25)), rng.uniform(-5, 30, (2, 25))  # beyond both ends
    d, d_rate, v = rng.normal(0, 2, (2, 25)), rng.normal(0, 1, (2, 25)), rng.uniform(-1, 9, (2, 25))
    u = np.clip(s / 0.5, 0, xy.shape[1] - 1.001)
    i = np.floor(u).astype(np.int64)
    t = u - i
    base = xy[route, i] * (1 - t)[..., None] + xy[route, i + 1] * t[..., None]
    h = heading[route, i] * (1 - t) + heading[route, i + 1] * t
    at = base + d[..., None] * np.stack([-np.sin(h), np.cos(h)], axis=-1)
    got = kernels.poses(xy, heading, route, s, d, d_rate, v, 0.5)
    assert np.array_equal(got[0], at)
    assert np.array_equal(got[1], h)
    # the body turned by the lateral motion (numpy's arctan2 may differ in the last bit)
    np.testing.assert_allclose(
        got[2], h + np.arctan2(d_rate, np.maximum(v, 0.1)), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("seed", range(6))
def test_nearest_waypoints_equal_numpy(seed):
    """The closed loop's projection on the AV's route, against numpy's norm and argmin; a
    line that doubles back, and points equally near two waypoints, on purpose."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 3 * np.pi, 300)
    line = np.stack([20 * np.cos(t), 10 * np.sin(t)], -1)  # comes back near itself
    points = rng.uniform(-25, 25, (400, 2))
    points[:5] = (line[10] + line[11]) / 2  # halfway between two waypoints
    first = int(rng.integers(0, 100))
    want = first + np.argmin(np.linalg.norm(points[:, None] - line[None, first:], axis=-1), axis=-1)
    np.testing.assert_array_equal(kernels.nearest_waypoints(points, line, first), want)
