"""Map context of every window of a scenario: per agent routes and crosswalks, the AV's
reference route and its lane-change options, and the IRL filter flags (the last three in
:mod:`womd_tools.maps.filters`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from womd_tools.configs import check_ranges, within
from womd_tools.maps.crosswalks import crosswalks_ahead, resample_polygon
from womd_tools.maps.filters import Surface, av_filters
from womd_tools.maps.lane_graph import LaneGraph, lane_graph
from womd_tools.maps.routes import (
    NoRouteReason,
    RouteBatch,
    RouteConfig,
    RoutePlan,
    candidate_plans,
    distinct_rows,
    match_lanes,
    reaching,
    resample,
)
from womd_tools.scenario.types import Scenario
from womd_tools.windows.extract import Windows


@dataclass(frozen=True, slots=True)
class MapConfig:
    routes: RouteConfig = field(default_factory=RouteConfig)
    max_crosswalks: int = within(1, 32, default=3)  # crosswalk counts are stored as int8
    crosswalk_points: int = within(3, 256, default=16)  # a polygon
    crosswalk_distance_m: float = within(0, 1000, default=40.0)
    crosswalk_behind_m: float = within(0, 1000, default=5.0)
    # a lane change is offered where a neighbour lane lies beside the AV's point on its
    # reference route, or begins within this many metres ahead of it: 0, beside the AV now,
    # as the proposals' lateral offsets (and the synthetic world's) assume
    lane_change_horizon_m: float = within(0, 1000, default=0.0)
    # the AV's logged future must stay on the surface of its routes to give a reference
    # route (maps/filters.py): half the lane width from the lane's boundary lines, this
    # where none are recorded (half a 3.7 m, 12 ft lane), ...
    lane_half_width_m: float = within(0.5, 5, default=1.85)
    # ... and there, up to this far sideways with no road edge between: a turn through a
    # junction cuts its corner (real drivers 1.8-3.5 m off the junction lane's centre)
    junction_offset_m: float = within(0.5, 20, default=3.5)
    stop_point_radius_m: float = within(0, 100, default=2.0)
    irl_min_speed_mps: float = within(0, 100, default=3.0)
    irl_keep_no_lane_change_share: float = within(0, 1, default=0.5)

    def __post_init__(self) -> None:
        check_ranges(self)


# Waypoint channels and their numpy types, in table order.
WAYPOINT_CHANNELS: dict[str, type] = {
    "x": np.float64,
    "y": np.float64,
    "heading": np.float32,
    "curvature": np.float32,
    "speed_limit_mps": np.float32,
    "lane_type": np.int8,
    "signal_state": np.int8,
    "stop_sign": np.bool_,
    "stop_point": np.bool_,
    "left_boundary": np.int8,
    "right_boundary": np.int8,
    "lane_id": np.int64,
    "valid": np.bool_,
}


@dataclass(frozen=True, slots=True)
class MapContext:
    """``W`` windows, ``S`` slots, ``R`` routes, ``P`` waypoints, ``C`` crosswalks, ``Q``."""

    route_count: np.ndarray  # (W, S) int8
    routes_same_road: np.ndarray  # (W, S) int8: candidates dropped as the road of a kept one
    no_route_reason: np.ndarray  # (W, S) int8 NoRouteReason
    route_start_kind: np.ndarray  # (W, S, R) int8 StartKind, -1 padding
    waypoints: dict[str, np.ndarray]  # channel -> (W, S, R, P)
    crosswalk_count: np.ndarray  # (W, S) int8
    crosswalk_id: np.ndarray  # (W, S, C) int64, -1 padding
    crosswalk_xy: np.ndarray  # (W, S, C, Q, 2) float64
    av_reference_route: np.ndarray  # (W,) int8, -1 when no AV route fits its logged future
    av_reference_reason: np.ndarray  # (W,) int8 filters.ReferenceReason
    can_change_left: np.ndarray  # (W,) bool
    can_change_right: np.ndarray  # (W,) bool
    irl_eligible: np.ndarray  # (W,) bool

    @property
    def lane_change_possible(self) -> np.ndarray:
        both: np.ndarray = self.can_change_left | self.can_change_right
        return both


def _stop_positions(scenario: Scenario, graph: LaneGraph, step: int) -> dict[int, list[np.ndarray]]:
    """Stop points per lane position: signal stop points seen at ``step`` and stop signs."""
    out: dict[int, list[np.ndarray]] = {}
    signals = scenario.signals
    for j in np.flatnonzero(signals.observed[step]).tolist():
        lane = graph.index_of.get(int(signals.lane_ids[j]))
        if lane is not None:
            out.setdefault(lane, []).append(signals.stop_points[j, :2])
    signs = scenario.map.stop_signs
    for k in range(len(signs.ids)):
        for lane_id in signs.lanes[k].tolist():
            lane = graph.index_of.get(int(lane_id))
            if lane is not None:
                out.setdefault(lane, []).append(signs.positions[k, :2])
    return out


# A signal reads UNKNOWN now and then between known states (the sample's red arrow for one
# step in 30): the last state seen within this many steps (1 s of the history) holds.
SIGNAL_HOLD_STEPS = 10


def _signal_by_lane(scenario: Scenario, graph: LaneGraph, step: int) -> np.ndarray:
    """``(F,)`` int8 signal state of every lane at ``step``: the latest known (not UNKNOWN)
    state observed within :data:`SIGNAL_HOLD_STEPS` steps up to it, UNKNOWN where none."""
    states = np.zeros(graph.num_lanes, dtype=np.int8)
    signals = scenario.signals
    first = max(step - SIGNAL_HOLD_STEPS, 0)
    seen = signals.observed[first : step + 1] & (signals.states[first : step + 1] != 0)
    for j in np.flatnonzero(seen.any(axis=0)).tolist():
        lane = graph.index_of.get(int(signals.lane_ids[j]))
        if lane is not None:
            latest = first + int(np.flatnonzero(seen[:, j])[-1])
            states[lane] = signals.states[latest, j]
    return states


def _stop_point_flags(
    graph: LaneGraph,
    plans: list[RoutePlan],
    batch: RouteBatch,
    stops_per_window: list[dict[int, list[np.ndarray]]],
    windows_of: np.ndarray,
    radius: float,
) -> np.ndarray:
    """``(n, P)``: the waypoint nearest each stop point of the route's lanes (within radius).

    Every (route, stop on one of its lanes) pair at once: the distances from the stop to the
    route's valid waypoints on that lane, the nearest flagged where it is close enough."""
    flags = np.zeros(batch.valid.shape, dtype=bool)
    lane = graph.owner[batch.point]
    pairs = [
        (r, position, stop)
        for r, plan in enumerate(plans)
        for position in set(plan.lanes) & stops_per_window[windows_of[r]].keys()
        for stop in stops_per_window[windows_of[r]][position]
    ]
    if not pairs:
        return flags
    rows = np.asarray([r for r, _, _ in pairs], dtype=np.int64)
    positions = np.asarray([position for _, position, _ in pairs], dtype=lane.dtype)
    stops = np.asarray([stop for _, _, stop in pairs], dtype=np.float64)  # (m, 2)
    d = np.hypot(*np.moveaxis(batch.xy[rows] - stops[:, None, :], -1, 0))  # (m, P)
    d[(lane[rows] != positions[:, None]) | ~batch.valid[rows]] = np.inf
    nearest = np.argmin(d, axis=1)
    close = d[np.arange(rows.shape[0]), nearest] <= radius
    flags[rows[close], nearest[close]] = True
    return flags


