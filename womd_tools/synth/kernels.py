"""The synthetic world's step, compiled: the traffic (:mod:`womd_tools.synth.traffic` says
its rules), the pedestrians (:mod:`womd_tools.synth.pedestrians`) and the loop over steps
that the real world and every rollout under the AV's proposals run. In numpy each step was
some 150 small calls and a dozen ``(M, A, A)`` temporaries; compiled, it is a few passes
over the agents.

Everything that runs inside the compiled loop lives in this one module on purpose: numba's
cache is invalidated by the defining file only, so a compiled loop calling a kernel of
another file would go on running that kernel's old code after an edit. No fast-math and no
fused multiply-add, so that a world is the same on every run of one machine. Compiled on
first use and cached beside the module (``numba``'s ``cache=True``; a read-only install
caches in the user's cache folder). ``tests/unit/synth/test_kernels.py`` checks the pairwise
searches against numpy expressions written out as references."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from womd_tools.scenario.enums import SignalState
from womd_tools.synth.roads import LANE_WIDTH, SPACING
from womd_tools.synth.state import State, WalkerState

LANE_CHANGE_S = 4.0  # at LANE_CHANGE_SPEED or faster; longer when slower
LANE_CHANGE_SPEED = 5.0
LOOKAHEAD_M = 150.0  # the farthest leader an agent follows
# A driver who does not let others in speeds up (desired speed x CLOSING_BOOST) while a
# vehicle up to CLOSING_RANGE_M ahead in a lane beside moves towards its lane, and nobody
# changes in front of it closer than CLOSING_HEADWAY_S of its speed (and 5 m).
CLOSING_BOOST = 1.25
CLOSING_RANGE_M = 30.0
CLOSING_HEADWAY_S = 1.5
STOP, CAUTION = int(SignalState.STOP), int(SignalState.CAUTION)


# Per-agent helpers, shared by the kernels below.


@njit(cache=True)
def lane_index(lane_start: np.ndarray, r: int, s: float) -> int:
    """Index ``q`` into route ``r``'s lanes of the lane at arc ``s``."""
    count = 0
    for q in range(lane_start.shape[1]):
        if lane_start[r, q] <= s:
            count += 1
    return max(count - 1, 0)


@njit(cache=True)
def _point_along(
    xy: np.ndarray, heading: np.ndarray, r: int, s: float, spacing: float
) -> tuple[float, float, float]:
    """The point and path heading at arc ``s`` along route ``r``."""
    u = min(max(s / spacing, 0.0), xy.shape[1] - 1.001)
    i = math.floor(u)
    t = u - i
    return (
        xy[r, i, 0] * (1 - t) + xy[r, i + 1, 0] * t,
        xy[r, i, 1] * (1 - t) + xy[r, i + 1, 1] * t,
        heading[r, i] * (1 - t) + heading[r, i + 1] * t,
    )


@njit(cache=True)
def _leader_along(
    k: int,
    row: int,
    route: int,
    s: float,
    offset: np.ndarray,
    primary: np.ndarray,
    s_primary: np.ndarray,
    secondary: np.ndarray,
    s_secondary: np.ndarray,
    length: np.ndarray,
    active: np.ndarray,
    lookahead_m: float,
    positions: np.ndarray,  # (A,) filled with every agent's arc along ``route`` (NaN: off it)
    lets_in: bool,
) -> tuple[float, int]:
    """In world ``k``, the gap from agent ``row`` at arc ``s`` along ``route`` to the nearest
    agent ahead along it (inf if none) and that agent (0 if none). An agent straddling a
    lane line occupies both lanes for a row that ``lets_in``; for one that does not, only
    the lane its centre is in."""
    best, index = np.inf, 0
    for j in range(length.shape[0]):
        p = offset[route, primary[k, j]] + s_primary[k, j]
        if secondary[k, j] >= 0 and lets_in:
            q = offset[route, secondary[k, j]] + s_secondary[k, j]
            if math.isnan(p) or (not math.isnan(q) and q < p):
                p = q
        positions[j] = p
        if j == row or not active[k, j] or not p > s:
            continue
        gap = p - s - (length[row] + length[j]) / 2
        if gap < lookahead_m and gap < best:
            best, index = gap, j
    return best, index


