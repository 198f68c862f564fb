"""The filters step: per window, the AV's reference route, whether it can change lanes, and
whether the window is IRL-eligible.

The AV reference route is the one, among the AV's own-lane routes, that its logged track
follows most closely (mean distance to the route of its positions over the route's reach,
the whole track where the scenario holds more than the window's 5 s: a navigation route
knows the destination): the route a route planner would hand over. It must fit: the
window's logged 5 s future must stay on the drivable surface of the AV's routes (own and
neighbour lanes: a lane change moves onto a neighbour's; :func:`off_surface`). Where the
nearest route's lane has boundary lines, that surface is the lane, half its width either
side of the route; where it has none (a junction's lanes rarely do), it reaches up to
``junction_offset_m`` sideways, as long as no road edge lies between the route and the
position: a driver cuts a turn's corner inside the kerbs. A window loses its reference only
when its future stays off that surface for ``MIN_OFF_STEPS`` steps in a row (half a
second): a position a few centimetres over a line does not decide 5 s. Otherwise there is
none, and ``av_reference_reason`` says why. Only that choice uses the logged future; speeds
and lateral offsets of the future never reach planning inputs.

The AV can change lanes to a side when a neighbour lane lies there beside its point on its
reference route (the route's first waypoint), or begins within ``lane_change_horizon_m``
ahead of it (0 by default: the proposals move sideways from the AV's position now, so a
neighbour lane that only begins 40 m on, past a junction, offers none), and the line
between is not solid (:data:`UNCROSSABLE`).

A window is IRL-eligible when it has a reference route, the AV's mean speed is at least
``min_speed_mps`` and it can change lanes, or else when it falls into the deterministic
``keep_share`` of the windows without that option.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from womd_tools.geometry import nearest_on_segments, segments_cross, wrap_angle
from womd_tools.maps.lane_graph import LaneGraph, half_widths
from womd_tools.maps.routes import RouteBatch, RoutePlan, StartKind
from womd_tools.scenario.enums import RoadLineType
from womd_tools.windows.extract import Windows

# A position counts as within a lane this far beyond its half width: a centre on the line
# between two lanes (half way through a lane change) is in both, stored positions rounded.
LANE_LINE_M = 0.05
# Half a lane is never less: a narrower measure is a boundary recorded across the lane.
NARROWEST_HALF_WIDTH_M = 0.5
# A lane within this of the opposite of the route's direction carries oncoming traffic: a
# junction's crossing and turning lanes, which a cut corner passes over, do not.
ONCOMING_RAD = np.radians(170.0)


# A window's future off the routes' surface this many steps in a row (0.5 s at 10 Hz) loses
# its reference; fewer (a position rounded, a line touched in a lane change) do not.
MIN_OFF_STEPS = 5


class ReferenceReason(IntEnum):
    FOUND = 0
    NO_OWN_LANE_ROUTE = 1  # the AV has no routes of its own lane (no lane near, aligned)
    NO_LOGGED_FUTURE = 2  # the AV is not valid after the window's current step
    LEFT_LANES = 3  # the logged future leaves the lanes of its routes (their lines recorded)
    LEFT_ROAD = 4  # where no lines are recorded, it crosses a road edge or goes farther
    # than junction_offset_m from the routes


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
    graph: LaneGraph,
    batch: RouteBatch,
    rows: list[int],
    kinds: list[StartKind],
    driven_xy: np.ndarray,
    future_xy: np.ndarray,
    surface: Surface,
) -> tuple[int, ReferenceReason]:
    """Index into ``rows`` of the own-lane route closest to the logged track over the
    route's reach (``driven_xy``), or -1, and why; the window's logged future
    (``future_xy``) must stay on the routes' surface (:func:`off_surface`)."""
    own = [j for j, kind in enumerate(kinds) if kind == StartKind.OWN_LANE]
    if not own:
        return -1, ReferenceReason.NO_OWN_LANE_ROUTE
    if driven_xy.shape[0] == 0 or future_xy.shape[0] == 0:
        return -1, ReferenceReason.NO_LOGGED_FUTURE
    costs = _mean_distances(driven_xy, batch, [rows[j] for j in own])
    best = own[int(np.argmin(costs))]
    # Fitting is judged against all the AV's routes, neighbours too: a lane change leaves
    # the own lane for a neighbour's, and its window keeps the own lane as reference.
    reason = fit(graph, future_xy, batch, rows, surface)
    return (best if reason == ReferenceReason.FOUND else -1), reason


