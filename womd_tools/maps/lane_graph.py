"""The lane graph of one scenario as flat index arrays, built once and shared by all windows.

Lanes are addressed by position ``0..F-1`` and their points by a flat index over all lanes
(``offsets`` per lane). Per point the graph precomputes what routes look up per waypoint:
heading, arc length, boundary types and whether a neighbour lane lies beside it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from womd_tools.geometry import along_lanes, distance_to_segments
from womd_tools.maps.inferred_links import with_inferred_links
from womd_tools.scenario.enums import BoundaryField, LaneType, NeighborField
from womd_tools.scenario.types import Ragged, Scenario, range_indices


@dataclass(frozen=True, slots=True)
class LaneGraph:
    ids: np.ndarray  # (F,) int64 lane ids
    types: np.ndarray  # (F,) int8 LaneType
    speed_limit_mps: np.ndarray  # (F,) float32
    index_of: dict[int, int]  # lane id -> position
    offsets: np.ndarray  # (F + 1,) first flat point of each lane
    points: np.ndarray  # (P, 2) float64
    heading: np.ndarray  # (P,) direction of the segment leaving each point (last: previous)
    arc: np.ndarray  # (P,) arc length from the start of the point's lane
    owner: np.ndarray  # (P,) int32 lane position of each point
    left_boundary: np.ndarray  # (P,) int8 RoadLineType of the left boundary, 0 none
    right_boundary: np.ndarray  # (P,) int8
    has_left: np.ndarray  # (P,) bool, a left neighbour lane lies beside the point
    has_right: np.ndarray  # (P,) bool
    left_line: np.ndarray  # (P,) int64 feature id of the left boundary's line, -1 none
    right_line: np.ndarray  # (P,) int64
    lines: dict[int, np.ndarray]  # road line and road edge feature id -> (n, 2) points
    edges: np.ndarray  # (E, 2, 2) the road edges' segments: where the drivable surface ends
    exits: list[list[int]]  # exit lane positions per lane (dangling ids dropped)
    left: list[np.ndarray]  # per lane, NeighborField rows, FEATURE_ID as a position
    right: list[np.ndarray]
    stop_sign: np.ndarray  # (F,) bool, a stop sign controls the lane
    by_x: np.ndarray  # (P,) int64 point indices in increasing x, to find points near a place

    @property
    def num_lanes(self) -> int:
        return int(self.offsets.shape[0] - 1)

    def length(self, lane: int) -> float:
        last = int(self.offsets[lane + 1]) - 1
        return float(self.arc[last]) if last >= self.offsets[lane] else 0.0


def _per_point(
    table: Ragged,
    offsets: np.ndarray,
    size: int,
    start: int,
    end: int,
    fill: np.ndarray,
    empty: int = 0,
) -> np.ndarray:
    """Paints ``fill[k]`` over the point range ``[rows[k, start], rows[k, end]]`` of row
    ``k``'s lane, all rows at once, ``empty`` elsewhere; where ranges overlap, the later
    row's value holds."""
    owner = np.repeat(np.arange(len(table)), table.lengths)
    rows = table.values
    lengths = np.diff(offsets)[owner]
    first = np.clip(rows[:, start], 0, np.maximum(lengths - 1, 0))
    last = np.clip(rows[:, end], 0, np.maximum(lengths - 1, 0))
    counts = np.maximum(last - first + 1, 0)
    begin = offsets[owner] + first
    points = range_indices(begin, counts)
    painter = np.full(size, -1, np.int64)
    np.maximum.at(painter, points, np.repeat(np.arange(rows.shape[0]), counts))
    out = np.full(size, empty, dtype=fill.dtype)
    painted = painter >= 0
    out[painted] = fill[painter[painted]]
    return out


def _positions(ids: np.ndarray, index_of: dict[int, int]) -> np.ndarray:
    """Lane positions of lane ids, -1 for an id the map does not have (a dangling link)."""
    return np.fromiter((index_of.get(i, -1) for i in ids.tolist()), np.int64, ids.shape[0])


def _per_lane(table: Ragged, known: np.ndarray, kept: Any) -> list[Any]:
    """``kept`` (the entries of ``table`` that are ``known``) cut into one slice per lane."""
    bounds = np.concatenate([[0], np.cumsum(known)])[table.offsets].tolist()
    return [kept[a:b] for a, b in itertools.pairwise(bounds)]


def _neighbours(table: Ragged, index_of: dict[int, int]) -> list[np.ndarray]:
    rows = table.values.copy()
    rows[:, NeighborField.FEATURE_ID] = _positions(rows[:, NeighborField.FEATURE_ID], index_of)
    known = rows[:, NeighborField.FEATURE_ID] >= 0
    return _per_lane(table, known, rows[known])


def _exits(table: Ragged, index_of: dict[int, int]) -> list[list[int]]:
    positions = _positions(table.values, index_of)
    known = positions >= 0
    return _per_lane(table, known, positions[known].tolist())


def segments_of(polylines: Ragged) -> np.ndarray:
    """``(E, 2, 2)`` the segments between consecutive points of each polyline (x, y)."""
    xy = polylines.values[:, :2].astype(np.float64)
    first = np.zeros(len(xy), bool)
    first[polylines.offsets[:-1][np.diff(polylines.offsets) > 0]] = True
    joined = ~first[1:]  # a point and the one after it lie on the same polyline
    segments: np.ndarray = np.stack([xy[:-1][joined], xy[1:][joined]], axis=1)
    return segments


