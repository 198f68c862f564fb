"""What a closed-loop run did, over the steps its driver drove: the metrics both worlds
share, and each world's own where what the world holds differs.

Both worlds (:func:`synthetic_metrics`, :func:`replay_metrics`):

- ``progress_m``: the distance the AV drove; ``stalled`` when it stood (under 0.5 m/s)
  through the run's last 2 s (a driver that freezes; a wait at a red light counts too);
- comfort: ``max_accel`` (|longitudinal|), ``max_jerk``, ``max_lateral_accel``, from the
  driven trajectory;
- ``red_crossings``: red or amber stop lines the AV's front crossed;
- ``ade_5s``/``fde_5s`` over the first 5 s, ``ade_run``/``fde_run`` over the run, against
  the reference run from the same start (the planted driver's; the logged AV).

The synthetic world:

- ``collision``: a step in collision with another agent, by the features' own test (boxes
  as three circles; an agent that comes from behind in the AV's lane is the follower's to
  avoid: ``FeatureConfig(followers_yield=True)``, while the cost counts every agent),
  checked second by second from each decision;
- ``off_route``: the share of steps the AV's centre is more than a lane width (3.5 m) off
  its route's centre line;
- ``min_headway_s``: the least time gap to a leader in the AV's lane (inf when none);
- at the states this driver visited, ``kl`` (mean KL of the planted driver's choice
  distribution from this driver's, over proposals by index) and ``cost_gap`` (the planted
  cost of this driver's choice above the cheapest, mean).

Logged scenes:

- ``overlap``: whether the AV's box overlapped any valid agent's box at any driven step
  (the separating-axis test on the logged sizes); ``overlap_steps`` how many steps;
- ``off_lanes``: the share of driven steps the AV's centre is farther than
  ``lane_half_width_m`` from every vehicle lane's centre line (WOMD lanes have no width);
  ``edge_crossings``: road edges the AV's centre path crossed;
- ``progress_ratio``: the arc length gained along the AV's logged path over the log's own
  over the same steps (NaN when the log stood); ``red_crossings`` are stop points of lanes
  red or amber at that step that the AV's front passed, in the lane's direction (within
  its half width).
"""

from __future__ import annotations

import numpy as np

from cpbp.closed_loop.fault import (
    TTC_BOUND_S,
    Collision,
    collisions,
    least_time_to_collision,
    off_drivable,
)
from cpbp.closed_loop.idm import logged_path
from cpbp.closed_loop.logs import LogWorld
from cpbp.closed_loop.synthetic import SyntheticWorld
from womd_tools.behaviour.features import FeatureConfig, Plans, Traffic, features
from womd_tools.geometry import (
    arc_at_nearest,
    crossing,
    distance_to_segments,
    to_frame,
    wrap_angle,
)
from womd_tools.maps.lane_graph import segments_of
from womd_tools.scenario.enums import LaneType, SignalState
from womd_tools.synth.roads import LANE_WIDTH
from womd_tools.timing import STEP_S, steps

STALLED_S, STOOD_MPS = 2.0, 0.5


# --- both worlds -------------------------------------------------------------------------


def comfort(xy: np.ndarray, speed: np.ndarray, heading: np.ndarray) -> dict[str, float]:
    """The distance driven, whether it stood at the end, and the largest |longitudinal
    acceleration|, |jerk| and |lateral acceleration| of a driven trajectory (``(T, 2)``,
    ``(T,)``, ``(T,)``)."""
    step = np.linalg.norm(np.diff(xy, axis=0), axis=-1)
    accel = np.diff(speed) / STEP_S
    jerk = np.diff(accel) / STEP_S
    lateral = speed[1:] * np.diff(np.unwrap(heading)) / STEP_S
    return {
        "progress_m": float(step.sum()),
        "stalled": float(np.all(speed[-steps(STALLED_S) :] < STOOD_MPS)),
        "max_accel": float(np.abs(accel).max(initial=0.0)),
        "max_jerk": float(np.abs(jerk).max(initial=0.0)),
        "max_lateral_accel": float(np.abs(lateral).max(initial=0.0)),
    }


