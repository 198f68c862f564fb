"""Judging a logged-scene run as nuPlan's closed-loop score does: whose fault a collision
is, whether the AV's box stays on the drivable surface, and how soon it would collide.

- **Collisions by kind** (nuPlan's ``no_ego_at_fault_collisions``), at the first step the AV's
  box overlaps another's: the AV stopped (under :data:`STOPPED_MPS`): not its fault; the other
  stopped: its fault; the AV's front bumper (the edge between its front corners) in the
  other's box: its fault; the other behind it (more than :data:`BEHIND_RAD` round from its
  heading, seen from its centre): not its fault (a replayed log drives into an AV that
  brakes); otherwise a lateral collision, its fault only while it is not wholly in one lane
  (changing lanes, or off the lanes). Each agent counts once, at its first overlap.
- **Drivable area** (nuPlan's ``drivable_area_compliance``, which judges the box against the
  map's drivable polygons): WOMD has no such polygons, so the road edges bound it: a part
  of the AV's box beyond one. (Distance from the lane centres does not: the tf.Example
  sample's AV drives where its corners lie up to 9 m from every lane centre.)
- **Time to collision** (nuPlan's ``time_to_collision_within_bound``): at each driven step
  the AV moving, both it and every agent ahead of it not yet overlapping carried on at
  constant velocity for up to :data:`TTC_HORIZON_S`; the least time at which the boxes meet.

Every function takes arrays, so each rule is tested on hand-built scenes
(``tests/unit/cpbp/closed_loop/test_fault.py``).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from womd_tools.geometry import (
    box_corners,
    boxes_overlap,
    distance_to_segments,
    segments_cross,
    wrap_angle,
)

STOPPED_MPS = 0.05  # nuPlan's stopped ego and stopped track
BEHIND_RAD = np.radians(150.0)  # an agent this far round from the AV's heading is behind it
TTC_HORIZON_S, TTC_STEP_S = 3.0, 0.1
TTC_BOUND_S = 0.95  # nuPlan's least time to collision


class Collision(IntEnum):
    STOPPED_EGO = 0  # the AV stood: not at fault
    STOPPED_TRACK = 1  # the other stood: at fault
    ACTIVE_FRONT = 2  # the AV's front bumper: at fault
    ACTIVE_REAR = 3  # from behind: not at fault
    ACTIVE_LATERAL = 4  # from the side: at fault while the AV is not wholly in one lane


def collision_kind(
    av: tuple[np.ndarray, float, np.ndarray, float],
    other: tuple[np.ndarray, float, np.ndarray, float],
) -> Collision:
    """The kind of a collision between the AV and another agent, each given as (centre
    ``(2,)``, heading, length and width ``(2,)``, speed)."""
    (xy, heading, size, speed), (o_xy, o_heading, o_size, o_speed) = av, other
    if speed <= STOPPED_MPS:
        return Collision.STOPPED_EGO
    if o_speed <= STOPPED_MPS:
        return Collision.STOPPED_TRACK
    corners = box_corners(xy, np.asarray(heading), size)
    theirs = box_corners(o_xy, np.asarray(o_heading), o_size)
    bumper = corners[None, :2]  # front left, front right
    edges = np.stack([theirs, np.roll(theirs, -1, axis=0)], axis=1)  # (4, 2, 2)
    if segments_cross(bumper[:, 0], bumper[:, 1], edges)[0] or _inside(corners[:2], theirs):
        return Collision.ACTIVE_FRONT
    towards = np.arctan2(o_xy[1] - xy[1], o_xy[0] - xy[0])
    if abs(float(wrap_angle(np.asarray(towards - heading)))) > BEHIND_RAD:
        return Collision.ACTIVE_REAR
    return Collision.ACTIVE_LATERAL


def at_fault(kind: Collision, in_one_lane: bool) -> bool:
    if kind == Collision.ACTIVE_LATERAL:
        return not in_one_lane
    return kind in (Collision.STOPPED_TRACK, Collision.ACTIVE_FRONT)


def _inside(points: np.ndarray, box: np.ndarray) -> bool:
    """Whether any of ``points`` ``(k, 2)`` lies inside the convex ``box`` ``(4, 2)``."""
    edge = np.roll(box, -1, axis=0) - box  # (4, 2)
    rel = points[:, None] - box[None]  # (k, 4, 2)
    turn = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
    return bool(((turn >= 0).all(axis=1) | (turn <= 0).all(axis=1)).any())


def in_one_lane(
    xy: np.ndarray, width: float, lanes: tuple[np.ndarray, np.ndarray], half_width_m: float
) -> bool:
    """Whether the AV's box lies wholly in its nearest lane: its centre no farther from the
    lane's centre line than the lane's half width less its own."""
    distance = distance_to_segments(xy[None], *lanes)[0]
    return bool(distance <= half_width_m - width / 2)


def off_drivable(
    xy: np.ndarray, heading: np.ndarray, size: np.ndarray, edges: np.ndarray
) -> np.ndarray:
    """``(T,)`` per pose of the AV (``xy`` ``(T, 2)``, ``heading`` ``(T,)``): a part of its box
    beyond a road edge ``(E, 2, 2)``: its outline across one, or a corner across one from its
    centre."""
    corners = box_corners(xy, heading, np.broadcast_to(size, (len(xy), 2)))  # (T, 4, 2)
    outline = (corners.reshape(-1, 2), np.roll(corners, -1, axis=1).reshape(-1, 2))
    spokes = (np.repeat(xy, 4, axis=0), corners.reshape(-1, 2))
    crossed = segments_cross(*outline, edges) | segments_cross(*spokes, edges)
    return np.asarray(crossed.reshape(len(xy), 4).any(axis=1))


def time_to_collision(
    av: tuple[np.ndarray, float, np.ndarray, float],
    others: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> float:
    """The least time (s) at which the AV (centre, heading, size, speed) and one of the
    ``others`` (centres ``(N, 2)``, headings, sizes ``(N, 2)``, speeds) meet, both carried on
    at constant velocity; inf within :data:`TTC_HORIZON_S` none does. Agents behind the AV
    and those overlapping it already are left out, as nuPlan does."""
    xy, heading, size, speed = av
    o_xy, o_heading, o_size, o_speed = others
    if speed <= STOPPED_MPS or len(o_xy) == 0:
        return float("inf")
    towards = np.arctan2(o_xy[:, 1] - xy[1], o_xy[:, 0] - xy[0])
    ahead = np.abs(wrap_angle(towards - heading)) <= BEHIND_RAD
    ahead &= ~boxes_overlap(xy, heading, size, o_xy, o_heading, o_size)
    if not ahead.any():
        return float("inf")
    o_xy, o_heading, o_size, o_speed = (a[ahead] for a in (o_xy, o_heading, o_size, o_speed))
    velocity = speed * np.array([np.cos(heading), np.sin(heading)])
    o_velocity = o_speed[:, None] * np.stack([np.cos(o_heading), np.sin(o_heading)], -1)
    for k in range(1, round(TTC_HORIZON_S / TTC_STEP_S) + 1):
        t = k * TTC_STEP_S
        hit = boxes_overlap(
            xy + t * velocity, heading, size, o_xy + t * o_velocity, o_heading, o_size
        )
        if hit.any():
            return t
    return float("inf")


def collisions(
    states: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    size: np.ndarray,
    av: int,
    steps: range,
    lanes: tuple[np.ndarray, np.ndarray],
    half_width_m: float,
) -> tuple[int, list[tuple[Collision, bool]]]:
    """Over ``steps`` of a run (``states``: xy ``(A, T, 2)``, heading, speed, valid ``(A, T)``;
    ``size`` ``(A, 2)``): the steps at which the AV's box overlaps another's, and per agent
    it collides with, at the first overlap, the kind and whether it is the AV's fault."""
    xy, heading, speed, valid = states
    others = np.flatnonzero(np.arange(len(size)) != av)
    overlapping, judged = 0, {}
    for t in steps:
        seen = others[valid[others, t]]
        if not valid[av, t] or not len(seen):
            continue
        hit = seen[
            boxes_overlap(
                xy[av, t],
                float(heading[av, t]),
                size[av],
                xy[seen, t],
                heading[seen, t],
                size[seen],
            )
        ]
        overlapping += int(len(hit) > 0)
        mine = (xy[av, t], float(heading[av, t]), size[av], float(speed[av, t]))
        for agent in (a for a in hit.tolist() if a not in judged):
            kind = collision_kind(
                mine, (xy[agent, t], float(heading[agent, t]), size[agent], float(speed[agent, t]))
            )
            lane = in_one_lane(xy[av, t], float(size[av, 1]), lanes, half_width_m)
            judged[agent] = (kind, at_fault(kind, lane))
    return overlapping, list(judged.values())


def least_time_to_collision(
    states: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    size: np.ndarray,
    av: int,
    steps: range,
) -> float:
    """The least :func:`time_to_collision` over ``steps`` (inf when none within reach)."""
    xy, heading, speed, valid = states
    others = np.flatnonzero(np.arange(len(size)) != av)
    least = float("inf")
    for t in steps:
        seen = others[valid[others, t]]
        if valid[av, t]:
            mine = (xy[av, t], float(heading[av, t]), size[av], float(speed[av, t]))
            theirs = (xy[seen, t], heading[seen, t], size[seen], speed[seen, t])
            least = min(least, time_to_collision(mine, theirs))
    return least
