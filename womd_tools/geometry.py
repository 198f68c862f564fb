"""Plane geometry shared by every package: angles, polylines and lanes laid end to end.

The map stage (lane graph, routes, links inferred from geometry), the cache, the synthetic
world's roads and traffic, the Frenet proposals and the planner's closed loop all read their
geometry here, so a convention (the wrap's half-open interval, a heading's finite
difference) has one definition.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    wrapped: np.ndarray = (angle + np.pi) % (2 * np.pi) - np.pi
    return wrapped


Coordinate = np.ndarray | float  # an array, or one number broadcast against the others


def to_frame(
    x: Coordinate, y: Coordinate, x0: Coordinate, y0: Coordinate, heading: Coordinate
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``x, y`` in the frame of the pose ``(x0, y0, heading)``: its origin at
    ``(x0, y0)``, its x axis along ``heading`` (every argument broadcast with numpy's
    rules). The one rotation into a frame: :func:`from_frame` is its inverse."""
    dx, dy = np.subtract(x, x0), np.subtract(y, y0)
    c, s = np.cos(heading), np.sin(heading)
    return c * dx + s * dy, -s * dx + c * dy


def from_frame(
    x: Coordinate, y: Coordinate, x0: Coordinate, y0: Coordinate, heading: Coordinate
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``x, y`` given in the frame of the pose ``(x0, y0, heading)``, in the frame
    that pose is given in (the inverse of :func:`to_frame`)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.add(x0, c * x) - s * y, np.add(y0, s * x) + c * y


def headings_along(xy: np.ndarray) -> np.ndarray:
    """``(B, P)`` headings of waypoints ``(B, P, 2)``: the direction of the central
    difference (one-sided at the ends)."""
    heading: np.ndarray = np.arctan2(
        np.gradient(xy[..., 1], axis=1), np.gradient(xy[..., 0], axis=1)
    )
    return heading


def curvature_along(heading: np.ndarray, spacing: float) -> np.ndarray:
    """``(B, P)`` curvature: the forward difference of the unwrapped headings over the
    spacing, the last repeated (no +-2 pi where a path's heading crosses +-pi)."""
    unwrapped = np.unwrap(heading, axis=1)
    curvature: np.ndarray = np.diff(unwrapped, axis=1, append=unwrapped[:, -1:]) / spacing
    return curvature


def along_lanes(points: np.ndarray, lengths: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per point of lanes laid end to end as one flat ``(n, 2)`` array: the owning lane,
    the arc from the lane's start and the direction of the segment leaving the point (the
    last point: the previous segment's; one-point lanes: 0)."""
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


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """``(n,)`` the arc length from the first point to each point of ``points`` ``(n, 2)``."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])


def resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres along ``points`` ``(n, 2)``, both ends kept."""
    arc = arc_lengths(points)
    count = max(int(np.ceil(arc[-1] / spacing)), 1) + 1
    s = np.linspace(0.0, arc[-1], count)
    return np.stack([np.interp(s, arc, points[:, 0]), np.interp(s, arc, points[:, 1])], axis=1)


def normals(points: np.ndarray) -> np.ndarray:
    """Unit left normals ``(n, 2)`` of a polyline."""
    tangent = np.gradient(points, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    return np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)


def offset(points: np.ndarray, distance: float) -> np.ndarray:
    """The polyline ``distance`` metres to the left (negative: right)."""
    shifted: np.ndarray = points + distance * normals(points)
    return shifted


def arc_length(points: np.ndarray) -> float:
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


def bezier(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float, count: int = 60) -> np.ndarray:
    """A cubic Bezier from ``p0`` leaving at heading ``h0`` to ``p1`` arriving at ``h1``."""
    reach = np.linalg.norm(p1 - p0) / 2.5
    c0 = p0 + reach * np.array([np.cos(h0), np.sin(h0)])
    c1 = p1 - reach * np.array([np.cos(h1), np.sin(h1)])
    t = np.linspace(0.0, 1.0, count)[:, None]
    curve: np.ndarray = (
        (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t**2 * c1 + t**3 * p1
    )
    return curve


def crossing(a: np.ndarray, b: np.ndarray) -> tuple[float, float] | None:
    """Arc lengths along polylines ``a`` and ``b`` of their first crossing, or None."""
    p, r = a[:-1], np.diff(a, axis=0)
    q, s = b[:-1], np.diff(b, axis=0)
    denom = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    qp = q[None, :, :] - p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / denom
        u = (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / denom
    hit = (np.abs(denom) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    if not hit.any():
        return None
    i, j = np.argwhere(hit)[0]
    arc_a = np.concatenate([[0.0], np.cumsum(np.linalg.norm(r, axis=1))])
    arc_b = np.concatenate([[0.0], np.cumsum(np.linalg.norm(s, axis=1))])
    return (
        float(arc_a[i] + t[i, j] * np.linalg.norm(r[i])),
        float(arc_b[j] + u[i, j] * np.linalg.norm(s[j])),
    )


def arc_at_nearest(path: np.ndarray, point: np.ndarray) -> float:
    """The arc length along ``path`` ``(P, 2)`` of the point on it nearest ``point``."""
    if len(path) < 2:
        return 0.0
    start, step = path[:-1], np.diff(path, axis=0)
    length2 = np.maximum((step**2).sum(-1), 1e-12)
    u = np.clip(((point - start) * step).sum(-1) / length2, 0.0, 1.0)
    nearest = start + u[:, None] * step
    k = int(np.argmin(np.linalg.norm(nearest - point, axis=-1)))
    return float(arc_lengths(path)[k] + u[k] * np.sqrt(length2[k]))


def point_at_arc(path: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(K, 2)`` and headings at arc lengths ``s`` along ``path``, continued along
    its last heading past its end (and its first before its start)."""
    if len(path) < 2:
        return np.repeat(path[:1], len(s), axis=0), np.zeros(len(s))
    cumulative = arc_lengths(path)
    k = np.clip(np.searchsorted(cumulative, s, side="right") - 1, 0, len(path) - 2)
    rest = s - cumulative[k]
    segment = np.diff(path, axis=0)
    direction = segment / np.maximum(np.linalg.norm(segment, axis=-1, keepdims=True), 1e-9)
    return path[k] + rest[:, None] * direction[k], np.arctan2(direction[k, 1], direction[k, 0])


def distance_to_segments(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """``(n,)`` the distance from each of ``points`` ``(n, 2)`` to the nearest of the
    segments ``start[k] -> end[k]`` (``(K, 2)`` each; inf when there are none)."""
    distance, _, _ = nearest_on_segments(points, start, end)
    return distance


def nearest_on_segments(
    points: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    open_start: np.ndarray | None = None,
    open_end: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point of ``points`` ``(n, 2)``: the distance to the nearest of the segments
    ``start[k] -> end[k]`` (``(K, 2)``), that segment's index and where on it (``u``, 0 at
    its start, 1 at its end). A segment marked in ``open_start`` / ``open_end`` (``(K,)``
    bool) extends beyond that end as a ray.

    Exact, without measuring every pair: a closed segment is no nearer to a point than its
    nearer endpoint less half its length, so one that cannot beat the nearest endpoint of
    all is skipped. Ties go to the lower segment index.
    """
    n, count = len(points), len(start)
    if count == 0:
        return np.full(n, np.inf), np.full(n, -1, np.int64), np.zeros(n)
    open_start = np.zeros(count, bool) if open_start is None else open_start
    open_end = np.zeros(count, bool) if open_end is None else open_end
    # the bounds only prune (with a hair to spare), so they need not round as hypot does
    nearer = np.sqrt(np.minimum(squared_distances(points, start), squared_distances(points, end)))
    half = np.sqrt(((end - start) ** 2).sum(-1)) / 2
    bound = nearer.min(axis=1)[:, None] + 1e-9
    may = (nearer - half[None] <= bound) | (open_start | open_end)[None]
    p, k = np.nonzero(may)  # point by point, segments in order
    step = end[k] - start[k]
    rel = points[p] - start[k]
    u = (rel * step).sum(-1) / np.maximum((step**2).sum(-1), 1e-12)
    u = np.clip(u, np.where(open_start[k], -np.inf, 0.0), np.where(open_end[k], np.inf, 1.0))
    gap = rel - u[:, None] * step
    distance = np.sqrt((gap**2).sum(-1))
    order = np.lexsort((distance, p))  # per point nearest first, ties in segment order
    best = order[np.searchsorted(p[order], np.arange(n))]
    return distance[best], k[best], u[best]


def segments_cross(a: np.ndarray, b: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """``(n,)`` whether the segment from ``a[i]`` to ``b[i]`` (``(n, 2)`` each) crosses one
    of ``segments`` ``(E, 2, 2)``; touching counts."""
    if len(a) == 0 or len(segments) == 0:
        return np.zeros(len(a), bool)
    p, q = segments[None, :, 0], segments[None, :, 1]  # (1, E, 2)
    a, b = a[:, None], b[:, None]  # (n, 1, 2)

    def side(o: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The sign of (u - o) x (v - o): which side of the line o -> u ``v`` lies on."""
        turn: np.ndarray = (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (
            u[..., 1] - o[..., 1]
        ) * (v[..., 0] - o[..., 0])
        return turn

    ends_apart = side(a, b, p) * side(a, b, q) <= 0  # the segment's ends either side of a-b
    ours_apart = side(p, q, a) * side(p, q, b) <= 0  # and a, b either side of the segment
    return np.asarray((ends_apart & ours_apart).any(axis=1))


def squared_distances(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """``(n, m)`` squared distances between ``points`` ``(n, 2)`` and ``targets`` ``(m, 2)``."""
    dx = points[:, None, 0] - targets[None, :, 0]
    dy = points[:, None, 1] - targets[None, :, 1]
    squared: np.ndarray = dx * dx + dy * dy
    return squared


def box_corners(center: np.ndarray, heading: np.ndarray, size: np.ndarray) -> np.ndarray:
    """``(..., 4, 2)`` corners of boxes: centres ``(..., 2)``, headings ``(...)``, length
    and width ``(..., 2)``."""
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    half_l, half_w = size[..., 0:1] / 2, size[..., 1:2] / 2
    signs_l = np.array([1.0, 1.0, -1.0, -1.0])
    signs_w = np.array([1.0, -1.0, -1.0, 1.0])
    x = center[..., 0:1] + c * half_l * signs_l - s * half_w * signs_w
    y = center[..., 1:2] + s * half_l * signs_l + c * half_w * signs_w
    return np.stack([x, y], -1)


def boxes_overlap(
    center: np.ndarray,
    heading: float,
    size: np.ndarray,
    others: np.ndarray,
    headings: np.ndarray,
    sizes: np.ndarray,
) -> np.ndarray:
    """``(N,)`` whether one box (centre ``(2,)``, heading, length and width ``(2,)``)
    overlaps each of ``N`` others, by the separating-axis test on both boxes' axes."""
    mine = box_corners(center, np.asarray(heading), size)  # (4, 2)
    theirs = box_corners(others, headings, sizes)  # (N, 4, 2)
    angles = np.concatenate(
        [
            np.broadcast_to(np.array([heading, heading + np.pi / 2]), (len(others), 2)),
            np.stack([headings, headings + np.pi / 2], -1),
        ],
        axis=1,
    )  # (N, 4) the four axes of each pair
    axes = np.stack([np.cos(angles), np.sin(angles)], -1)  # (N, 4, 2)
    a = np.einsum("kd,nad->nak", mine, axes)  # (N, axes, 4 corners)
    b = np.einsum("nkd,nad->nak", theirs, axes)
    apart = (a.max(-1) < b.min(-1)) | (b.max(-1) < a.min(-1))
    overlap: np.ndarray = ~apart.any(axis=1)
    return overlap
