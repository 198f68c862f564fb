"""The AV's logged future fits its routes when it stays within their lanes: sideways no
farther than half the lane's width (from the boundary lines, or the setting), not by a mean
distance."""

from __future__ import annotations

import numpy as np

from womd_tools.maps.context import MapConfig
from womd_tools.maps.filters import followed
from womd_tools.maps.lane_graph import graph_of_polylines, half_widths, lane_graph
from womd_tools.maps.routes import RouteConfig, RoutePlan, StartKind, resample
from womd_tools.scenario import scenario_from_proto
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.roads import LANE_WIDTH
from womd_tools.synth.world import WorldConfig, simulate

HALF = MapConfig().lane_half_width_m


def _straight_route():
    lane = np.stack([np.arange(0.0, 120.0, 0.5), np.zeros(240)], axis=1)
    graph = graph_of_polylines([lane], [[]])  # no boundary lines: the setting's width
    return graph, resample(graph, [RoutePlan((0,), 0, StartKind.OWN_LANE)], RouteConfig())


def _future(lateral):
    """50 positions 1 m apart along the lane, ``lateral`` metres to its left."""
    x = 10.0 + np.arange(50.0)
    return np.stack([x, np.broadcast_to(lateral, x.shape)], axis=1)


def test_a_driver_keeping_well_off_the_centre_but_in_the_lane_follows_it():
    graph, batch = _straight_route()
    # 1.5 m off the centre all along: a mean distance of 1.5 m (a 1 m mean refused it)
    assert followed(graph, _future(1.5), batch, [0], HALF)
    assert not followed(graph, _future(HALF + 0.2), batch, [0], HALF)


def test_a_driver_leaving_the_lane_for_a_second_does_not_follow_it():
    graph, batch = _straight_route()
    lateral = np.zeros(50)
    lateral[20:30] = 2.6  # onto the shoulder for 1 s: a mean distance of 0.52 m
    assert not followed(graph, _future(lateral), batch, [0], HALF)


def test_past_the_end_of_the_mapped_road_the_offset_is_sideways():
    graph, batch = _straight_route()
    beyond = np.stack([115.0 + np.arange(10.0), np.full(10, 0.3)], axis=1)  # the map ends at 119.5
    assert followed(graph, beyond, batch, [0], HALF)


def test_half_widths_come_from_the_lane_boundary_lines():
    """On the synthetic world's straight road every lane point has its boundary lines: a
    lane between two lane lines is LANE_WIDTH wide; beside the road edge, which lies 0.5 m
    beyond the outer lane's line, the mean of the two sides is 0.25 m more."""
    recording = simulate(0, "widths", "straight", 2, WorldConfig(duration_s=9.1))
    graph = lane_graph(scenario_from_proto(scenario_message(recording, np.random.default_rng(1))))
    widths = half_widths(graph, np.arange(len(graph.points)))
    between_lines = np.isclose(widths, LANE_WIDTH / 2, atol=0.01)
    beside_edge = np.isclose(widths, LANE_WIDTH / 2 + 0.25, atol=0.01)
    assert (between_lines | beside_edge).all()
    assert between_lines.any()
    assert beside_edge.any()
    assert np.isnan(half_widths(_straight_route()[0], np.arange(5))).all()