def displacement(xy: np.ndarray, reference: np.ndarray | None) -> dict[str, float]:
    """ADE / FDE of a driven trajectory against a reference over the same steps (the first,
    shared, step left out): over the first 5 s and over the run; NaN without a reference."""
    nan = float("nan")
    if reference is None:
        return {"ade_5s": nan, "fde_5s": nan, "ade_run": nan, "fde_run": nan}
    gap = np.linalg.norm(xy - reference, axis=-1)
    five = min(steps(5.0), len(gap) - 1)
    return {
        "ade_5s": float(gap[1 : five + 1].mean()),
        "fde_5s": float(gap[five]),
        "ade_run": float(gap[1:].mean()),
        "fde_run": float(gap[-1]),
    }


# --- the synthetic world -----------------------------------------------------------------

# The collisions a run answers for: not those of a follower running into it in its lane.
RESPONSIBLE = FeatureConfig(followers_yield=True)


def collision_steps(loop: SyntheticWorld) -> int:
    """Steps in collision, each decision's second checked against what the others did."""
    steps, size = loop.loop.replan_steps, loop.size[:, :2]
    total = 0
    for start in range(loop.start_step, loop.end_step, steps):
        part = slice(start + 1, min(start + steps, loop.end_step) + 1)
        others = np.arange(1, loop.xy.shape[0])
        traffic = Traffic(
            xy=loop.xy[others, part][None, None],
            heading=loop.heading[others, part][None, None],
            valid=loop.valid[others, part][None, None],
            size=size[others][None],
            probability=np.ones((1, 1)),
        )
        driven = Plans.driven(
            loop.xy[0, part][None, None],
            loop.heading[0, part][None, None],
            loop.speed[0, part][None, None],
            size[:1],
        )
        total += int(features(driven, traffic, RESPONSIBLE, names=["safety"])[0, 0, 0])
    return total


def _headway(loop: SyntheticWorld) -> float:
    """The least gap / speed to an agent ahead in the AV's lane over the driven steps."""
    best = np.inf
    lengths = loop.size[:, 0]
    for t in range(loop.start_step, loop.end_step + 1):
        x, y = loop.xy[:, t, 0], loop.xy[:, t, 1]
        lon, lat = to_frame(x[1:], y[1:], x[0], y[0], loop.heading[0, t])
        gap = lon - (lengths[1:] + lengths[0]) / 2
        ahead = loop.valid[1:, t] & (gap > 0) & (np.abs(lat) < LANE_WIDTH / 2)
        if ahead.any():
            best = min(best, float(gap[ahead].min()) / max(float(loop.speed[0, t]), 1.0))
    return best


def _red_crossings(loop: SyntheticWorld) -> int:
    """Red or amber stop lines ahead of the AV's front at one step and behind it at the next."""
    front = float(loop.scene.drivers.length[0]) / 2
    crossings = 0
    for t in range(loop.start_step, loop.end_step):
        line = loop.stop_lines.get(t)
        if line is None:
            continue
        lon, _ = to_frame(
            line[0], line[1], loop.xy[0, t + 1, 0], loop.xy[0, t + 1, 1], loop.heading[0, t + 1]
        )
        crossings += int(lon < front)
    return crossings


def synthetic_metrics(loop: SyntheticWorld, reference: SyntheticWorld | None) -> dict[str, float]:
    driven = slice(loop.start_step, loop.end_step + 1)
    xy, speed, heading = loop.xy[0, driven], loop.speed[0, driven], loop.heading[0, driven]
    offsets = np.asarray(loop.route_offset[driven])
    out = {
        "collision": float(collision_steps(loop) > 0),
        "off_route": float(np.mean(np.abs(offsets) > LANE_WIDTH)),
        **comfort(xy, speed, heading),
        "min_headway_s": _headway(loop),
        "red_crossings": float(_red_crossings(loop)),
    }
    out |= displacement(xy, None if reference is None else reference.xy[0, driven])
    kl, gap_cost = [], []
    for d in loop.decisions:
        if d.planted_probabilities is None or d.planted_cost is None:
            continue  # a decision outside ``run``
        p = d.planted_probabilities
        q = np.clip(d.probabilities, 1e-9, None)
        ok = p > 0
        kl.append(float(np.sum(p[ok] * np.log(p[ok] / q[ok]))))
        cheapest = float(np.min(np.where(np.isfinite(d.planted_cost), d.planted_cost, np.inf)))
        gap_cost.append(float(d.planted_cost[d.choice]) - cheapest)
    out["kl"] = float(np.mean(kl)) if kl else float("nan")
    out["cost_gap"] = float(np.mean(gap_cost)) if gap_cost else float("nan")
    return out


