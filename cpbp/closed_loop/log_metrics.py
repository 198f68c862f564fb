"""What a run on a logged scene did (:mod:`cpbp.closed_loop.logs`), over the steps driven.

- ``overlap``: whether the AV's box overlapped any valid agent's box at any driven step
  (the separating-axis test on the logged sizes); ``overlap_steps`` how many steps;
- ``off_lanes``: the share of driven steps the AV's centre is farther than
  ``lane_half_width_m`` from every vehicle lane's centre line (WOMD lanes have no width);
  ``edge_crossings``: road edges the AV's centre path crossed;
- ``progress_m`` (the distance driven) and ``progress_ratio``: the arc length gained along
  the AV's logged path over the log's own over the same steps (NaN when the log stood);
- ``red_crossings``: stop points of lanes red or amber at that step that the AV's front
  passed, in the lane's direction (within its half width);
- comfort as in the synthetic world (:func:`cpbp.closed_loop.metrics.comfort`);
- ``ade_5s`` / ``fde_5s`` / ``ade_run`` / ``fde_run`` against the logged AV.
"""

from __future__ import annotations

import numpy as np

from cpbp.closed_loop.logs import Replay, logged_path
from cpbp.closed_loop.metrics import comfort, displacement
from womd_tools.geometry import (
    arc_at_nearest,
    boxes_overlap,
    crossing,
    distance_to_segments,
    wrap_angle,
)
from womd_tools.scenario.enums import LaneType, SignalState

REPLAY_METRICS = (
    "overlap",
    "overlap_steps",
    "off_lanes",
    "edge_crossings",
    "progress_m",
    "progress_ratio",
    "stalled",
    "red_crossings",
    "max_accel",
    "max_jerk",
    "max_lateral_accel",
    "ade_5s",
    "fde_5s",
    "ade_run",
    "fde_run",
)
LANE_HALF_WIDTH_M = 2.0  # half a 4 m lane: WOMD gives lane centres, not widths
STOP_STATES = (
    SignalState.STOP,
    SignalState.ARROW_STOP,
    SignalState.FLASHING_STOP,
    SignalState.CAUTION,
    SignalState.ARROW_CAUTION,
)
SAME_DIRECTION_RAD = np.pi / 4  # a stop point binds an AV heading within this of its lane


def overlap_steps(run: Replay) -> int:
    """Driven steps at which the AV's box overlaps another valid agent's."""
    av, size = run.av, run.size
    others = np.flatnonzero(np.arange(len(size)) != av)
    count = 0
    for t in range(run.start_step + 1, run.end_step + 1):
        seen = others[run.valid[others, t]]
        if not run.valid[av, t] or not len(seen):
            continue
        hit = boxes_overlap(
            run.xy[av, t], float(run.heading[av, t]), size[av],
            run.xy[seen, t], run.heading[seen, t], size[seen],
        )  # fmt: skip
        count += int(hit.any())
    return count


def _lane_segments(run: Replay) -> tuple[np.ndarray, np.ndarray]:
    lanes = run.scenario.map.lanes
    starts, ends = [], []
    for kind, line in zip(lanes.types, lanes.polylines, strict=True):
        if (
            kind in (LaneType.FREEWAY, LaneType.SURFACE_STREET, LaneType.UNDEFINED)
            and len(line) > 1
        ):
            starts.append(line[:-1, :2])
            ends.append(line[1:, :2])
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.concatenate(starts), np.concatenate(ends)


def off_lanes(run: Replay, half_width_m: float = LANE_HALF_WIDTH_M) -> float:
    driven = run.xy[run.av, run.start_step + 1 : run.end_step + 1]
    distance = distance_to_segments(driven, *_lane_segments(run))
    return float(np.mean(distance > half_width_m)) if len(driven) else 0.0


def edge_crossings(run: Replay) -> int:
    path = run.xy[run.av, run.start_step : run.end_step + 1]
    edges = run.scenario.map.road_edges.points
    return sum(crossing(path, edge[:, :2]) is not None for edge in edges if len(edge) > 1)


def red_crossings(run: Replay) -> int:
    """Stop points passed while their lane was red or amber (see the module docstring)."""
    signals, lanes = run.scenario.signals, run.scenario.map.lanes
    front = run.size[run.av, 0] / 2
    lane_row = {int(i): k for k, i in enumerate(lanes.ids)}
    crossings = 0
    for column, (lane, (stop_x, stop_y, _)) in enumerate(
        zip(signals.lane_ids, signals.stop_points, strict=True)
    ):
        k = lane_row.get(int(lane))
        if k is None or len(lanes.polylines[k]) < 2:
            continue
        line = lanes.polylines[k][:, :2]
        nearest = int(np.argmin(np.linalg.norm(line - [stop_x, stop_y], axis=-1)))
        step = line[min(nearest + 1, len(line) - 1)] - line[max(nearest - 1, 0)]
        lane_heading = np.arctan2(step[1], step[0])
        for t in range(run.start_step, run.end_step):
            if signals.states[t, column] not in STOP_STATES:
                continue
            h = run.heading[run.av, t]
            if abs(wrap_angle(np.asarray(h - lane_heading))) > SAME_DIRECTION_RAD:
                continue
            ahead = []
            for when in (t, t + 1):
                rel = np.array([stop_x, stop_y]) - run.xy[run.av, when]
                c, s = np.cos(run.heading[run.av, when]), np.sin(run.heading[run.av, when])
                ahead.append((c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]))
            (lon0, lat0), (lon1, _) = ahead
            crossings += int(lon0 >= front > lon1 and abs(lat0) < LANE_HALF_WIDTH_M)
    return crossings


def replay_metrics(run: Replay, reference: Replay | None) -> dict[str, float]:
    driven = slice(run.start_step, run.end_step + 1)
    av = run.av
    xy, speed, heading = run.xy[av, driven], run.speed[av, driven], run.heading[av, driven]
    path = logged_path(run.scenario.tracks, av)
    gained = arc_at_nearest(path, xy[-1]) - arc_at_nearest(path, xy[0])
    logged = run.scenario.tracks
    log_xy = np.stack([logged.x[av, driven], logged.y[av, driven]], -1)[logged.valid[av, driven]]
    log_gained = (
        arc_at_nearest(path, log_xy[-1]) - arc_at_nearest(path, log_xy[0]) if len(log_xy) else 0.0
    )
    steps_overlapping = overlap_steps(run)
    return {
        "overlap": float(steps_overlapping > 0),
        "overlap_steps": float(steps_overlapping),
        "off_lanes": off_lanes(run),
        "edge_crossings": float(edge_crossings(run)),
        **comfort(xy, speed, heading),
        "progress_ratio": gained / log_gained if log_gained > 1.0 else float("nan"),
        "red_crossings": float(red_crossings(run)),
        **displacement(xy, None if reference is None else reference.xy[av, driven]),
    }