def map_context(scenario: Scenario, windows: Windows, cfg: MapConfig) -> MapContext:
    """Routes, crosswalks and flags for every window of ``scenario``, in three steps: each
    agent's route plans and crosswalks, the plans resampled into waypoint channels, and the
    AV's filter flags (:func:`womd_tools.maps.filters.av_filters`)."""
    graph = lane_graph(scenario)
    agents = _agent_plans(scenario, graph, windows, cfg)
    batch = agents.batch
    assert batch is not None
    waypoints = _waypoints(scenario, graph, windows, cfg, agents, batch)
    flags = av_filters(
        graph,
        windows,
        agents.av_rows(),
        agents.plans,
        batch,
        scenario.scenario_id,
        av_track=(
            np.stack(
                [scenario.tracks.x[scenario.sdc_index], scenario.tracks.y[scenario.sdc_index]], -1
            ),
            scenario.tracks.valid[scenario.sdc_index],
        ),
        spacing_m=cfg.routes.spacing_m,
        route_length_m=cfg.routes.length_m,
        lane_change_horizon_m=cfg.lane_change_horizon_m,
        surface=Surface(cfg.lane_half_width_m, cfg.junction_offset_m),
        min_speed_mps=cfg.irl_min_speed_mps,
        keep_share=cfg.irl_keep_no_lane_change_share,
    )
    return MapContext(waypoints=waypoints, **agents.arrays, **flags)