def fit(
    graph: LaneGraph, xy: np.ndarray, batch: RouteBatch, rows: list[int], surface: Surface
) -> ReferenceReason:
    """Whether the positions ``xy`` ``(n, 2)`` follow the routes ``rows`` (FOUND), or leave
    their lanes or the road: off their surface (:func:`off_surface`) for at least
    :data:`MIN_OFF_STEPS` positions in a row, the reason that of the first such run."""
    off = off_surface(graph, xy, batch, rows, surface)
    run = _first_run(off != OnSurface.ON, MIN_OFF_STEPS)
    if run is None:
        return ReferenceReason.FOUND
    left_road = bool(np.any(off[run] == OnSurface.OFF_ROAD))
    return ReferenceReason.LEFT_ROAD if left_road else ReferenceReason.LEFT_LANES


@dataclass(frozen=True, slots=True)
class Surface:
    """How far from its routes the AV may drive and still follow them (``maps:``)."""

    lane_half_width_m: float  # a lane's half width where no boundary lines are recorded
    junction_offset_m: float  # ... and how far sideways a driver may cut a corner there


class OnSurface(IntEnum):
    ON = 0
    OFF_LANE = 1  # beyond the lane's width where its boundary lines are recorded
    OFF_ROAD = 2  # where none are: across a road edge, or beyond junction_offset_m


def off_surface(
    graph: LaneGraph, xy: np.ndarray, batch: RouteBatch, rows: list[int], surface: Surface
) -> np.ndarray:
    """Per position ``(n, 2)``, :class:`OnSurface`: within the lane of its nearest route
    (half the lane's width at the route's nearest waypoint from the lane's boundary lines,
    at least :data:`NARROWEST_HALF_WIDTH_M`, plus :data:`LANE_LINE_M`) is on; where the lane
    has no lines, within ``lane_half_width_m`` is on, and so is up to ``junction_offset_m``
    with no road edge between the route and the position and no oncoming lane under it
    (a turn's corner cut inside the kerbs). Sideways is measured to the
    route's polyline with its first and last segments extended, so that a position past the
    end of the mapped road is judged by its offset, not by how far it has driven beyond."""
    offset, nearest, foot = _lateral_offsets(xy, batch, rows)
    heading = graph.heading[nearest]
    out = np.full(len(xy), OnSurface.ON, np.int8)
    # Only positions off by more than any lane's half width need their lane's measured.
    far = np.flatnonzero(offset > NARROWEST_HALF_WIDTH_M + LANE_LINE_M)
    half = half_widths(graph, nearest[far])
    lined = np.isfinite(half)
    limit = np.where(lined, np.maximum(half, NARROWEST_HALF_WIDTH_M), surface.lane_half_width_m)
    beyond = offset[far] > limit + LANE_LINE_M
    out[far[beyond & lined]] = OnSurface.OFF_LANE
    corner = far[beyond & ~lined]  # unlined, past the default half width
    cut = offset[corner] <= surface.junction_offset_m + LANE_LINE_M
    cut[cut] = ~segments_cross(foot[corner[cut]], xy[corner[cut]], graph.edges)
    cut[cut] = ~_oncoming(graph, xy[corner[cut]], heading[corner[cut]], surface)
    out[corner[~cut]] = OnSurface.OFF_ROAD
    return out


def _oncoming(
    graph: LaneGraph, xy: np.ndarray, heading: np.ndarray, surface: Surface
) -> np.ndarray:
    """``(n,)`` whether each position lies on a lane that runs against the route's
    ``heading`` there (within ``lane_half_width_m`` of a point heading more than
    :data:`ONCOMING_RAD` away): a corner cut inside the kerbs, but into oncoming traffic."""
    if len(xy) == 0:
        return np.zeros(0, bool)
    d = np.hypot(
        xy[:, None, 0] - graph.points[None, :, 0], xy[:, None, 1] - graph.points[None, :, 1]
    )
    against = np.abs(wrap_angle(graph.heading[None, :] - heading[:, None])) > ONCOMING_RAD
    return np.asarray(((d <= surface.lane_half_width_m) & against).any(axis=1))


def _first_run(mask: np.ndarray, length: int) -> np.ndarray | None:
    """Indices of the first run of at least ``length`` consecutive True in ``mask``."""
    count = 0
    for i, value in enumerate(mask.tolist()):
        count = count + 1 if value else 0
        if count == length:
            end = i + 1
            while end < len(mask) and mask[end]:
                end += 1
            return np.arange(i + 1 - length, end)
    return None


