"""Road layouts of the synthetic world: lane graphs with everything WOMD maps carry.

Four layouts: ``straight`` (a two-way road, three lanes one way and two the other, a mid-block
crosswalk), ``curved`` (the same bent through a 180 m radius), ``intersection`` (four arms of
two lanes each way, turn connectors, two signal phases, crosswalks on every arm) and
``merge`` (a two-lane road that an on-ramp joins). Lanes are centre polylines at about
0.5 m spacing, cut into segments linked by entry/exit ids; parallel lanes of a segment have
the same number of points, so their neighbour index ranges are the whole lane.

Traffic rules the simulator reads from the road: ``Lane.phase`` (the signal phase that
controls the lane's end), ``Lane.yields`` (left turns and the on-ramp give way at their
conflicts) and ``Lane.lane_change`` (whether vehicles may change out of the lane).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from womd_tools.geometry import arc_length, bezier, crossing, offset, resample
from womd_tools.scenario.enums import LaneType, RoadEdgeType, RoadLineType, SignalState

LANE_WIDTH = 3.5
SPACING = 0.5
MPH = 0.44704  # m/s per mph
LAYOUTS = ("straight", "curved", "intersection", "merge")


@dataclass
class Lane:
    id: int
    points: np.ndarray  # (P, 2)
    speed_limit_mph: float
    type: LaneType = LaneType.SURFACE_STREET
    entries: list[int] = field(default_factory=list)
    exits: list[int] = field(default_factory=list)
    left: int | None = None  # neighbour lane ids, index ranges the whole lane
    right: int | None = None
    left_boundary: tuple[int, int] | None = None  # (feature id, RoadLineType/edge type)
    right_boundary: tuple[int, int] | None = None
    phase: int | None = None
    yields: bool = False
    lane_change: bool = True
    interpolating: bool = False

    @property
    def length(self) -> float:
        return arc_length(self.points)

    @property
    def speed_limit_mps(self) -> float:
        return self.speed_limit_mph * MPH


@dataclass(frozen=True, slots=True)
class Conflict:
    """Where a yielding lane meets a priority lane (arc lengths along each)."""

    yielding: int
    s_yielding: float
    priority: int
    s_priority: float


@dataclass(frozen=True, slots=True)
class CrosswalkCrossing:
    lane: int
    s: float  # along the lane
    crosswalk: int
    point: np.ndarray  # (2,)


@dataclass
class Road:
    layout: str
    lanes: dict[int, Lane]
    lines: list[tuple[int, int, np.ndarray]]  # (feature id, RoadLineType, points)
    edges: list[tuple[int, int, np.ndarray]]  # (feature id, RoadEdgeType, points)
    crosswalks: list[tuple[int, np.ndarray]]  # (feature id, polygon (4, 2))
    walkways: list[tuple[int, np.ndarray, np.ndarray, int | None]]  # crosswalk, ends, phase
    stop_signs: list[tuple[int, list[int], np.ndarray]]
    routes: list[tuple[int, ...]]  # lane id sequences that traffic drives
    av_routes: list[int]  # indices of routes the AV may start on
    cyclist_routes: list[int]
    cycle: list[tuple[float, tuple[SignalState, ...]]]  # (seconds, state per phase)
    conflicts: list[Conflict] = field(default_factory=list)
    crossings: list[CrosswalkCrossing] = field(default_factory=list)

    def signal_states(self, time_s: np.ndarray, start_s: float) -> np.ndarray:
        """``(len(time_s), phases)`` state of each phase at each time."""
        if not self.cycle:
            return np.zeros((len(time_s), 0), dtype=np.int8)
        ends = np.cumsum([d for d, _ in self.cycle])
        at = np.searchsorted(ends, (time_s + start_s) % ends[-1], side="right")
        table = np.array([states for _, states in self.cycle], dtype=np.int8)
        out: np.ndarray = table[at]
        return out


class _Ids:
    def __init__(self) -> None:
        self.next = 100

    def __call__(self) -> int:
        self.next += 1
        return self.next


def _corridor(
    centre: np.ndarray,
    num_lanes: int,
    mph: float,
    ids: _Ids,
    lanes: dict[int, Lane],
    lines: list[tuple[int, int, np.ndarray]],
    *,
    segment_m: float,
    inner: tuple[int, int] | None,
    lane_type: LaneType = LaneType.SURFACE_STREET,
    lane_change: bool = True,
) -> list[list[int]]:
    """Lanes to the right of ``centre`` (in its direction), cut into segments; returns the
    lane ids per lane index, in driving order. ``inner`` is the boundary left of lane 0."""
    centre = resample(centre, SPACING)
    count = len(centre)
    cuts = np.unique(
        np.r_[np.arange(0, count - 1, max(int(segment_m / SPACING), 2)), count - 1]
    ).tolist()
    by_lane: list[list[int]] = [[] for _ in range(num_lanes)]
    for a, b in itertools.pairwise(cuts):
        piece = centre[a : b + 1]
        line_ids = []
        # lanes that may not be left are parted by solid lines, as a real road marks them
        between = (
            RoadLineType.BROKEN_SINGLE_WHITE if lane_change else RoadLineType.SOLID_SINGLE_WHITE
        )
        for k in range(1, num_lanes):
            line_id = ids()
            lines.append((line_id, between, offset(piece, -k * LANE_WIDTH)))
            line_ids.append(line_id)
        segment = []
        for k in range(num_lanes):
            lane = Lane(
                ids(),
                offset(piece, -(k + 0.5) * LANE_WIDTH),
                mph,
                lane_type,
                lane_change=lane_change,
            )
            lane.left_boundary = inner
            if k > 0:
                lane.left_boundary = (line_ids[k - 1], between)
            if k < num_lanes - 1:
                lane.right_boundary = (line_ids[k], between)
            lanes[lane.id] = lane
            segment.append(lane.id)
        for k, lane_id in enumerate(segment):
            lanes[lane_id].left = segment[k - 1] if k > 0 else None
            lanes[lane_id].right = segment[k + 1] if k + 1 < num_lanes else None
            if by_lane[k]:
                _link(lanes, by_lane[k][-1], lane_id)
            by_lane[k].append(lane_id)
    return by_lane


def _link(lanes: dict[int, Lane], a: int, b: int) -> None:
    lanes[a].exits.append(b)
    lanes[b].entries.append(a)


def _edge(ids: _Ids, points: np.ndarray, kind: RoadEdgeType) -> tuple[int, int, np.ndarray]:
    return (ids(), int(kind), resample(points, 2.0))


def _crosswalk(
    centre: np.ndarray, heading: float, half_length: float, width: float = 4.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rectangle across a road: ``centre``, road ``heading``; returns polygon and walk ends."""
    along = np.array([np.cos(heading), np.sin(heading)])
    across = np.array([-along[1], along[0]])
    polygon = np.array(
        [
            centre - along * width / 2 - across * half_length,
            centre + along * width / 2 - across * half_length,
            centre + along * width / 2 + across * half_length,
            centre - along * width / 2 + across * half_length,
        ]
    )
    return polygon, centre - across * (half_length + 1.0), centre + across * (half_length + 1.0)


