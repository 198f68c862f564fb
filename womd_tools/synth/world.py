"""One synthetic scenario: a road, reactive traffic, pedestrians, and an AV that chooses its
behaviour by the max-ent rule from a planted linear cost.

The AV decides at the windows' current steps (at 0 to start moving, at
``first_decision_step`` = history steps - 1, then every ``replan_s``) and commits to its
draw until the next decision: with the default ``replan_s`` of 5 s (the proposal horizon)
the logged 5 s future of a decision window *is* the proposal it chose; 1 s gives the
receding-horizon driver (labels blend draws) for robustness experiments. Every
``safety_check_s`` (the windows' stride) it checks the rest of its plan against what it
observes then, and decides afresh if that would collide (a queue or a cut-in it could not
see at the last decision); ``av_decisions.parquet`` holds every decision with its step.

At a decision it builds Frenet proposals along its route (target
speeds x keep/left/right, :mod:`womd_tools.behaviour.frenet`), rolls the traffic forward
under each proposal at once (the traffic reacts to it), computes the paper's seven features
of each proposal (:mod:`womd_tools.behaviour.features`) against what the planner will see in
the cache (:mod:`womd_tools.behaviour.observation`: the nearest ``num_agents`` agents it
observes now, the signals now, a red or amber stop line as a stopped obstacle), and draws one
with probability proportional to ``exp(-w.f / temperature)``.

Agents are observed as the recorded tracks show them: within ``view_radius_m`` of the AV
and not in one of their occlusion gaps (drawn when the scenario starts).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import NamedTuple

import numpy as np

from womd_tools.behaviour.features import (
    Plans,
    Traffic,
    features,
    maxent_probabilities,
    planted_weights,
    weights_in_order,
    with_obstacles,
)
from womd_tools.behaviour.frenet import (
    Lateral,
    Paths,
    ProposalConfig,
    Proposals,
    generate,
    plan_tensor,
    proposal_speed_limit,
)
from womd_tools.behaviour.observation import (
    STOP_LINE_SIZE_M,
    ObservationConfig,
    nearest_agents,
    stop_line,
)
from womd_tools.geometry import curvature_along, headings_along, wrap_angle
from womd_tools.scenario.enums import ObjectType
from womd_tools.synth import pedestrians
from womd_tools.synth.pedestrians import Crossings, WalkerState
from womd_tools.synth.roads import LANE_WIDTH, SPACING, Road, build_road
from womd_tools.synth.traffic import Drivers, RouteTable, Rules, State, step, take_drivers
from womd_tools.timing import STEP_S, steps

ROUTE_SPACING_M = 1.0  # the maps stage's maps.spacing_m
ROLLOUT_RADIUS_M = 120.0  # agents farther from the AV cannot reach it within the horizon


@dataclass(frozen=True)
class WorldConfig:
    duration_s: float = 20.0
    layouts: tuple[str, ...] = ("straight", "curved", "intersection", "merge")
    replan_s: float = 5.0  # the AV commits to a draw this long (5 s: label = decision)
    safety_check_s: float = 1.0  # and checks it this often, redrawing if it would collide
    first_decision_step: int = 19  # the windows' first current step (history steps - 1)
    weights: dict[str, float] = field(default_factory=planted_weights)
    temperature: float = 0.5  # the choice noise: 0 picks the cheapest proposal
    vehicle_spacing_m: float = 35.0  # mean distance between vehicles placed along a lane
    spawn_rate_per_s: float = 0.12  # arrivals per entry lane
    pedestrian_rate_per_s: float = 0.08  # per crosswalk
    cyclists: int = 1
    view_radius_m: float = 90.0
    occlusion_share: float = 0.15  # agents that drop out of view once for 0.3-1.5 s
    proposals: ProposalConfig = field(default_factory=ProposalConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    rules: Rules = field(default_factory=Rules)
    counterfactuals: int = 5  # proposals besides the chosen one whose rollouts are stored

    def __post_init__(self) -> None:
        weights_in_order(self.weights, "synth weights")
        if self.duration_s <= 1.0:
            raise ValueError("synth duration_s must be above 1 s")
        if not STEP_S <= self.replan_s <= self.proposals.horizon_s or self.first_decision_step < 0:
            raise ValueError(
                f"synth replan_s must lie in [{STEP_S}, {self.proposals.horizon_s}] s (the "
                f"proposal horizon), first_decision_step at least 0; got {self.replan_s}, "
                f"{self.first_decision_step}"
            )
        if self.counterfactuals < 0:
            raise ValueError("synth counterfactuals must be at least 0")
        if self.safety_check_s < STEP_S:
            raise ValueError(f"synth safety_check_s must be at least {STEP_S} s")
        if min(self.view_radius_m, self.observation.max_distance_m) > ROLLOUT_RADIUS_M:
            raise ValueError(
                f"synth: the AV observes agents up to {ROLLOUT_RADIUS_M} m away (the rollout "
                "radius); lower view_radius_m or observation.max_distance_m"
            )

    @property
    def num_steps(self) -> int:
        """WOMD's shapes: 9.1 s gives 91 steps, 20 s gives 199 (``training_20s``)."""
        count = steps(self.duration_s)
        return count if self.duration_s < 10 else count - 1

    @property
    def current_index(self) -> int:
        return 10 if self.duration_s < 10 else 0

    @property
    def weight_vector(self) -> np.ndarray:
        return weights_in_order(self.weights, "synth weights")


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


