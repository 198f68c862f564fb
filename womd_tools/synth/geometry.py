"""Polyline helpers for building synthetic roads."""

from __future__ import annotations

import numpy as np


def resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` metres along ``points`` ``(n, 2)``, both ends kept."""
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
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
    """Arc lengths along ``a`` and ``b`` of their first crossing, or None."""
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