def _two_way(
    centre: np.ndarray, forward: int, backward: int, mph: float, ids: _Ids, road: Road
) -> tuple[list[list[int]], list[list[int]]]:
    """A two-way road along ``centre``; returns forward and backward lane ids per index."""
    middle = ids()
    road.lines.append((middle, RoadLineType.SOLID_DOUBLE_YELLOW, resample(centre, 2.0)))
    inner = (middle, int(RoadLineType.SOLID_DOUBLE_YELLOW))
    fwd = _corridor(centre, forward, mph, ids, road.lanes, road.lines, segment_m=90.0, inner=inner)
    back = _corridor(
        centre[::-1], backward, mph, ids, road.lanes, road.lines, segment_m=90.0, inner=inner
    )
    edge_r = _edge(ids, offset(centre, -forward * LANE_WIDTH - 0.5), RoadEdgeType.BOUNDARY)
    edge_l = _edge(ids, offset(centre, backward * LANE_WIDTH + 0.5), RoadEdgeType.BOUNDARY)
    road.edges += [edge_r, edge_l]
    for lane_id in [*fwd[-1], *back[-1]]:
        edge = edge_r if lane_id in fwd[-1] else edge_l
        road.lanes[lane_id].right_boundary = (edge[0], RoadLineType.SOLID_SINGLE_WHITE)
    return fwd, back


def _empty(layout: str) -> Road:
    return Road(layout, {}, [], [], [], [], [], [], [], [], [])


