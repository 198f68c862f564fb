"""Where the maps stage offers a lane change: a neighbour lane beside the AV's point, across
a line that is not solid (lane graphs drawn by hand)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from womd_tools.maps.filters import changes_to
from womd_tools.maps.lane_graph import graph_of_polylines
from womd_tools.scenario.enums import RoadLineType

SPACING = 0.5


def lane(neighbour_from_m=0.0, line=RoadLineType.BROKEN_SINGLE_WHITE):
    """One straight 100 m lane with a left neighbour from ``neighbour_from_m`` on."""
    points = np.c_[np.arange(0.0, 100.0 + 1e-9, SPACING), np.zeros(201)]
    graph = graph_of_polylines([points], [[]])
    beside = points[:, 0] >= neighbour_from_m
    return dataclasses.replace(
        graph, has_left=beside, left_boundary=np.where(beside, int(line), 0).astype(np.int8)
    )


def test_a_neighbour_beside_the_av_is_offered_one_that_begins_later_is_not():
    here = np.array([0])  # the AV's point: the reference route's first waypoint
    within_50_m = np.arange(101)
    assert changes_to(lane(0.0), here, "left")
    assert not changes_to(lane(30.0), here, "left")  # past the junction, 30 m on
    assert changes_to(lane(30.0), within_50_m, "left")  # lane_change_horizon_m=50
    assert not changes_to(lane(0.0), here, "right")


@pytest.mark.parametrize(
    ("line", "offered"),
    [
        (RoadLineType.BROKEN_SINGLE_WHITE, True),
        (RoadLineType.BROKEN_DOUBLE_YELLOW, True),
        (RoadLineType.UNKNOWN, True),  # most WOMD lanes record no boundary type
        (RoadLineType.SOLID_SINGLE_WHITE, False),
        (RoadLineType.SOLID_DOUBLE_WHITE, False),
        (RoadLineType.SOLID_DOUBLE_YELLOW, False),
    ],
)
def test_a_solid_line_forbids_the_lane_change(line, offered):
    assert changes_to(lane(0.0, line), np.array([0]), "left") == offered