@njit(cache=True)
def _in_frame(xy: np.ndarray, k: int, i: int, j: int, c: float, s: float) -> tuple[float, float]:
    """In world ``k``, agent ``j``'s longitudinal and lateral offset in the frame of agent
    ``i`` (heading cosine ``c``, sine ``s``)."""
    rx = xy[k, j, 0] - xy[k, i, 0]
    ry = xy[k, j, 1] - xy[k, i, 1]
    return rx * c + ry * s, -rx * s + ry * c


@njit(cache=True)
def nearby_in_front(
    xy: np.ndarray,  # (M, A, 2) positions
    cos_h: np.ndarray,  # (M, A)
    sin_h: np.ndarray,
    d_rate: np.ndarray,  # (M, A) lateral rates
    active: np.ndarray,  # (M, A)
    length: np.ndarray,  # (A,)
    width: np.ndarray,  # (A,)
    anticipation_s: np.ndarray,  # (A,) each agent's
    lane_width: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per agent the gap to the nearest agent within 15 m ahead whose body overlaps its path
    laterally or will within its ``anticipation_s`` (inf if none) and that agent (0 if
    none)."""
    m, a = active.shape
    best = np.full((m, a), np.inf)
    index = np.zeros((m, a), np.int64)
    for k in range(m):
        for i in range(a):
            c, s = cos_h[k, i], sin_h[k, i]
            for j in range(a):
                if j == i or not active[k, j]:
                    continue
                lon, lat = _in_frame(xy, k, i, j, c, s)
                if not lon > 0:
                    continue
                gap = lon - (length[i] + length[j]) / 2
                if not gap < 15.0:
                    continue
                half = (width[i] + width[j]) / 2 + 0.5
                lat_rate = d_rate[k, j] - d_rate[k, i]
                coming = abs(lat + lat_rate * anticipation_s[i]) < half
                overlapping = abs(lat) < half or (coming and abs(lat) < half + lane_width)
                if overlapping and gap < best[k, i]:
                    best[k, i], index[k, i] = gap, j
    return best, index


@njit(cache=True)
def closing_in(
    xy: np.ndarray,  # (M, A, 2) positions
    cos_h: np.ndarray,  # (M, A)
    sin_h: np.ndarray,
    d_rate: np.ndarray,  # (M, A) lateral rates
    active: np.ndarray,  # (M, A)
    lets_in: np.ndarray,  # (A,)
    lane_width: float,
) -> np.ndarray:
    """``(M, A)``: an agent that does not let others in sees another within
    ``CLOSING_RANGE_M`` ahead, in a lane beside its own, moving towards its lane."""
    m, a = active.shape
    out = np.zeros((m, a), np.bool_)
    for k in range(m):
        for i in range(a):
            if lets_in[i] or not active[k, i]:
                continue
            c, s = cos_h[k, i], sin_h[k, i]
            for j in range(a):
                if j == i or not active[k, j]:
                    continue
                lon, lat = _in_frame(xy, k, i, j, c, s)
                if not (lon > 0 and lon < CLOSING_RANGE_M):
                    continue
                if abs(lat) < lane_width / 2 or abs(lat) > 1.5 * lane_width:
                    continue
                lat_rate = d_rate[k, j] - d_rate[k, i]
                if lat * lat_rate < 0 and abs(lat_rate) > 0.2:
                    out[k, i] = True
                    break
    return out


@njit(cache=True)
def leaders(
    s: np.ndarray,  # (M, R) the rows' arcs along their routes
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
    lets_in: np.ndarray,  # (A,) whether a straddling agent counts in both lanes for each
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
    scratch = np.empty(a)
    for k in range(m):
        for i in range(r_count):
            best[k, i], index[k, i] = _leader_along(
                k, rows[i], route[k, i], s[k, i], offset, primary, s_primary, secondary,
                s_secondary, length, active, lookahead_m, scratch, lets_in[rows[i]],
            )  # fmt: skip
            if keep_positions:
                pos[k, i] = scratch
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
            q = lane_index(lane_start, r, s[k, i])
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
    gap_s: np.ndarray,  # (A,) the gap each driver accepts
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
                        and t_j < t_i + gap_s[i]
                    ):
                        stop_at[k, i, c] = dist_i - 1.0
                        break
    return stop_at, anybody


@njit(cache=True)
def poses(
    xy: np.ndarray,  # (R, P, 2) every route's points, ``spacing`` apart
    heading: np.ndarray,  # (R, P)
    route: np.ndarray,  # (M, A)
    s: np.ndarray,  # (M, A)
    d: np.ndarray,  # (M, A) lateral offsets, left positive
    d_rate: np.ndarray,  # (M, A)
    v: np.ndarray,  # (M, A)
    spacing: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global positions ``(M, A, 2)``, path headings and body headings ``(M, A)`` (the path's
    turned by the lateral motion) at (route, s, d)."""
    m, a = s.shape
    out = np.empty((m, a, 2))
    path = np.empty((m, a))
    body = np.empty((m, a))
    for k in range(m):
        for i in range(a):
            x, y, h = _point_along(xy, heading, route[k, i], s[k, i], spacing)
            out[k, i, 0] = x - d[k, i] * math.sin(h)
            out[k, i, 1] = y + d[k, i] * math.cos(h)
            path[k, i] = h
            body[k, i] = h + math.atan2(d_rate[k, i], max(v[k, i], 0.1))
    return out, path, body


@njit(cache=True)
def idm(
    v: float,
    gap: float,
    v_lead: float,
    speed_factor: float,
    headway_s: float,
    min_gap_m: float,
    max_accel: float,
    comfort_decel: float,
    limit: float,
) -> float:
    """The intelligent driver model's acceleration behind a leader ``gap`` ahead (inf: none)."""
    v0 = max(speed_factor * limit, 0.5)
    b = math.sqrt(max_accel * comfort_decel)
    star = min_gap_m + max(v * headway_s + v * (v - v_lead) / (2 * b), 0.0)
    free = 1 - (v / v0) ** 4
    return max_accel * (free - (star / max(gap, 0.1)) ** 2)


@njit(cache=True)
def _rule_gap(
    k: int,
    i: int,
    r: int,
    v: float,
    front: float,
    table: Any,
    rules: Any,
    signal: np.ndarray,
    blocked: np.ndarray,
    crossings: Any,
    stop_at: np.ndarray,
) -> float:
    """The gap from agent ``i`` of world ``k`` to the nearest stopped obstacle the rules put
    before it (inf if none): a red stop line, an amber one it can stop for at
    ``amber_decel``, a crosswalk a pedestrian is on or about to be that it can stop for at
    ``yield_decel``, and the waiting point of a conflict where priority traffic is due."""
    gap = np.inf
    for x in range(table.signal_lane.shape[0]):
        lane = table.signal_lane[x]
        at = table.offset[r, lane] + table.lane_length[lane]
        braking = (at - front) > v * v / (2 * rules.amber_decel)
        if (signal[x] == STOP or (signal[x] == CAUTION and braking)) and at > front:
            gap = min(gap, at - front)
    for e in range(crossings.lane.shape[0]):
        at = table.offset[r, crossings.lane[e]] + crossings.arc[e] - rules.crosswalk_radius_m
        # Too close to stop in comfort: go on (the pedestrian is not on the lane yet).
        can_stop = (at - front) > v * v / (2 * rules.yield_decel)
        if blocked[k, e] and can_stop and at > front:
            gap = min(gap, at - front)
    for c in range(stop_at.shape[2]):
        at = stop_at[k, i, c] + front
        if math.isfinite(stop_at[k, i, c]) and at > front:
            gap = min(gap, at - front)
    return gap


@njit(cache=True)
def _follow(
    k: int,
    i: int,
    gap: float,
    v_lead: float,
    limit: float,
    drivers: Any,
    v: np.ndarray,
    boost: float = 1.0,
) -> float:
    """IDM for agent ``i`` of world ``k`` behind a leader ``gap`` ahead at ``v_lead``, its
    desired speed raised by ``boost``."""
    return idm(
        v[k, i], gap, v_lead, drivers.speed_factor[i] * boost, drivers.headway_s[i],
        drivers.min_gap_m[i], drivers.max_accel[i], drivers.comfort_decel[i], limit,
    )  # fmt: skip


@njit(cache=True)
def _lane_change(
    k: int,
    i: int,
    q: int,
    accel: float,
    table: Any,
    drivers: Any,
    route: np.ndarray,
    v: np.ndarray,
    active: np.ndarray,
    occ: tuple[Any, ...],
    rules: Any,
    along: np.ndarray,
) -> tuple[int, int, float]:
    """MOBIL for agent ``i`` of world ``k`` in lane ``q`` of its route: the side (0 left, 1
    right; -1 stay), route and arc of the best change. A change must bring
    ``change_threshold`` more acceleration than staying, counting the politeness-weighted
    loss of the new follower, who need not brake harder than ``safe_decel``."""
    primary, s_primary, secondary, s_secondary = occ
    length = drivers.length
    lane = primary[k, i]
    limit = table.speed_limit[lane]
    best_gain, best_side, best_route, best_s = rules.change_threshold, -1, -1, 0.0
    for side in range(2):
        target = table.change[route[k, i], q, side]
        beside = table.left[lane] if side == 0 else table.right[lane]
        if target < 0 or beside < 0:
            continue
        s_new = table.offset[target, beside] + s_primary[k, i]
        if not math.isfinite(s_new):
            continue
        gap, j = _leader_along(
            k, i, target, s_new, table.offset, primary, s_primary, secondary, s_secondary,
            length, active, LOOKAHEAD_M, along, drivers.lets_in[i],
        )  # fmt: skip
        gain = _follow(k, i, gap, v[k, j], limit, drivers, v) - accel
        # The new follower: the nearest agent behind on the target route.
        back_gap, f = np.inf, 0
        for b in range(length.shape[0]):
            if b == i or not active[k, b] or not along[b] < s_new:
                continue
            back = s_new - along[b] - (length[i] + length[b]) / 2
            if back < back_gap:
                back_gap, f = back, b
        follower = _follow(k, f, back_gap, v[k, i], limit, drivers, v)
        safe = follower > -rules.safe_decel and back_gap > 2.0 and gap > 2.0
        if not drivers.lets_in[f]:  # it closes the gap instead of braking: well ahead only
            safe = safe and back_gap > 5.0 + v[k, f] * CLOSING_HEADWAY_S
        gain = gain + drivers.politeness[i] * min(follower, 0.0)
        if safe and gain > best_gain:
            best_gain, best_side, best_route, best_s = gain, side, target, s_new
    return best_side, best_route, best_s


@njit(cache=True)
def traffic_step(
    table: Any,  # traffic.RouteTable
    drivers: Any,  # traffic.Drivers, (A,) each
    state: State,  # (M, A) each
    at: np.ndarray,  # (M, A, 2) and (M, A): the agents' positions and path headings now
    path: np.ndarray,
    rules: Any,  # traffic.RuleValues
    signal: np.ndarray,  # (S,) the signal lanes' states now
    blocked: np.ndarray,  # (M, E) a pedestrian is on the crossing or about to be
    crossings: Any,  # pedestrians.Crossings
    conflicts: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],  # yielding lane, arc,
    # priority lane, arc, (C,) each
    script: tuple[Any, ...],  # (s, d, v, d') (M,) each: the scripted agent 0 at the step's end
    decide: np.ndarray,  # (A,) agents that may decide a lane change now
    dt: float,
) -> State:
    """One step of every world in the batch, by the rules of :mod:`~womd_tools.synth.traffic`:
    each agent follows (IDM) the nearest of its leader along its lanes, whoever is right in
    front on any lane, and the stopped obstacles the rules put before it; then lane changes
    are decided (MOBIL) on the state before any of them, and the motion is integrated.
    Returns the new state."""
    active, route, s, v, d = state.active, state.route, state.s, state.v, state.d
    d_rate, change_start, change_age = state.d_rate, state.change_start, state.change_age
    length = drivers.length
    m, a = s.shape
    occ = occupancy(
        route, s, d, table.lanes, table.lane_start, table.left, table.right, table.lane_length,
        LANE_WIDTH,
    )  # fmt: skip
    lead_gap, lead, _ = leaders(
        s, np.arange(a), route, table.offset, *occ, length, active, LOOKAHEAD_M, False,
        drivers.lets_in,
    )  # fmt: skip
    # Whoever is right in front, whatever lane it is on: a vehicle that turned off into a
    # sibling connector, one merging or crossing, one cutting in. Lanes alone miss these.
    near_gap, near = nearby_in_front(
        at, np.cos(path), np.sin(path), d_rate, active, length, drivers.width,
        drivers.anticipation_s, LANE_WIDTH,
    )  # fmt: skip
    closing = closing_in(
        at, np.cos(path), np.sin(path), d_rate, active, drivers.lets_in, LANE_WIDTH
    )
    front = s + length / 2
    stop_at, anybody = conflict_stops(
        route, s, v, active, front, length, drivers.max_accel, table.offset, *conflicts,
        drivers.gap_s, LOOKAHEAD_M,
    )  # fmt: skip
    if not anybody:
        stop_at = np.empty((m, a, 0))

    accel = np.empty((m, a))
    for k in range(m):
        for i in range(a):
            gap, v_lead = lead_gap[k, i], v[k, lead[k, i]]
            if near_gap[k, i] < gap:
                j = near[k, i]
                gap = near_gap[k, i]
                v_lead = max(v[k, j] * math.cos(path[k, j] - path[k, i]), 0.0)
            rule_gap = _rule_gap(
                k, i, route[k, i], v[k, i], front[k, i], table, rules, signal, blocked,
                crossings, stop_at,
            )  # fmt: skip
            if rule_gap < gap:
                gap, v_lead = rule_gap, 0.0
            boost = CLOSING_BOOST if closing[k, i] else 1.0
            limit = table.speed_limit[occ[0][k, i]]
            own = _follow(k, i, gap, v_lead, limit, drivers, v, boost)
            accel[k, i] = min(max(own, -9.0), drivers.max_accel[i])

    new_route, new_s, new_d = route.copy(), s.copy(), d.copy()
    new_start, new_age = change_start.copy(), change_age.copy()
    along = np.empty(a)
    for k in range(m):
        for i in range(a):
            may = decide[i] and drivers.can_change[i] and active[k, i] and v[k, i] > 3.0
            if not may or math.isfinite(change_age[k, i]):
                continue
            side, target, s_new = _lane_change(
                k, i, lane_index(table.lane_start, route[k, i], s[k, i]), accel[k, i], table,
                drivers, route, v, active, occ, rules, along,
            )  # fmt: skip
            if side >= 0:
                # The vehicle keeps its place: after moving left it sits one lane width
                # right of the new lane's centre (d = -W), and glides to it.
                start_d = (-LANE_WIDTH if side == 0 else LANE_WIDTH) + d[k, i]
                new_route[k, i], new_s[k, i], new_d[k, i] = target, s_new, start_d
                new_start[k, i], new_age[k, i] = start_d, 0.0

    out_active = np.empty((m, a), np.bool_)
    out_s, out_v, out_d = np.empty((m, a)), np.empty((m, a)), np.empty((m, a))
    out_rate, out_accel = np.empty((m, a)), np.empty((m, a))
    for k in range(m):
        for i in range(a):
            v1 = max(v[k, i] + accel[k, i] * dt, 0.0)
            s1 = new_s[k, i] + (v[k, i] + v1) / 2 * dt
            # A lane change progresses with distance, not time: no sideways motion when
            # stopped.
            age = new_age[k, i] + dt * min(max(v[k, i] / LANE_CHANGE_SPEED, 0.0), 1.0)
            progress = min(max(age / LANE_CHANGE_S, 0.0), 1.0)
            smooth = progress * progress * progress * (10 + progress * (6 * progress - 15))
            d1 = new_start[k, i] * (1 - smooth) if math.isfinite(age) else 0.0
            rate = (d1 - new_d[k, i]) / dt
            new_age[k, i] = np.inf if progress >= 1 else age
            out_active[k, i] = active[k, i] and s1 < table.length[new_route[k, i]] - 1.0
            if i == 0:  # the scripted agent, where its plan puts it
                s1, d1, v1, rate = script[0][k], script[1][k], script[2][k], script[3][k]
                out_active[k, i] = active[k, i]
            out_accel[k, i] = (v1 - v[k, i]) / dt
            out_s[k, i], out_v[k, i], out_d[k, i], out_rate[k, i] = s1, v1, d1, rate
    return State(
        active=out_active, route=new_route, s=out_s, v=out_v, d=out_d, d_rate=out_rate,
        change_start=new_start, change_age=new_age, accel=out_accel,
    )  # fmt: skip


