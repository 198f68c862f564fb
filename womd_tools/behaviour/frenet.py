"""Frenet behaviour proposals along a reference path: target speeds x keep/left/right lane.

One numpy implementation serves the synthetic world's AV and the planner. Longitudinally a
quartic s(tau) reaches each target speed with zero terminal acceleration; laterally a quintic
d(tau) reaches the lane offset with zero terminal d' and d''; both over the horizon T. The
pair maps back to Cartesian with the path's heading and curvature. Everything is vectorised
over a leading batch axis ``B`` (windows, or replanning AVs); proposals are laid out on a
fixed grid ``M = num_speeds x 3`` (lateral: keep, left, right) with a mask for lanes that do
not exist, so batches stack.

Paths are polylines resampled at a uniform arc spacing (``(B, P, 2)``), which makes looking
up ``s`` an index computation; beyond the last valid point a path continues straight.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from womd_tools.configs import check_ranges, within
from womd_tools.geometry import curvature_along, headings_along, to_frame
from womd_tools.timing import STEP_S


class PlanChannel(IntEnum):
    """An AV plan ``(..., T, 4)``: what the cache's ``plan_target``, the counterfactual
    plans and the proposals the CMP network reads all hold."""

    X = 0
    Y = 1
    HEADING = 2
    SPEED = 3


def plan_tensor(xy: np.ndarray, heading: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """``(..., T, 4)`` plans from positions ``(..., T, 2)``, headings and speeds, channels
    placed by :class:`PlanChannel`."""
    plan = np.empty((*heading.shape, len(PlanChannel)), dtype=np.result_type(xy, heading, speed))
    plan[..., PlanChannel.X] = xy[..., 0]
    plan[..., PlanChannel.Y] = xy[..., 1]
    plan[..., PlanChannel.HEADING] = heading
    plan[..., PlanChannel.SPEED] = speed
    return plan


class Lateral(IntEnum):
    KEEP = 0
    LEFT = 1
    RIGHT = 2


@dataclass(frozen=True, slots=True)
class ProposalConfig:
    num_speeds: int = within(2, 50, default=10)  # target speeds evenly in [0, v_limit]
    horizon_s: float = within(0, 20, default=5.0, low_open=True)
    dt: float = within(0, 1, default=STEP_S, low_open=True)
    min_speed_mps: float = within(0, 50, default=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    @classmethod
    def over(cls, future_steps: int, dt: float = STEP_S, **settings: Any) -> ProposalConfig:
        """Proposals over a window's future of ``future_steps`` steps of ``dt`` (the window
        contract's: a plan is as long as the future it is judged against)."""
        return cls(horizon_s=round(future_steps * dt, 9), dt=dt, **settings)

    @property
    def num_steps(self) -> int:
        return round(self.horizon_s / self.dt)

    @property
    def num_proposals(self) -> int:
        return self.num_speeds * len(Lateral)


SMOOTHING_M = 5.0  # the path's heading and curvature are averaged over this length


def _box(values: np.ndarray, width: int) -> np.ndarray:
    """A centred moving average of ``width`` samples along axis 1, ends held."""
    if width <= 1:
        return values
    before, after = width // 2, width - 1 - width // 2
    padded = np.pad(values, ((0, 0), (before, after)), mode="edge")
    total = np.cumsum(np.pad(padded, ((0, 0), (1, 0))), axis=1)
    out: np.ndarray = (total[:, width:] - total[:, :-width]) / width
    return out