def _straight_or_curved(layout: str, ids: _Ids) -> Road:
    road = _empty(layout)
    if layout == "straight":
        centre = np.array([[0.0, 0.0], [600.0, 0.0]])
    else:
        radius, sweep = 180.0, np.deg2rad(75)
        theta = np.linspace(-np.pi / 2, -np.pi / 2 + sweep, 120)
        arc = np.stack([120 + radius * np.cos(theta), radius + radius * np.sin(theta)], axis=1)
        end = arc[-1] + 150 * np.array([np.cos(sweep), np.sin(sweep)])
        centre = np.vstack([[0.0, 0.0], arc, end])
    fwd, back = _two_way(centre, 3, 2, 40.0, ids, road)
    road.routes = [tuple(lanes) for lanes in fwd + back]
    road.av_routes = [0, 1, 2]
    road.cyclist_routes = [2, 4]
    # A mid-block crosswalk across both directions.
    dense = resample(centre, SPACING)
    middle = len(dense) // 2
    heading = float(np.arctan2(*(dense[middle + 1] - dense[middle - 1])[::-1]))
    # centre the crosswalk on the whole roadway (3 lanes right, 2 left)
    normal = np.array([-np.sin(heading), np.cos(heading)])
    shift = -0.5 * LANE_WIDTH * normal
    polygon, start, end = _crosswalk(dense[middle] + shift, heading, 2.5 * LANE_WIDTH + 0.5)
    crosswalk = ids()
    road.crosswalks.append((crosswalk, polygon))
    road.walkways.append((crosswalk, start, end, None))
    return road


def _intersection(ids: _Ids) -> Road:
    road = _empty("intersection")
    box, arm = 18.0, 150.0
    arms = {}
    for name, angle in (
        ("south", -np.pi / 2),
        ("east", 0.0),
        ("north", np.pi / 2),
        ("west", np.pi),
    ):
        direction = np.array([np.cos(angle), np.sin(angle)])
        centre = np.array([direction * arm, direction * box])  # towards the middle
        inbound = {}
        outbound = {}
        middle = ids()
        road.lines.append((middle, RoadLineType.SOLID_DOUBLE_YELLOW, resample(centre, 2.0)))
        inner = (middle, int(RoadLineType.SOLID_DOUBLE_YELLOW))
        lanes_in = _corridor(
            centre,
            2,
            30.0,
            ids,
            road.lanes,
            road.lines,
            segment_m=70.0,
            inner=inner,
            lane_change=False,
        )
        lanes_out = _corridor(
            centre[::-1],
            2,
            30.0,
            ids,
            road.lanes,
            road.lines,
            segment_m=70.0,
            inner=inner,
            lane_change=False,
        )
        phase = 0 if name in ("south", "north") else 1
        for k in range(2):
            road.lanes[lanes_in[k][-1]].phase = phase
            inbound[k] = lanes_in[k]
            outbound[k] = lanes_out[k]
        for side, lanes in ((-1, lanes_in), (1, lanes_out)):
            edge = _edge(
                ids,
                offset(centre if side < 0 else centre[::-1], -2 * LANE_WIDTH - 0.5),
                RoadEdgeType.BOUNDARY,
            )
            road.edges.append(edge)
            road.lanes[lanes[-1][-1]].right_boundary = (edge[0], RoadLineType.SOLID_SINGLE_WHITE)
            road.lanes[lanes[-1][0]].right_boundary = (edge[0], RoadLineType.SOLID_SINGLE_WHITE)
        heading = angle + np.pi  # traffic heading into the box
        polygon, start, end = _crosswalk(direction * (box - 3.0), heading, 2 * LANE_WIDTH + 0.5)
        crosswalk = ids()
        road.crosswalks.append((crosswalk, polygon))
        # Pedestrians cross an arm while the traffic parallel to them (the other phase) goes.
        road.walkways.append((crosswalk, start, end, 1 - phase))
        arms[name] = (angle, inbound, outbound)
    order = ["south", "east", "north", "west"]
    for i, name in enumerate(order):
        angle, inbound, _ = arms[name]
        left, straight, right = order[(i - 1) % 4], order[(i + 2) % 4], order[(i + 1) % 4]
        moves = [
            (0, left, 0, "left"),
            (0, straight, 0, "through"),
            (1, straight, 1, "through"),
            (1, right, 1, "right"),
        ]
        for k_in, target, k_out, movement in moves:
            src = road.lanes[inbound[k_in][-1]]
            dst_id = arms[target][2][k_out][0]
            dst = road.lanes[dst_id]
            h0 = angle + np.pi
            h1 = arms[target][0]
            curve = resample(bezier(src.points[-1], h0, dst.points[0], h1), SPACING)
            connector = Lane(ids(), curve, 25.0, interpolating=True, lane_change=False)
            connector.yields = movement == "left"
            road.lanes[connector.id] = connector
            _link(road.lanes, src.id, connector.id)
            _link(road.lanes, connector.id, dst_id)
            road.routes.append((*inbound[k_in], connector.id, *arms[target][2][k_out]))
    road.av_routes = list(range(len(road.routes)))
    road.cyclist_routes = [
        r for r, lanes in enumerate(road.routes) if lanes[0] in {arms[n][1][1][0] for n in order}
    ]
    go, caution, stop = SignalState.GO, SignalState.CAUTION, SignalState.STOP
    road.cycle = [
        (12.0, (go, stop)),
        (3.0, (caution, stop)),
        (1.5, (stop, stop)),
        (12.0, (stop, go)),
        (3.0, (stop, caution)),
        (1.5, (stop, stop)),
    ]
    return road