@njit(cache=True)
def walker_step(
    walkers: Any,  # pedestrians.Walkers, (P,) each
    walk_length: np.ndarray,  # (P,) the length of each one's crossing (walker_lengths)
    walking: WalkerState,  # (M, P) each
    traffic: State,  # the vehicles before the step
    length: np.ndarray,  # (A,) the vehicles' lengths
    offset: np.ndarray,  # (routes, lanes) a lane's start along a route, NaN off it
    crossings: Any,  # pedestrians.Crossings
    rules: Any,  # traffic.RuleValues
    time_s: float,
    dt: float,
) -> WalkerState:
    """One step of every pedestrian (:mod:`~womd_tools.synth.pedestrians`): who starts and
    how far everyone walks. Returns the new state."""
    progress, started_at, finished_at = walking.progress, walking.started_at, walking.finished_at
    m, p = progress.shape
    e_count = crossings.lane.shape[0]
    gap_missing = np.zeros((m, e_count), np.bool_)
    hard = np.zeros((m, e_count), np.bool_)
    if e_count and p:
        gap_missing, hard = crossing_threats(
            traffic.s, traffic.v, traffic.route, traffic.active, length, offset, crossings.lane,
            crossings.arc, rules.pedestrian_gap_s, rules.yield_decel,
        )  # fmt: skip
    new_progress, new_started, new_finished = progress.copy(), started_at.copy(), finished_at.copy()
    for i in range(p):
        ready = time_s >= walkers.wants_at[i] and time_s >= walkers.arrives_at[i]
        # After waiting long enough a pedestrian goes whenever every vehicle can stop.
        waited = (
            time_s - max(walkers.wants_at[i], walkers.arrives_at[i]) > rules.pedestrian_max_wait_s
        )
        step = walkers.speed[i] * dt / max(walk_length[i], 1e-6)
        for k in range(m):
            threat = False
            for e in range(e_count):
                if crossings.walkway[e] == walkers.walkway[i]:
                    threat |= hard[k, e] if waited else gap_missing[k, e]
            if not math.isfinite(started_at[k, i]) and ready and not threat:
                new_started[k, i] = time_s
            if math.isfinite(new_started[k, i]) and not math.isfinite(finished_at[k, i]):
                new_progress[k, i] = min(progress[k, i] + step, 1.0)
                if new_progress[k, i] >= 1.0:
                    new_finished[k, i] = time_s + dt
    return WalkerState(new_progress, new_started, new_finished)


