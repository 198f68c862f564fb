"""What a closed-loop run did (:mod:`cpbp.closed_loop.synthetic`), per run and over many.

Per run, over the steps the driver drove:

- ``collision``: a step in collision with another agent, by the features' own test (boxes
  as three circles; an agent that comes from behind in the AV's lane is the follower's to
  avoid: ``FeatureConfig(followers_yield=True)``, while the cost counts every agent),
  checked second by second from each decision;
- ``off_route``: the share of steps the AV's centre is more than a lane width (3.5 m) off
  its route's centre line;
- ``progress_m``: the distance the AV drove; ``stalled`` when it stood (under 0.5 m/s)
  through the run's last 2 s (a driver that freezes; a wait at a red light counts too);
- comfort: ``max_accel`` (|longitudinal|), ``max_jerk``, ``max_lateral_accel``, from the
  driven trajectory;
- ``min_headway_s``: the least time gap to a leader in the AV's lane (inf when none);
- ``red_crossings``: red or amber stop lines the AV's front crossed;
- human-likeness against the planted driver's run from the same start and seed
  (``reference``): ``ade_5s``/``fde_5s`` over the first 5 s, ``ade_run``/``fde_run`` over
  the run; at the states this driver visited, ``kl`` (mean KL of the planted driver's choice
  distribution from this driver's, over proposals by index) and ``cost_gap`` (the planted
  cost of this driver's choice above the cheapest, mean).
"""

from __future__ import annotations

import numpy as np

from cpbp.closed_loop.synthetic import Loop
from womd_tools.behaviour.features import FeatureConfig, Plans, Traffic, features
from womd_tools.synth.roads import LANE_WIDTH
from womd_tools.timing import STEP_S, steps

# The collisions a run answers for: not those of a follower running into it in its lane.
RESPONSIBLE = FeatureConfig(followers_yield=True)
METRICS = (
    "collision",
    "off_route",
    "progress_m",
    "stalled",
    "max_accel",
    "max_jerk",
    "max_lateral_accel",
    "min_headway_s",
    "red_crossings",
    "ade_5s",
    "fde_5s",
    "ade_run",
    "fde_run",
    "kl",
    "cost_gap",
)
STALLED_S, STOOD_MPS = 2.0, 0.5


def _driven(loop: Loop) -> slice:
    return slice(loop.start_step, loop.end_step + 1)


def collision_steps(loop: Loop) -> int:
    """Steps in collision, each decision's second checked against what the others did."""
    steps, size = loop.cfg.replan_steps, loop.size[:, :2]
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


def _headway(loop: Loop) -> float:
    """The least gap / speed to an agent ahead in the AV's lane over the driven steps."""
    best = np.inf
    lengths = loop.size[:, 0]
    for t in range(loop.start_step, loop.end_step + 1):
        rel = loop.xy[1:, t] - loop.xy[0, t]
        h = loop.heading[0, t]
        lon = rel[:, 0] * np.cos(h) + rel[:, 1] * np.sin(h)
        lat = -rel[:, 0] * np.sin(h) + rel[:, 1] * np.cos(h)
        gap = lon - (lengths[1:] + lengths[0]) / 2
        ahead = loop.valid[1:, t] & (gap > 0) & (np.abs(lat) < LANE_WIDTH / 2)
        if ahead.any():
            best = min(best, float(gap[ahead].min()) / max(float(loop.speed[0, t]), 1.0))
    return best


def _red_crossings(loop: Loop) -> int:
    """Red or amber stop lines ahead of the AV's front at one step and behind it at the next."""
    front = float(loop.world.drivers.length[0]) / 2
    crossings = 0
    for t in range(loop.start_step, loop.end_step):
        line = loop.stop_lines.get(t)
        if line is None:
            continue
        rel, h = line - loop.xy[0, t + 1], loop.heading[0, t + 1]
        crossings += int(rel[0] * np.cos(h) + rel[1] * np.sin(h) < front)
    return crossings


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


def run_metrics(loop: Loop, reference: Loop | None) -> dict[str, float]:
    driven = _driven(loop)
    xy, speed, heading = loop.xy[0, driven], loop.speed[0, driven], loop.heading[0, driven]
    offsets = np.asarray(loop.route_offset[driven])
    out = {
        "collision": float(collision_steps(loop) > 0),
        "off_route": float(np.mean(np.abs(offsets) > LANE_WIDTH)),
        **comfort(xy, speed, heading),
        "min_headway_s": _headway(loop),
        "red_crossings": float(_red_crossings(loop)),
    }
    out |= displacement(xy, None if reference is None else reference.xy[0, _driven(reference)])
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