def _lateral_offsets(
    xy: np.ndarray, batch: RouteBatch, rows: list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per position: the distance to the nearest of the routes' polylines (ends extended),
    the lane point of that route's waypoint nearest to it, and the nearest point on it."""
    starts, ends, opens, closes, points = [], [], [], [], []
    for row in rows:
        line, at = batch.xy[row][batch.valid[row]], batch.point[row][batch.valid[row]]
        if len(line) == 1:  # a route of one waypoint: a point, not extended
            line, at = np.vstack([line, line]), np.r_[at, at]
        starts.append(line[:-1])
        ends.append(line[1:])
        opens.append(np.arange(len(line) - 1) == 0)
        closes.append(np.arange(len(line) - 1) == len(line) - 2)
        points.append(np.stack([at[:-1], at[1:]], axis=1))
    distance, segment, along = nearest_on_segments(
        xy,
        np.concatenate(starts),
        np.concatenate(ends),
        open_start=np.concatenate(opens),  # the first segment extends backwards,
        open_end=np.concatenate(closes),  # the last forwards
    )
    lane_point = np.vstack(points)[segment, (along > 0.5).astype(np.int64)]
    start, end = np.concatenate(starts)[segment], np.concatenate(ends)[segment]
    foot = start + along[:, None] * (end - start)
    return distance, lane_point, foot


def _mean_distances(xy: np.ndarray, batch: RouteBatch, rows: list[int]) -> np.ndarray:
    """Per route of ``rows``: the mean distance of positions ``(n, 2)`` to its nearest valid
    waypoint, from one distance matrix (each route has its first waypoint at least)."""
    per_route = [batch.xy[row][batch.valid[row]] for row in rows]
    starts = np.cumsum([0] + [len(pts) for pts in per_route[:-1]])
    nearest = np.minimum.reduceat(_distances(xy, np.concatenate(per_route)), starts, axis=1)
    # each route's column made contiguous, so that its mean sums as a route on its own would
    return np.asarray([np.ascontiguousarray(column).mean() for column in nearest.T])


def _distances(xy: np.ndarray, pts: np.ndarray) -> np.ndarray:
    d: np.ndarray = np.hypot(xy[:, None, 0] - pts[None, :, 0], xy[:, None, 1] - pts[None, :, 1])
    return d


# lines a lane change does not cross (WOMD's road-line types); a boundary of unknown type,
# or none recorded (26 % of the real sample scene's lane points), does not forbid it
UNCROSSABLE = (
    RoadLineType.SOLID_SINGLE_WHITE,
    RoadLineType.SOLID_DOUBLE_WHITE,
    RoadLineType.SOLID_SINGLE_YELLOW,
    RoadLineType.SOLID_DOUBLE_YELLOW,
)


def changes_to(graph: LaneGraph, points: np.ndarray, side: str) -> bool:
    """Whether a lane change to ``side`` is possible from one of the lane-graph ``points``:
    a neighbour lane lies beside it and the boundary between is not a solid line."""
    beside = getattr(graph, f"has_{side}")[points]
    crossable = ~np.isin(getattr(graph, f"{side}_boundary")[points], UNCROSSABLE)
    return bool((beside & crossable).any())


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
    surface: Surface,
    min_speed_mps: float,
    keep_share: float,
) -> dict[str, np.ndarray]:
    """``av_reference_route`` and ``av_reference_reason``, ``can_change_left`` / ``_right``
    and ``irl_eligible``, ``(W,)`` each; ``av_rows[k]`` are the indices into ``plans`` /
    ``batch`` of window k's AV routes; ``av_track`` the AV's whole logged track (``(T, 2)``
    positions, ``(T,)`` validity)."""
    w = len(av_rows)
    out = {
        "av_reference_route": np.full(w, -1, np.int8),
        "av_reference_reason": np.zeros(w, np.int8),
        "can_change_left": np.zeros(w, bool),
        "can_change_right": np.zeros(w, bool),
        "irl_eligible": np.zeros(w, bool),
    }
    within_horizon = np.arange(batch.valid.shape[1]) * spacing_m <= lane_change_horizon_m
    track_xy, track_valid = av_track
    future_steps = windows.future["x"].shape[-1]
    for k, rows in enumerate(av_rows):
        step = int(windows.current_step[k])
        driven_xy = _driven(track_xy, track_valid, step, route_length_m)
        window_future = track_valid[step + 1 : step + 1 + future_steps]
        future_xy = track_xy[step + 1 : step + 1 + future_steps][window_future]
        kinds = [plans[i].start_kind for i in rows]
        ref, reason = reference_route(graph, batch, rows, kinds, driven_xy, future_xy, surface)
        out["av_reference_route"][k] = ref
        out["av_reference_reason"][k] = reason
        if ref >= 0:
            points = batch.point[rows[ref]][batch.valid[rows[ref]] & within_horizon]
            out["can_change_left"][k] = changes_to(graph, points, "left")
            out["can_change_right"][k] = changes_to(graph, points, "right")
        fast = windows.av_mean_speed_mps[k] >= min_speed_mps
        options = out["can_change_left"][k] or out["can_change_right"][k]
        sampled = keep_share_hash(scenario_id, int(windows.window_index[k])) < keep_share
        out["irl_eligible"][k] = bool(ref >= 0 and fast and (options or sampled))
    return out
