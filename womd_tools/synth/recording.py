"""What a scenario leaves behind: its tracks as a sensor saw them, every AV decision with
how much the observed agents' futures depend on it (the reaction statistics
:mod:`womd_tools.synth.interaction` sums up), and the counterfactuals: the observed agents'
futures under plans the AV did not take, in the decision window's AV frame."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from womd_tools.behaviour.features import Plans, Traffic, features
from womd_tools.behaviour.frenet import Proposals, plan_tensor
from womd_tools.geometry import wrap_angle
from womd_tools.scenario.enums import ObjectType
from womd_tools.synth import pedestrians
from womd_tools.synth.driver import Decision
from womd_tools.synth.planted import PlantedDecision, Scored
from womd_tools.synth.roads import Road
from womd_tools.synth.scene import Scene
from womd_tools.timing import STEP_S


@dataclass
class Recording:
    """What one scenario holds, in the road's own frame."""

    scenario_id: str
    layout: str
    road: Road
    x: np.ndarray  # (A, T)
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    valid: np.ndarray
    size: np.ndarray  # (A, 3) length, width, height
    types: np.ndarray  # (A,) ObjectType
    signal_lanes: np.ndarray  # (S,) lane ids
    signal_states: np.ndarray  # (T, S)
    tracks_to_predict: list[int]
    current_index: int
    decisions: list[dict[str, object]]  # with each decision's reaction statistics
    counterfactuals: list[Counterfactual] = field(default_factory=list)


@dataclass
class Counterfactual:
    """At one decision step: the other observed agents' futures under ``K`` of the AV's
    proposals (the chosen one first), in the AV frame of that step as the cache holds it.
    ``agents`` are recording track indices."""

    step: int
    proposals: np.ndarray  # (K,) proposal indices
    plan: np.ndarray  # (K, T, 4) x, y, heading, speed
    agents: np.ndarray  # (N,)
    xy: np.ndarray  # (K, N, T, 2)
    valid: np.ndarray  # (K, N, T)


def reaction(
    scene: Scene,
    t: int,
    traffic: Traffic,
    cars: np.ndarray,
    peds: np.ndarray,
    p: np.ndarray,
    valid: np.ndarray,
) -> dict[str, list[float] | list[int]]:
    """How much the observed agents' positions at the horizon depend on the AV's
    proposal (:mod:`womd_tools.synth.interaction` sums these up): per agent valid there
    under every valid proposal, the residual against constant velocity (its
    ``p``-weighted mean over proposals), the ``p``-weighted variance of that residual
    over the proposals, the span (largest distance between two proposals' positions),
    and the mean and variance over the valid proposals taken alike (``_any``)."""
    n = len(cars) + len(peds)
    end = traffic.xy[valid, 0, :n, -1]  # (M_valid, N, 2)
    ok = traffic.valid[valid, 0, :n, -1].all(axis=0)
    xy_now, heading_now = scene.pose(scene.state)
    car_velocity = scene.state.v[0, cars, None] * np.stack(
        [np.cos(heading_now[0, cars]), np.sin(heading_now[0, cars])], axis=-1
    )
    ped_velocity = pedestrians.velocity(scene.walkers, scene.walking)[0, peds]
    ped_now = pedestrians.positions(scene.walkers, scene.walking)[0, peds]
    start = np.concatenate([xy_now[0, cars], ped_now])
    velocity = np.concatenate([car_velocity, ped_velocity])
    horizon_s = traffic.xy.shape[3] * STEP_S
    residual = end - (start + velocity * horizon_s)

    def moments(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = (w[:, None, None] * residual).sum(axis=0)  # (N, 2)
        return mean, (w[:, None] * ((residual - mean) ** 2).sum(axis=-1)).sum(axis=0)

    mean, variance = moments(p[valid])
    mean_any, variance_any = moments(np.full(len(end), 1.0 / len(end)))
    span = np.linalg.norm(end[:, None] - end[None], axis=-1).max(axis=(0, 1))
    kinds = np.concatenate(
        [np.array(scene.kinds)[cars], np.full(len(peds), ObjectType.PEDESTRIAN)]
    ).astype(np.int64)
    return {
        "reaction_kind": kinds[ok].tolist(),
        "reaction_residual": mean[ok].tolist(),
        "reaction_variance": variance[ok].tolist(),
        "reaction_span": span[ok].tolist(),
        "reaction_residual_any": mean_any[ok].tolist(),
        "reaction_variance_any": variance_any[ok].tolist(),
    }


def features_against(scene: Scene, scored: Scored, rows: Sequence[int]) -> np.ndarray:
    """``(R, M, 7)``: every proposal's features against the rollout under proposal
    ``rows[r]`` for all of them, in one pass. With the chosen one, what the logged futures
    give a planner whatever it proposes (the oracle); with the reference, the world as if
    nobody reacted to a change of plan. The reaction headroom
    (:mod:`womd_tools.synth.headroom`) ranks by both."""
    av_size = np.array([scene.drivers.length[0], scene.drivers.width[0]])
    plans = Plans.each_its_own_row(scored.proposals, 0, av_size)
    each = [scored.traffic.row_for_every_plan(row) for row in rows]

    def stacked(cls: type[Any], parts: Sequence[Any]) -> Any:
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)))

    f = features(stacked(Plans, [plans] * len(rows)), stacked(Traffic, each))[:, 0]
    out: np.ndarray = f.reshape(len(rows), -1, f.shape[-1])
    return out


