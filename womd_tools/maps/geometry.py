"""Geometry of lanes laid end to end as one flat point array, shared by the lane graph
(``lane_graph.py``), the routes and the links inferred from geometry
(``inferred_links.py``)."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    wrapped: np.ndarray = (angle + np.pi) % (2 * np.pi) - np.pi
    return wrapped


def along_lanes(points: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per point of lanes laid end to end: the owning lane, the arc from the lane's start
    and the direction of the segment leaving the point (the last point: the previous
    segment's; one-point lanes: 0)."""
    size = points.shape[0]
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    owner = np.repeat(np.arange(len(lengths), dtype=np.int32), lengths)
    same_lane = np.zeros(size, dtype=bool)
    same_lane[:-1] = owner[1:] == owner[:-1]  # point i and i + 1 belong to one lane
    step = np.zeros(size)
    step[:-1] = np.hypot(*(points[1:] - points[:-1]).T)
    step[~same_lane] = 0.0
    arc = np.zeros(size)
    arc[1:] = np.cumsum(step[:-1])
    arc -= arc[offsets[:-1]][owner]
    delta = np.zeros_like(points)
    delta[:-1] = points[1:] - points[:-1]
    heading = np.arctan2(delta[:, 1], delta[:, 0])
    last = np.flatnonzero(~same_lane & np.r_[False, same_lane[:-1]])  # last of a multi-point lane
    heading[last] = heading[last - 1]
    heading[np.flatnonzero(~same_lane & ~np.r_[False, same_lane[:-1]])] = 0.0  # one-point lanes
    return offsets, owner, arc, heading
