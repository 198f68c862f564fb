"""The planted driver: the synthetic world's own AV, which chooses its behaviour by the
max-ent rule from the planted linear cost.

It decides at the windows' current steps (at 0 to start moving, at ``first_decision_step``
= history steps - 1, then every ``replan_s``) and commits to its draw until the next
decision: with the default ``replan_s`` of 5 s (the proposal horizon) the logged 5 s
future of a decision window *is* the proposal it chose; 1 s gives the receding-horizon
driver (labels blend draws) for robustness experiments. Every ``safety_check_s`` (the
windows' stride) it checks the rest of its plan against what it observes then, and decides
afresh if that would collide (a queue or a cut-in it could not see at the last decision).

At a decision it builds Frenet proposals along its route (target speeds x keep/left/right,
:mod:`womd_tools.behaviour.frenet`), rolls the traffic forward under each proposal at once
(the traffic reacts to it), computes the cost features of each proposal
(:mod:`womd_tools.behaviour.features`) against what it observes (:mod:`womd_tools.synth.observe`)
and draws one with probability proportional to ``exp(-w.f / temperature)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from womd_tools.behaviour.features import Plans, Traffic, features, maxent_probabilities
from womd_tools.behaviour.frenet import (
    Lateral,
    Paths,
    Proposals,
    generate,
    proposal_speed_limit,
)
from womd_tools.geometry import curvature_along, headings_along
from womd_tools.synth.config import ROUTE_SPACING_M, WorldConfig
from womd_tools.synth.driver import Commitment, Decision
from womd_tools.synth.observe import observed_traffic
from womd_tools.synth.roads import LANE_WIDTH, SPACING
from womd_tools.synth.scene import Scene
from womd_tools.timing import STEP_S, steps


class Scored(NamedTuple):
    """The AV's proposals at one step and what a decision weighs them by."""

    proposals: Proposals
    script: tuple[np.ndarray, ...]  # (s, d, v, d') of each proposal, (M, T) each
    traffic: Traffic  # the observed agents' rollouts under each proposal
    cars: np.ndarray  # the observed vehicle slots
    peds: np.ndarray  # and pedestrians
    features: np.ndarray  # (M, 7)
    valid: np.ndarray  # (M,)


@dataclass
class PlantedDecision(Decision):
    scored: Scored  # what it weighed
    choice: int
    probabilities: np.ndarray  # (M,) its choice distribution


class PlantedDriver:
    """Draws from ``rng`` (the scene's own generator in ``womd-prep synth``; a closed loop
    gives it one of its own, so that its draws and the traffic's arrivals are apart)."""

    def __init__(self, cfg: WorldConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng

    def decide(self, scene: Scene, t: int, plan: Commitment) -> PlantedDecision | None:
        """A decision when one is due (see the module docstring) or when, at a safety
        check, the committed plan would now collide."""
        cfg, first = self.cfg, self.cfg.first_decision_step
        due = t == 0 or t == first or (t > first and plan.since >= steps(cfg.replan_s))
        checked = t > 0 and (t - first) % steps(cfg.safety_check_s) == 0
        if due or (checked and not self.plan_still_safe(scene, t, plan.rest(scene.horizon))):
            return self.choose(scene, t)
        return None

    def proposals(self, scene: Scene) -> tuple[Proposals, int, int]:
        """The AV's Frenet proposals from where it is now, its route and lane."""
        scene.av_lane_switch()
        st, table = scene.state, scene.table
        route = int(st.route[0, 0])
        q = int(table.lane_index(np.array(route), np.array(st.s[0, 0])))
        lane = int(table.lanes[route, q])
        # The route as the maps stage gives it to the planner: waypoints every metre, their
        # headings and curvature by the same functions.
        every = round(ROUTE_SPACING_M / SPACING)
        xy = table.xy[route][None, ::every]
        heading = headings_along(xy)
        valid = np.ones(xy.shape[:2], bool)
        paths = Paths.from_points(
            xy, valid, ROUTE_SPACING_M, heading, curvature_along(heading, ROUTE_SPACING_M)
        )
        left = LANE_WIDTH if table.change[route, q, 0] >= 0 else np.nan
        right = -LANE_WIDTH if table.change[route, q, 1] >= 0 else np.nan
        props = generate(
            paths,
            s0=st.s[0, :1],
            d0=st.d[0, :1],
            speed0=st.v[0, :1],
            accel0=np.clip(st.accel[0, :1], -4, 3),
            d_rate0=st.d_rate[0, :1],
            speed_limit=proposal_speed_limit(np.array([table.speed_limit[lane]]), st.v[0, :1]),
            left_offset=np.array([left]),
            right_offset=np.array([right]),
            cfg=self.cfg.proposals,
        )
        return props, route, lane

    @staticmethod
    def script(props: Proposals) -> tuple[np.ndarray, ...]:
        """The proposals as AV scripts ``(s, d, v, d')``, each ``(M, T)``."""
        d_rate = np.gradient(props.d[0], STEP_S, axis=-1)
        return props.s[0], props.d[0], props.speed[0], d_rate

    def scored(self, scene: Scene, t: int) -> Scored:
        """The AV's proposals now, as scripts, with their features against the observed
        agents' rollouts under each (what a decision weighs), without drawing."""
        props, route, _ = self.proposals(scene)
        script = self.script(props)
        traffic, _, _, cars, peds = observed_traffic(scene, t, route, script)
        av_size = np.array([scene.drivers.length[0], scene.drivers.width[0]])
        f = features(Plans.each_its_own_row(props, 0, av_size), traffic)[:, 0]
        valid = props.valid[0].copy()
        if t < self.cfg.first_decision_step:
            # The start-up decision keeps the lane: a change begun now would still be under
            # way at the first window, whose reference lane would then be ambiguous.
            valid &= props.lateral == Lateral.KEEP
        return Scored(props, script, traffic, cars, peds, f, valid)

    def choose(self, scene: Scene, t: int) -> PlantedDecision:
        """Proposals, their rollouts and the max-ent draw against what the AV observes now."""
        scored = self.scored(scene, t)
        choice, p = self.draw(scored.features @ self.cfg.weight_vector, scored.valid)
        script = tuple(part[choice] for part in scored.script)
        return PlantedDecision(t, script, scored, choice, p)

    def plan_still_safe(self, scene: Scene, t: int, rest: tuple[np.ndarray, ...]) -> bool:
        """Whether the rest of the committed plan (``s, d, v, d'`` from ``t`` on) is free
        of collisions with what the AV observes now (the safety feature is 0)."""
        script = tuple(part[None] for part in rest)  # in the route of its decision
        route = int(scene.state.route[0, 0])
        traffic, xy, heading, _, _ = observed_traffic(scene, t, route, script)
        av_size = np.array([[scene.drivers.length[0], scene.drivers.width[0]]])
        plan = Plans.driven(xy[None], heading[None], script[2][None], av_size)
        return bool(features(plan, traffic, names=["safety"])[0, 0, 0] == 0)

    def draw(self, cost: np.ndarray, valid: np.ndarray) -> tuple[int, np.ndarray]:
        """The max-ent draw over proposals (the cheapest at temperature 0): index, P."""
        temperature = self.cfg.temperature
        if temperature > 0:
            p = maxent_probabilities(cost[None] / temperature, valid[None])[0]
            return int(self.rng.choice(len(cost), p=p)), p
        p = np.where(valid & (cost == cost[valid].min()), 1.0, 0.0)
        return int(np.argmax(p)), p
