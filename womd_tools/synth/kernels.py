"""The traffic and pedestrian step's hot loops, compiled: the searches over pairs of agents
(the nearest agent right in front, the leaders along a route, priority traffic at
conflicts), lane occupancy, crosswalk checks and poses along routes. In numpy each is a
dozen ``(M, A, A)`` temporaries or small calls per step; compiled, one pass.

Each kernel computes exactly the float operations of the numpy expressions it replaces (the
same products and sums in the same order, no fused multiply-add, no fast-math; the
trigonometry stays numpy's), and keeps the first of equal minima as ``argmin`` does, so the
world's bytes do not change (``tests/unit/synth/test_kernels.py`` checks each against its
numpy expression). Compiled on first use and cached beside the module (``numba``'s
``cache=True``; a read-only install caches in the user's cache folder)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def nearby_in_front(
    xy: np.ndarray,  # (M, A, 2) positions
    cos_h: np.ndarray,  # (M, A)
    sin_h: np.ndarray,
    d_rate: np.ndarray,  # (M, A) lateral rates
    active: np.ndarray,  # (M, A)
    length: np.ndarray,  # (A,)
    width: np.ndarray,  # (A,)
    anticipation_s: float,
    lane_width: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per agent the gap to the nearest agent within 15 m ahead whose body overlaps its path
    laterally or will within ``anticipation_s`` (inf if none) and that agent (0 if none)."""
    m, a = active.shape
    best = np.full((m, a), np.inf)
    index = np.zeros((m, a), np.int64)
    for k in range(m):
        for i in range(a):
            c, s = cos_h[k, i], sin_h[k, i]
            for j in range(a):
                if j == i or not active[k, j]:
                    continue
                rx = xy[k, j, 0] - xy[k, i, 0]
                ry = xy[k, j, 1] - xy[k, i, 1]
                lon = rx * c + ry * s
                if not lon > 0:
                    continue
                gap = lon - (length[i] + length[j]) / 2
                if not gap < 15.0:
                    continue
                lat = -rx * s + ry * c
                half = (width[i] + width[j]) / 2 + 0.5
                lat_rate = d_rate[k, j] - d_rate[k, i]
                coming = abs(lat + lat_rate * anticipation_s) < half
                overlapping = abs(lat) < half or (coming and abs(lat) < half + lane_width)
                if overlapping and gap < best[k, i]:
                    best[k, i], index[k, i] = gap, j
    return best, index