@dataclass(frozen=True, slots=True)
class Paths:
    """``B`` reference paths sampled every ``spacing`` metres from their start."""

    xy: np.ndarray  # (B, P, 2)
    heading: np.ndarray  # (B, P)
    curvature: np.ndarray  # (B, P)
    length: np.ndarray  # (B,) metres of valid path
    spacing: float

    @classmethod
    def from_points(
        cls,
        xy: np.ndarray,
        valid: np.ndarray,
        spacing: float,
        heading: np.ndarray | None = None,
        curvature: np.ndarray | None = None,
    ) -> Paths:
        """``xy`` ``(B, P, 2)`` evenly spaced along each path, ``valid`` ``(B, P)`` a prefix.

        Heading and curvature come from the points' differences unless given ``(B, P)``:
        differences of rounded points (the cache's float16 waypoints, ~0.06 m at 100 m) are
        noise that the proposals' lateral terms turn into jerk and lateral acceleration."""
        xy = np.asarray(xy, dtype=np.float64)
        count = np.maximum(valid.sum(axis=1), 1)
        last = count - 1
        b = np.arange(xy.shape[0])
        # Continue each path straight past its end so that lookups never fall off it.
        tail_dir = xy[b, last] - xy[b, np.maximum(last - 1, 0)]
        norm = np.linalg.norm(tail_dir, axis=-1, keepdims=True)
        tail_dir = np.where(norm > 0, tail_dir / np.where(norm > 0, norm, 1.0), [1.0, 0.0])
        steps = np.arange(xy.shape[1])[None, :] - last[:, None]
        extended = xy[b, last][:, None, :] + steps[..., None] * spacing * tail_dir[:, None, :]
        xy = np.where(valid[..., None], xy, extended)
        if heading is None or curvature is None:
            heading = np.unwrap(headings_along(xy), axis=1)
            curvature = curvature_along(heading, spacing)
        else:
            # Past the end the path runs straight on: the last heading held, no curvature.
            held = np.asarray(heading, dtype=np.float64)[b, last][:, None]
            heading = np.unwrap(np.where(valid, heading, held), axis=1)
            curvature = np.where(valid, np.asarray(curvature, dtype=np.float64), 0.0)
        # Lane polylines turn at their vertices: the headings step and the curvature spikes
        # there, and a lane-change proposal's speed (s' (1 - k d)) would jump with them.
        # Averaged over SMOOTHING_M both describe the road, not its sampling.
        width = max(1, round(SMOOTHING_M / spacing))
        return cls(xy, _box(heading, width), _box(curvature, width), last * spacing, spacing)

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y, heading, curvature at arc lengths ``s`` ``(B, ...)``."""
        p = self.xy.shape[1]
        u = np.clip(s / self.spacing, 0.0, p - 1.0)
        i0 = np.minimum(np.floor(u).astype(np.int64), p - 2)
        t = u - i0
        b = np.arange(self.xy.shape[0]).reshape((-1,) + (1,) * (s.ndim - 1))

        def lerp(a: np.ndarray) -> np.ndarray:
            out: np.ndarray = a[b, i0] * (1 - t) + a[b, i0 + 1] * t
            return out

        return (
            lerp(self.xy[..., 0]),
            lerp(self.xy[..., 1]),
            lerp(self.heading),
            lerp(self.curvature),
        )

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (left positive) of one point per path."""
        rel = self.xy - xy[:, None, :]
        nearest = np.argmin(np.einsum("bpc,bpc->bp", rel, rel), axis=1)
        b = np.arange(self.xy.shape[0])
        at = self.xy[b, nearest]
        along, lateral = to_frame(xy[:, 0], xy[:, 1], at[:, 0], at[:, 1], self.heading[b, nearest])
        return nearest * self.spacing + along, lateral


@dataclass(frozen=True, slots=True)
class Proposals:
    """``M`` proposals for each of ``B`` starts, ``T`` future steps (the start excluded)."""

    xy: np.ndarray  # (B, M, T, 2)
    heading: np.ndarray  # (B, M, T)
    speed: np.ndarray  # (B, M, T)
    accel: np.ndarray  # (B, M, T) longitudinal acceleration
    jerk: np.ndarray  # (B, M, T)
    lateral_accel: np.ndarray  # (B, M, T)
    s: np.ndarray  # (B, M, T) Frenet arc length along the path
    d: np.ndarray  # (B, M, T) Frenet lateral offset
    target_speed: np.ndarray  # (B, M)
    lateral: np.ndarray  # (M,) Lateral of each proposal
    valid: np.ndarray  # (B, M) False where the target lane does not exist

    @property
    def plan(self) -> np.ndarray:
        """``(B, M, T, 4)``: the plan tensor the CMP network reads."""
        return plan_tensor(self.xy, self.heading, self.speed)

    def carrying_on(self, speed: np.ndarray) -> np.ndarray:
        """``(B,)``: each start's proposal that carries on, keeping the lane at the target
        speed nearest the AV's ``speed`` ``(B,)``: the plan nobody has to react to."""
        keep = np.flatnonzero(self.lateral == Lateral.KEEP)
        gap = np.abs(self.target_speed[:, keep] - np.asarray(speed, np.float64)[:, None])
        chosen: np.ndarray = keep[np.argmin(gap, axis=1)]
        return chosen


def _quartic(
    s0: np.ndarray, v0: np.ndarray, a0: np.ndarray, v1: np.ndarray, tau: np.ndarray, horizon: float
) -> tuple[np.ndarray, np.ndarray]:
    """s(tau) and s'(tau) reaching speed ``v1`` with zero acceleration at ``horizon``."""
    c4 = (v0 + a0 * horizon / 2 - v1) / (2 * horizon**3)
    c3 = -(a0 + 12 * c4 * horizon**2) / (6 * horizon)
    s = s0 + v0 * tau + a0 / 2 * tau**2 + c3 * tau**3 + c4 * tau**4
    v = v0 + a0 * tau + 3 * c3 * tau**2 + 4 * c4 * tau**3
    return s, v


def _quintic(
    d0: np.ndarray, v0: np.ndarray, a0: np.ndarray, d1: np.ndarray, tau: np.ndarray, horizon: float
) -> tuple[np.ndarray, np.ndarray]:
    """d(tau), d'(tau) from (d0, d0', d0'') to (d1, 0, 0) at ``horizon``."""
    t = horizon
    gap = d1 - (d0 + v0 * t + a0 / 2 * t**2)  # position still to cover at t
    rate = -(v0 + a0 * t)  # rate still to cancel
    acc = -a0
    c3 = (10 * gap - 4 * rate * t + acc * t**2 / 2) / t**3
    c4 = (-15 * gap + 7 * rate * t - acc * t**2) / t**4
    c5 = (6 * gap - 3 * rate * t + acc * t**2 / 2) / t**5
    d = d0 + v0 * tau + a0 / 2 * tau**2 + c3 * tau**3 + c4 * tau**4 + c5 * tau**5
    dv = v0 + a0 * tau + 3 * c3 * tau**2 + 4 * c4 * tau**3 + 5 * c5 * tau**4
    return d, dv


