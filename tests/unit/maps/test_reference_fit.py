"""The AV's logged future fits its routes when it stays on their surface: within the lane
(half its width from the boundary lines) where lines are recorded; where none are (a
junction's lanes), up to ``junction_offset_m`` sideways with no road edge and no oncoming
lane between, as a driver cuts a turn's corner. Only half a second off decides a window."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from womd_tools.maps.context import MapConfig
from womd_tools.maps.filters import MIN_OFF_STEPS, ReferenceReason, Surface, fit
from womd_tools.maps.lane_graph import graph_of_polylines, half_widths, lane_graph
from womd_tools.maps.routes import RouteConfig, RoutePlan, StartKind, resample
from womd_tools.scenario import scenario_from_proto
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.roads import LANE_WIDTH
from womd_tools.synth.world import WorldConfig, simulate

CFG = MapConfig()
SURFACE = Surface(CFG.lane_half_width_m, CFG.junction_offset_m)
HALF = CFG.lane_half_width_m
LINED_HALF = 1.75  # the hand-drawn lane's lines, 3.5 m apart
FOUND, LEFT_LANES, LEFT_ROAD = (
    ReferenceReason.FOUND,
    ReferenceReason.LEFT_LANES,
    ReferenceReason.LEFT_ROAD,
)


def _straight(lined: bool, others: list[np.ndarray] | None = None):
    """A lane along x from 0 to 119.5 m (and ``others``), its route; with ``lined``, boundary
    lines 1.75 m either side of it."""
    lane = np.stack([np.arange(0.0, 120.0, 0.5), np.zeros(240)], axis=1)
    polylines = [lane, *(others or [])]
    graph = graph_of_polylines(polylines, [[] for _ in polylines])
    if lined:
        on_lane = graph.owner == 0
        graph = replace(
            graph,
            left_line=np.where(on_lane, 900, -1),
            right_line=np.where(on_lane, 901, -1),
            lines={900: lane + np.array([0, LINED_HALF]), 901: lane - np.array([0, LINED_HALF])},
        )
    return graph, resample(graph, [RoutePlan((0,), 0, StartKind.OWN_LANE)], RouteConfig())


def _future(lateral):
    """50 positions 1 m apart along the lane, ``lateral`` metres to its left."""
    x = 10.0 + np.arange(50.0)
    return np.stack([x, np.broadcast_to(lateral, x.shape)], axis=1)


def _fit(graph, batch, lateral, surface=SURFACE):
    return fit(graph, _future(lateral), batch, [0], surface)


def test_a_driver_keeping_well_off_the_centre_but_in_the_lane_follows_it():
    graph, batch = _straight(lined=True)
    # 1.5 m off the centre all along: a mean distance of 1.5 m (a 1 m mean refused it)
    assert _fit(graph, batch, 1.5) == FOUND
    assert _fit(graph, batch, LINED_HALF + 0.2) == LEFT_LANES


def test_a_driver_leaving_the_lane_for_a_second_loses_it():
    graph, batch = _straight(lined=True)
    lateral = np.zeros(50)
    lateral[20:30] = 2.6  # onto the shoulder for 1 s: a mean distance of 0.52 m
    assert _fit(graph, batch, lateral) == LEFT_LANES


def test_a_few_positions_over_the_line_do_not_decide_the_window():
    graph, batch = _straight(lined=True)
    lateral = np.zeros(50)
    lateral[30 : 30 + MIN_OFF_STEPS - 1] = LINED_HALF + 0.1  # 0.4 s, 10 cm over
    assert _fit(graph, batch, lateral) == FOUND
    lateral[30 : 30 + MIN_OFF_STEPS] = LINED_HALF + 0.1  # half a second
    assert _fit(graph, batch, lateral) == LEFT_LANES


def test_where_no_lines_are_recorded_a_corner_is_cut_inside_the_road_edges():
    graph, batch = _straight(lined=False)
    assert _fit(graph, batch, 3.0) == FOUND  # beyond the default half width, inside the road
    assert _fit(graph, batch, CFG.junction_offset_m + 0.3) == LEFT_ROAD  # too far out
    kerb = np.stack([np.arange(0.0, 120.0, 5.0), np.full(24, 2.5)], axis=1)
    with_kerb = replace(graph, edges=np.stack([kerb[:-1], kerb[1:]], axis=1))
    assert _fit(with_kerb, batch, 3.0) == LEFT_ROAD  # across the kerb
    assert _fit(with_kerb, batch, -3.0) == FOUND  # the other side has none
    assert _fit(with_kerb, batch, 2.0) == FOUND  # within the lane's default half width


def test_cutting_a_corner_into_oncoming_lanes_is_leaving_the_road():
    oncoming = np.stack([np.arange(119.5, -0.5, -0.5), np.full(240, 3.5)], axis=1)
    graph, batch = _straight(lined=False, others=[oncoming])
    assert _fit(graph, batch, 3.0) == LEFT_ROAD
    assert _fit(graph, batch, -3.0) == FOUND


def test_past_the_end_of_the_mapped_road_the_offset_is_sideways():
    graph, batch = _straight(lined=True)
    beyond = np.stack([115.0 + np.arange(10.0), np.full(10, 0.3)], axis=1)  # the map ends at 119.5
    assert fit(graph, beyond, batch, [0], SURFACE) == FOUND


def _intersection_graph():
    recording = simulate(0, "turns", "intersection", 2, WorldConfig(duration_s=9.1))
    return lane_graph(scenario_from_proto(scenario_message(recording, np.random.default_rng(1))))


def _turns(graph):
    """``(before, turn, after)`` lane positions of every turn through the junction."""
    found = []
    for lane in range(graph.num_lanes):
        a, b = graph.offsets[lane], graph.offsets[lane + 1] - 1
        turn = float(np.angle(np.exp(1j * (graph.heading[b] - graph.heading[a]))))
        if abs(turn) > np.pi / 4:
            before = [k for k in range(graph.num_lanes) if lane in graph.exits[k]]
            found += [
                (k, lane, after, np.sign(turn)) for k in before for after in graph.exits[lane]
            ]
    return found


@pytest.mark.parametrize(
    ("cut_m", "reason"), [(2.0, FOUND), (3.0, FOUND), (5.0, LEFT_ROAD)], ids=["2m", "3m", "5m"]
)
def test_a_turn_through_the_synthetic_junction_keeps_its_reference_with_its_corner_cut(
    cut_m, reason
):
    """Every turn of the synthetic intersection (its junction lanes carry no lines, as WOMD's
    rarely do), driven with the corner cut by ``cut_m`` at the turn's middle. Cut by 3 m,
    more than the default half width off the lane for half a second or more (what the old
    rule refused), on the road: the window keeps its reference; 5 m in is off the road."""
    graph = _intersection_graph()
    turns = _turns(graph)
    assert len(turns) == 8  # a left and a right turn from each of the four approaches
    for before, lane, after, side in turns:
        start = max(int(graph.offsets[before + 1] - graph.offsets[before]) - 30, 0)
        plan = RoutePlan((before, lane, after), start, StartKind.OWN_LANE)
        batch = resample(graph, [plan], RouteConfig())
        xy, heading = batch.xy[0][batch.valid[0]], batch.heading[0][batch.valid[0]]
        in_turn = graph.owner[batch.point[0][batch.valid[0]]] == lane
        s = np.cumsum(in_turn) / in_turn.sum()
        cut = np.where(in_turn, np.sin(np.pi * s) ** 2, 0.0)[:50] * cut_m
        inside = side * np.stack([-np.sin(heading), np.cos(heading)], axis=1)[:50]  # left: +1
        future = xy[:50] + cut[:, None] * inside
        if cut_m >= 3.0:
            assert (cut > HALF + 0.05).sum() >= MIN_OFF_STEPS
        assert fit(graph, future, batch, [0], SURFACE) == reason, (before, lane, after)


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
    assert np.isnan(half_widths(_straight(lined=False)[0], np.arange(5))).all()