@njit(cache=True)
def leaders(
    s: np.ndarray,  # (M, R) the rows' arcs along their routes
    length_rows: np.ndarray,  # (R,)
    rows: np.ndarray,  # (R,) the rows' agent indices (an agent never leads itself)
    route: np.ndarray,  # (M, R) the route each row looks along
    offset: np.ndarray,  # (routes, lanes) a lane's start along a route, NaN off it
    primary: np.ndarray,  # (M, A) occupancy: the lane each agent is in, its arc there
    s_primary: np.ndarray,
    secondary: np.ndarray,  # (M, A) the lane it straddles into (-1 none), its arc there
    s_secondary: np.ndarray,
    length: np.ndarray,  # (A,)
    active: np.ndarray,  # (M, A)
    lookahead_m: float,
    keep_positions: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row the gap to the nearest agent ahead along its route (inf if none), that
    agent (0 if none), and, with ``keep_positions``, every agent's arc along the row's
    route ``(M, R, A)`` (NaN off it; else ``(M, R, 0)``): the nearer of the two lanes it
    occupies."""
    m, r_count = s.shape
    a = length.shape[0]
    best = np.full((m, r_count), np.inf)
    index = np.zeros((m, r_count), np.int64)
    pos = np.empty((m, r_count, a if keep_positions else 0))
    for k in range(m):
        for i in range(r_count):
            r = route[k, i]
            for j in range(a):
                p = offset[r, primary[k, j]] + s_primary[k, j]
                if secondary[k, j] >= 0:
                    q = offset[r, secondary[k, j]] + s_secondary[k, j]
                    if math.isnan(p) or (not math.isnan(q) and q < p):
                        p = q
                if keep_positions:
                    pos[k, i, j] = p
                if j == rows[i] or not active[k, j] or not p > s[k, i]:
                    continue
                gap = p - s[k, i] - (length_rows[i] + length[j]) / 2
                if gap < lookahead_m and gap < best[k, i]:
                    best[k, i], index[k, i] = gap, j
    return best, index, pos


@njit(cache=True)
def crossings_blocked(
    progress: np.ndarray,  # (M, P) the pedestrians' progress along their crossings
    started_at: np.ndarray,  # (M, P)
    finished_at: np.ndarray,  # (M, P)
    start: np.ndarray,  # (P, 2) where each crossing begins and ends
    end: np.ndarray,
    speed: np.ndarray,  # (P,)
    length: np.ndarray,  # (P,) each crossing's length
    walkway: np.ndarray,  # (P,)
    point: np.ndarray,  # (E, 2) where lanes cross walkways
    point_walkway: np.ndarray,  # (E,)
    radius_m: float,
    anticipation_s: float,
) -> np.ndarray:
    """``(M, E)``: a pedestrian who has started is within ``radius_m`` of the crossing point
    now or will be within ``anticipation_s`` (the segment it walks next)."""
    m, p = progress.shape
    out = np.zeros((m, point.shape[0]), np.bool_)
    for k in range(m):
        for i in range(p):
            if not (math.isfinite(started_at[k, i]) and not math.isfinite(finished_at[k, i])):
                continue
            ahead = min(progress[k, i] + speed[i] * anticipation_s / max(length[i], 1e-6), 1.0)
            ax = start[i, 0] + progress[k, i] * (end[i, 0] - start[i, 0])
            ay = start[i, 1] + progress[k, i] * (end[i, 1] - start[i, 1])
            sx = start[i, 0] + ahead * (end[i, 0] - start[i, 0]) - ax
            sy = start[i, 1] + ahead * (end[i, 1] - start[i, 1]) - ay
            for e in range(point.shape[0]):
                if walkway[i] != point_walkway[e]:
                    continue
                rx, ry = point[e, 0] - ax, point[e, 1] - ay
                along = (rx * sx + ry * sy) / max(sx * sx + sy * sy, 1e-9)
                along = min(max(along, 0.0), 1.0)
                dx = ax + along * sx - point[e, 0]
                dy = ay + along * sy - point[e, 1]
                if math.sqrt(dx * dx + dy * dy) < radius_m:
                    out[k, e] = True
    return out


@njit(cache=True)
def crossing_threats(
    s: np.ndarray,  # (M, A) the vehicles' arcs along their routes
    v: np.ndarray,  # (M, A)
    route: np.ndarray,  # (M, A)
    active: np.ndarray,  # (M, A)
    length: np.ndarray,  # (A,)
    offset: np.ndarray,  # (routes, lanes) a lane's start along a route, NaN off it
    lane: np.ndarray,  # (E,) the crossings' lanes
    arc: np.ndarray,  # (E,) and arcs along them
    gap_s: float,
    yield_decel: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(M, E)`` per crossing: a vehicle is on it or due within ``gap_s`` (a pedestrian's
    gap is missing), and one is on it or due and cannot stop (even a bold walker waits)."""
    m, a = s.shape
    e_count = lane.shape[0]
    gap_missing = np.zeros((m, e_count), np.bool_)
    hard = np.zeros((m, e_count), np.bool_)
    for k in range(m):
        for j in range(a):
            if not active[k, j]:
                continue
            front = s[k, j] + length[j] / 2
            speed = max(v[k, j], 0.1)
            for e in range(e_count):
                distance = offset[route[k, j], lane[e]] + arc[e] - front
                on_it = distance < 0 and distance > -(length[j] + 1.0)
                coming = distance >= 0 and distance < 60.0 and distance / speed < gap_s
                cannot_stop = distance < v[k, j] * v[k, j] / (2 * yield_decel) + 2.0
                if on_it or coming:
                    gap_missing[k, e] = True
                if on_it or (coming and cannot_stop):
                    hard[k, e] = True
    return gap_missing, hard


@njit(cache=True)
def occupancy(
    route: np.ndarray,  # (M, A)
    s: np.ndarray,  # (M, A) arcs along the routes
    d: np.ndarray,  # (M, A) lateral offsets
    lanes: np.ndarray,  # (R, Q) each route's lanes
    lane_start: np.ndarray,  # (R, Q) where each starts along it, +inf padding
    left: np.ndarray,  # (L,) neighbour lanes, -1 none
    right: np.ndarray,
    lane_length: np.ndarray,  # (L,)
    lane_width: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per agent the lane it is in and, while straddling a lane line, the other one, with
    its arc within each (``-1`` none)."""
    m, a = s.shape
    primary = np.empty((m, a), np.int64)
    secondary = np.empty((m, a), np.int64)
    s_primary = np.empty((m, a))
    s_secondary = np.empty((m, a))
    for k in range(m):
        for i in range(a):
            r = route[k, i]
            count = 0
            for q in range(lane_start.shape[1]):
                if lane_start[r, q] <= s[k, i]:
                    count += 1
            q = max(count - 1, 0)
            lane = lanes[r, q]
            s_in = s[k, i] - lane_start[r, q]
            shift = np.int64(np.rint(d[k, i] / lane_width))
            here = lane
            if shift >= 1:
                here = left[lane]
            if shift <= -1:
                here = right[lane]
            if here < 0:
                here = lane
            residual = d[k, i] - shift * lane_width
            other = left[here] if residual > 0 else right[here]
            beside = other if abs(residual) > lane_width / 2 - 1.0 else -1
            base = max(lane_length[lane], 1e-6)
            primary[k, i], secondary[k, i] = here, beside
            s_primary[k, i] = s_in * (lane_length[here] / base)
            s_secondary[k, i] = s_in * (lane_length[max(beside, 0)] / base)
    return primary, s_primary, secondary, s_secondary


@njit(cache=True)
def conflict_stops(
    route: np.ndarray,  # (M, A)
    s: np.ndarray,  # (M, A)
    v: np.ndarray,  # (M, A)
    active: np.ndarray,  # (M, A)
    front: np.ndarray,  # (M, A) arcs of the agents' fronts
    length: np.ndarray,  # (A,)
    max_accel: np.ndarray,  # (A,)
    offset: np.ndarray,  # (routes, lanes) a lane's start along a route, NaN off it
    lane_y: np.ndarray,  # (C,) each conflict's yielding lane and arc, priority lane and arc
    arc_y: np.ndarray,
    lane_p: np.ndarray,
    arc_p: np.ndarray,
    gap_s: float,
    lookahead_m: float,
) -> tuple[np.ndarray, bool]:
    """``(M, A, C)`` distance ahead at which a yielding agent waits for priority traffic
    (inf where it need not), and whether anybody approaches a conflict at all."""
    m, a = s.shape
    c_count = lane_y.shape[0]
    stop_at = np.full((m, a, c_count), np.inf)
    anybody = False
    for k in range(m):
        for i in range(a):
            if not active[k, i]:
                continue
            for c in range(c_count):
                dist_i = offset[route[k, i], lane_y[c]] + arc_y[c] - front[k, i]
                if not (dist_i > 0.5 and dist_i < 80.0):
                    continue
                anybody = True
                # The yielding vehicle needs the time to clear the conflict (its length and
                # a margin beyond it) at its own acceleration, not just the time to reach it.
                v_i, a_i = v[k, i], max_accel[i]
                clear = dist_i + length[i] + 2.0
                t_i = (math.sqrt(v_i * v_i + 2 * a_i * clear) - v_i) / a_i
                for j in range(a):
                    if j == i or not active[k, j]:
                        continue
                    dist_j = offset[route[k, j], lane_p[c]] + arc_p[c] - s[k, j]
                    t_j = dist_j / max(v[k, j], 1.0)
                    if (
                        dist_j > -(length[j] / 2 + 2.0)
                        and dist_j < lookahead_m
                        and t_j < t_i + gap_s
                    ):
                        stop_at[k, i, c] = dist_i - 1.0
                        break
    return stop_at, anybody


@njit(cache=True)
def along_routes(
    xy: np.ndarray,  # (R, P, 2) every route's points, ``spacing`` apart
    heading: np.ndarray,  # (R, P)
    route: np.ndarray,  # (N,)
    s: np.ndarray,  # (N,) arcs along them
    spacing: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The points and path headings at arcs ``s`` along ``route``, interpolated linearly
    between the two points around each (held at the ends)."""
    n = s.shape[0]
    last = xy.shape[1] - 1.001
    base = np.empty((n, 2))
    h = np.empty(n)
    for k in range(n):
        r = route[k]
        u = min(max(s[k] / spacing, 0.0), last)
        i = math.floor(u)
        t = u - i
        base[k, 0] = xy[r, i, 0] * (1 - t) + xy[r, i + 1, 0] * t
        base[k, 1] = xy[r, i, 1] * (1 - t) + xy[r, i + 1, 1] * t
        h[k] = heading[r, i] * (1 - t) + heading[r, i + 1] * t
    return base, h