@cache
def _road(layout: str) -> tuple[Road, RouteTable]:
    road = build_road(layout)
    return road, RouteTable.build(road)


def _drivers(rng: np.random.Generator, kinds: list[ObjectType]) -> Drivers:
    n = len(kinds)
    cyclist = np.array([k == ObjectType.CYCLIST for k in kinds])
    length = np.where(cyclist, rng.uniform(1.6, 1.9, n), rng.uniform(4.2, 5.2, n))
    length[1:] = np.where(rng.random(n - 1) < 0.08, rng.uniform(8, 11, n - 1), length[1:])
    length = np.where(cyclist, rng.uniform(1.6, 1.9, n), length)
    width = np.where(
        cyclist, rng.uniform(0.6, 0.8, n), np.where(length > 7, 2.5, rng.uniform(1.8, 2.1, n))
    )
    scripted = np.zeros(n, bool)
    scripted[0] = True
    return Drivers(
        length=length,
        width=width,
        speed_factor=np.where(cyclist, rng.uniform(0.25, 0.35, n), rng.uniform(0.85, 1.1, n)),
        headway_s=rng.uniform(1.0, 1.8, n),
        min_gap_m=rng.uniform(2.0, 3.0, n),
        max_accel=np.where(cyclist, 1.0, rng.uniform(1.2, 2.0, n)),
        comfort_decel=rng.uniform(1.8, 2.5, n),
        can_change=~cyclist & ~scripted,
        scripted=scripted,
    )


def _place_traffic(
    rng: np.random.Generator,
    road: Road,
    table: RouteTable,
    cfg: WorldConfig,
    av: tuple[int, float],
    cyclists: list[int],
) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """(route, s) of vehicles spread along every route, 14 m clear of each other and the AV
    along any lane they share."""
    placed: list[tuple[int, float]] = []

    def clear(route: int, s: float) -> bool:
        for other_route, other_s in [av, *placed]:
            q = int(table.lane_index(np.array(other_route), np.array(other_s)))
            lane = int(table.lanes[other_route, q])
            at = table.offset[route, lane]
            s_in = other_s - float(table.lane_start[other_route, q])
            if not np.isnan(at) and abs(at + s_in - s) < 14.0:
                return False
        return True

    riders = []
    for route in cyclists:
        for _ in range(10):
            s = float(rng.uniform(10, 80))
            if clear(route, s):
                placed.append((route, s))
                riders.append((route, s))
                break
    for route in rng.permutation(len(road.routes)).tolist():
        s = rng.uniform(0, cfg.vehicle_spacing_m)
        while s < table.length[route] - 40:
            q = int(table.lane_index(np.array(route), np.array(s)))
            on_connector = road.lanes[int(table.lane_ids[table.lanes[route, q]])].interpolating
            if not on_connector and clear(route, s):
                placed.append((route, s))
            s += rng.uniform(0.5, 1.5) * cfg.vehicle_spacing_m
    return [p for p in placed if p not in riders], riders


