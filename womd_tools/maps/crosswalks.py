"""Crosswalks ahead of an agent, their polygons resampled to a fixed number of points."""

from __future__ import annotations

import numpy as np

from womd_tools.scenario.types import Polylines


def resample_polygon(points: np.ndarray, num_points: int) -> np.ndarray:
    """``(num_points, 2)`` evenly along the closed perimeter of ``points`` ``(n, 2)``."""
    closed = np.vstack([points, points[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(closed, axis=0).T))])
    if arc[-1] == 0.0:
        return np.repeat(points[:1], num_points, axis=0)
    s = np.linspace(0.0, arc[-1], num_points, endpoint=False)
    return np.stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])], axis=1)


def crosswalks_ahead(
    crosswalks: Polylines,
    xy: np.ndarray,
    heading: float,
    *,
    max_count: int,
    distance_m: float,
    behind_m: float,
) -> list[int]:
    """Crosswalks with a vertex within ``distance_m`` of the agent and no more than
    ``behind_m`` behind it (along its heading), nearest first (at most ``max_count``)."""
    if len(crosswalks.ids) == 0:
        return []
    pts = crosswalks.points.values[:, :2] - xy
    owner = np.repeat(np.arange(len(crosswalks.ids)), crosswalks.points.lengths)
    distance = np.hypot(pts[:, 0], pts[:, 1])
    along = pts[:, 0] * np.cos(heading) + pts[:, 1] * np.sin(heading)
    ok = (distance <= distance_m) & (along >= -behind_m)
    nearest = np.full(len(crosswalks.ids), np.inf)
    np.minimum.at(nearest, owner[ok], distance[ok])
    order = np.argsort(nearest, kind="stable")
    return [int(i) for i in order if np.isfinite(nearest[i])][:max_count]
