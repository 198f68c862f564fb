"""Reactive traffic: lane following with IDM, MOBIL-style lane changes, signals, yielding.

Every vehicle drives a route (a lane sequence of the road) at arc length ``s`` with a lateral
offset ``d`` that is non-zero only while it changes lanes. The state carries a leading batch
axis ``M`` so that the AV can roll the same world forward under each of its candidate
behaviours at once; the real world is the batch of one.

Who reacts to whom (the part the method needs): a follower's IDM leader is whoever occupies
its lanes ahead, the AV included, so followers brake when the AV brakes or cuts in; a vehicle
on a yielding lane (an on-ramp, a permissive left turn) stops short of the conflict point
while a priority vehicle, the AV included, would reach it within ``gap_s`` of its own arrival,
so it goes or waits depending on what the AV does; vehicles stop for red (and for amber when
they can) and for pedestrians on crosswalks ahead, who in turn wait for a gap in the
traffic, the AV included (:mod:`womd_tools.synth.pedestrians`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from womd_tools.geometry import resample
from womd_tools.scenario.enums import SignalState
from womd_tools.synth import kernels
from womd_tools.synth.config import Rules
from womd_tools.synth.roads import LANE_WIDTH, SPACING, Road

LANE_CHANGE_S = 4.0  # at LANE_CHANGE_SPEED or faster; longer when slower
LANE_CHANGE_SPEED = 5.0
LOOKAHEAD_M = 150.0


@dataclass(frozen=True)
class RouteTable:
    """The road's routes as uniform arrays; lanes are addressed by position ``0..L-1``."""

    lane_ids: np.ndarray  # (L,) lane id of each position
    lane_length: np.ndarray  # (L,)
    speed_limit: np.ndarray  # (L,) m/s
    left: np.ndarray  # (L,) neighbour position or -1
    right: np.ndarray
    xy: np.ndarray  # (R, P, 2) every SPACING metres
    heading: np.ndarray  # (R, P)
    length: np.ndarray  # (R,)
    lanes: np.ndarray  # (R, Q) lane positions in order, -1 padding
    lane_start: np.ndarray  # (R, Q) arc where each lane starts, +inf padding
    offset: np.ndarray  # (R, L) arc where lane l starts in route r, NaN if absent
    change: np.ndarray  # (R, Q, 2) route to change into (left, right) or -1
    signal_lane: np.ndarray  # (S,) positions of signal-controlled lanes
    signal_phase: np.ndarray  # (S,)

    @classmethod
    def build(cls, road: Road) -> RouteTable:
        ids = sorted(road.lanes)
        pos = {lane_id: i for i, lane_id in enumerate(ids)}
        lanes = [road.lanes[i] for i in ids]
        lane_length = np.array([lane.length for lane in lanes])
        routes = [[pos[i] for i in r] for r in road.routes]
        geometry = []
        for r in routes:
            pts = np.vstack([lanes[r[0]].points] + [lanes[p].points[1:] for p in r[1:]])
            geometry.append(resample(pts, SPACING))
        p_max = max(len(g) for g in geometry) + 2 * int(LOOKAHEAD_M / SPACING)
        n_r, q_max = len(routes), max(len(r) for r in routes)
        xy = np.zeros((n_r, p_max, 2))
        for k, g in enumerate(geometry):
            tail = g[-1] - g[-2]
            tail /= np.linalg.norm(tail)
            extra = g[-1] + np.arange(1, p_max - len(g) + 1)[:, None] * SPACING * tail
            xy[k] = np.vstack([g, extra])
        heading = np.unwrap(
            np.arctan2(np.gradient(xy[..., 1], axis=1), np.gradient(xy[..., 0], axis=1)), axis=1
        )
        lane_pos = np.full((n_r, q_max), -1, np.int64)
        lane_start = np.full((n_r, q_max), np.inf)
        offset = np.full((n_r, len(ids)), np.nan)
        for k, r in enumerate(routes):
            starts = np.concatenate([[0.0], np.cumsum(lane_length[r])[:-1]])
            lane_pos[k, : len(r)] = r
            lane_start[k, : len(r)] = starts
            offset[k, r] = starts
        left = np.array([pos.get(lane.left, -1) if lane.left else -1 for lane in lanes])
        right = np.array([pos.get(lane.right, -1) if lane.right else -1 for lane in lanes])
        change = np.full((n_r, q_max, 2), -1, np.int64)
        for k, r in enumerate(routes):
            for q, lane in enumerate(r):
                if not lanes[lane].lane_change:
                    continue
                for side, beside in enumerate((left, right)):
                    target = beside[lane]
                    if target < 0:
                        continue
                    # The route through the neighbour lane that stays beside this one longest.
                    best, best_run = -1, 0
                    for j, other in enumerate(routes):
                        if target not in other:
                            continue
                        at = other.index(target)
                        run = 0
                        while (
                            q + run < len(r)
                            and at + run < len(other)
                            and beside[r[q + run]] == other[at + run]
                        ):
                            run += 1
                        if run > best_run:
                            best, best_run = j, run
                    change[k, q, side] = best
        signal = [(pos[lane.id], lane.phase) for lane in lanes if lane.phase is not None]
        return cls(
            lane_ids=np.array(ids),
            lane_length=lane_length,
            speed_limit=np.array([lane.speed_limit_mps for lane in lanes]),
            left=left,
            right=right,
            xy=xy,
            heading=heading,
            length=np.array([lane_length[r].sum() for r in routes]),
            lanes=lane_pos,
            lane_start=lane_start,
            offset=offset,
            change=change,
            signal_lane=np.array([s for s, _ in signal], np.int64),
            signal_phase=np.array([p for _, p in signal], np.int64),
        )

    def lane_index(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Index ``q`` into ``lanes[route]`` of the lane at arc ``s``."""
        starts = self.lane_start[route]  # (..., Q)
        q: np.ndarray = np.maximum((starts <= s[..., None]).sum(axis=-1) - 1, 0)
        return q

    def pose(
        self, route: np.ndarray, s: np.ndarray, d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Global x, y and path heading at (route, s, d)."""
        route, s = np.broadcast_arrays(route, s)
        flat_base, flat_h = kernels.along_routes(
            self.xy, self.heading, route.ravel(), s.ravel().astype(np.float64), SPACING
        )
        base, h = flat_base.reshape(*s.shape, 2), flat_h.reshape(s.shape)
        normal = np.stack([-np.sin(h), np.cos(h)], axis=-1)
        return base + d[..., None] * normal, h


@dataclass(frozen=True)
class Drivers:
    """Per agent constants ``(A,)``."""

    length: np.ndarray
    width: np.ndarray
    speed_factor: np.ndarray  # desired speed as a share of the lane's limit
    headway_s: np.ndarray
    min_gap_m: np.ndarray
    max_accel: np.ndarray
    comfort_decel: np.ndarray
    can_change: np.ndarray  # bool: cyclists and the AV do not change lanes by IDM/MOBIL
    scripted: np.ndarray  # bool: the AV, moved by its plan instead of IDM


@dataclass(frozen=True)
class State:
    """``(M, A)`` arrays: the batch of worlds and their agents."""

    active: np.ndarray
    route: np.ndarray
    s: np.ndarray
    v: np.ndarray
    d: np.ndarray
    d_rate: np.ndarray
    change_start: np.ndarray  # d when the current lane change began
    change_age: np.ndarray  # seconds since it began, inf when none
    accel: np.ndarray

    def take(self, agents: np.ndarray) -> State:
        return State(*(getattr(self, f)[:, agents] for f in self.__dataclass_fields__))

    def tile(self, m: int) -> State:
        return State(*(np.repeat(getattr(self, f), m, axis=0) for f in self.__dataclass_fields__))


def _occupancy(table: RouteTable, state: State) -> tuple[np.ndarray, ...]:
    """Per agent the lane it is in and, while straddling a lane line, the other one, with
    its arc within each: ``(M, A)`` positions (-1 none) and arcs."""
    return kernels.occupancy(
        state.route,
        state.s,
        state.d,
        table.lanes,
        table.lane_start,
        table.left,
        table.right,
        table.lane_length,
        LANE_WIDTH,
    )


def _nearby_in_front(
    table: RouteTable, drivers: Drivers, state: State, anticipation_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Gap to and speed (along the follower) of the nearest agent within 15 m ahead whose
    body overlaps the follower's path laterally, or will within ``anticipation_s`` at its
    present lateral rate (a vehicle cutting in is yielded to before it is in the lane),
    ``(M, A)``."""
    xy, heading = table.pose(state.route, state.s, state.d)
    gap, j = kernels.nearby_in_front(
        xy,
        np.cos(heading),
        np.sin(heading),
        state.d_rate,
        state.active,
        drivers.length,
        drivers.width,
        anticipation_s,
        LANE_WIDTH,
    )
    along = np.cos(np.take_along_axis(heading, j, -1) - heading)
    speed = np.maximum(np.take_along_axis(state.v, j, -1) * along, 0.0)
    return gap, speed


def _idm(
    v: np.ndarray, gap: np.ndarray, v_lead: np.ndarray, drivers: Drivers, limit: np.ndarray
) -> np.ndarray:
    v0 = np.maximum(drivers.speed_factor * limit, 0.5)
    b = np.sqrt(drivers.max_accel * drivers.comfort_decel)
    star = drivers.min_gap_m + np.maximum(v * drivers.headway_s + v * (v - v_lead) / (2 * b), 0.0)
    free = 1 - (v / v0) ** 4
    accel: np.ndarray = drivers.max_accel * (free - (star / np.maximum(gap, 0.1)) ** 2)
    return accel


def _leaders_along(
    table: RouteTable,
    routes: np.ndarray,
    s: np.ndarray,
    rows: np.ndarray,
    drivers: Drivers,
    state: State,
    occ: tuple[np.ndarray, ...],
    *,
    keep_positions: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the agents ``rows`` at arcs ``s`` along ``routes`` (both ``(M, R)``): the gap to
    and index of the nearest agent ahead along that route, and with ``keep_positions``
    every agent's arc along it ``(M, R, A)`` (NaN if not on it): the nearer of the two
    lanes it occupies."""
    primary, s_p, secondary, s_s = occ
    return kernels.leaders(
        s,
        drivers.length[rows],
        rows,
        routes,
        table.offset,
        primary,
        s_p,
        secondary,
        s_s,
        drivers.length,
        state.active,
        LOOKAHEAD_M,
        keep_positions,
    )


def step(
    table: RouteTable,
    road_rules: Rules,
    drivers: Drivers,
    state: State,
    *,
    signal: np.ndarray,  # (S,) SignalState of each signal lane now
    blocked_crossings: np.ndarray,  # (M, E) a pedestrian is on the crossing or about to be
    crossings: tuple[np.ndarray, np.ndarray],  # lane positions (E,), arcs (E,)
    conflicts: tuple[np.ndarray, ...],  # yielding lane, arc, priority lane, arc (C,)
    scripted: tuple[np.ndarray, ...] | None,
    decide_changes: np.ndarray,  # (A,) bool: agents that may decide a lane change now
    dt: float,
) -> State:
    """One step of every world in the batch. ``scripted``: (s, d, v, d_rate) ``(M,)`` of
    the scripted agent (index 0) at the end of the step.

    Each agent follows (IDM) the nearest of: its leader on its lanes, whoever is right in
    front on any lane, and the stopped obstacles the rules put before it (red and amber
    stop lines, occupied crosswalks, conflicts where priority traffic is due); then lane
    changes are decided and the motion is integrated."""
    occ = _occupancy(table, state)
    gap, v_lead = _gap_to_leader(table, road_rules, drivers, state, occ)
    front = state.s + drivers.length / 2
    for at, when in _rule_obstacles(
        table, road_rules, drivers, state, front, signal, blocked_crossings, crossings, conflicts
    ):
        g = np.where(when & (at > front[..., None]), at - front[..., None], np.inf).min(axis=-1)
        closer = g < gap
        gap = np.where(closer, g, gap)
        v_lead = np.where(closer, 0.0, v_lead)
    accel = _idm(state.v, gap, v_lead, drivers, table.speed_limit[occ[0]])
    accel = np.clip(accel, -9.0, drivers.max_accel)
    new = _lane_changes(table, road_rules, drivers, state, occ, accel, decide_changes)
    return _integrate(table, new, accel, scripted, dt)


def _gap_to_leader(
    table: RouteTable,
    road_rules: Rules,
    drivers: Drivers,
    state: State,
    occ: tuple[np.ndarray, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """``(M, A)`` gap to and speed of what each agent follows, before the rules."""
    everyone = np.arange(state.s.shape[1])
    gap, j, _ = _leaders_along(
        table, state.route, state.s, everyone, drivers, state, occ, keep_positions=False
    )
    v_lead = np.take_along_axis(state.v, j, axis=-1)
    # Whoever is right in front, whatever lane it is on: a vehicle that turned off into a
    # sibling connector, one merging or crossing, one cutting in. Lanes alone miss these.
    near_gap, near_v = _nearby_in_front(table, drivers, state, road_rules.cut_in_anticipation_s)
    closer = near_gap < gap
    return np.where(closer, near_gap, gap), np.where(closer, near_v, v_lead)


def _rule_obstacles(
    table: RouteTable,
    road_rules: Rules,
    drivers: Drivers,
    state: State,
    front: np.ndarray,
    signal: np.ndarray,
    blocked_crossings: np.ndarray,
    crossings: tuple[np.ndarray, np.ndarray],
    conflicts: tuple[np.ndarray, ...],
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Stopped obstacles ``(at, when)``, arcs ``(M, A, X)`` along each agent's route and
    whether each holds now."""
    out = []
    if table.signal_lane.size:
        stop_line = (
            table.offset[state.route][..., table.signal_lane] + table.lane_length[table.signal_lane]
        )
        red = signal == SignalState.STOP
        amber = signal == SignalState.CAUTION
        braking = (stop_line - front[..., None]) > state.v[..., None] ** 2 / (
            2 * road_rules.amber_decel
        )
        out.append((stop_line, red[None, None] | (amber[None, None] & braking)))
    lanes_e, arcs_e = crossings
    if lanes_e.size:
        at = table.offset[state.route][..., lanes_e] + arcs_e - road_rules.crosswalk_radius_m
        # Too close to stop in comfort: go on (the pedestrian is not on the lane yet).
        can_stop = (at - front[..., None]) > state.v[..., None] ** 2 / (2 * road_rules.yield_decel)
        out.append((at, blocked_crossings[:, None, :] & can_stop))
    if conflicts[0].size:
        stop_at = _conflict_stops(table, road_rules, drivers, state, front, conflicts)
        if stop_at is not None:
            out.append((stop_at + front[..., None], np.isfinite(stop_at)))
    return out


def _conflict_stops(
    table: RouteTable,
    road_rules: Rules,
    drivers: Drivers,
    state: State,
    front: np.ndarray,
    conflicts: tuple[np.ndarray, ...],
) -> np.ndarray | None:
    """``(M, A, C)`` distance ahead at which a yielding agent waits for priority traffic
    (inf where it need not), or None when nobody approaches a conflict."""
    lane_y, arc_y, lane_p, arc_p = conflicts
    stop_at, anybody = kernels.conflict_stops(
        state.route,
        state.s,
        state.v,
        state.active,
        front,
        drivers.length,
        drivers.max_accel,
        table.offset,
        lane_y,
        arc_y,
        lane_p,
        arc_p,
        road_rules.gap_s,
        LOOKAHEAD_M,
    )
    return stop_at if anybody else None


def _integrate(
    table: RouteTable,
    new: State,
    accel: np.ndarray,
    scripted: tuple[np.ndarray, ...] | None,
    dt: float,
) -> State:
    """Speeds, arcs and lateral offsets after ``dt``; the scripted agent set as given."""
    v = np.maximum(new.v + accel * dt, 0.0)
    s = new.s + (new.v + v) / 2 * dt
    # A lane change progresses with distance, not time: no sideways motion when stopped.
    age = new.change_age + dt * np.clip(new.v / LANE_CHANGE_SPEED, 0.0, 1.0)
    progress = np.clip(age / LANE_CHANGE_S, 0, 1)
    smooth = 10 * progress**3 - 15 * progress**4 + 6 * progress**5
    d = np.where(np.isfinite(age), new.change_start * (1 - smooth), 0.0)
    d_rate = (d - new.d) / dt
    age = np.where(progress >= 1, np.inf, age)
    accel_out = (v - new.v) / dt
    if scripted is not None:
        s_a, d_a, v_a, dr_a = scripted
        accel_out[:, 0] = (v_a - new.v[:, 0]) / dt
        s, d, v, d_rate = s.copy(), d.copy(), v.copy(), d_rate.copy()
        s[:, 0], d[:, 0], v[:, 0], d_rate[:, 0] = s_a, d_a, v_a, dr_a
    active = new.active & (s < table.length[new.route] - 1.0)
    if scripted is not None:
        active[:, 0] = new.active[:, 0]
    return replace(
        new, active=active, s=s, v=v, d=d, d_rate=d_rate, change_age=age, accel=accel_out
    )


def _lane_changes(
    table: RouteTable,
    rules: Rules,
    drivers: Drivers,
    state: State,
    occ: tuple[np.ndarray, ...],
    accel: np.ndarray,
    decide: np.ndarray,
) -> State:
    """MOBIL: change when the new lane gives ``change_threshold`` more acceleration than
    the current one, counting the politeness-weighted loss of the new follower, and that
    follower need not brake harder than ``safe_decel``. Only the agents deciding this step
    (a tenth of them) are evaluated."""
    q = table.lane_index(state.route, state.s)
    may = decide[None, :] & drivers.can_change[None, :] & state.active & (state.v > 3.0)
    may &= ~np.isfinite(state.change_age)
    rows = np.flatnonzero(may.any(axis=0))
    if rows.size == 0:
        return state
    m = state.s.shape[0]
    route, s_rows, v_rows = state.route[:, rows], state.s[:, rows], state.v[:, rows]
    lane = occ[0][:, rows]
    limit = table.speed_limit[lane]
    length = drivers.length
    not_self = rows[:, None] != np.arange(length.shape[0])[None, :]
    row_drivers = take_drivers(drivers, rows)
    best_gain = np.full((m, rows.size), rules.change_threshold)
    best_route = np.full((m, rows.size), -1)
    best_s = np.zeros((m, rows.size))
    best_side = np.full((m, rows.size), -1)
    for side, beside_of in enumerate((table.left, table.right)):
        target = table.change[route, q[:, rows], side]
        beside = beside_of[lane]
        ok = may[:, rows] & (target >= 0) & (beside >= 0)
        if not ok.any():
            continue
        target = np.where(ok, target, route)
        s_new = table.offset[target, beside.clip(0)] + occ[1][:, rows]
        ok &= np.isfinite(s_new)
        s_new = np.where(ok, s_new, s_rows)
        # everyone along the target route (M, rows, A) and who leads there
        gap, j, pos = _leaders_along(
            table, target, s_new, rows, drivers, state, occ, keep_positions=True
        )
        gain = (
            _idm(v_rows, gap, np.take_along_axis(state.v, j, -1), row_drivers, limit)
            - (accel[:, rows])
        )
        # The new follower: the nearest agent behind on the target route.
        back = s_new[..., None] - pos - (length[rows][:, None] + length[None, :]) / 2
        back = np.where(
            (pos < s_new[..., None]) & state.active[:, None, :] & not_self, back, np.inf
        )
        f = np.argmin(back, axis=-1)
        back_gap = np.take_along_axis(back, f[..., None], axis=-1)[..., 0]
        follower = _idm(
            np.take_along_axis(state.v, f, -1), back_gap, v_rows, take_drivers(drivers, f), limit
        )
        safe = (follower > -rules.safe_decel) & (back_gap > 2.0) & (gap > 2.0)
        gain = gain + rules.politeness * np.minimum(follower, 0.0)
        better = ok & safe & (gain > best_gain)
        best_gain = np.where(better, gain, best_gain)
        best_route = np.where(better, target, best_route)
        best_s = np.where(better, s_new, best_s)
        best_side = np.where(better, side, best_side)
    changing = best_route >= 0
    if not changing.any():
        return state
    # The vehicle keeps its place: after moving left it sits one lane width right of the
    # new lane's centre (d = -W), and glides to it.
    start_d = np.where(best_side == 0, -LANE_WIDTH, LANE_WIDTH) + state.d[:, rows]

    def put(full: np.ndarray, values: np.ndarray) -> np.ndarray:
        out = full.copy()
        out[:, rows] = np.where(changing, values, full[:, rows])
        return out

    return replace(
        state,
        route=put(state.route, best_route),
        s=put(state.s, best_s),
        d=put(state.d, start_d),
        change_start=put(state.change_start, start_d),
        change_age=put(state.change_age, np.zeros_like(start_d)),
    )


def take_drivers(drivers: Drivers, index: np.ndarray) -> Drivers:
    """The constants of the agents ``index`` (any shape), as arrays of that shape."""
    return Drivers(*(getattr(drivers, f)[index] for f in drivers.__dataclass_fields__))
