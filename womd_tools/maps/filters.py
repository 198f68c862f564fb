"""The filters step: per window, the AV's reference route, whether it can change lanes, and
whether the window is IRL-eligible.

The AV reference route is the one, among the AV's own-lane routes, that its logged future
follows most closely (mean distance of the valid future positions to the route): the
navigation route a route planner would hand over. Only that choice uses the logged future;
speeds and lateral offsets of the future never reach planning inputs. The AV can change
lanes to a side when a neighbour lane exists there within ``lane_change_horizon_m`` along
its reference route. A window is IRL-eligible when the AV's mean speed is at least
``min_speed_mps`` and it can change lanes, or else when it falls into the deterministic
``keep_share`` of the windows without that option.
"""

from __future__ import annotations

import hashlib

import numpy as np

from womd_tools.maps.lane_graph import LaneGraph
from womd_tools.maps.routes import RouteBatch, RoutePlan, StartKind
from womd_tools.windows.extract import Windows


def keep_share_hash(scenario_id: str, window_index: int) -> float:
    """A deterministic number in [0, 1) per window, for sampling shares reproducibly."""
    digest = hashlib.sha256(f"{scenario_id}/{window_index}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64


def _driven(xy: np.ndarray, valid: np.ndarray, step: int, length_m: float) -> np.ndarray:
    """The AV's logged positions after ``step`` until it has driven ``length_m`` (a route's
    reach): the whole logged track, not only the window's 5 s, so that routes that agree
    over the next 5 s and part later (straight on or turn) are told apart."""
    after: np.ndarray = xy[step + 1 :][valid[step + 1 :]]
    if len(after) == 0:
        return after
    travelled = np.cumsum(np.hypot(*np.diff(np.vstack([xy[step], after]), axis=0).T))
    driven: np.ndarray = after[travelled <= length_m]
    return driven


def reference_route(
    batch: RouteBatch, rows: list[int], kinds: list[StartKind], future_xy: np.ndarray
) -> int:
    """Index into ``rows`` of the own-lane route closest to the logged future (mean distance
    of its points to the route), or -1."""
    best, best_cost = -1, np.inf
    for j, (row, kind) in enumerate(zip(rows, kinds, strict=True)):
        if kind != StartKind.OWN_LANE or future_xy.shape[0] == 0:
            continue
        pts = batch.xy[row][batch.valid[row]]
        d = np.hypot(
            future_xy[:, None, 0] - pts[None, :, 0], future_xy[:, None, 1] - pts[None, :, 1]
        )
        cost = float(d.min(axis=1).mean())
        if cost < best_cost:
            best, best_cost = j, cost
    return best


def av_filters(
    graph: LaneGraph,
    windows: Windows,
    av_rows: list[list[int]],
    plans: list[RoutePlan],
    batch: RouteBatch,
    scenario_id: str,
    *,
    av_track: tuple[np.ndarray, np.ndarray],
    spacing_m: float,
    route_length_m: float,
    lane_change_horizon_m: float,
    min_speed_mps: float,
    keep_share: float,
) -> dict[str, np.ndarray]:
    """``av_reference_route``, ``can_change_left`` / ``_right`` and ``irl_eligible``, ``(W,)``
    each; ``av_rows[k]`` are the indices into ``plans`` / ``batch`` of window k's AV routes;
    ``av_track`` the AV's whole logged track (``(T, 2)`` positions, ``(T,)`` validity)."""
    w = len(av_rows)
    out = {
        "av_reference_route": np.full(w, -1, np.int8),
        "can_change_left": np.zeros(w, bool),
        "can_change_right": np.zeros(w, bool),
        "irl_eligible": np.zeros(w, bool),
    }
    within_horizon = np.arange(batch.valid.shape[1]) * spacing_m <= lane_change_horizon_m
    track_xy, track_valid = av_track
    for k, rows in enumerate(av_rows):
        future_xy = _driven(track_xy, track_valid, int(windows.current_step[k]), route_length_m)
        ref = reference_route(batch, rows, [plans[i].start_kind for i in rows], future_xy)
        out["av_reference_route"][k] = ref
        if ref >= 0:
            points = batch.point[rows[ref]][batch.valid[rows[ref]] & within_horizon]
            out["can_change_left"][k] = bool(graph.has_left[points].any())
            out["can_change_right"][k] = bool(graph.has_right[points].any())
        fast = windows.av_mean_speed_mps[k] >= min_speed_mps
        options = out["can_change_left"][k] or out["can_change_right"][k]
        sampled = keep_share_hash(scenario_id, int(windows.window_index[k])) < keep_share
        out["irl_eligible"][k] = bool(fast and (options or sampled))
    return out