def _merge(ids: _Ids) -> Road:
    road = _empty("merge")
    centre = np.array([[0.0, 0.0], [450.0, 0.0]])
    median = ids()
    road.edges.append((median, int(RoadEdgeType.MEDIAN), resample(centre, 2.0)))
    inner = (median, int(RoadLineType.SOLID_SINGLE_YELLOW))
    main = _corridor(centre, 2, 45.0, ids, road.lanes, road.lines, segment_m=75.0, inner=inner)
    merge_at = 3  # the ramp joins the right lane at the start of its 4th segment (225 m)
    join = road.lanes[main[1][merge_at]]
    ramp_points = resample(
        bezier(np.array([0.0, -60.0]), np.deg2rad(12), join.points[0], 0.0, 200), SPACING
    )
    ramp = Lane(ids(), ramp_points, 35.0, yields=True, lane_change=False)
    road.lanes[ramp.id] = ramp
    _link(road.lanes, ramp.id, join.id)
    edge = _edge(ids, offset(centre, -2 * LANE_WIDTH - 0.5), RoadEdgeType.BOUNDARY)
    road.edges.append(edge)
    ramp_edge = _edge(ids, offset(ramp_points, -LANE_WIDTH / 2 - 0.5), RoadEdgeType.BOUNDARY)
    road.edges.append(ramp_edge)
    ramp.right_boundary = (ramp_edge[0], RoadLineType.SOLID_SINGLE_WHITE)
    for lane_id in main[1]:
        road.lanes[lane_id].right_boundary = (edge[0], RoadLineType.SOLID_SINGLE_WHITE)
    road.routes = [tuple(main[0]), tuple(main[1]), (ramp.id, *main[1][merge_at:])]
    road.av_routes = [0, 1, 2]
    road.cyclist_routes = []
    for lane in road.lanes.values():
        lane.type = LaneType.FREEWAY
    return road


def _conflicts(road: Road) -> None:
    lanes = road.lanes
    for a in lanes.values():
        if not a.yields:
            continue
        for b in lanes.values():
            if b.id == a.id or b.yields or (a.phase is not None and a.phase != b.phase):
                continue
            shared_exit = set(a.exits) & set(b.exits)
            if shared_exit:
                road.conflicts.append(Conflict(a.id, a.length, b.id, b.length))
                continue
            if set(a.entries) & set(b.entries) or not (a.interpolating or b.interpolating):
                continue
            hit = crossing(a.points, b.points)
            if hit is not None:
                road.conflicts.append(Conflict(a.id, hit[0], b.id, hit[1]))
    for crosswalk, start, end, _ in road.walkways:
        walk = np.array([start, end])
        for lane in lanes.values():
            hit = crossing(lane.points, walk)
            if hit is not None:
                point = start + (end - start) * hit[1] / np.linalg.norm(end - start)
                road.crossings.append(CrosswalkCrossing(lane.id, hit[0], crosswalk, point))


def _phases_of_connectors(road: Road) -> None:
    """Connectors inherit the phase of the approach they leave, for conflict matching."""
    for lane in road.lanes.values():
        if lane.interpolating and lane.entries:
            entry = road.lanes[lane.entries[0]]
            lane.phase = entry.phase


def build_road(layout: str) -> Road:
    ids = _Ids()
    if layout in ("straight", "curved"):
        road = _straight_or_curved(layout, ids)
    elif layout == "intersection":
        road = _intersection(ids)
    elif layout == "merge":
        road = _merge(ids)
    else:
        raise ValueError(f"unknown layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    connectors_phase = {lane.id: lane.phase for lane in road.lanes.values()}
    _phases_of_connectors(road)
    _conflicts(road)
    # Only approach lanes carry signals; connectors' phases served the conflict matching.
    for lane in road.lanes.values():
        lane.phase = connectors_phase[lane.id]
    return road
