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
- **Lanes that split or merge**: WOMD also lists as neighbours two lanes that share their
  points for a few metres where one leaves the other (a turn pocket opening beside a
  through lane). Lane ``j`` is such a neighbour of ``i`` where at least
  ``SHARED_MIN_PAIRS`` of their points coincide (within ``SHARED_M``, running the same
  way), on the side to which ``j`` parts from ``i`` (its points ``PARTING_M`` away from
  ``i``, nearest the shared stretch); the row spans the shared points. On the real sample
  these were every listed neighbour the first rule missed (136 of 382, measured in
  ``tests/unit/maps/test_inferred_links.py``).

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
SHARED_M = 0.2  # points of two lanes this close are shared (WOMD's lie within 0.1 m)
SHARED_MIN_PAIRS = 3  # 1 m of shared points: more than the one a junction shares
PARTING_M = (0.3, NEIGHBOUR_OFFSET_M[1])  # where a lane that shared points has left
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
    shared = _shared(points, heading, owner, lanes)
    result = []
    for pick, sign in ((side > 0, 1), (side < 0, -1)):  # left, right
        beside_rows = _rows(owner, index, a[pick], b[pick], lanes, NEIGHBOUR_MIN_PAIRS)
        parting = shared[2] == sign
        shared_rows = _rows(owner, index, shared[0][parting], shared[1][parting], lanes, 0)
        result.append(_merged(beside_rows, shared_rows, lanes))
    return result[0], result[1]


def _rows(
    owner: np.ndarray, index: np.ndarray, a: np.ndarray, b: np.ndarray, lanes: int, least: int
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour rows (``NeighborField``) of the lane pairs with at least ``least`` of the
    point pairs ``(a, b)``, spanning those points, and their keys ``i * lanes + j``."""
    pair = owner[a] * lanes + owner[b]
    order = np.argsort(pair, kind="stable")
    pair = pair[order]
    mine, theirs = index[a][order], index[b][order]
    keys, starts, counts = np.unique(pair, return_index=True, return_counts=True)
    table = np.zeros((len(keys), len(NeighborField)), np.int64)
    if len(keys):
        table[:, NeighborField.FEATURE_ID] = keys % lanes
        table[:, NeighborField.SELF_START] = np.minimum.reduceat(mine, starts)
        table[:, NeighborField.SELF_END] = np.maximum.reduceat(mine, starts)
        table[:, NeighborField.NEIGHBOR_START] = np.minimum.reduceat(theirs, starts)
        table[:, NeighborField.NEIGHBOR_END] = np.maximum.reduceat(theirs, starts)
    enough = counts >= least
    return table[enough], keys[enough]


def _merged(
    first: tuple[np.ndarray, np.ndarray], second: tuple[np.ndarray, np.ndarray], lanes: int
) -> Ragged:
    """One row per lane pair of both rules' rows (a pair both find spans both ranges), as
    per-lane lists."""
    table = np.concatenate([first[0], second[0]])
    keys = np.concatenate([first[1], second[1]])
    unique, inverse = np.unique(keys, return_inverse=True)
    rows = np.zeros((len(unique), len(NeighborField)), np.int64)
    rows[:, NeighborField.FEATURE_ID] = unique % lanes
    for column, reduce, start in (
        (NeighborField.SELF_START, np.minimum, np.iinfo(np.int64).max),
        (NeighborField.SELF_END, np.maximum, -1),
        (NeighborField.NEIGHBOR_START, np.minimum, np.iinfo(np.int64).max),
        (NeighborField.NEIGHBOR_END, np.maximum, -1),
    ):
        rows[:, column] = start
        reduce.at(rows[:, column], inverse, table[:, column])
    per_lane = np.bincount(unique // lanes, minlength=lanes)
    return Ragged(values=rows, offsets=np.concatenate([[0], np.cumsum(per_lane)]))


def _shared(
    points: np.ndarray, heading: np.ndarray, owner: np.ndarray, lanes: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point pairs ``(a, b)`` of lanes that share points where they split or merge, and per
    pair the side (+1 left, -1 right) to which ``b``'s lane parts from ``a``'s."""
    a, b = _pairs_within(points, SHARED_M)
    same_way = np.abs(wrap_angle(heading[a] - heading[b])) <= NEIGHBOUR_TURN_RAD
    keep = (owner[a] != owner[b]) & same_way
    a, b = a[keep], b[keep]
    pair = owner[a] * lanes + owner[b]
    keys, inverse, counts = np.unique(pair, return_inverse=True, return_counts=True)
    sides = np.zeros(len(keys), np.int64)
    for k in np.flatnonzero(counts >= SHARED_MIN_PAIRS).tolist():
        sides[k] = _parting_side(points, heading, owner, a[inverse == k], b[inverse == k])
    side = sides[inverse]
    enough = (counts[inverse] >= SHARED_MIN_PAIRS) & (side != 0)
    return a[enough], b[enough], side[enough]


def _parting_side(
    points: np.ndarray, heading: np.ndarray, owner: np.ndarray, a: np.ndarray, b: np.ndarray
) -> int:
    """+1 when lane ``owner[b]`` parts to the left of lane ``owner[a]`` (the points of
    ``b``'s lane nearest the shared ones among those ``PARTING_M`` from ``a``'s lane), -1
    right, 0 when it never parts within reach."""
    mine = np.flatnonzero(owner == owner[a[0]])
    theirs = np.flatnonzero(owner == owner[b[0]])
    gap = points[theirs][:, None] - points[mine][None]  # (their points, my points, 2)
    distance = np.hypot(gap[..., 0], gap[..., 1])
    nearest = distance.argmin(axis=1)
    away = distance[np.arange(len(theirs)), nearest]
    parted = (away >= PARTING_M[0]) & (away <= PARTING_M[1])
    if not parted.any():
        return 0
    shared = np.isin(theirs, b)
    # their parted point closest (along their lane) to the shared stretch
    position = np.arange(len(theirs))
    edge = position[shared]
    closest = position[parted][np.abs(position[parted][:, None] - edge[None]).min(axis=1).argmin()]
    at = mine[nearest[closest]]
    dx, dy = points[theirs[closest]] - points[at]
    return 1 if np.cos(heading[at]) * dy - np.sin(heading[at]) * dx > 0 else -1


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