def _initial_state(
    rng: np.random.Generator,
    table: RouteTable,
    drivers: Drivers,
    starts: list[tuple[int, float]],
    capacity: int,
) -> State:
    """``capacity`` agent slots, the first ``len(starts)`` active at their (route, s), at a
    share of their lanes' limits (the AV, slot 0, at 40-90 %)."""
    n = capacity
    route = np.zeros(n, np.int64)
    s = np.zeros(n)
    active = np.zeros(n, bool)
    for i, (r, s0) in enumerate(starts):
        route[i], s[i], active[i] = r, s0, True
    limit = table.speed_limit[table.lanes[route, 0]]
    v = np.where(active, limit * drivers.speed_factor * rng.uniform(0.6, 0.95, n), 0.0)
    v[0] = float(limit[0] * rng.uniform(0.4, 0.9))
    return State(
        active=active[None],
        route=route[None],
        s=s[None],
        v=v[None],
        d=np.zeros((1, n)),
        d_rate=np.zeros((1, n)),
        change_start=np.zeros((1, n)),
        change_age=np.full((1, n), np.inf),
        accel=np.zeros((1, n)),
    )


def _occlusions(rng: np.random.Generator, count: int, cfg: WorldConfig) -> np.ndarray:
    """``(A, T)``: the steps at which each agent (vehicle slots, then pedestrians) is hidden:
    a share of them drop out of view once for 0.3-1.5 s; never the AV."""
    hidden = np.zeros((count, cfg.num_steps), bool)
    for i in np.flatnonzero(rng.random(count) < cfg.occlusion_share).tolist():
        if i == 0:
            continue
        start = int(rng.integers(0, cfg.num_steps))
        hidden[i, start : start + int(rng.integers(3, 16))] = True
    return hidden


def _conflicts(road: Road, table: RouteTable) -> tuple[np.ndarray, ...]:
    """Conflicts (yielding lane, arc, priority lane, arc) in the route table's lane
    positions, as the traffic step takes them."""
    pos = {int(lane_id): i for i, lane_id in enumerate(table.lane_ids)}
    return (
        np.array([pos[c.yielding] for c in road.conflicts], np.int64),
        np.array([c.s_yielding for c in road.conflicts]),
        np.array([pos[c.priority] for c in road.conflicts], np.int64),
        np.array([c.s_priority for c in road.conflicts]),
    )


@dataclass(frozen=True)
class Rollouts:
    """The world under ``M`` AV scripts over ``K`` steps: the vehicles rolled out (the AV
    first) with ``(M, A, K, 2)`` positions, headings and validity, and every pedestrian's
    ``(M, P, K, 2)`` positions and whether it is in the scene."""

    agents: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    valid: np.ndarray
    ped_xy: np.ndarray
    ped_shown: np.ndarray


class Scored(NamedTuple):
    """The AV's proposals at one step and what a decision weighs them by."""

    proposals: Proposals
    script: tuple[np.ndarray, ...]  # (s, d, v, d') of each proposal, (M, T) each
    traffic: Traffic  # the observed agents' rollouts under each proposal
    cars: np.ndarray  # the observed vehicle slots
    peds: np.ndarray  # and pedestrians
    features: np.ndarray  # (M, 7)
    valid: np.ndarray  # (M,)


