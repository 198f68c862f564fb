"""The route search on lane graphs drawn by hand and on the real sample: every distinct road
ahead within the routes' reach is found (when there are at most ``max_routes``), none
twice, and the search ends on cycles."""

from __future__ import annotations

import numpy as np
import pytest

from womd_tools.maps.lane_graph import LaneGraph, graph_of_polylines, lane_graph
from womd_tools.maps.routes import (
    DUPLICATE_TOLERANCE_M,
    RouteConfig,
    RoutePlan,
    StartKind,
    distinct_plans,
    distinct_rows,
    lane_sequences,
    match_lanes,
    plan_routes,
    reaching,
    resample,
)
from womd_tools.scenario.enums import ObjectType

SPACING = 0.5  # WOMD's lane point spacing


def straight(start, heading, length):
    s = np.arange(0.0, length + 1e-9, SPACING)
    return np.asarray(start) + s[:, None] * [np.cos(heading), np.sin(heading)]


def arc(start, heading, length, radius):
    """A left (radius > 0) or right (< 0) turn of ``length`` metres."""
    s = np.arange(0.0, length + 1e-9, SPACING)
    angle = heading + s / radius
    centre = np.asarray(start) + radius * np.array([-np.sin(heading), np.cos(heading)])
    return centre + radius * np.stack([np.sin(angle), -np.cos(angle)], axis=1)


def end(polyline):
    direction = polyline[-1] - polyline[-2]
    return polyline[-1], float(np.arctan2(direction[1], direction[0]))


def routes(graph: LaneGraph, cfg: RouteConfig | None = None):
    cfg = cfg or RouteConfig()
    plans = plan_routes(graph, [(0, 0)], cfg)
    return plans, resample(graph, plans, cfg)


def fork(first_length, branch_lengths, radii):
    """Lane 0 straight east for ``first_length``, then one branch per radius (0: straight)."""
    first = straight((0.0, 0.0), 0.0, first_length)
    start, heading = end(first)
    lanes = [first]
    for length, radius in zip(branch_lengths, radii, strict=True):
        lanes.append(
            straight(start, heading, length) if radius == 0 else arc(start, heading, length, radius)
        )
    return graph_of_polylines(lanes, [list(range(1, len(lanes)))] + [[]] * (len(lanes) - 1))


def test_a_fork_gives_both_roads():
    plans, _ = routes(fork(20.0, [100.0, 100.0], [0, 30.0]))
    assert sorted(p.lanes for p in plans) == [(0, 1), (0, 2)]


def test_a_fork_beyond_the_routes_reach_gives_one_route():
    """Branches that part after 99.5 m: within the 100 m the routes reach they are the same
    road, and only one is kept."""
    plans, batch = routes(fork(99.5, [20.0, 20.0], [20.0, -20.0]))
    assert len(plans) == 1
    assert batch.valid[0].all()


def test_the_far_road_is_not_crowded_out_by_branches_of_the_near_one():
    """Lane 0 (20 m) leads to a through road C (100 m) and to B (70 m), which fans out into
    four roads after 90 m. A depth-first walk returned the four B roads and never C."""
    first = straight((0.0, 0.0), 0.0, 20.0)
    start, heading = end(first)
    b = straight(start, heading, 70.0)
    c = arc(start, heading, 100.0, 40.0)
    b_end, b_heading = end(b)
    fans = [arc(b_end, b_heading, 40.0, r) for r in (15.0, 40.0, -40.0, -15.0)]
    graph = graph_of_polylines([first, b, c, *fans], [[1, 2], [3, 4, 5, 6], [], [], [], [], []])
    four, _ = routes(graph, RouteConfig(max_routes=4))
    assert (0, 2) in [p.lanes for p in four]
    five, batch = routes(graph, RouteConfig(max_routes=5))
    assert sorted(p.lanes for p in five) == [(0, 1, 3), (0, 1, 4), (0, 1, 5), (0, 1, 6), (0, 2)]
    _assert_distinct(batch)