# --- logged scenes -----------------------------------------------------------------------

LANE_HALF_WIDTH_M = 2.0  # half a 4 m lane: WOMD gives lane centres, not widths
RED = (SignalState.STOP, SignalState.ARROW_STOP, SignalState.FLASHING_STOP)
AMBER = (SignalState.CAUTION, SignalState.ARROW_CAUTION)
SAME_DIRECTION_RAD = np.pi / 4  # a stop point binds an AV heading within this of its lane


def _lane_segments(run: LogWorld) -> tuple[np.ndarray, np.ndarray]:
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


def off_lanes(run: LogWorld, half_width_m: float = LANE_HALF_WIDTH_M) -> float:
    driven = run.xy[run.av, run.start_step + 1 : run.end_step + 1]
    distance = distance_to_segments(driven, *_lane_segments(run))
    return float(np.mean(distance > half_width_m)) if len(driven) else 0.0


def edge_crossings(run: LogWorld) -> int:
    path = run.xy[run.av, run.start_step : run.end_step + 1]
    edges = run.scenario.map.road_edges.points
    return sum(crossing(path, edge[:, :2]) is not None for edge in edges if len(edge) > 1)


def stop_crossings(run: LogWorld, states: tuple[SignalState, ...]) -> int:
    """Stop points passed while their lane showed one of ``states`` (the docstring above)."""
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
            if signals.states[t, column] not in states:
                continue
            h = run.heading[run.av, t]
            if abs(wrap_angle(np.asarray(h - lane_heading))) > SAME_DIRECTION_RAD:
                continue
            x, y, h = (
                run.xy[run.av, t : t + 2, 0],
                run.xy[run.av, t : t + 2, 1],
                run.heading[run.av, t : t + 2],
            )
            (lon0, lon1), (lat0, _) = to_frame(stop_x, stop_y, x, y, h)
            crossings += int(lon0 >= front > lon1 and abs(lat0) < LANE_HALF_WIDTH_M)
    return crossings


def replay_metrics(run: LogWorld, reference: LogWorld | None) -> dict[str, float]:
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
    states, steps = (
        (run.xy, run.heading, run.speed, run.valid),
        range(driven.start + 1, driven.stop),
    )
    lanes = _lane_segments(run)
    overlapping, judged = collisions(states, run.size, av, steps, lanes, LANE_HALF_WIDTH_M)
    at_fault = sum(fault for _, fault in judged)
    edges = segments_of(run.scenario.map.road_edges.points)
    outside = off_drivable(xy[1:], heading[1:], run.size[av], edges)
    ttc = least_time_to_collision(states, run.size, av, steps)
    return {
        "overlap": float(overlapping > 0),
        "overlap_steps": float(overlapping),
        "at_fault": float(at_fault > 0),
        "at_fault_collisions": float(at_fault),
        "rear_ended": float(any(kind == Collision.ACTIVE_REAR for kind, _ in judged)),
        "off_lanes": off_lanes(run),
        "off_drivable": float(outside.any()),
        "edge_crossings": float(edge_crossings(run)),
        "ttc_s": ttc,
        "ttc_short": float(ttc < TTC_BOUND_S),
        **comfort(xy, speed, heading),
        "progress_ratio": gained / log_gained if log_gained > 1.0 else float("nan"),
        "red_crossings": float(stop_crossings(run, RED)),
        "amber_crossings": float(stop_crossings(run, AMBER)),
        **displacement(xy, None if reference is None else reference.xy[av, driven]),
    }
