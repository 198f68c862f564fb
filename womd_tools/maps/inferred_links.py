"""Lane links inferred from geometry, for layouts that carry lane centres but no lane graph
(WOMD's ``tf.Example`` layout: roadgraph samples with ids and types, no exit lanes, no
neighbours), so that one route search serves both layouts.

- **Successors**: lane ``j`` is an exit of lane ``i`` when ``j`` starts within
  ``JOIN_GAP_M`` of where ``i`` ends and its first direction is within ``JOIN_TURN_RAD`` of
  ``i``'s last one (WOMD's lanes of one road share their junction point).
- **Neighbours**: a point of lane ``j`` lies beside a point of lane ``i`` when it is
  ``NEIGHBOUR_OFFSET_M`` to the side (left: positive offset), within ``NEIGHBOUR_ALONG_M``
  along, and ``j`` runs within ``NEIGHBOUR_TURN_RAD`` of ``i``'s direction there; lanes
  with fewer than ``NEIGHBOUR_MIN_PAIRS`` such point pairs (lanes that meet at a junction)
  are not neighbours; the rows (``NeighborField``) span the points of ``i`` and of ``j``
  where that holds.

They are inferences, not the map's own links: ``lane_graph`` uses them only for a scenario
whose lanes have no links at all, and ``womd-prep`` documents them as inferred. Measured
against the Scenario layout's own links in ``tests/unit/maps/test_inferred_links.py``.
"""

from __future__ import annotations

import numpy as np

from womd_tools.geometry import along_lanes, wrap_angle
from womd_tools.scenario.enums import NeighborField
from womd_tools.scenario.types import Lanes, Ragged

JOIN_GAP_M = 0.5
JOIN_TURN_RAD = np.pi / 12  # wider joins are kinks the routes would carry as curvature
NEIGHBOUR_OFFSET_M = (2.0, 5.5)  # a lane is 3-4 m wide
NEIGHBOUR_ALONG_M = 1.0
NEIGHBOUR_TURN_RAD = np.pi / 9
NEIGHBOUR_MIN_PAIRS = 10  # point pairs beside each other: a few metres of shared road
_CELL_M = NEIGHBOUR_OFFSET_M[1] + NEIGHBOUR_ALONG_M


def infer_exits(points: np.ndarray, offsets: np.ndarray) -> list[list[int]]:
    """Per lane, the positions of the lanes that continue it."""
    _, _, _, heading = along_lanes(points, np.diff(offsets))
    first, last = offsets[:-1], offsets[1:] - 1
    gap = np.hypot(
        points[first][None, :, 0] - points[last][:, None, 0],
        points[first][None, :, 1] - points[last][:, None, 1],
    )  # (F, F): lane i's end to lane j's start
    turn = np.abs(wrap_angle(heading[first][None, :] - heading[last][:, None]))
    joins = (gap <= JOIN_GAP_M) & (turn <= JOIN_TURN_RAD)
    np.fill_diagonal(joins, False)
    return [np.flatnonzero(row).tolist() for row in joins]


def _pairs_within(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All point pairs ``(a, b)``, ``a != b``, closer than ``radius``: a grid of
    ``radius`` cells, each point against its own and the eight cells around it."""
    cell = np.floor(points / radius).astype(np.int64)
    key = cell[:, 0] * 1_000_003 + cell[:, 1]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    firsts, seconds = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            target = (cell[:, 0] + dx) * 1_000_003 + (cell[:, 1] + dy)
            lo = np.searchsorted(sorted_key, target, side="left")
            hi = np.searchsorted(sorted_key, target, side="right")
            counts = hi - lo
            a = np.repeat(np.arange(len(points)), counts)
            starts = np.repeat(lo, counts)
            within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
            b = order[starts + within]
            firsts.append(a)
            seconds.append(b)
    a, b = np.concatenate(firsts), np.concatenate(seconds)
    near = (a != b) & (np.hypot(*(points[a] - points[b]).T) <= radius)
    return a[near], b[near]


def infer_neighbours(points: np.ndarray, offsets: np.ndarray) -> tuple[Ragged, Ragged]:
    """Left and right neighbour rows per lane (``NeighborField`` columns, ``FEATURE_ID`` a
    lane position)."""
    _, owner32, _, heading = along_lanes(points, np.diff(offsets))
    owner = owner32.astype(np.int64)  # lane pairs are keyed as owner * lanes + owner
    index = np.arange(len(points)) - offsets[owner]
    a, b = _pairs_within(points, _CELL_M)
    a, b = a[owner[a] != owner[b]], b[owner[a] != owner[b]]
    ux, uy = np.cos(heading[a]), np.sin(heading[a])
    dx, dy = (points[b] - points[a]).T
    along, side = ux * dx + uy * dy, ux * dy - uy * dx
    low, high = NEIGHBOUR_OFFSET_M
    beside = (
        (np.abs(along) <= NEIGHBOUR_ALONG_M)
        & (np.abs(side) >= low)
        & (np.abs(side) <= high)
        & (np.abs(wrap_angle(heading[a] - heading[b])) <= NEIGHBOUR_TURN_RAD)
    )
    a, b, side = a[beside], b[beside], side[beside]
    lanes = len(offsets) - 1
    result = []
    for pick in (side > 0, side < 0):  # left, right
        pair = owner[a[pick]] * lanes + owner[b[pick]]
        order = np.argsort(pair, kind="stable")
        pair = pair[order]
        mine, theirs = index[a[pick]][order], index[b[pick]][order]
        keys, starts, counts = np.unique(pair, return_index=True, return_counts=True)
        table = np.zeros((len(keys), len(NeighborField)), np.int64)
        if len(keys):
            table[:, NeighborField.FEATURE_ID] = keys % lanes
            table[:, NeighborField.SELF_START] = np.minimum.reduceat(mine, starts)
            table[:, NeighborField.SELF_END] = np.maximum.reduceat(mine, starts)
            table[:, NeighborField.NEIGHBOR_START] = np.minimum.reduceat(theirs, starts)
            table[:, NeighborField.NEIGHBOR_END] = np.maximum.reduceat(theirs, starts)
        # Lanes that cross or touch at a junction are beside each other for a point or two.
        long_enough = counts >= NEIGHBOUR_MIN_PAIRS
        table, keys = table[long_enough], keys[long_enough]
        per_lane = np.bincount(keys // lanes, minlength=lanes)
        result.append(Ragged(values=table, offsets=np.concatenate([[0], np.cumsum(per_lane)])))
    return result[0], result[1]


def with_inferred_links(lanes: Lanes) -> Lanes:
    """``lanes`` with exits and neighbours inferred from their polylines, as lane ids (the
    form the Scenario layout gives them)."""
    from dataclasses import replace

    points = lanes.polylines.values[:, :2].astype(np.float64)
    offsets = lanes.polylines.offsets
    exits = infer_exits(points, offsets)
    left, right = infer_neighbours(points, offsets)
    ids = lanes.ids

    def as_ids(rows: Ragged) -> Ragged:
        values = rows.values.copy()
        values[:, NeighborField.FEATURE_ID] = ids[values[:, NeighborField.FEATURE_ID]]
        return Ragged(values=values, offsets=rows.offsets)

    return replace(
        lanes,
        exit_lanes=Ragged.from_lists([ids[np.asarray(e, np.int64)] for e in exits], (), np.int64),
        left_neighbors=as_ids(left),
        right_neighbors=as_ids(right),
    )