@njit(cache=True)
def walker_lengths(walkers: Any) -> np.ndarray:
    """``(P,)``: the length of each pedestrian's crossing."""
    out = np.empty(walkers.speed.shape[0])
    for i in range(out.shape[0]):
        dx = walkers.end[i, 0] - walkers.start[i, 0]
        dy = walkers.end[i, 1] - walkers.start[i, 1]
        out[i] = math.sqrt(dx * dx + dy * dy)
    return out


@njit(cache=True)
def blocked_crossings(
    walkers: Any, walk_length: np.ndarray, walking: WalkerState, crossings: Any, rules: Any
) -> np.ndarray:
    """``(M, E)``: a pedestrian who has started is within ``crosswalk_radius_m`` of the
    crossing now or will be within ``crosswalk_anticipation_s``."""
    progress, started_at, finished_at = walking.progress, walking.started_at, walking.finished_at
    if not walkers.speed.shape[0] or not crossings.lane.shape[0]:
        return np.zeros((progress.shape[0], crossings.lane.shape[0]), np.bool_)
    return crossings_blocked(
        progress, started_at, finished_at, walkers.start, walkers.end, walkers.speed, walk_length,
        walkers.walkway, crossings.point, crossings.walkway, rules.crosswalk_radius_m,
        rules.crosswalk_anticipation_s,
    )  # fmt: skip