def test_an_exit_that_forks_again_soon_does_not_crowd_out_the_other_exit():
    """Lane 0 (20 m) has two exits of 30 m: B fans out into four roads, C runs on as one
    (D, 80 m). Breadth first, B's four roads all came before C's one: the exit the AV drove
    was fifth, past max_routes=4 (issue 30, seen on real junctions). Each exit gets a
    route before any gets a second."""
    first = straight((0.0, 0.0), 0.0, 20.0)
    start, heading = end(first)
    b = arc(start, heading, 30.0, -60.0)
    c = arc(start, heading, 30.0, 60.0)
    fans = [arc(*end(b), 80.0, r) for r in (-20.0, -60.0, 60.0, 20.0)]
    d = straight(*end(c), 80.0)
    lanes = [first, b, c, *fans, d]
    exits = [[1, 2], [3, 4, 5, 6], [7], [], [], [], [], []]
    graph = graph_of_polylines(lanes, exits)
    breadth_first = [(0, 1, 3), (0, 1, 4), (0, 1, 5), (0, 1, 6), (0, 2, 7)]
    cfg = RouteConfig(max_routes=4)
    found = lane_sequences(graph, 0, 0, cfg, limit=12)
    assert sorted(map(tuple, found)) == sorted(breadth_first)  # the same roads, reordered
    plans, batch = routes(graph, cfg)
    assert [p.lanes for p in plans] == [(0, 1, 3), (0, 2, 7), (0, 1, 4), (0, 1, 5)]
    _assert_distinct(batch)


def test_a_roundabout_search_ends_with_distinct_routes():
    """Four quarter-circle lanes of a ring (radius 15 m, 23.6 m each), each with an exit
    road; the ring is a cycle."""
    radius, quarter = 15.0, np.pi / 2 * 15.0
    ring, exits_out = [], []
    start, heading = np.array([0.0, -radius]), 0.0
    for _ in range(4):
        lane = arc(start, heading, quarter, radius)
        ring.append(lane)
        start, heading = end(lane)
    for lane in ring:
        point, direction = end(lane)
        exits_out.append(straight(point, direction - np.pi / 4, 60.0))
    lanes = ring + exits_out
    exits = [[(k + 1) % 4, 4 + k] for k in range(4)] + [[] for _ in range(4)]
    graph = graph_of_polylines(lanes, exits)
    plans, batch = routes(graph, RouteConfig(max_routes=4))
    assert len(plans) == 4
    assert all(len(set(p.lanes)) == len(p.lanes) for p in plans)
    _assert_distinct(batch)
    # The first exit and the next ones round the ring are all offered.
    assert {p.lanes[-1] for p in plans} >= {4, 5}


def test_a_parking_loop_ends_and_offers_the_way_out():
    """A 60 m loop A -> B -> C -> A with an exit D from B."""
    a = straight((0.0, 0.0), 0.0, 20.0)
    b = arc(end(a)[0], end(a)[1], 20.0, 8.0)
    c = arc(end(b)[0], end(b)[1], 20.0, 8.0)
    d = straight(end(b)[0], end(b)[1], 80.0)
    graph = graph_of_polylines([a, b, c, d], [[1], [2, 3], [0], []])
    plans, batch = routes(graph)
    assert (0, 1, 3) in [p.lanes for p in plans]
    assert all(len(set(p.lanes)) == len(p.lanes) for p in plans)
    _assert_distinct(batch)


def test_distinct_plans_drops_the_same_lanes_offered_twice():
    graph = fork(20.0, [100.0, 100.0], [0, 30.0])
    twice = [RoutePlan((0, 1), 0, StartKind.OWN_LANE)] * 2 + [
        RoutePlan((0, 2), 0, StartKind.OWN_LANE)
    ]
    assert [p.lanes for p in distinct_plans(graph, twice, RouteConfig())] == [(0, 1), (0, 2)]


def _assert_distinct(batch):
    for a in range(len(batch.valid)):
        for b in range(a):
            both = batch.valid[a] & batch.valid[b]
            gap = np.hypot(*(batch.xy[a][both] - batch.xy[b][both]).T)
            assert gap.max() > DUPLICATE_TOLERANCE_M, (a, b)


def _every_road(graph: LaneGraph, lane: int, index: int, cfg: RouteConfig) -> list[tuple]:
    """Brute force: every lane sequence from the start to the routes' reach (depth first,
    unbounded), as the truth the search is checked against."""
    found = []
    start_arc = float(graph.arc[graph.offsets[lane] + index])

    def walk(path, covered):
        exits = [e for e in graph.exits[path[-1]] if e not in path]
        if covered >= cfg.length_m or not exits:
            found.append(tuple(path))
            return
        for e in exits:
            walk([*path, e], covered + graph.length(e))

    walk([lane], graph.length(lane) - start_arc)
    return found


