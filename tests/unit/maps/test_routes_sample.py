"""Routes and crosswalks on the real WOMD sample, checked against the lane graph itself."""

from __future__ import annotations

import itertools

import numpy as np

from womd_tools.maps.context import MapConfig
from womd_tools.maps.crosswalks import crosswalks_ahead
from womd_tools.maps.routes import (
    NoRouteReason,
    RouteConfig,
    StartKind,
    lane_sequences,
    match_lanes,
    plan_routes,
    resample,
)
from womd_tools.scenario.enums import ObjectType

CFG = MapConfig()  # the context fixture's (tests/unit/maps/conftest.py)


def _route_rows(context, k, slot):
    """Per route of (window k, slot): waypoints (n, 2), heading, lane ids, valid mask."""
    wp = context.waypoints
    for j in range(int(context.route_count[k, slot])):
        ok = wp["valid"][k, slot, j]
        xy = np.stack([wp["x"][k, slot, j][ok], wp["y"][k, slot, j][ok]], axis=1)
        yield xy, wp["heading"][k, slot, j][ok], wp["lane_id"][k, slot, j][ok]


def test_the_av_has_routes_in_every_window(context):
    assert (context.route_count[:, 0] >= 1).all()
    assert (context.no_route_reason[:, 0] == NoRouteReason.HAS_ROUTES).all()
    assert (context.av_reference_route >= 0).all()


def test_routes_follow_connected_lanes_of_the_graph(scenario, context, windows):
    lanes = scenario.map.lanes
    exits = {int(i): set(lanes.exit_lanes[k].tolist()) for k, i in enumerate(lanes.ids)}
    checked = 0
    for k in range(len(windows.current_step)):
        for slot in np.flatnonzero(windows.slot_valid[k]).tolist():
            for _, _, lane_ids in _route_rows(context, k, slot):
                # Consecutive distinct lanes along the route: each is an exit of the one before.
                sequence = lane_ids[np.r_[True, lane_ids[1:] != lane_ids[:-1]]].tolist()
                assert len(sequence) == len(set(sequence)), "a lane appears twice in a route"
                for a, b in itertools.pairwise(sequence):
                    assert b in exits[a], f"lane {b} is not an exit of lane {a}"
                checked += 1
    assert checked > 20


def test_waypoints_are_spaced_one_metre_within_100_m(context, windows):
    spacing = CFG.routes.spacing_m
    for k in range(len(windows.current_step)):
        for slot in np.flatnonzero(windows.slot_valid[k]).tolist():
            for xy, _, _ in _route_rows(context, k, slot):
                steps = np.hypot(*np.diff(xy, axis=0).T)
                # Chords across a lane's polyline vertex are a little shorter than 1 m.
                assert np.all(np.abs(steps - spacing) <= 0.05 * spacing), steps.min()
                assert (len(xy) - 1) * spacing <= CFG.routes.length_m


def test_route_heading_is_continuous_and_matches_direction(context, windows):
    for k in range(len(windows.current_step)):
        for slot in np.flatnonzero(windows.slot_valid[k]).tolist():
            for xy, heading, _ in _route_rows(context, k, slot):
                turn = np.abs(np.angle(np.exp(1j * np.diff(heading.astype(np.float64)))))
                # The sample's tightest turn lane bends ~18 degrees per metre (radius ~3 m);
                # a jump at a lane junction would be far larger.
                assert turn.max(initial=0.0) < np.deg2rad(30), np.rad2deg(turn.max())
                chord = np.arctan2(*np.diff(xy, axis=0)[:, ::-1].T)
                error = np.abs(np.angle(np.exp(1j * (chord - heading[:-1]))))
                assert np.median(error) < np.deg2rad(3)


def test_routes_start_at_the_agent(context, windows):
    for k in range(len(windows.current_step)):
        for slot in np.flatnonzero(context.route_count[k] > 0).tolist():
            agent = np.array([windows.history["x"][k, slot, -1], windows.history["y"][k, slot, -1]])
            kinds = context.route_start_kind[k, slot]
            for j, (xy, _, _) in enumerate(_route_rows(context, k, slot)):
                limit = CFG.routes.vehicle_distance_m + 1.0
                if kinds[j] != StartKind.OWN_LANE:
                    limit += 6.0  # a neighbour lane is about one lane width further away
                assert np.hypot(*(xy[0] - agent)) <= limit


def test_pedestrians_get_no_routes_and_a_reason(context, windows):
    pedestrians = (windows.types == ObjectType.PEDESTRIAN) & windows.slot_valid
    assert pedestrians.any()
    assert (context.route_count[pedestrians] == 0).all()
    assert (context.no_route_reason[pedestrians] == NoRouteReason.PEDESTRIAN).all()
    assert (context.no_route_reason[~windows.slot_valid] == NoRouteReason.PADDING).all()


