"""Lane links inferred from geometry (the tf.Example layout has none), checked against the
Scenario layout's own links on the real sample and on a synthetic world."""

from __future__ import annotations

import numpy as np

from womd_tools.maps.inferred_links import infer_exits, infer_neighbours, with_inferred_links
from womd_tools.maps.lane_graph import lane_graph
from womd_tools.scenario.reader import read_scenarios


def _links(lanes, exits, left, right):
    ids = lanes.ids
    as_id = lambda j: int(ids[j])  # noqa: E731
    return (
        {(int(ids[i]), as_id(j)) for i in range(len(ids)) for j in exits[i]},
        {(int(ids[i]), as_id(r[0])) for i in range(len(ids)) for r in left[i]},
        {(int(ids[i]), as_id(r[0])) for i in range(len(ids)) for r in right[i]},
    )


def _truth(lanes):
    ids = lanes.ids
    return (
        {(int(ids[i]), int(e)) for i in range(len(ids)) for e in lanes.exit_lanes[i]},
        {(int(ids[i]), int(r[0])) for i in range(len(ids)) for r in lanes.left_neighbors[i]},
        {(int(ids[i]), int(r[0])) for i in range(len(ids)) for r in lanes.right_neighbors[i]},
    )


def agreement(lanes):
    """(true, inferred, both) counts for exits, left and right neighbours."""
    points, offsets = lanes.polylines.values[:, :2], lanes.polylines.offsets
    inferred = _links(lanes, infer_exits(points, offsets), *infer_neighbours(points, offsets))
    return [(len(t), len(g), len(t & g)) for t, g in zip(_truth(lanes), inferred, strict=True)]


def test_inferred_exits_agree_with_the_real_map(scenario):
    (exits, left, right) = agreement(scenario.map.lanes)
    true, inferred, both = exits
    assert both / true >= 0.99, exits
    assert both / inferred >= 0.99, exits
    for counts in (left, right):
        true, inferred, both = counts
        # Neighbours are harder (the map lists them where a lane change is allowed):
        # measured 123 of 191 found, 123 of 143 inferred right.
        assert both / true >= 0.6, counts
        assert both / inferred >= 0.8, counts


def test_inferred_links_agree_with_a_synthetic_world(synth_world_scenarios):
    """Exits exactly; every neighbour found. The intersection's approach lanes are beside
    each other without being listed as neighbours (measured: 16 listed, 44 inferred)."""
    for scenario in synth_world_scenarios:
        exits, *neighbours = agreement(scenario.map.lanes)
        assert exits[0] == exits[1] == exits[2], exits
        for true, _, both in neighbours:
            assert both == true


def test_the_tf_example_layout_gets_a_lane_graph_and_routes(example_path):
    scenario = next(read_scenarios(str(example_path))).scenario
    assert len(scenario.map.lanes.exit_lanes.values) == 0  # the layout has no links
    graph = lane_graph(scenario)
    assert sum(1 for e in graph.exits if e) > graph.num_lanes // 2
    assert graph.has_left.any()
    assert graph.has_right.any()
    inferred = with_inferred_links(scenario.map.lanes)
    assert np.isin(inferred.exit_lanes.values, scenario.map.lanes.ids).all()