def test_on_the_real_sample_every_distinct_road_is_found_and_none_twice(scenario, windows):
    graph = lane_graph(scenario)
    cfg = RouteConfig()
    checked = 0
    for k in range(windows.ids.shape[0]):
        slots = np.flatnonzero(windows.slot_valid[k])
        xy = np.stack([windows.history["x"][k, slots, -1], windows.history["y"][k, slots, -1]], 1)
        heading = windows.history["heading"][k, slots, -1].astype(np.float64)
        for starts, _ in match_lanes(graph, xy, heading, windows.types[k, slots], cfg):
            if not starts:
                continue
            lane, index = starts[0]
            plans = plan_routes(graph, [(lane, index)], cfg)
            batch = resample(graph, plans, cfg)
            plans = [p for p in plans if p.start_kind == StartKind.OWN_LANE]
            _assert_distinct(batch)
            truth = [
                RoutePlan(p, index, StartKind.OWN_LANE)
                for p in _every_road(graph, lane, index, cfg)
            ]
            roads = distinct_plans(graph, truth, RouteConfig(max_routes=len(truth)))
            if len(roads) <= cfg.max_routes:
                assert len(plans) == len(roads), (k, lane, [p.lanes for p in roads])
                checked += 1
    assert checked >= 10


@pytest.mark.parametrize("kind", [ObjectType.VEHICLE])
def test_route_curvature_is_bounded_by_the_road_on_the_real_sample(context, kind):
    """|curvature| on every valid waypoint of the real sample's routes stays below 1/3 m^-1
    (a 3 m radius, tighter than any road lane): no +-2 pi jumps where headings cross +-pi."""
    valid = context.waypoints["valid"]
    curvature = np.abs(context.waypoints["curvature"][valid])
    assert curvature.size > 1000
    assert curvature.max() < 1 / 3, curvature.max()


@pytest.mark.parametrize("order", ["longer first", "shorter first"])
def test_a_route_on_a_longer_routes_road_is_dropped_and_counted(order):
    """The agent is 2.5 m before the end of lane 0, so its exit lane 1 is a start lane too;
    the route from lane 1 is lane 0's route started 2.5 m later (the map ends after lane 1).
    Whichever comes first, the longer one is kept, and the other counts as the same road."""
    a = straight((0.0, 0.0), 0.0, 20.0)
    b = straight(end(a)[0], end(a)[1], 30.0)
    graph = graph_of_polylines([a, b], [[1], []])
    near_end = len(a) - 1 - int(2.5 / SPACING)
    longer = RoutePlan((0, 1), near_end, StartKind.OWN_LANE)
    shorter = RoutePlan((1,), 0, StartKind.OWN_LANE)
    plans = [longer, shorter] if order == "longer first" else [shorter, longer]
    cfg = RouteConfig()
    batch = resample(graph, plans, cfg)
    assert int(batch.valid[plans.index(shorter)].sum()) < int(
        batch.valid[plans.index(longer)].sum()
    )
    kept, same_road = distinct_rows(batch, [0, 1], cfg.max_routes, cfg.spacing_m)
    assert [plans[k] for k in kept] == [longer]
    assert same_road == 1
    # a neighbour lane 3.5 m to the side is another road
    c = straight((0.0, 3.5), 0.0, 50.0)
    beside = graph_of_polylines([a, b, c], [[1], [], []])
    both = [longer, RoutePlan((2,), 0, StartKind.LEFT_NEIGHBOUR)]
    kept, same_road = distinct_rows(
        resample(beside, both, cfg), [0, 1], cfg.max_routes, cfg.spacing_m
    )
    assert (len(kept), same_road) == (2, 0)


def test_an_agent_past_the_end_of_a_dead_end_lane_gets_no_route_not_a_point():
    """Its nearest lane point is the dead end's last, within the matching tolerance: the
    route from there is one waypoint long. No route is kept of it (the maps stage gives
    the agent NoRouteReason.PAST_LANE_END); one behind the end keeps its road."""
    graph = graph_of_polylines([straight((0.0, 0.0), 0.0, 40.0)], [[]])
    cfg = RouteConfig()
    xy = np.array([[42.3, 0.0], [35.0, 0.0]])  # 2.3 m past the end; 5 m before it
    matches = match_lanes(graph, xy, np.zeros(2), np.full(2, ObjectType.VEHICLE), cfg)
    past, before = (plan_routes(graph, starts, cfg) for starts, _ in matches)
    batch = resample(graph, [*past, *before], cfg)
    assert batch.valid[0].sum() == 1  # the point the agent has driven past
    assert reaching(batch, list(range(len(past) + len(before)))) == [len(past)]
