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
- Every agent is charged, as the paper's features count every agent: a follower that a
  non-reactive prediction drives into a braking or merging proposal costs that proposal,
  as it would cost a real planner; that followers brake for the AV is what conditional
  predictions (and the world's rollouts) say. ``followers_yield=True`` exempts an agent that
  starts behind the AV in its lane (front behind the AV's rear, lateral offset under
  ``lane_half_width`` at the first step) for the whole horizon: it is never a leader nor
  beside, and collisions with it are its to avoid. Agents behind in another lane are charged
  either way: changing lanes in front of one, or into one, is the AV's doing.

Shapes: plans ``(B, M, T, ...)``; predictions ``(B, K, N, T, 2)`` with headings, validity
``(B, K, N, T)``, mode probabilities ``(B, K)``, sizes ``(B, N, 2)`` (length, width).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from womd_tools.behaviour.frenet import Proposals
from womd_tools.geometry import to_frame


@dataclass(frozen=True, slots=True)
class FeatureConfig:
    lane_half_width: float = 1.8
    beside_m: float = 4.0
    circles: int = 3
    min_speed_mps: float = 1.0
    followers_yield: bool = False  # True: followers in the AV's lane are exempt


@dataclass(frozen=True, slots=True)
class Traffic:
    """Predicted (or simulated) futures of the other agents around each start."""

    xy: np.ndarray  # (B, K, N, T, 2)
    heading: np.ndarray  # (B, K, N, T)
    valid: np.ndarray  # (B, K, N, T)
    size: np.ndarray  # (B, N, 2) length, width
    probability: np.ndarray  # (B, K)

    def row_for_every_plan(self, row: int) -> Traffic:
        """Batch row ``row``'s futures in every row: what a non-reactive prediction gives
        each proposal (the logged futures are the world's rollout under the chosen one)."""

        def every(a: np.ndarray) -> np.ndarray:
            return np.broadcast_to(a[row : row + 1], a.shape)

        return Traffic(
            xy=every(self.xy),
            heading=every(self.heading),
            valid=every(self.valid),
            size=every(self.size),
            probability=every(self.probability),
        )


@dataclass(frozen=True, slots=True)
class Plans:
    """The AV's candidate futures ``(B, M, T, ...)``, the speed limit ``(B,)`` and the AV's
    footprint ``(B, 2)`` (length, width)."""

    xy: np.ndarray  # (B, M, T, 2)
    heading: np.ndarray
    speed: np.ndarray
    accel: np.ndarray
    jerk: np.ndarray
    lateral_accel: np.ndarray
    speed_limit: np.ndarray  # (B,)
    av_size: np.ndarray  # (B, 2)

    @classmethod
    def driven(
        cls, xy: np.ndarray, heading: np.ndarray, speed: np.ndarray, av_size: np.ndarray
    ) -> Plans:
        """Paths whose derivatives nobody asks for (a collision check, a driven log): the
        comfort features of these read zeros, and efficiency a speed limit of 1 m/s."""
        zeros = np.zeros(speed.shape)
        return cls(xy, heading, speed, zeros, zeros, zeros, np.ones(xy.shape[0]), av_size)

    @classmethod
    def each_its_own_row(cls, proposals: Proposals, row: int, av_size: np.ndarray) -> Plans:
        """Row ``row`` of Frenet proposals as ``M`` rows of one plan each, so that every
        proposal meets its own traffic (traffic that reacts to it); the speed limit is the
        fastest target speed (the generator's limit), ``av_size`` ``(2,)``."""

        def one(a: np.ndarray) -> np.ndarray:
            rows: np.ndarray = a[row][:, None]
            return rows

        m = proposals.xy.shape[1]
        return cls(
            one(proposals.xy),
            one(proposals.heading),
            one(proposals.speed),
            one(proposals.accel),
            one(proposals.jerk),
            one(proposals.lateral_accel),
            np.full(m, proposals.target_speed[row].max()),
            np.tile(av_size, (m, 1)),
        )


class Interaction:
    """What the interaction features share, each part computed once on first use: every
    agent in each plan's frame at each step ``(B, M, K, N, T)``, who leads, who follows."""

    def __init__(self, plans: Plans, traffic: Traffic, cfg: FeatureConfig) -> None:
        self.plans, self.traffic, self.cfg = plans, traffic, cfg
        self.valid = traffic.valid[:, None]
        self.length = traffic.size[:, None, None, :, None, 0]
        self.width = traffic.size[:, None, None, :, None, 1]
        self.av_length = plans.av_size[:, None, None, None, None, 0]
        self.av_width = plans.av_size[:, None, None, None, None, 1]
        self.probability = traffic.probability[:, None, :]  # (B, 1, K)

    @cached_property
    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Longitudinal and lateral offsets of every agent in the plan's frame."""
        agents, plan = self.traffic.xy[:, None], self.plans.xy[:, :, None, None]
        heading = self.plans.heading[:, :, None, None]
        return to_frame(agents[..., 0], agents[..., 1], plan[..., 0], plan[..., 1], heading)

    @cached_property
    def ahead(self) -> np.ndarray:
        """Agents the AV answers for: not followers (behind it in its lane at the start)."""
        lon, lat = self.frame
        behind = lon[..., :1] < -(self.length + self.av_length) / 2
        follows = behind & (np.abs(lat[..., :1]) < self.cfg.lane_half_width)
        kept: np.ndarray = ~follows if self.cfg.followers_yield else np.ones_like(follows)
        return kept

    def expected(self, per_mode: np.ndarray) -> np.ndarray:
        """``(B, M)``: the mode probabilities' expectation of ``(B, M, K)``."""
        expectation: np.ndarray = np.sum(self.probability * per_mode, axis=-1)
        return expectation


def _circles(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, count: int) -> np.ndarray:
    """Circle centres ``(..., count, 2)`` spread along a box's length."""
    spread = (np.arange(count) - (count - 1) / 2) / max(count, 1)
    offset = length[..., None] * spread  # (..., count)
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    centres: np.ndarray = xy[..., None, :] + offset[..., None] * direction[..., None, :]
    return centres


# The seven features, each ``(B, M)`` of an Interaction.


def travel_efficiency(c: Interaction) -> np.ndarray:
    limit = np.maximum(c.plans.speed_limit, 0.1)[:, None, None]
    mean: np.ndarray = np.mean(np.abs(c.plans.speed - limit) / limit, axis=-1)
    return mean


def max_acceleration(c: Interaction) -> np.ndarray:
    peak: np.ndarray = np.max(np.abs(c.plans.accel), axis=-1) / 5.0
    return peak


def max_jerk(c: Interaction) -> np.ndarray:
    peak: np.ndarray = np.max(np.abs(c.plans.jerk), axis=-1) / 10.0
    return peak


def max_lateral_acceleration(c: Interaction) -> np.ndarray:
    peak: np.ndarray = np.max(np.abs(c.plans.lateral_accel), axis=-1) / 5.0
    return peak


def headway(c: Interaction) -> np.ndarray:
    lon, lat = c.frame
    gap = lon - (c.length + c.av_length) / 2
    leader = c.valid & c.ahead & (gap > 0) & (np.abs(lat) < c.cfg.lane_half_width)
    av_speed = np.maximum(c.plans.speed, c.cfg.min_speed_mps)[:, :, None, None]
    time_gap = np.where(leader, gap / av_speed, np.inf)
    nearest = np.min(time_gap, axis=(-1, -2), initial=np.inf)
    return c.expected(np.exp(-(nearest**2)))  # 0 if no leader


def lateral_distance(c: Interaction) -> np.ndarray:
    lon, lat = c.frame
    overlap = np.abs(lon) < (c.length + c.av_length) / 2
    clearance = np.abs(lat) - (c.width + c.av_width) / 2
    beside = c.valid & c.ahead & overlap & (clearance > 0) & (clearance < c.cfg.beside_m)
    lateral_gap = np.where(beside, clearance, np.inf)
    return c.expected(np.exp(-(np.min(lateral_gap, axis=(-1, -2), initial=np.inf) ** 2)))


def safety(c: Interaction) -> np.ndarray:
    plans, traffic, cfg = c.plans, c.traffic, c.cfg
    lon, lat = c.frame
    # Circle pairs are tested only where the bodies can touch: circle centres lie within
    # half a length of the box centre, so boxes farther apart than half the two lengths
    # plus half the two widths cannot collide (the same steps, a fraction of the work).
    reach = (c.length + c.av_length + c.width + c.av_width) / 2
    near = c.valid & c.ahead & (lon**2 + lat**2 < reach**2)  # (B, M, K, N, T)
    b, m, k, n, t = np.nonzero(near)
    av = _circles(
        plans.xy[b, m, t], plans.heading[b, m, t], plans.av_size[b, 0], cfg.circles
    )  # (P, circles, 2)
    other = _circles(
        traffic.xy[b, k, n, t], traffic.heading[b, k, n, t], traffic.size[b, n, 0], cfg.circles
    )
    diff = other[:, None, :, :] - av[:, :, None, :]  # (P, circles, circles, 2)
    radius = (traffic.size[b, n, 1] + plans.av_size[b, 1]) / 2
    distance = np.sqrt(np.sum(diff**2, axis=-1))
    touching = np.any(distance < radius[:, None, None], axis=(-1, -2))
    colliding = np.zeros(near.shape, bool)
    colliding[b[touching], m[touching], k[touching], n[touching], t[touching]] = True
    steps_in_collision = np.any(colliding, axis=-2).sum(axis=-1)  # (B, M, K)
    return c.expected(steps_in_collision)


@dataclass(frozen=True, slots=True)
class CostFeature:
    """One feature of the linear cost, declared once: the world's AV, the rankers, the
    reports and the stored files all read the registry below."""

    name: str
    compute: Callable[[Interaction], np.ndarray]  # (B, M)
    short: str  # the reports' column label
    manual_weight: float  # the cost an engineer sets by hand (``ranker=manual``)
    planted_weight: float  # the synthetic world AV's cost (``womd-prep synth``)


# Order is the feature vector's order. The manual weights' reasoning: make progress (1 m/s
# in 10 below the limit costs 0.1); comfort matters half as much, and jerk is bounded by
# the generator anyway; lateral discomfort is felt more than longitudinal; e^{-HW^2} is near
# 1 only under ~1 s; someone beside is mildly unpleasant, not dangerous; a colliding step
# outweighs every comfort term.
_REGISTRY: dict[str, CostFeature] = {
    f.name: f
    for f in (
        CostFeature("travel_efficiency", travel_efficiency, "travel", 1.0, 3.0),
        CostFeature("max_acceleration", max_acceleration, "acc", 0.5, 1.0),
        CostFeature("max_jerk", max_jerk, "jerk", 0.5, 1.0),
        CostFeature("max_lateral_acceleration", max_lateral_acceleration, "lat", 1.0, 2.0),
        CostFeature("headway", headway, "HW", 1.0, 2.0),
        CostFeature("lateral_distance", lateral_distance, "LD", 0.5, 0.5),
        CostFeature("safety", safety, "safety", 5.0, 1.0),
    )
}


def cost_features() -> tuple[CostFeature, ...]:
    return tuple(_REGISTRY.values())


def feature_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def planted_weights() -> dict[str, float]:
    return {f.name: f.planted_weight for f in _REGISTRY.values()}


def manual_weights() -> dict[str, float]:
    return {f.name: f.manual_weight for f in _REGISTRY.values()}


def weights_in_order(weights: dict[str, float], where: str) -> np.ndarray:
    """``weights`` by name as a vector in feature order; one line naming what is wrong."""
    unknown, missing = set(weights) - set(_REGISTRY), set(_REGISTRY) - set(weights)
    if unknown or missing:
        raise ValueError(f"{where}: unknown {sorted(unknown)}, missing {sorted(missing)}")
    return np.array([float(weights[name]) for name in _REGISTRY])


@contextmanager
def registered(feature: CostFeature) -> Iterator[CostFeature]:
    """``feature`` appended to the registry while the block runs (an experiment's extra
    feature, the test that proves one entry is all a new feature takes)."""
    if feature.name in _REGISTRY:
        raise ValueError(f"cost feature {feature.name!r} exists already")
    _REGISTRY[feature.name] = feature
    try:
        yield feature
    finally:
        del _REGISTRY[feature.name]


def features(
    plans: Plans,
    traffic: Traffic,
    cfg: FeatureConfig | None = None,
    names: Sequence[str] | None = None,
) -> np.ndarray:
    """``(B, M, F)`` features of ``plans`` against ``traffic``: every registered feature,
    or the ``names`` asked for, in that order."""
    context = Interaction(plans, traffic, cfg or FeatureConfig())
    chosen = [_REGISTRY[name] for name in (names or _REGISTRY)]
    return np.stack([f.compute(context) for f in chosen], axis=-1)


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
