"""Crosswalks ahead of an agent, their polygons resampled to a fixed number of points."""

from __future__ import annotations

import numpy as np

from womd_tools.geometry import to_frame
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
    heading: np.ndarray,
    *,
    max_count: int,
    distance_m: float,
    behind_m: float,
) -> list[list[int]]:
    """Per agent (``xy`` ``(n, 2)``, ``heading`` ``(n,)``): the crosswalks with a vertex
    within ``distance_m`` of it and no more than ``behind_m`` behind it (along its
    heading), nearest first (at most ``max_count``)."""
    n, lengths = xy.shape[0], crosswalks.points.lengths
    if len(crosswalks.ids) == 0 or n == 0:
        return [[] for _ in range(n)]
    pts = crosswalks.points.values[None, :, :2] - xy[:, None, :]  # (n, points, 2)
    distance = np.hypot(pts[..., 0], pts[..., 1])
    along, _ = to_frame(pts[..., 0], pts[..., 1], 0.0, 0.0, heading[:, None])
    ok = (distance <= distance_m) & (along >= -behind_m)
    nearest = np.full((n, len(crosswalks.ids)), np.inf)
    held = lengths > 0  # a polygon without points is never near
    if held.any():
        starts = crosswalks.points.offsets[:-1][held]
        nearest[:, held] = np.minimum.reduceat(np.where(ok, distance, np.inf), starts, axis=1)
    order = np.argsort(nearest, axis=1, kind="stable")  # the unreachable (inf) last
    counts = np.minimum(np.isfinite(nearest).sum(axis=1), max_count).tolist()
    return [order[k, :count].tolist() for k, count in enumerate(counts)]