class _World:
    """The scenario being simulated; ``state`` is the real world (batch of one).
    ``side_rng`` draws what only the stored extras need (which counterfactuals), so that
    the scenario itself does not depend on them."""

    def __init__(
        self,
        rng: np.random.Generator,
        layout: str,
        cfg: WorldConfig,
        side_rng: np.random.Generator | None = None,
    ) -> None:
        self.cfg, self.rng = cfg, rng
        self.side_rng = side_rng or np.random.default_rng(0)
        self.road, self.table = _road(layout)
        road, table = self.road, self.table
        self.horizon = cfg.proposals.num_steps
        self.total_steps = cfg.num_steps + self.horizon + 1
        cycle = sum(d for d, _ in road.cycle) if road.cycle else 1.0
        self.signal_start = float(rng.uniform(0, cycle))
        self.signals_over_time = road.signal_states(
            np.arange(self.total_steps) * STEP_S, self.signal_start
        )
        self.signal_per_lane = (
            self.signals_over_time[:, table.signal_phase]
            if table.signal_lane.size
            else np.zeros((self.total_steps, 0), np.int8)
        )
        av_route = int(rng.choice(road.av_routes))
        first_lane = float(table.lane_length[table.lanes[av_route, 0]])
        av_s = float(rng.uniform(15.0, min(90.0, first_lane + 60.0)))
        cyclist_routes = road.cyclist_routes[: cfg.cyclists]
        placed, riders = _place_traffic(rng, road, table, cfg, (av_route, av_s), cyclist_routes)
        starts = [(av_route, av_s), *placed, *riders]
        kinds = [ObjectType.VEHICLE] * (1 + len(placed)) + [ObjectType.CYCLIST] * len(riders)
        entries = sorted({int(table.lanes[r, 0]) for r in range(len(road.routes))})
        expected = cfg.spawn_rate_per_s * len(entries) * cfg.num_steps * STEP_S
        capacity = len(starts) + int(expected * 2 + 4)
        kinds += [ObjectType.VEHICLE] * (capacity - len(starts))
        self.kinds = kinds
        self.drivers = _drivers(rng, kinds)
        self.entries = entries
        self.next_spawn = len(starts)
        self.state = _initial_state(rng, table, self.drivers, starts, capacity)
        self.walkers = pedestrians.draw_walkers(
            rng, road, cfg.pedestrian_rate_per_s, self.total_steps, STEP_S, self.signal_start
        )
        self.walking = pedestrians.initial_state(self.walkers)  # the real world's pedestrians
        self.crossings = Crossings.of(road, table)
        self.conflicts = _conflicts(road, table)
        self.decide_phase = rng.integers(0, 10, capacity)
        self.hidden = _occlusions(rng, capacity + len(self.walkers), cfg)
        self.plan: tuple[np.ndarray, ...] = ()  # the committed (s, d, v, d') of the AV
        self.since = 0  # steps since the plan was drawn
        self.last_decision: dict[str, object] = {}
        self.last_counterfactual: dict[str, np.ndarray] = {}

    def drive(self, t: int) -> bool:
        """Whether the AV decides at step ``t``, and if so the decision: when one is due
        (see the module docstring) or when, at a safety check, the committed plan would now
        collide."""
        cfg, first = self.cfg, self.cfg.first_decision_step
        due = t == 0 or t == first or (t > first and self.since >= steps(cfg.replan_s))
        checked = t > 0 and (t - first) % steps(cfg.safety_check_s) == 0
        if due or (checked and not self.plan_still_safe(t, self._rest_of_plan())):
            self.plan, self.since = self.decide(t), 0
            return True
        return False

    def _rest_of_plan(self) -> tuple[np.ndarray, ...]:
        """The committed plan from now on, continued at its last speed and offset to a full
        horizon (what lies just past the plan's end matters as much as what lies in it)."""
        s, d, v, d_rate = (p[self.since :] for p in self.plan)
        more = self.horizon - len(s)
        if more <= 0:
            return s, d, v, d_rate
        ahead = s[-1] + v[-1] * STEP_S * np.arange(1, more + 1)
        return (
            np.concatenate([s, ahead]),
            np.concatenate([d, np.full(more, d[-1])]),
            np.concatenate([v, np.full(more, v[-1])]),
            np.concatenate([d_rate, np.zeros(more)]),
        )

    def av_target(self) -> tuple[np.ndarray, ...]:
        """The committed plan's (s, d, v, d') for the current step, and the clock moves on."""
        target = tuple(np.array([p[self.since]]) for p in self.plan)
        self.since += 1
        return target

    def advance(
        self,
        state: State,
        walking: WalkerState,
        t: int,
        scripted: tuple[np.ndarray, ...] | None,
        agents: np.ndarray | None = None,
    ) -> tuple[State, WalkerState]:
        """One step of ``state`` (of all vehicles, or of the subset ``agents``) and of the
        pedestrians, who react to those vehicles."""
        drivers = self.drivers if agents is None else take_drivers(self.drivers, agents)
        phase = self.decide_phase if agents is None else self.decide_phase[agents]
        rules, crossings = self.cfg.rules, self.crossings
        moved = step(
            self.table,
            rules,
            drivers,
            state,
            signal=self.signal_per_lane[t],
            blocked_crossings=pedestrians.blocked(self.walkers, walking, crossings, rules),
            crossings=(crossings.lane, crossings.arc),
            conflicts=self.conflicts,
            scripted=scripted,
            decide_changes=(t + phase) % 10 == 0,
            dt=STEP_S,
        )
        walked = pedestrians.step(
            self.walkers, walking, state, drivers, self.table, crossings, rules, t * STEP_S, STEP_S
        )
        return moved, walked

    def pose(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        xy, path_heading = self.table.pose(state.route, state.s, state.d)
        heading = path_heading + np.arctan2(state.d_rate, np.maximum(state.v, 0.1))
        return xy, heading

    def spawn(self, t: int) -> None:
        """Poisson arrivals at every entry lane that is clear near its start."""
        st = self.state
        for lane in self.entries:
            if (
                self.next_spawn >= st.s.shape[1]
                or self.rng.random() > self.cfg.spawn_rate_per_s * STEP_S
            ):
                continue
            routes = [r for r in range(len(self.road.routes)) if self.table.lanes[r, 0] == lane]
            route = int(self.rng.choice(routes))
            on_lane = st.active[0] & (self.table.lanes[st.route[0], 0] == lane) & (st.s[0] < 20.0)
            if on_lane.any():
                continue
            i = self.next_spawn
            self.next_spawn += 1
            limit = self.table.speed_limit[lane]
            st.active[0, i], st.route[0, i], st.s[0, i] = True, route, 0.0
            st.v[0, i] = limit * self.drivers.speed_factor[i] * 0.8

    def _av_lane_switch(self) -> None:
        """After the AV crosses into a neighbour lane its route becomes that lane's."""
        st, table = self.state, self.table
        d = float(st.d[0, 0])
        if abs(d) <= LANE_WIDTH / 2:
            return
        route = int(st.route[0, 0])
        q = int(table.lane_index(np.array(route), np.array(st.s[0, 0])))
        side = 0 if d > 0 else 1
        target = int(table.change[route, q, side])
        lane = int(table.lanes[route, q])
        beside = int((table.left if side == 0 else table.right)[lane])
        if target < 0 or beside < 0:
            return
        s_in = float(st.s[0, 0] - table.lane_start[route, q])
        st.route[0, 0] = target
        st.s[0, 0] = (
            table.offset[target, beside]
            + s_in * table.lane_length[beside] / table.lane_length[lane]
        )
        st.d[0, 0] = d - LANE_WIDTH if side == 0 else d + LANE_WIDTH

    def av_route_now(self) -> int:
        """The AV's route now (after a lane change it has crossed, the new lane's)."""
        self._av_lane_switch()
        return int(self.state.route[0, 0])

    def proposals(self) -> tuple[Proposals, int, int]:
        """The AV's Frenet proposals from where it is now, its route and lane."""
        self._av_lane_switch()
        st, table = self.state, self.table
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

    def rollouts(self, script: tuple[np.ndarray, ...], t: int) -> Rollouts:
        """The traffic and the pedestrians under each of ``M`` AV scripts at once (``s, d,
        v, d'``, each ``(M, K)``) over the script's ``K`` steps."""
        st = self.state
        m, steps = script[0].shape
        # Only the agents that can matter within the horizon are rolled out.
        xy_now, _ = self.pose(st)
        near = st.active[0] & (np.linalg.norm(xy_now[0] - xy_now[0, 0], axis=-1) < ROLLOUT_RADIUS_M)
        near[0] = True
        agents = np.flatnonzero(near)
        rollout, walking = st.take(agents).tile(m), self.walking.tile(m)
        xy_t, heading_t, valid_t, ped_t, shown_t = [], [], [], [], []
        for k in range(steps):
            scripted = tuple(part[:, k] for part in script)
            rollout, walking = self.advance(rollout, walking, t + k, scripted, agents)
            xy, heading = self.pose(rollout)
            xy_t.append(xy)
            heading_t.append(heading)
            valid_t.append(rollout.active.copy())
            ped_t.append(pedestrians.positions(self.walkers, walking))
            shown_t.append(pedestrians.shown(self.walkers, walking, (t + k + 1) * STEP_S))
        return Rollouts(
            agents,
            np.stack(xy_t, axis=2),
            np.stack(heading_t, axis=2),
            np.stack(valid_t, axis=2),
            np.stack(ped_t, axis=2),
            np.stack(shown_t, axis=2),
        )

    @staticmethod
    def script(props: Proposals) -> tuple[np.ndarray, ...]:
        """The proposals as AV scripts ``(s, d, v, d')``, each ``(M, T)``."""
        d_rate = np.gradient(props.d[0], STEP_S, axis=-1)
        return props.s[0], props.d[0], props.speed[0], d_rate

    def observed(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """The agents the cache's window at ``t`` holds (:mod:`~womd_tools.behaviour.observation`):
        vehicle slots and pedestrian indices, nearest first."""
        st, cfg = self.state, self.cfg
        n = st.s.shape[1]
        xy_now, _ = self.pose(st)
        walkers_now = pedestrians.shown(self.walkers, self.walking, t * STEP_S)[0]
        positions = np.vstack([xy_now[0], pedestrians.positions(self.walkers, self.walking)[0]])
        seen = np.concatenate([st.active[0], walkers_now]) & ~self.hidden[:, t]
        distance = np.linalg.norm(positions - positions[0], axis=-1)
        seen &= distance <= min(cfg.view_radius_m, cfg.observation.max_distance_m)
        seen[0] = False
        picked = nearest_agents(distance[None], seen[None], cfg.observation.num_agents)[0]
        picked = picked[picked >= 0]
        return picked[picked < n], picked[picked >= n] - n

    def stop_line(self, t: int, route: int) -> tuple[np.ndarray, float] | None:
        """The red or amber stop line ahead on the AV's route now, as the cache's route
        channels give it (a flagged waypoint whose lane's signal is red or amber)."""
        st, table = self.state, self.table
        xy = table.xy[route]
        signal = np.zeros(len(xy), np.int64)
        stop = np.zeros(len(xy), bool)
        for k, lane in enumerate(table.signal_lane.tolist()):
            at = table.offset[route, lane]
            if np.isnan(at):
                continue
            point = min(round((at + table.lane_length[lane]) / SPACING), len(xy) - 1)
            stop[point], signal[point] = True, self.signal_per_lane[t, k]
        ahead = float(st.s[0, 0] + self.drivers.length[0] / 2)
        return stop_line(xy, np.ones(len(xy), bool), signal, stop, ahead)

    def scored(self, t: int) -> Scored:
        """The AV's proposals now, as scripts, with their features against the observed
        agents' rollouts under each (what a decision weighs), without drawing."""
        props, route, _ = self.proposals()
        script = self.script(props)
        traffic, _, _, cars, peds = self._observed_traffic(t, route, script)
        av_size = np.array([self.drivers.length[0], self.drivers.width[0]])
        f = features(Plans.each_its_own_row(props, 0, av_size), traffic)[:, 0]
        valid = props.valid[0].copy()
        if t < self.cfg.first_decision_step:
            # The start-up decision keeps the lane: a change begun now would still be under
            # way at the first window, whose reference lane would then be ambiguous.
            valid &= props.lateral == Lateral.KEEP
        return Scored(props, script, traffic, cars, peds, f, valid)

    def decide(self, t: int) -> tuple[np.ndarray, ...]:
        """Proposals, their rollouts and the max-ent draw against what the AV observes now;
        returns the chosen (s, d, v, d') for the next ``horizon`` steps."""
        cfg = self.cfg
        props, script, traffic, cars, peds, f, valid = self.scored(t)
        choice, p = self._draw(f @ cfg.weight_vector, valid)
        self.last_decision = {
            "step": t,
            "choice": choice,
            "target_speed": float(props.target_speed[0, choice]),
            "lateral": int(props.lateral[choice]),
            "probability": float(p[choice]),
            "features": f.tolist(),
            "valid": valid.tolist(),
            **self._reaction(t, traffic, cars, peds, p, valid),
        }
        self.last_counterfactual = self._counterfactual(props, traffic, cars, peds, choice, valid)
        return tuple(part[choice] for part in script)

    def _reaction(
        self,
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
        xy_now, heading_now = self.pose(self.state)
        car_velocity = self.state.v[0, cars, None] * np.stack(
            [np.cos(heading_now[0, cars]), np.sin(heading_now[0, cars])], axis=-1
        )
        ped_velocity = pedestrians.velocity(self.walkers, self.walking)[0, peds]
        ped_now = pedestrians.positions(self.walkers, self.walking)[0, peds]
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
            [np.array(self.kinds)[cars], np.full(len(peds), ObjectType.PEDESTRIAN)]
        ).astype(np.int64)
        return {
            "reaction_kind": kinds[ok].tolist(),
            "reaction_residual": mean[ok].tolist(),
            "reaction_variance": variance[ok].tolist(),
            "reaction_span": span[ok].tolist(),
            "reaction_residual_any": mean_any[ok].tolist(),
            "reaction_variance_any": variance_any[ok].tolist(),
        }

    def _counterfactual(
        self,
        props: Proposals,
        traffic: Traffic,
        cars: np.ndarray,
        peds: np.ndarray,
        choice: int,
        valid: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """The chosen proposal and ``counterfactuals`` other valid ones drawn at random, with
        the observed agents' futures under each, in the road frame (world indices: vehicle
        slots, then ``n + pedestrian``)."""
        others = np.flatnonzero(valid)
        others = others[others != choice]
        count = min(self.cfg.counterfactuals, len(others))
        picked = np.concatenate(
            [[choice], np.sort(self.side_rng.choice(others, size=count, replace=False))]
        ).astype(np.int64)
        n = len(cars) + len(peds)
        return {
            "proposals": picked,
            "plan_xy": props.xy[0, picked],
            "plan_heading": props.heading[0, picked],
            "plan_speed": props.speed[0, picked],
            "agents": np.concatenate([cars, self.state.s.shape[1] + peds]),
            "xy": traffic.xy[picked, 0, :n],
            "valid": traffic.valid[picked, 0, :n],
        }

    def _observed_traffic(
        self, t: int, route: int, script: tuple[np.ndarray, ...]
    ) -> tuple[Traffic, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What the features charge under each AV script: the observed vehicles' and
        pedestrians' reactive rollouts and a red or amber stop line (the traffic's agents in
        that order); the AV's own ``(M, K, 2)`` positions and headings under the scripts;
        the observed vehicle slots and pedestrians."""
        m, steps = script[0].shape
        world = self.rollouts(script, t)
        cars, peds = self.observed(t)
        rows = np.searchsorted(world.agents, cars)  # every observed car is within the rollouts
        size = np.concatenate(
            [
                np.stack([self.drivers.length[cars], self.drivers.width[cars]], axis=-1),
                np.full((len(peds), 2), pedestrians.SIZE_M),
            ]
        )
        traffic = Traffic(
            xy=np.concatenate([world.xy[:, rows], world.ped_xy[:, peds]], axis=1)[:, None],
            heading=np.concatenate(
                [world.heading[:, rows], np.zeros((m, len(peds), steps))], axis=1
            )[:, None],
            valid=np.concatenate([world.valid[:, rows], world.ped_shown[:, peds]], axis=1)[:, None],
            size=np.broadcast_to(size[None], (m, *size.shape)),
            probability=np.ones((m, 1)),
        )
        traffic = with_obstacles(traffic, *self._stop_line_obstacle(t, route, steps))
        return traffic, world.xy[:, 0], world.heading[:, 0], cars, peds

    def plan_still_safe(self, t: int, rest: tuple[np.ndarray, ...]) -> bool:
        """Whether the rest of the committed plan (``s, d, v, d'`` from ``t`` on) is free
        of collisions with what the AV observes now (the safety feature is 0)."""
        script = tuple(part[None] for part in rest)  # in the route of its decision
        route = int(self.state.route[0, 0])
        traffic, xy, heading, _, _ = self._observed_traffic(t, route, script)
        av_size = np.array([[self.drivers.length[0], self.drivers.width[0]]])
        plan = Plans.driven(xy[None], heading[None], script[2][None], av_size)
        return bool(features(plan, traffic, names=["safety"])[0, 0, 0] == 0)

    def _draw(self, cost: np.ndarray, valid: np.ndarray) -> tuple[int, np.ndarray]:
        """The max-ent draw over proposals (the cheapest at temperature 0): index, P."""
        temperature = self.cfg.temperature
        if temperature > 0:
            p = maxent_probabilities(cost[None] / temperature, valid[None])[0]
            return int(self.rng.choice(len(cost), p=p)), p
        p = np.where(valid & (cost == cost[valid].min()), 1.0, 0.0)
        return int(np.argmax(p)), p

    def _stop_line_obstacle(self, t: int, route: int, steps: int) -> tuple[np.ndarray, ...]:
        """A red or amber stop line on the route now, held over the horizon as a stopped
        obstacle under every proposal (none when there is none): ``(X, T, 2)`` positions,
        ``(X, T)`` headings and validity, ``(X, 2)`` sizes."""
        line = self.stop_line(t, route)
        if line is None:
            return (
                np.zeros((0, steps, 2)),
                np.zeros((0, steps)),
                np.zeros((0, steps), bool),
                np.zeros((0, 2)),
            )
        centre, line_heading = line
        return (
            np.tile(centre, (1, steps, 1)),
            np.full((1, steps), line_heading),
            np.ones((1, steps), bool),
            np.array([STOP_LINE_SIZE_M]),
        )


# The world as a closed-loop run drives it (``cpbp.planning.closed_loop``): its state, the
# traffic step, rollouts and the planted AV's scoring, with the AV's plan set from outside.
World = _World


def simulate(index: int, scenario_id: str, layout: str, seed: int, cfg: WorldConfig) -> Recording:
    rng = np.random.default_rng([seed, index])
    world = _World(rng, layout, cfg, side_rng=np.random.default_rng([seed, index, 2]))
    n_steps = cfg.num_steps
    n = world.state.s.shape[1]
    x = np.zeros((n, n_steps))
    y, heading, vx, vy = (np.zeros((n, n_steps)) for _ in range(4))
    valid = np.zeros((n, n_steps), bool)
    peds = np.zeros((len(world.walkers), n_steps, 2))
    shown = np.zeros((len(world.walkers), n_steps), bool)
    decisions = []
    counterfactuals: list[tuple[int, dict[str, np.ndarray]]] = []
    for t in range(n_steps):
        xy, h = world.pose(world.state)
        x[:, t], y[:, t], heading[:, t] = xy[0, :, 0], xy[0, :, 1], h[0]
        speed = world.state.v[0]
        vx[:, t], vy[:, t] = speed * np.cos(h[0]), speed * np.sin(h[0])
        valid[:, t] = world.state.active[0]
        peds[:, t] = pedestrians.positions(world.walkers, world.walking)[0]
        shown[:, t] = pedestrians.shown(world.walkers, world.walking, t * STEP_S)[0]
        if t == n_steps - 1:
            break
        if world.drive(t):
            decisions.append(world.last_decision)
            if t >= cfg.first_decision_step:  # a window's current step
                counterfactuals.append((t, world.last_counterfactual))
        world.state, world.walking = world.advance(world.state, world.walking, t, world.av_target())
        world.spawn(t)

    # Pedestrians join the tracks after the vehicles.
    ped_v = np.asarray(np.gradient(peds, STEP_S, axis=1)) if n_steps > 1 else np.zeros_like(peds)
    ped_heading = np.arctan2(ped_v[..., 1], ped_v[..., 0])
    x = np.vstack([x, peds[..., 0]])
    y = np.vstack([y, peds[..., 1]])
    heading = np.vstack([heading, ped_heading])
    vx = np.vstack([vx, ped_v[..., 0]])
    vy = np.vstack([vy, ped_v[..., 1]])
    valid = np.vstack([valid, shown])
    types = np.array(world.kinds + [ObjectType.PEDESTRIAN] * len(peds), np.int8)
    size = np.vstack(
        [
            np.stack(
                [
                    world.drivers.length,
                    world.drivers.width,
                    np.where(world.drivers.length > 7, 3.2, rng.uniform(1.4, 1.8, n)),
                ],
                axis=1,
            ),
            np.tile([[0.6, 0.6, 1.75]], (len(peds), 1)),
        ]
    )
    # What a sensor sees (and the AV observed): agents beyond the view radius and in their
    # occlusion gaps are invalid.
    distance = np.hypot(x - x[0], y - y[0])
    valid &= (distance <= cfg.view_radius_m) & ~world.hidden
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
        road=world.road,
        x=x[order],
        y=y[order],
        heading=wrap_angle(heading[order]),
        vx=vx[order],
        vy=vy[order],
        valid=valid[order],
        size=size[order],
        types=types[order],
        signal_lanes=world.table.lane_ids[world.table.signal_lane],
        signal_states=world.signal_per_lane[:n_steps],
        tracks_to_predict=[remap[i] for i in predict],
        current_index=cfg.current_index,
        decisions=decisions,
        counterfactuals=[_in_av_frame(t, c, av_pose, remap) for t, c in counterfactuals],
    )


def _in_av_frame(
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


def reaction_to_av(
    seed: int, index: int, layout: str, cfg: WorldConfig, at_step: int
) -> np.ndarray:
    """How far the other agents' positions 5 s ahead move when the AV, at ``at_step``,
    keeps its lane at the speed limit instead of stopping: ``(N,)`` metres per agent
    rolled out (the world is simulated with the planted AV up to ``at_step``)."""
    world = _World(np.random.default_rng([seed, index]), layout, cfg)
    for t in range(at_step):
        world.drive(t)
        world.state, world.walking = world.advance(world.state, world.walking, t, world.av_target())
    props, _, _ = world.proposals()
    keep = np.flatnonzero(props.lateral == Lateral.KEEP)
    fastest, stopping = keep[np.argmax(props.target_speed[0, keep])], keep[0]
    rolled = world.rollouts(world.script(props), at_step)
    xy, valid = rolled.xy, rolled.valid
    both = valid[fastest, 1:, -1] & valid[stopping, 1:, -1]
    moved: np.ndarray = np.linalg.norm(xy[fastest, 1:, -1] - xy[stopping, 1:, -1], axis=-1)
    reacted: np.ndarray = moved[both]
    return reacted