def proposal_speed_limit(lane_limit: np.ndarray, speed0: np.ndarray) -> np.ndarray:
    """The top target speed (and the limit the efficiency feature measures against): the
    lane's limit, or the current speed where that is higher (a proposal never has to
    brake to get under it); 5 m/s or the current speed where the limit is unknown (0)."""
    limit: np.ndarray = np.maximum(lane_limit, speed0)
    return np.where(limit > 0.5, limit, np.maximum(speed0, 5.0))


def generate(
    paths: Paths,
    *,
    s0: np.ndarray,
    d0: np.ndarray,
    speed0: np.ndarray,
    accel0: np.ndarray,
    d_rate0: np.ndarray,
    speed_limit: np.ndarray,
    left_offset: np.ndarray,
    right_offset: np.ndarray,
    cfg: ProposalConfig,
    heading_min_speed_mps: float = 0.0,
) -> Proposals:
    """Proposals for every start ``b``: all arguments ``(B,)``; an offset of NaN marks a
    neighbour lane that does not exist (the proposals towards it are masked)."""
    t_count, horizon = cfg.num_steps, cfg.horizon_s
    tau = np.arange(t_count + 1) * cfg.dt  # the start included for derivatives
    fraction = np.linspace(0.0, 1.0, cfg.num_speeds)
    targets = np.maximum(speed_limit[:, None] * fraction[None, :], cfg.min_speed_mps)  # (B, V)
    lateral = np.repeat(np.arange(len(Lateral)), cfg.num_speeds)  # (M,)
    offsets = np.stack([np.zeros_like(d0), left_offset, right_offset], axis=1)  # (B, 3)
    valid = np.isfinite(offsets)[:, lateral]
    d1 = np.nan_to_num(offsets)[:, lateral]  # (B, M)
    v1 = np.tile(targets, (1, len(Lateral)))  # (B, M)

    def col(a: np.ndarray) -> np.ndarray:
        return a[:, None, None]

    s, s_rate = _quartic(
        col(s0), col(speed0), col(accel0), v1[..., None], tau[None, None, :], horizon
    )
    # A target speed below the current one must not drive the path backwards.
    s_rate = np.maximum(s_rate, 0.0)
    s = (
        col(s0)
        + np.concatenate(
            [np.zeros_like(s[..., :1]), np.cumsum((s_rate[..., 1:] + s_rate[..., :-1]) / 2, -1)],
            axis=-1,
        )
        * cfg.dt
    )
    d, d_rate = _quintic(
        col(d0), col(d_rate0), np.zeros_like(col(d0)), d1[..., None], tau[None, None, :], horizon
    )
    x_r, y_r, h_r, k_r = paths.at(s)
    x = x_r - d * np.sin(h_r)
    y = y_r + d * np.cos(h_r)
    along = s_rate * np.clip(1 - k_r * d, 0.1, None)
    # With heading_min_speed_mps the heading turns towards the lateral motion only as far as
    # that forward speed lets it: a proposal that stands while its offset settles (a stopped
    # AV a little off its lane's centre) keeps the lane's heading, not one turned 90 degrees
    # that puts its box across the neighbour lane (the planner's; 0, the synthetic world's
    # own AV, keeps the world's bytes).
    forward = np.maximum(along, heading_min_speed_mps) if heading_min_speed_mps > 0 else along
    heading = h_r + np.arctan2(d_rate, forward)
    speed = np.hypot(along, d_rate)
    # Longitudinal acceleration and jerk of the arc-length profile itself: the same whatever
    # the path's sampling (the Cartesian speed's second derivative amplifies curvature noise).
    accel = np.gradient(s_rate, cfg.dt, axis=-1)
    jerk = np.gradient(accel, cfg.dt, axis=-1)
    # Lateral acceleration in the path's frame: the centripetal s'^2 k of the path plus the
    # offset's own d''. The path's curvature is accurate where its headings are not (the
    # cache stores headings in float16, 0.004 rad apart near pi, curvature to 0.05 %).
    lateral_accel = s_rate**2 * k_r + np.gradient(d_rate, cfg.dt, axis=-1)
    future = slice(1, None)
    return Proposals(
        xy=np.stack([x, y], axis=-1)[:, :, future],
        heading=heading[..., future],
        speed=speed[..., future],
        accel=accel[..., future],
        jerk=jerk[..., future],
        lateral_accel=lateral_accel[..., future],
        s=s[..., future],
        d=d[..., future],
        target_speed=v1,
        lateral=lateral,
        valid=valid,
    )