@dataclass
class _AgentPlans:
    """What the first step finds: per agent arrays, and every route plan with its place
    and its resampled waypoints."""

    arrays: dict[str, np.ndarray]
    plans: list[RoutePlan]
    where: list[tuple[int, int, int]]  # (window, slot, route) of each plan
    signals: list[np.ndarray]  # per window: signal state of every lane at its current step
    stops: list[dict[int, list[np.ndarray]]]  # per window: stop points per lane
    batch: RouteBatch | None = None  # rows follow ``plans``

    def av_rows(self) -> list[list[int]]:
        """Per window, the indices into ``plans`` of the AV's (slot 0) routes."""
        rows: list[list[int]] = [[] for _ in self.signals]
        for i, (k, slot, _) in enumerate(self.where):
            if slot == 0:
                rows[k].append(i)
        return rows


def _agent_plans(
    scenario: Scenario, graph: LaneGraph, windows: Windows, cfg: MapConfig
) -> _AgentPlans:
    w, s = windows.ids.shape
    r, c, q = cfg.routes.max_routes, cfg.max_crosswalks, cfg.crosswalk_points
    out: dict[str, np.ndarray] = {
        "route_count": np.zeros((w, s), np.int8),
        "routes_same_road": np.zeros((w, s), np.int8),
        "no_route_reason": np.full((w, s), NoRouteReason.PADDING, np.int8),
        "route_start_kind": np.full((w, s, r), -1, np.int8),
        "crosswalk_count": np.zeros((w, s), np.int8),
        "crosswalk_id": np.full((w, s, c), -1, np.int64),
        "crosswalk_xy": np.zeros((w, s, c, q, 2), np.float64),
    }
    crosswalks = scenario.map.crosswalks
    polygons = [
        resample_polygon(crosswalks.points[i][:, :2], q) for i in range(len(crosswalks.ids))
    ]
    found = _AgentPlans(out, [], [], [], [])
    candidates: list[RoutePlan] = []
    offered: list[tuple[int, int, list[int]]] = []  # (window, slot, candidate rows)
    # An agent that stands still (parked cars, queues at a light) matches the same start
    # lanes in every window of the scenario: its candidates are searched once. (They are
    # still resampled once per window: resample()'s last bits depend on the whole batch.)
    searched: dict[tuple[tuple[int, int], ...], list[RoutePlan]] = {}
    # Every agent of every window at once: lane matching and crosswalks are per agent.
    window_of, slot_of = np.nonzero(windows.slot_valid)
    xy = np.stack(
        [
            windows.history["x"][window_of, slot_of, -1],
            windows.history["y"][window_of, slot_of, -1],
        ],
        axis=1,
    )
    heading = windows.history["heading"][window_of, slot_of, -1].astype(np.float64)
    matches = match_lanes(graph, xy, heading, windows.types[window_of, slot_of], cfg.routes)
    ahead = crosswalks_ahead(
        crosswalks,
        xy,
        heading,
        max_count=c,
        distance_m=cfg.crosswalk_distance_m,
        behind_m=cfg.crosswalk_behind_m,
    )
    for k in range(w):
        step = int(windows.current_step[k])
        found.signals.append(_signal_by_lane(scenario, graph, step))
        found.stops.append(_stop_positions(scenario, graph, step))
        agents = np.flatnonzero(window_of == k).tolist()
        for slot, (starts, reason), agent_crosswalks in zip(
            slot_of[agents].tolist(),
            [matches[i] for i in agents],
            [ahead[i] for i in agents],
            strict=True,
        ):
            out["no_route_reason"][k, slot] = reason
            key = tuple(starts)
            if key not in searched:
                searched[key] = candidate_plans(graph, starts, cfg.routes)
            first = len(candidates)
            candidates += searched[key]
            offered.append((k, slot, list(range(first, len(candidates)))))
            out["crosswalk_count"][k, slot] = len(agent_crosswalks)
            for j, index in enumerate(agent_crosswalks):
                out["crosswalk_id"][k, slot, j] = crosswalks.ids[index]
                out["crosswalk_xy"][k, slot, j] = polygons[index]
    # Every candidate of the scenario resampled at once; each agent keeps its distinct ones.
    every = resample(graph, candidates, cfg.routes)
    kept_rows: list[int] = []
    for k, slot, offered_rows in offered:
        rows = reaching(every, offered_rows)
        if offered_rows and not rows:
            out["no_route_reason"][k, slot] = NoRouteReason.PAST_LANE_END
        kept, same_road = distinct_rows(every, rows, r, cfg.routes.spacing_m)
        out["route_count"][k, slot] = len(kept)
        out["routes_same_road"][k, slot] = min(same_road, 127)
        for j, row in enumerate(kept):
            out["route_start_kind"][k, slot, j] = candidates[row].start_kind
            found.plans.append(candidates[row])
            found.where.append((k, slot, j))
        kept_rows += kept
    found.batch = every.take(kept_rows)
    return found