def test_an_agent_far_from_every_lane_gets_no_lane_near(graph):
    far = graph.points.max(axis=0) + 500.0
    ((starts, reason),) = match_lanes(
        graph, far[None], np.zeros(1), np.array([ObjectType.VEHICLE]), CFG.routes
    )
    assert starts == []
    assert reason == NoRouteReason.NO_LANE_NEAR


def test_an_agent_facing_against_traffic_gets_no_lane_aligned(graph):
    lane = int(np.argmax(np.diff(graph.offsets)))
    point = int(graph.offsets[lane]) + 3
    ((starts, reason),) = match_lanes(
        graph,
        graph.points[point][None],
        np.array([graph.heading[point] + np.pi]),
        np.array([ObjectType.VEHICLE]),
        RouteConfig(vehicle_distance_m=0.1),
    )
    assert starts == []
    assert reason == NoRouteReason.NO_LANE_ALIGNED


def test_lane_search_ends_on_a_cyclic_graph(graph):
    """Every lane an exit of every other: the walk must still end, bounded by its settings."""
    from dataclasses import replace

    everything = list(range(graph.num_lanes))
    cyclic = replace(graph, exits=[everything for _ in everything])
    # the longest route its range allows: far beyond what 50 expansions reach here
    cfg = RouteConfig(length_m=1000.0, max_routes=4, max_expansions=50)
    sequences = lane_sequences(cyclic, 0, 0, cfg)
    assert 1 <= len(sequences) <= cfg.max_routes
    assert all(len(s) == len(set(s)) for s in sequences)
    plans = plan_routes(cyclic, [(0, 0)], cfg)
    assert resample(cyclic, plans, RouteConfig()).valid.any()


def test_neighbour_lane_routes_start_beside_the_own_lane(context, windows):
    kinds = context.route_start_kind[context.route_start_kind >= 0]
    assert {StartKind.OWN_LANE} <= set(kinds.tolist())
    # The sample's AV waits in a multi-lane approach: a neighbour lane route exists.
    assert (kinds != StartKind.OWN_LANE).any()
    assert context.lane_change_possible.dtype == bool


def test_crosswalks_ahead_match_brute_force(scenario, windows, context):
    crosswalks = scenario.map.crosswalks
    found_any = False
    for k in range(len(windows.current_step)):
        for slot in np.flatnonzero(windows.slot_valid[k]).tolist():
            xy = np.array([windows.history["x"][k, slot, -1], windows.history["y"][k, slot, -1]])
            heading = float(windows.history["heading"][k, slot, -1])
            expected = []
            for i in range(len(crosswalks.ids)):
                pts = crosswalks.points[i][:, :2] - xy
                d = np.hypot(pts[:, 0], pts[:, 1])
                along = pts[:, 0] * np.cos(heading) + pts[:, 1] * np.sin(heading)
                ok = (d <= CFG.crosswalk_distance_m) & (along >= -CFG.crosswalk_behind_m)
                if ok.any():
                    expected.append((d[ok].min(), int(crosswalks.ids[i])))
            expected_ids = [i for _, i in sorted(expected)][: CFG.max_crosswalks]
            count = int(context.crosswalk_count[k, slot])
            assert context.crosswalk_id[k, slot, :count].tolist() == expected_ids
            assert (context.crosswalk_id[k, slot, count:] == -1).all()
            found_any |= count > 0
            (got,) = crosswalks_ahead(
                crosswalks,
                xy[None],
                np.array([heading]),
                max_count=CFG.max_crosswalks,
                distance_m=CFG.crosswalk_distance_m,
                behind_m=CFG.crosswalk_behind_m,
            )
            assert [int(crosswalks.ids[i]) for i in got] == expected_ids
    assert found_any, "the sample's intersection has crosswalks in front of its agents"


def test_reference_route_is_the_one_the_logged_future_follows(context, windows):
    for k in range(len(windows.current_step)):
        ok = windows.future_valid[k, 0]
        future = np.stack([windows.future["x"][k, 0][ok], windows.future["y"][k, 0][ok]], axis=1)
        costs = []
        for j, (xy, _, _) in enumerate(_route_rows(context, k, 0)):
            if context.route_start_kind[k, 0, j] == StartKind.OWN_LANE:
                d = np.hypot(
                    future[:, None, 0] - xy[None, :, 0], future[:, None, 1] - xy[None, :, 1]
                )
                costs.append((d.min(axis=1).mean(), j))
        assert int(context.av_reference_route[k]) == min(costs)[1]
