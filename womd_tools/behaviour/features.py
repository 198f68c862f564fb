"""The paper's seven cost features of AV proposals against predicted traffic.

``f = [travel efficiency, max |a_lon|, max |jerk|, max |a_lat|, headway, lateral distance,
safety]``, normalised as the paper does: efficiency ``mean |v - v_limit| / v_limit``, the
maxima divided by 5 m/s^2, 10 m/s^3 and 5 m/s^2, headway ``exp(-HW^2)``, lateral distance
``exp(-LD^2)`` (0 when nobody is beside), safety the count of steps in collision. The three
interaction features are expectations over the prediction modes (mode probabilities weight
each mode's value); predictions enter through their means.

Decisions the paper leaves open, taken here:

- A *leader* at a step is an agent ahead of the AV (longitudinal offset in the AV's frame
  beyond half the two lengths) whose lateral offset is under ``lane_half_width``; HW is the
  minimum over steps and leaders of gap / AV speed (speed floored at 1 m/s).
- An agent is *beside* when the boxes overlap longitudinally and it is within
  ``beside_m`` laterally; LD is the minimum lateral clearance (gap between the box sides).
- Boxes are covered by three circles each along their length (radius half the width);
  a step is in collision when any pair of circles overlaps.
- An agent that starts *behind* the AV (its front behind the AV's rear at the first
  step, in any lane) is a follower for the whole horizon: collisions with it are its to
  avoid, and it is never a leader nor beside (``followers_yield=True``). Nor is an agent
  that runs into the AV from behind in the AV's lane (centre behind the AV's, lateral
  offset under ``lane_half_width``) at that step. In the synthetic world every agent brakes
  for a body ahead of it that overlaps its path, the AV changing into its lane too; a
  non-reactive prediction would instead drive it into every braking or merging proposal
  and out in front of the AV. An agent alongside at the start is always charged: changing
  lanes into it is the AV's fault.

Shapes: plans ``(B, M, T, ...)``; predictions ``(B, K, N, T, 2)`` with headings, validity
``(B, K, N, T)``, mode probabilities ``(B, K)``, sizes ``(B, N, 2)`` (length, width).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FEATURE_NAMES = (
    "travel_efficiency",
    "max_acceleration",
    "max_jerk",
    "max_lateral_acceleration",
    "headway",
    "lateral_distance",
    "safety",
)


@dataclass(frozen=True, slots=True)
class FeatureConfig:
    lane_half_width: float = 1.8
    beside_m: float = 4.0
    circles: int = 3
    min_speed_mps: float = 1.0
    followers_yield: bool = True


@dataclass(frozen=True, slots=True)
class Traffic:
    """Predicted (or simulated) futures of the other agents around each start."""

    xy: np.ndarray  # (B, K, N, T, 2)
    heading: np.ndarray  # (B, K, N, T)
    valid: np.ndarray  # (B, K, N, T)
    size: np.ndarray  # (B, N, 2) length, width
    probability: np.ndarray  # (B, K)


def _circles(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, count: int) -> np.ndarray:
    """Circle centres ``(..., count, 2)`` spread along a box's length."""
    spread = (np.arange(count) - (count - 1) / 2) / max(count, 1)
    offset = length[..., None] * spread  # (..., count)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    centres: np.ndarray = xy[..., None, :] + offset[..., None] * direction[..., None, :]
    return centres