def _waypoints(
    scenario: Scenario,
    graph: LaneGraph,
    windows: Windows,
    cfg: MapConfig,
    agents: _AgentPlans,
    batch: RouteBatch,
) -> dict[str, np.ndarray]:
    """Every waypoint channel, ``(W, S, R, P)``, from the resampled plans."""
    w, s = windows.ids.shape
    r, p = cfg.routes.max_routes, cfg.routes.num_points
    where = agents.where
    at = tuple(np.asarray(where, dtype=np.int64).reshape(-1, 3).T)
    windows_of = at[0] if where else np.zeros(0, np.int64)
    lane = graph.owner[batch.point]  # (n, P)
    signal = np.stack(agents.signals)[windows_of[:, None], lane] if where else lane.astype(np.int8)
    values = {
        "x": batch.xy[..., 0],
        "y": batch.xy[..., 1],
        "heading": batch.heading,
        "curvature": batch.curvature,
        "speed_limit_mps": graph.speed_limit_mps[lane],
        "lane_type": graph.types[lane],
        "signal_state": signal,
        "stop_sign": graph.stop_sign[lane],
        "stop_point": _stop_point_flags(
            graph, agents.plans, batch, agents.stops, windows_of, cfg.stop_point_radius_m
        ),
        "left_boundary": graph.left_boundary[batch.point],
        "right_boundary": graph.right_boundary[batch.point],
        "lane_id": graph.ids[lane],
        "valid": batch.valid,
    }
    waypoints: dict[str, np.ndarray] = {}
    for name, dtype in WAYPOINT_CHANNELS.items():
        grid: np.ndarray = np.zeros((w, s, r, p), dtype=dtype)
        if where:
            grid[at] = values[name]
        waypoints[name] = grid
    return waypoints