def half_widths(graph: LaneGraph, points: np.ndarray) -> np.ndarray:
    """Half the lane's width at each of the lane ``points`` (flat indices): the mean of the
    point's distances to its left and right boundary lines, the one side's where only one is
    recorded, NaN where neither is (on the real sample scene, 26 % of lane points)."""
    unique, back = np.unique(points, return_inverse=True)  # positions share lane points
    gaps = np.full((len(unique), 2), np.nan)
    for column, ids in enumerate((graph.left_line[unique], graph.right_line[unique])):
        for feature in np.unique(ids[ids >= 0]).tolist():
            line = graph.lines.get(feature)
            if line is None or len(line) < 2:
                continue
            at = np.flatnonzero(ids == feature)
            gaps[at, column] = distance_to_segments(graph.points[unique[at]], line[:-1], line[1:])
    known = np.isfinite(gaps).sum(axis=1)
    half = np.where(known > 0, np.nansum(gaps, axis=1) / np.maximum(known, 1), np.nan)
    widths: np.ndarray = half[back.reshape(-1)]
    return widths


def graph_of_polylines(
    polylines: list[np.ndarray], exits: list[list[int]], ids: list[int] | None = None
) -> LaneGraph:
    """A graph of surface-street lanes from their ``(n, 2)`` polylines and exit lists
    (positions), without neighbours, boundaries, signs or speed limits: lane graphs drawn
    by hand (tests) or inferred from geometry."""
    lengths = np.asarray([len(p) for p in polylines], dtype=np.int64)
    points = np.concatenate(polylines).astype(np.float64)[:, :2]
    offsets, owner, arc, heading = along_lanes(points, lengths)
    lane_ids = np.asarray(ids if ids is not None else range(len(polylines)), dtype=np.int64)
    n, size = len(polylines), points.shape[0]
    no_rows = np.zeros((0, len(NeighborField)), np.int64)
    return LaneGraph(
        ids=lane_ids,
        types=np.full(n, LaneType.SURFACE_STREET, np.int8),
        speed_limit_mps=np.zeros(n, np.float32),
        index_of={int(i): k for k, i in enumerate(lane_ids.tolist())},
        offsets=offsets,
        points=points,
        heading=heading,
        arc=arc,
        owner=owner,
        left_boundary=np.zeros(size, np.int8),
        right_boundary=np.zeros(size, np.int8),
        has_left=np.zeros(size, bool),
        has_right=np.zeros(size, bool),
        left_line=np.full(size, -1, np.int64),
        right_line=np.full(size, -1, np.int64),
        lines={},
        edges=np.zeros((0, 2, 2)),
        exits=[list(e) for e in exits],
        left=[no_rows] * n,
        right=[no_rows] * n,
        stop_sign=np.zeros(n, bool),
        by_x=np.argsort(points[:, 0], kind="stable"),
    )


def lane_graph(scenario: Scenario) -> LaneGraph:
    """The scenario's lane graph; for the ``tf.Example`` layout, which has no lane links,
    with exits and neighbours inferred from the lanes' geometry (``inferred_links``)."""
    lanes = scenario.map.lanes
    if scenario.extras.get("layout") == "tf_example" and len(lanes.exit_lanes.values) == 0:
        lanes = with_inferred_links(lanes)
    index_of = {int(i): k for k, i in enumerate(lanes.ids.tolist())}
    points = lanes.polylines.values[:, :2]
    size = points.shape[0]
    offsets, owner, arc, heading = along_lanes(points, lanes.polylines.lengths)
    boundary, line = {}, {}
    for side in ("left", "right"):
        table = getattr(lanes, f"{side}_boundaries")
        bounds = (offsets, size, BoundaryField.LANE_START, BoundaryField.LANE_END)
        fill = table.values[:, BoundaryField.TYPE].astype(np.int8)
        boundary[side] = _per_point(table, *bounds, fill)
        line[side] = _per_point(table, *bounds, table.values[:, BoundaryField.FEATURE_ID], -1)
    drawn = (scenario.map.road_lines, scenario.map.road_edges)
    beside = {
        side: _per_point(
            table,
            offsets,
            size,
            NeighborField.SELF_START,
            NeighborField.SELF_END,
            np.ones(table.values.shape[0], dtype=bool),
        )
        for side, table in (("left", lanes.left_neighbors), ("right", lanes.right_neighbors))
    }
    stop_sign = np.isin(lanes.ids, scenario.map.stop_signs.lanes.values)
    return LaneGraph(
        ids=lanes.ids,
        types=lanes.types,
        speed_limit_mps=lanes.speed_limit_mps,
        index_of=index_of,
        offsets=offsets,
        points=points,
        heading=heading,
        arc=arc,
        owner=owner,
        left_boundary=boundary["left"],
        right_boundary=boundary["right"],
        has_left=beside["left"],
        has_right=beside["right"],
        left_line=line["left"],
        right_line=line["right"],
        lines={
            int(i): kind.points[k][:, :2] for kind in drawn for k, i in enumerate(kind.ids.tolist())
        },
        edges=segments_of(scenario.map.road_edges.points),
        exits=_exits(lanes.exit_lanes, index_of),
        left=_neighbours(lanes.left_neighbors, index_of),
        right=_neighbours(lanes.right_neighbors, index_of),
        stop_sign=stop_sign,
        by_x=np.argsort(points[:, 0], kind="stable"),
    )
