"""Routes for one agent: match its pose to lanes, follow exit lanes, resample at 1 m.

Matching takes the lanes that have a point within the distance tolerance of the agent whose
direction there is within the heading tolerance; the nearest ``max_start_lanes`` of them
start routes, and so do their left and right neighbours at the matched point (where a lane
change is possible). From each start, a breadth-first walk over exit lanes collects lane
sequences until they reach ``length_m`` beyond the start point or end, so every road that
leaves a junction is tried before variants that part far ahead; no lane appears twice in one
route and the walk expands at most ``max_expansions`` lanes, so it always ends. A route whose
waypoints coincide with another's (within ``DUPLICATE_TOLERANCE_M``), or lie on a longer
one's road, is dropped and counted; own lanes rank first, then neighbours. Pedestrians get
no routes (their map context is crosswalks).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from womd_tools.configs import check_ranges, within
from womd_tools.geometry import (
    curvature_along,
    distance_to_segments,
    headings_along,
    squared_distances,
    wrap_angle,
)
from womd_tools.maps.lane_graph import LaneGraph
from womd_tools.scenario.enums import LaneType, NeighborField, ObjectType
from womd_tools.scenario.types import range_indices


class NoRouteReason(IntEnum):
    HAS_ROUTES = 0
    PADDING = 1  # no agent in the slot
    PEDESTRIAN = 2
    NO_LANE_NEAR = 3  # no lane of a usable type within the distance tolerance
    NO_LANE_ALIGNED = 4  # lanes near, none within the heading tolerance
    PAST_LANE_END = 5  # its lanes end behind it (past a dead end): no road ahead to follow


class StartKind(IntEnum):
    OWN_LANE = 0
    LEFT_NEIGHBOUR = 1
    RIGHT_NEIGHBOUR = 2


MIN_SPACING_M = 0.1
MAX_ROUTE_POINTS = 10_000  # per route; the default is 100
# Routes whose waypoints all lie this close to another route's are the same road.
DUPLICATE_TOLERANCE_M = 0.5
# Candidate sequences per start lane: enough to fill max_routes after duplicates go.
_CANDIDATES_PER_START = 3


@dataclass(frozen=True, slots=True)
class RouteConfig:
    length_m: float = within(0, 1000, default=100.0, low_open=True)
    # Below 0.1 m a 100 m route is over a thousand points per agent: memory, not detail.
    spacing_m: float = within(MIN_SPACING_M, 100, default=1.0)
    max_routes: int = within(1, 32, default=4)  # route counts are stored as int8
    max_start_lanes: int = within(1, 16, default=2)
    vehicle_distance_m: float = within(0, 50, default=3.0, low_open=True)
    cyclist_distance_m: float = within(0, 50, default=4.0, low_open=True)
    heading_tolerance_rad: float = within(0, np.pi, default=np.pi / 4, low_open=True)
    max_expansions: int = within(1, 100_000, default=256)

    def __post_init__(self) -> None:
        check_ranges(self)
        # at least 3 for a heading and a curvature at every waypoint (a spacing_m above
        # length_m gives fewer)
        if not 3 <= self.num_points <= MAX_ROUTE_POINTS:
            raise ValueError(
                f"maps.routes: length_m / spacing_m = {self.num_points} waypoints per route, "
                f"outside [3, {MAX_ROUTE_POINTS}]"
            )

    @property
    def num_points(self) -> int:
        return round(self.length_m / self.spacing_m)


@dataclass(frozen=True, slots=True)
class RoutePlan:
    """A candidate route before resampling: lane positions and where it starts."""

    lanes: tuple[int, ...]  # lane positions in the graph, in driving order
    start_index: int  # point index in the first lane
    start_kind: StartKind


@dataclass(frozen=True, slots=True)
class RouteBatch:
    """``n`` routes resampled at once; rows follow the plans given to :func:`resample`."""

    xy: np.ndarray  # (n, P, 2) float64 waypoints
    heading: np.ndarray  # (n, P) float64
    curvature: np.ndarray  # (n, P) float64 1/m
    point: np.ndarray  # (n, P) int64 flat graph point at or before each waypoint
    valid: np.ndarray  # (n, P) bool, False past the end of the lanes

    def take(self, rows: list[int]) -> RouteBatch:
        """The routes ``rows``, in that order."""
        index = np.asarray(rows, dtype=np.int64)
        return RouteBatch(
            self.xy[index],
            self.heading[index],
            self.curvature[index],
            self.point[index],
            self.valid[index],
        )


_USABLE = {
    ObjectType.VEHICLE: (LaneType.UNDEFINED, LaneType.FREEWAY, LaneType.SURFACE_STREET),
    ObjectType.CYCLIST: (LaneType.UNDEFINED, LaneType.SURFACE_STREET, LaneType.BIKE_LANE),
}


def match_lanes(
    graph: LaneGraph, xy: np.ndarray, heading: np.ndarray, types: np.ndarray, cfg: RouteConfig
) -> list[tuple[list[tuple[int, int]], NoRouteReason]]:
    """Per agent (``xy`` ``(n, 2)``, ``heading``/``types`` ``(n,)``): start lanes
    ``(lane, point index)`` nearest first, or why there are none.

    All agents at once, over (agent, lane point) pairs: only points within an agent's
    tolerance in x can be near it, one slice of the x-ordered points each (a hair wider, so
    that rounding cannot drop one), and of those only the ones within it in y."""
    types = np.asarray(types)
    results: list[tuple[list[tuple[int, int]], NoRouteReason]] = [
        ([], NoRouteReason.PEDESTRIAN) for _ in range(types.shape[0])
    ]
    agents = np.flatnonzero(types != ObjectType.PEDESTRIAN)
    if agents.size == 0:
        return results
    cyclist = types[agents] == ObjectType.CYCLIST
    tolerance = np.where(cyclist, cfg.cyclist_distance_m, cfg.vehicle_distance_m)
    x, y = xy[agents, 0], xy[agents, 1]
    xs = graph.points[graph.by_x, 0]
    lo = np.searchsorted(xs, x - (tolerance + 1e-6), side="left")
    hi = np.searchsorted(xs, x + (tolerance + 1e-6), side="left")
    counts = np.maximum(hi - lo, 0)
    agent = np.repeat(np.arange(agents.size), counts)
    points = graph.by_x[range_indices(lo, counts)]
    # the same for y: no farther in y than in distance (hypot(dx, dy) >= |dy|)
    dy = graph.points[points, 1] - y[agent]
    inside = np.abs(dy) <= tolerance[agent] + 1e-6
    agent, points, dy = agent[inside], points[inside], dy[inside]
    distance = np.hypot(graph.points[points, 0] - x[agent], dy)
    usable = np.stack(  # per lane, for a vehicle (row 0) and a cyclist (row 1)
        [np.isin(graph.types, np.asarray(_USABLE[t], dtype=np.int8)) for t in _USABLE]
    )
    near = usable[cyclist[agent].astype(np.int64), graph.owner[points]]
    near &= distance <= tolerance[agent]
    turn = np.abs(wrap_angle(graph.heading[points] - heading[agents][agent]))
    chosen = near & (turn <= cfg.heading_tolerance_rad)
    # nearest first, ties in point order; then each lane once, at most max_start_lanes
    picked = np.flatnonzero(chosen)
    picked = picked[np.lexsort((points[picked], distance[picked], agent[picked]))]
    lane = graph.owner[points[picked]].astype(np.int64)
    _, first = np.unique(agent[picked] * graph.num_lanes + lane, return_index=True)
    first.sort()
    picked, lane = picked[first], lane[first]
    group_start = np.searchsorted(agent[picked], agent[picked], side="left")
    keep = (np.arange(picked.size) - group_start) < cfg.max_start_lanes
    picked, lane = picked[keep], lane[keep]
    starts: list[list[tuple[int, int]]] = [[] for _ in range(agents.size)]
    within = points[picked] - graph.offsets[lane]
    for k, start_lane, index in zip(
        agent[picked].tolist(), lane.tolist(), within.tolist(), strict=True
    ):
        starts[k].append((start_lane, index))
    any_near = np.bincount(agent, weights=near, minlength=agents.size) > 0
    for k, index in enumerate(agents.tolist()):
        if starts[k]:
            results[index] = (starts[k], NoRouteReason.HAS_ROUTES)
        else:
            reason = NoRouteReason.NO_LANE_ALIGNED if any_near[k] else NoRouteReason.NO_LANE_NEAR
            results[index] = ([], reason)
    return results


def _neighbour_start(rows: np.ndarray, index: int) -> tuple[int, int] | None:
    for row in rows:
        if row[NeighborField.SELF_START] <= index <= row[NeighborField.SELF_END]:
            offset = index - int(row[NeighborField.SELF_START])
            at = min(
                int(row[NeighborField.NEIGHBOR_START]) + offset,
                int(row[NeighborField.NEIGHBOR_END]),
            )
            return int(row[NeighborField.FEATURE_ID]), at
    return None


def lane_sequences(
    graph: LaneGraph, lane: int, index: int, cfg: RouteConfig, limit: int | None = None
) -> list[list[int]]:
    """Lane sequences from ``lane`` (at point ``index``) reaching ``length_m`` or a dead end,
    found breadth first: every continuation at a branch point is followed one lane further
    before any is followed two, so the distinct roads ahead come out before variants that
    part only far ahead; then ordered by :func:`cover_branches`. At most ``limit`` (default
    ``max_routes``) sequences and ``max_expansions`` expanded lanes; no lane twice in one
    sequence."""
    limit = cfg.max_routes if limit is None else limit
    sequences: list[list[int]] = []
    expansions = 0
    start_arc = float(graph.arc[graph.offsets[lane] + index])
    queue: deque[tuple[list[int], float]] = deque([([lane], graph.length(lane) - start_arc)])
    while queue and len(sequences) < limit:
        path, covered = queue.popleft()
        expansions += 1
        exits = [e for e in graph.exits[path[-1]] if e not in path]
        if covered >= cfg.length_m or not exits or expansions >= cfg.max_expansions:
            sequences.append(path)
            continue
        queue.extend(([*path, nxt], covered + graph.length(nxt)) for nxt in exits)
    return cover_branches(sequences)


def cover_branches(sequences: list[list[int]], depth: int = 1) -> list[list[int]]:
    """``sequences`` (sharing their first ``depth`` lanes) reordered so that at every fork
    each exit gets its first sequence before any exit gets a second: round robin over the
    exits, recursively, breadth-first order kept within an exit. Breadth first alone let
    an exit that forks again soon fill the budget before a longer exit's one road came out
    (the AV's driven exit came fifth of four)."""
    if len(sequences) <= 1:
        return sequences
    by_exit: dict[int, list[list[int]]] = {}
    for sequence in sequences:  # a sequence ending here is an exit of its own (-1 - k)
        key = sequence[depth] if depth < len(sequence) else -1 - len(by_exit)
        by_exit.setdefault(key, []).append(sequence)
    if len(by_exit) == 1:
        return cover_branches(sequences, depth + 1)
    branches = [cover_branches(group, depth + 1) for group in by_exit.values()]
    return [b[k] for k in range(max(map(len, branches))) for b in branches if k < len(b)]


def resample(graph: LaneGraph, plans: list[RoutePlan], cfg: RouteConfig) -> RouteBatch:
    """Waypoints every ``spacing_m`` from each plan's start along its lanes, all at once.

    Consecutive lanes share their junction point, so each lane after the first starts at
    its second point. All routes are laid end to end on one axis (route ``r`` occupies
    ``[r * span, r * span + length]``) so one ``searchsorted`` finds every waypoint's segment.
    """
    n, p = len(plans), cfg.num_points
    if n == 0:
        empty = np.zeros((0, p))
        return RouteBatch(np.zeros((0, p, 2)), empty, empty, empty.astype(np.int64), empty > 0)
    # Every (plan, lane) piece's range of flat points, then all ranges concatenated.
    lanes = np.fromiter((lane for plan in plans for lane in plan.lanes), np.int64)
    per_plan = np.fromiter((len(plan.lanes) for plan in plans), np.int64, n)
    owner = np.repeat(np.arange(n), per_plan)
    opens_plan = np.r_[0, np.cumsum(per_plan)[:-1]]
    first, end = graph.offsets[lanes].astype(np.int64), graph.offsets[lanes + 1].astype(np.int64)
    first += np.minimum(1, end - first - 1)
    start_index = np.fromiter((plan.start_index for plan in plans), np.int64, n)
    first[opens_plan] = graph.offsets[lanes[opens_plan]] + start_index
    counts = np.maximum(end - first, 0)
    flat = range_indices(first, counts)
    route = np.repeat(owner, counts)
    xy = graph.points[flat]
    step = np.hypot(*np.diff(xy, axis=0).T)
    step[route[1:] != route[:-1]] = 0.0
    arc = np.concatenate([[0.0], np.cumsum(step)])
    first_of_route = np.searchsorted(route, np.arange(n))
    arc -= arc[first_of_route][route]
    length = np.zeros(n)
    np.maximum.at(length, route, arc)
    span = cfg.length_m + float(length.max()) + 1.0
    key = route * span + arc  # increasing along the concatenation
    s = np.arange(p) * cfg.spacing_m
    query = (np.arange(n)[:, None] * span + s[None, :]).reshape(-1)
    last_of_route = np.r_[first_of_route[1:], route.shape[0]] - 1
    rows = np.repeat(np.arange(n), p)
    seg = np.clip(
        np.searchsorted(key, query, side="right") - 1, first_of_route[rows], last_of_route[rows]
    )
    nxt = np.minimum(seg + 1, last_of_route[rows])
    gap = key[nxt] - key[seg]
    t = np.where(gap > 0, (query - key[seg]) / np.where(gap > 0, gap, 1.0), 0.0).clip(0, 1)
    points = xy[seg] + t[:, None] * (xy[nxt] - xy[seg])
    valid = (s[None, :] <= length[:, None] + 1e-9).reshape(-1)
    sx, sy = points[:, 0].reshape(n, p), points[:, 1].reshape(n, p)
    heading = headings_along(np.stack([sx, sy], axis=-1))
    count = valid.reshape(n, p).sum(axis=1)
    # Past the end (and on routes too short for a direction) keep the last known heading.
    lane_heading = graph.heading[flat[first_of_route]]
    last_valid = np.maximum(count - 2, 0)
    held = np.where(count >= 2, heading[np.arange(n), last_valid], lane_heading)
    beyond = np.arange(p)[None, :] >= np.maximum(count - 1, 0)[:, None]
    heading = np.where(beyond, held[:, None], heading)
    curvature = curvature_along(heading, cfg.spacing_m)
    return RouteBatch(
        xy=np.stack([sx, sy], axis=-1),
        heading=heading,
        curvature=curvature,
        point=flat[seg].reshape(n, p),
        valid=valid.reshape(n, p),
    )


def candidate_plans(
    graph: LaneGraph, starts: list[tuple[int, int]], cfg: RouteConfig
) -> list[RoutePlan]:
    """Every candidate plan in rank order: own lanes first, then left and right
    neighbours, taken round-robin over the starts so that neighbour lanes are not crowded
    out by branching; the same lanes from two starts once (a second own lane may be a
    neighbour lane too). :func:`distinct_rows` then keeps those of distinct geometry."""
    if not starts:
        return []
    heads: list[tuple[int, int, StartKind]] = [(lane, i, StartKind.OWN_LANE) for lane, i in starts]
    own_lane, own_index = starts[0]
    for kind, rows in (
        (StartKind.LEFT_NEIGHBOUR, graph.left[own_lane]),
        (StartKind.RIGHT_NEIGHBOUR, graph.right[own_lane]),
    ):
        found = _neighbour_start(rows, own_index)
        if found is not None:
            heads.append((*found, kind))
    limit = _CANDIDATES_PER_START * cfg.max_routes
    branches = [(i, kind, lane_sequences(graph, lane, i, cfg, limit)) for lane, i, kind in heads]
    candidates: list[RoutePlan] = []
    taken: set[tuple[int, ...]] = set()
    for depth in range(max(len(b[2]) for b in branches)):
        for index, kind, sequences in branches:
            if depth < len(sequences) and tuple(sequences[depth]) not in taken:
                taken.add(tuple(sequences[depth]))
                candidates.append(RoutePlan(tuple(sequences[depth]), index, kind))
    return candidates


def reaching(batch: RouteBatch, rows: list[int]) -> list[int]:
    """The rows of ``batch`` that reach ahead (two waypoints or more): a start at the end of
    a dead-end lane, the agent past it, leaves a route of one waypoint, no road to follow
    (the agent gets no route from it, :attr:`NoRouteReason.PAST_LANE_END` if none is left)."""
    return [row for row in rows if int(batch.valid[row].sum()) >= 2]


def distinct_rows(
    batch: RouteBatch, rows: list[int], max_routes: int, spacing_m: float
) -> tuple[list[int], int]:
    """The first ``max_routes`` of ``rows`` (resampled candidates in rank order) that are
    distinct roads, and how many were dropped as the same road as a kept one.

    A candidate whose waypoints all lie within ``DUPLICATE_TOLERANCE_M`` of a kept route
    (its waypoints in step, or anywhere on its polyline: the same road started a few metres
    later on the next lane) is dropped; one that a kept route lies on in turn, and is longer,
    takes that route's place. These are a branch that parts beyond the route's reach,
    overlapping lanes of a junction, a second start lane that is the first one's exit."""
    kept: list[int] = []
    dropped = 0
    lines: dict[int, np.ndarray] = {}  # each candidate's valid waypoints, taken out once

    def line(row: int) -> np.ndarray:
        if row not in lines:
            lines[row] = batch.xy[row][batch.valid[row]]
        return lines[row]

    for row in rows:
        if len(kept) == max_routes:
            break
        if any(
            _same_road(line(row), line(k)) or _lies_on(line(row), line(k), spacing_m) for k in kept
        ):
            dropped += 1
            continue
        shorter = [j for j, k in enumerate(kept) if _lies_on(line(k), line(row), spacing_m)]
        if shorter:  # the longer road keeps the first one's rank; the others go
            kept[shorter[0]] = row
            kept = [k for j, k in enumerate(kept) if j not in shorter[1:]]
            dropped += len(shorter)
            continue
        kept.append(row)
    return kept, dropped


def plan_routes(
    graph: LaneGraph, starts: list[tuple[int, int]], cfg: RouteConfig
) -> list[RoutePlan]:
    """Up to ``max_routes`` plans of distinct geometry for one agent (the maps stage does
    the same for all agents of a scenario with one resampling)."""
    return distinct_plans(graph, candidate_plans(graph, starts, cfg), cfg)


def distinct_plans(
    graph: LaneGraph, candidates: list[RoutePlan], cfg: RouteConfig
) -> list[RoutePlan]:
    batch = resample(graph, candidates, cfg)
    kept, _ = distinct_rows(batch, list(range(len(candidates))), cfg.max_routes, cfg.spacing_m)
    return [candidates[j] for j in kept]


def _lies_on(inner: np.ndarray, outer: np.ndarray, spacing_m: float) -> bool:
    """Whether the route of valid waypoints ``inner`` is no longer than that of ``outer``
    and every waypoint of it lies within ``DUPLICATE_TOLERANCE_M`` of ``outer``'s polyline.

    Decided from the distances to ``outer``'s waypoints where they settle it (its two ends
    first): a point that close to a waypoint is that close to the polyline, and one farther
    from every waypoint than that plus half the step between them (``spacing_m`` along the
    route, so no more in a straight line) is not."""
    if len(inner) > len(outer) or len(outer) < 2:
        return False
    # the waypoint distances settle only what is clear by more than rounding
    slack = DUPLICATE_TOLERANCE_M + spacing_m / 2 + 1e-9

    def to_waypoints(points: np.ndarray) -> np.ndarray:
        nearest: np.ndarray = np.sqrt(squared_distances(points, outer).min(axis=1))
        return nearest

    if to_waypoints(inner[[0, -1]]).max() > slack:
        return False
    nearest = to_waypoints(inner)
    if nearest.max() > slack:
        return False
    unsettled = inner[nearest > DUPLICATE_TOLERANCE_M - 1e-9]
    distance = distance_to_segments(unsettled, outer[:-1], outer[1:])
    return bool((distance <= DUPLICATE_TOLERANCE_M).all())


def _same_road(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two routes' valid waypoints (which come first) are the same road in step:
    they end within a waypoint of each other and every common waypoint lies within
    ``DUPLICATE_TOLERANCE_M``."""
    if abs(len(a) - len(b)) > 1:  # one ends well before the other
        return False
    both = min(len(a), len(b))
    gap = np.hypot(*(a[:both] - b[:both]).T)
    return bool(both > 0 and gap.max() <= DUPLICATE_TOLERANCE_M)
