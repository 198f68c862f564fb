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
        # Measured: 184 of 191 found, 184 of 209 (left) and 208 (right) inferred right. The
        # rule for lanes beside each other alone found 123 of 191 (123 of 143 right): the
        # others share their points with the lane where they split from or merge into it.
        # The 7 still missed are lanes of 3-7 points lying wholly on their neighbour, so
        # they part to no side within themselves.
        assert both / true >= 0.95, counts
        assert both / inferred >= 0.85, counts


def test_inferred_links_agree_with_a_synthetic_world(synth_world_scenarios):
    """Exits exactly; every neighbour found. The intersection's approach lanes are beside
    each other, and its turn lanes share their first points with the through lanes, without
    being listed as neighbours (measured: 16 listed, 60 inferred; 44 before the rule for
    lanes that split, which WOMD's own maps list)."""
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


def test_a_turn_pocket_that_splits_off_is_the_through_lanes_neighbour_on_its_side():
    """A through lane east, and a pocket that shares its first 4 m, then bends 1.2 m away to
    the left (never 2 m beside it, so only the rule for lanes that split can find it): the
    pocket is the left neighbour over the shared points, the through lane its right one; a
    lane that only continues the through lane shares one point and is neither."""
    s = np.arange(0.0, 40.0, 0.5)
    through = np.stack([s, np.zeros_like(s)], axis=1)
    bend = np.clip(s[:40] - 4.0, 0.0, None)
    pocket = np.stack([s[:40], np.minimum(0.1 * bend**2, 1.2)], axis=1)
    after = np.stack([40.0 + s[:20], np.zeros(20)], axis=1)
    lanes = [through, pocket, after]
    points = np.concatenate(lanes)
    offsets = np.concatenate([[0], np.cumsum([len(lane) for lane in lanes])])
    left, right = infer_neighbours(points, offsets)
    assert left[0][:, 0].tolist() == [1]
    assert right[1][:, 0].tolist() == [0]
    assert [len(left[1]), len(right[0]), len(left[2]), len(right[2])] == [0, 0, 0, 0]
    shared = left[0][0]  # [neighbour, self start, self end, its start, its end]
    assert shared[1] == 0
    assert 8 <= shared[2] <= 11  # 4 m of 0.5 m spacing, and the first 0.2 m of the bend