def counterfactual(
    scene: Scene,
    side_rng: np.random.Generator,
    count: int,
    props: Proposals,
    traffic: Traffic,
    cars: np.ndarray,
    peds: np.ndarray,
    choice: int,
    valid: np.ndarray,
) -> dict[str, np.ndarray]:
    """The chosen proposal and ``count`` other valid ones drawn at random, with
    the observed agents' futures under each, in the road frame (world indices: vehicle
    slots, then ``n + pedestrian``)."""
    others = np.flatnonzero(valid)
    others = others[others != choice]
    count = min(count, len(others))
    picked = np.concatenate(
        [[choice], np.sort(side_rng.choice(others, size=count, replace=False))]
    ).astype(np.int64)
    n = len(cars) + len(peds)
    return {
        "proposals": picked,
        "plan_xy": props.xy[0, picked],
        "plan_heading": props.heading[0, picked],
        "plan_speed": props.speed[0, picked],
        "agents": np.concatenate([cars, scene.state.s.shape[1] + peds]),
        "xy": traffic.xy[picked, 0, :n],
        "valid": traffic.valid[picked, 0, :n],
    }


def in_av_frame(
    t: int,
    raw: dict[str, np.ndarray],
    av_pose: tuple[np.ndarray, np.ndarray, np.ndarray],
    remap: dict[int, int],
) -> Counterfactual:
    """A decision's counterfactuals in the AV frame at step ``t`` (origin at the AV, x along
    its recorded heading, as the cache stage puts every window), agents by track index."""
    x0, y0, h0 = (float(part[t]) for part in av_pose)
    c, s = np.cos(h0), np.sin(h0)

    def frame(xy: np.ndarray) -> np.ndarray:
        dx, dy = xy[..., 0] - x0, xy[..., 1] - y0
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    heading = wrap_angle(raw["plan_heading"] - h0)
    plan = plan_tensor(frame(raw["plan_xy"]), heading, raw["plan_speed"])
    return Counterfactual(
        step=t,
        proposals=raw["proposals"],
        plan=plan,
        agents=np.array([remap[int(i)] for i in raw["agents"]], np.int64),
        xy=frame(raw["xy"]),
        valid=raw["valid"],
    )