def features(
    xy: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    accel: np.ndarray,
    jerk: np.ndarray,
    lateral_accel: np.ndarray,
    speed_limit: np.ndarray,
    av_size: np.ndarray,
    traffic: Traffic,
    cfg: FeatureConfig | None = None,
) -> np.ndarray:
    """``(B, M, 7)`` features of plans (``xy`` ``(B, M, T, 2)``, the rest ``(B, M, T)``;
    ``speed_limit`` ``(B,)``, ``av_size`` ``(B, 2)``) against ``traffic``."""
    cfg = cfg or FeatureConfig()
    limit = np.maximum(speed_limit, 0.1)[:, None, None]
    efficiency = np.mean(np.abs(speed - limit) / limit, axis=-1)
    max_accel = np.max(np.abs(accel), axis=-1) / 5.0
    max_jerk = np.max(np.abs(jerk), axis=-1) / 10.0
    max_lateral = np.max(np.abs(lateral_accel), axis=-1) / 5.0

    # Every agent in the AV's frame at each step: (B, M, K, N, T).
    plan_xy = xy[:, :, None, None]  # (B, M, 1, 1, T, 2)
    rel = traffic.xy[:, None] - plan_xy
    c, s = np.cos(heading)[:, :, None, None], np.sin(heading)[:, :, None, None]
    lon = rel[..., 0] * c + rel[..., 1] * s
    lat = -rel[..., 0] * s + rel[..., 1] * c
    valid = traffic.valid[:, None]
    length = traffic.size[:, None, None, :, None, 0]
    width = traffic.size[:, None, None, :, None, 1]
    av_length = av_size[:, None, None, None, None, 0]
    av_width = av_size[:, None, None, None, None, 1]
    probability = traffic.probability[:, None, :]  # (B, 1, K)

    gap = lon - (length + av_length) / 2
    follows = lon[..., :1] < -(length + av_length) / 2  # behind, no overlap, at the start
    ahead = ~follows if cfg.followers_yield else np.ones_like(follows)
    leader = valid & ahead & (gap > 0) & (np.abs(lat) < cfg.lane_half_width)
    av_speed = np.maximum(speed, cfg.min_speed_mps)[:, :, None, None]
    time_gap = np.where(leader, gap / av_speed, np.inf)
    headway_per_mode = np.exp(-(np.min(time_gap, axis=(-1, -2)) ** 2))  # (B, M, K), 0 if none
    headway = np.sum(probability * headway_per_mode, axis=-1)

    overlap = np.abs(lon) < (length + av_length) / 2
    clearance = np.abs(lat) - (width + av_width) / 2
    beside = valid & ahead & overlap & (clearance > 0) & (clearance < cfg.beside_m)
    lateral_gap = np.where(beside, clearance, np.inf)
    lateral_per_mode = np.exp(-(np.min(lateral_gap, axis=(-1, -2)) ** 2))
    lateral = np.sum(probability * lateral_per_mode, axis=-1)

    av_circles = _circles(
        xy, heading, np.broadcast_to(av_size[:, None, None, 0], heading.shape), cfg.circles
    )
    other = _circles(
        traffic.xy,
        traffic.heading,
        np.broadcast_to(traffic.size[:, None, :, None, 0], traffic.heading.shape),
        cfg.circles,
    )
    # (B, M, K, N, T, circles, circles) distances between circle centres
    diff = other[:, None, :, :, :, None, :, :] - av_circles[:, :, None, None, :, :, None, :]
    distance = np.sqrt(np.sum(diff**2, axis=-1))
    radius = (width + av_width)[..., None, None] / 2
    colliding = valid & ahead & np.any(distance < radius, axis=(-1, -2))
    if cfg.followers_yield:  # rear-ended in its own lane
        colliding &= ~((lon < 0) & (np.abs(lat) < cfg.lane_half_width))
    steps_in_collision = np.any(colliding, axis=-2).sum(axis=-1)  # (B, M, K)
    safety = np.sum(probability * steps_in_collision, axis=-1)
    return np.stack(
        [efficiency, max_accel, max_jerk, max_lateral, headway, lateral, safety], axis=-1
    )


def with_obstacles(
    traffic: Traffic, xy: np.ndarray, heading: np.ndarray, valid: np.ndarray, size: np.ndarray
) -> Traffic:
    """``traffic`` and ``X`` more agents known to every start and mode alike (pedestrians
    whose futures are given, stop lines): ``xy`` ``(X, T, 2)``, ``heading`` and ``valid``
    ``(X, T)``, ``size`` ``(X, 2)``."""
    b, k = traffic.probability.shape

    def repeat(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a[None, None], (b, k, *a.shape))

    return Traffic(
        xy=np.concatenate([traffic.xy, repeat(xy)], axis=2),
        heading=np.concatenate([traffic.heading, repeat(heading)], axis=2),
        valid=np.concatenate([traffic.valid, repeat(valid)], axis=2),
        size=np.concatenate([traffic.size, np.broadcast_to(size[None], (b, *size.shape))], 1),
        probability=traffic.probability,
    )


def maxent_probabilities(costs: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """P(proposal) proportional to exp(-cost) over the valid proposals, ``(B, M)``."""
    logits = np.where(valid, -costs, -np.inf)
    logits = logits - logits.max(axis=-1, keepdims=True)
    weights = np.exp(logits)
    probabilities: np.ndarray = weights / weights.sum(axis=-1, keepdims=True)
    return probabilities