@njit(cache=True)
def run_steps(
    table: Any,  # traffic.RouteTable
    drivers: Any,  # traffic.Drivers of the agents rolled
    decide_phase: np.ndarray,  # (A,) an agent may decide a lane change when (t + it) % 10 == 0
    state: State,  # (M, A) each
    walkers: Any,  # pedestrians.Walkers
    walking: WalkerState,  # (M, P) each
    rules: Any,  # traffic.RuleValues
    crossings: Any,  # pedestrians.Crossings
    conflicts: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    signals: np.ndarray,  # (T, S) every signal lane's state at every step of the scenario
    t0: int,
    script: tuple[Any, ...],  # (s, d, v, d') (M, K) each: the scripted agent 0 after each step
    dt: float,
) -> tuple[Any, ...]:
    """``K`` steps of the traffic and the pedestrians (who react to the vehicles as they
    were at the step's start) from step ``t0``. Returns the state and the walkers' state at
    the end, and, after each step, the vehicles' ``(M, A, K, 2)`` positions, ``(M, A, K)``
    body headings and activity, the pedestrians' ``(M, P, K, 2)`` positions and whether each
    is in the scene."""
    m, a = state.s.shape
    k_count = script[0].shape[1]
    p = walkers.speed.shape[0]
    xy = np.empty((m, a, k_count, 2))
    heading = np.empty((m, a, k_count))
    valid = np.empty((m, a, k_count), np.bool_)
    ped_xy = np.empty((m, p, k_count, 2))
    ped_shown = np.empty((m, p, k_count), np.bool_)
    decide = np.empty(a, np.bool_)
    walk_length = walker_lengths(walkers)
    at, path, _ = poses(
        table.xy, table.heading, state.route, state.s, state.d, state.d_rate, state.v, SPACING
    )
    for step in range(k_count):
        t = t0 + step
        for i in range(a):
            decide[i] = (t + decide_phase[i]) % 10 == 0
        blocked = blocked_crossings(walkers, walk_length, walking, crossings, rules)
        now = (script[0][:, step], script[1][:, step], script[2][:, step], script[3][:, step])
        moved = traffic_step(
            table, drivers, state, at, path, rules, signals[t], blocked, crossings, conflicts,
            now, decide, dt,
        )  # fmt: skip
        walking = walker_step(
            walkers, walk_length, walking, state, drivers.length, table.offset, crossings,
            rules, t * dt, dt,
        )  # fmt: skip
        state = moved
        at, path, body = poses(
            table.xy, table.heading, state.route, state.s, state.d, state.d_rate, state.v, SPACING
        )
        xy[:, :, step] = at
        heading[:, :, step] = body
        valid[:, :, step] = state.active
        shown_at = (t + 1) * dt
        for k in range(m):
            for i in range(p):
                u = walking.progress[k, i]
                ped_xy[k, i, step, 0] = walkers.start[i, 0] + u * (
                    walkers.end[i, 0] - walkers.start[i, 0]
                )
                ped_xy[k, i, step, 1] = walkers.start[i, 1] + u * (
                    walkers.end[i, 1] - walkers.start[i, 1]
                )
                ped_shown[k, i, step] = shown_at >= walkers.arrives_at[i] and (
                    shown_at <= walking.finished_at[k, i] + walkers.linger_s[i]
                )
    # Plain tuples across the boundary: boxing a named tuple calls its class's Python
    # constructor, and a signal handler raising there (womd-prep's Ctrl-C or SIGTERM) left
    # numba's boxing with a NULL it does not check (measured: segfaults in 3 of 20 signalled
    # runs); the caller names them again.
    vehicles = (
        state.active, state.route, state.s, state.v, state.d, state.d_rate, state.change_start,
        state.change_age, state.accel,
    )  # fmt: skip
    walkers_now = (walking.progress, walking.started_at, walking.finished_at)
    return vehicles, walkers_now, xy, heading, valid, ped_xy, ped_shown


@njit(cache=True)
def nearest_waypoints(points: np.ndarray, line: np.ndarray, first: int) -> np.ndarray:
    """``(n,)`` the index of the waypoint of ``line`` ``(P, 2)`` from ``first`` on nearest
    to each of ``points`` ``(n, 2)`` (the first of equals): ``first + argmin`` of numpy's
    ``norm(points[:, None] - line[None, first:], axis=-1)``, without its ``(n, P)``
    temporaries (the closed loop projects every proposal's points on the AV's route)."""
    out = np.empty(points.shape[0], np.int64)
    for i in range(points.shape[0]):
        best, at = np.inf, first
        for k in range(first, line.shape[0]):
            dx, dy = points[i, 0] - line[k, 0], points[i, 1] - line[k, 1]
            distance = math.sqrt(dx * dx + dy * dy)
            if distance < best:
                best, at = distance, k
        out[i] = at
    return out