class Recorder:
    """Collects a scenario step by step (``on_step``, ``on_decision`` of the loop) and
    makes its :class:`Recording` at the end. ``side_rng`` draws what only the stored extras
    need (which counterfactuals), so that the scenario itself does not depend on them."""

    def __init__(self, scene: Scene, side_rng: np.random.Generator) -> None:
        self.scene, self.side_rng = scene, side_rng
        n_steps, n = scene.cfg.num_steps, scene.state.s.shape[1]
        self.x = np.zeros((n, n_steps))
        self.y, self.heading, self.vx, self.vy = (np.zeros((n, n_steps)) for _ in range(4))
        self.valid = np.zeros((n, n_steps), bool)
        self.peds = np.zeros((len(scene.walkers.speed), n_steps, 2))
        self.shown = np.zeros((len(scene.walkers.speed), n_steps), bool)
        self.decisions: list[dict[str, object]] = []
        self.counterfactuals: list[tuple[int, dict[str, np.ndarray]]] = []

    def on_step(self, t: int) -> None:
        scene = self.scene
        xy, h = scene.pose(scene.state)
        self.x[:, t], self.y[:, t], self.heading[:, t] = xy[0, :, 0], xy[0, :, 1], h[0]
        speed = scene.state.v[0]
        self.vx[:, t], self.vy[:, t] = speed * np.cos(h[0]), speed * np.sin(h[0])
        self.valid[:, t] = scene.state.active[0]
        self.peds[:, t] = pedestrians.positions(scene.walkers, scene.walking)[0]
        self.shown[:, t] = pedestrians.shown(scene.walkers, scene.walking, t * STEP_S)[0]

    def on_decision(self, decision: Decision) -> None:
        if not isinstance(decision, PlantedDecision):
            raise TypeError("a recording holds the planted driver's decisions")
        scene, t, scored = self.scene, decision.step, decision.scored
        props, traffic, cars, peds, valid = (
            scored.proposals,
            scored.traffic,
            scored.cars,
            scored.peds,
            scored.valid,
        )
        choice, p = decision.choice, decision.probabilities
        reference = int(props.carrying_on(scene.state.v[0, :1])[0])
        logged, carried_on = features_against(scene, scored, [choice, reference])
        self.decisions.append(
            {
                "step": t,
                "choice": choice,
                "target_speed": float(props.target_speed[0, choice]),
                "lateral": int(props.lateral[choice]),
                "probability": float(p[choice]),
                "features": scored.features.tolist(),
                "features_logged": logged.tolist(),
                "reference": reference,
                "features_reference": carried_on.tolist(),
                "valid": valid.tolist(),
                **reaction(scene, t, traffic, cars, peds, p, valid),
            }
        )
        count = scene.cfg.counterfactuals
        stored = counterfactual(
            scene, self.side_rng, count, props, traffic, cars, peds, choice, valid
        )
        if t >= scene.cfg.first_decision_step:  # a window's current step
            self.counterfactuals.append((t, stored))

    def recording(self, scenario_id: str, layout: str) -> Recording:
        """The scenario as its tracks show it: pedestrians after the vehicles, agents a
        sensor never saw dropped, the tracks to predict chosen (9.1 s scenarios)."""
        scene, cfg, rng = self.scene, self.scene.cfg, self.scene.rng
        n_steps, n = cfg.num_steps, scene.state.s.shape[1]
        x, y, heading, vx, vy = self.x, self.y, self.heading, self.vx, self.vy
        valid, peds, shown, decisions = self.valid, self.peds, self.shown, self.decisions
        counterfactuals = self.counterfactuals
        # Pedestrians join the tracks after the vehicles.
        ped_v = (
            np.asarray(np.gradient(peds, STEP_S, axis=1)) if n_steps > 1 else np.zeros_like(peds)
        )
        ped_heading = np.arctan2(ped_v[..., 1], ped_v[..., 0])
        x = np.vstack([x, peds[..., 0]])
        y = np.vstack([y, peds[..., 1]])
        heading = np.vstack([heading, ped_heading])
        vx = np.vstack([vx, ped_v[..., 0]])
        vy = np.vstack([vy, ped_v[..., 1]])
        valid = np.vstack([valid, shown])
        types = np.array(scene.kinds + [ObjectType.PEDESTRIAN] * len(peds), np.int8)
        size = np.vstack(
            [
                np.stack(
                    [
                        scene.drivers.length,
                        scene.drivers.width,
                        np.where(scene.drivers.length > 7, 3.2, rng.uniform(1.4, 1.8, n)),
                    ],
                    axis=1,
                ),
                np.tile([[0.6, 0.6, 1.75]], (len(peds), 1)),
            ]
        )
        # What a sensor sees (and the AV observed): agents beyond the view radius and in their
        # occlusion gaps are invalid.
        distance = np.hypot(x - x[0], y - y[0])
        valid &= (distance <= cfg.view_radius_m) & ~scene.hidden
        valid[0] = True
        keep = np.asarray(valid.any(axis=1))
        keep[0] = True
        predict = []
        if cfg.current_index > 0:
            c = cfg.current_index
            candidates = np.flatnonzero(keep & valid[:, c] & (valid[:, c + 1 :].mean(axis=1) > 0.8))
            close = candidates[np.argsort(distance[candidates, c])]
            predict = [int(i) for i in close if i != 0][:8]
        order = np.flatnonzero(keep)
        remap = {int(old): new for new, old in enumerate(order)}
        av_pose = (x[0], y[0], heading[0])
        return Recording(
            scenario_id=scenario_id,
            layout=layout,
            road=scene.road,
            x=x[order],
            y=y[order],
            heading=wrap_angle(heading[order]),
            vx=vx[order],
            vy=vy[order],
            valid=valid[order],
            size=size[order],
            types=types[order],
            signal_lanes=scene.table.lane_ids[scene.table.signal_lane],
            signal_states=scene.signal_per_lane[:n_steps],
            tracks_to_predict=[remap[i] for i in predict],
            current_index=cfg.current_index,
            decisions=decisions,
            counterfactuals=[in_av_frame(t, c, av_pose, remap) for t, c in counterfactuals],
        )
