"""One scenario's scene and its state: the road, the drivers and their constants, the
traffic and pedestrian state, the signals, occlusions, arrivals, and the traffic step that
moves it all on, for the real world (a batch of one) and for rollouts under many AV scripts
at once. The AV is slot 0; what it does is its driver's (:mod:`womd_tools.synth.driver`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from womd_tools.geometry import headings_along, to_frame
from womd_tools.scenario.enums import ObjectType
from womd_tools.synth import kernels, pedestrians
from womd_tools.synth.config import ROLLOUT_RADIUS_M, Rules, WorldConfig
from womd_tools.synth.pedestrians import Crossings
from womd_tools.synth.roads import LANE_WIDTH, SPACING, Road, build_road
from womd_tools.synth.state import State, WalkerState
from womd_tools.synth.traffic import Drivers, RouteTable, RuleValues, take_drivers
from womd_tools.timing import STEP_S


@cache
def _road(layout: str) -> tuple[Road, RouteTable]:
    road = build_road(layout)
    return road, RouteTable.build(road)


def _drivers(
    rng: np.random.Generator,
    traits_rng: np.random.Generator,
    kinds: list[ObjectType],
    rules: Rules,
    slow: int | None,
) -> Drivers:
    """Every agent's constants. The traits that differ between drivers come from
    ``traits_rng``, so that a world whose drivers all keep the rules' values draws the same
    scene as before they could differ. Agent ``slow`` (if any) is a heavy vehicle at under
    half its lane's limit that never changes lanes."""
    n = len(kinds)
    cyclist = np.array([k == ObjectType.CYCLIST for k in kinds])
    length = np.where(cyclist, rng.uniform(1.6, 1.9, n), rng.uniform(4.2, 5.2, n))
    length[1:] = np.where(rng.random(n - 1) < 0.08, rng.uniform(8, 11, n - 1), length[1:])
    length = np.where(cyclist, rng.uniform(1.6, 1.9, n), length)
    width = np.where(
        cyclist, rng.uniform(0.6, 0.8, n), np.where(length > 7, 2.5, rng.uniform(1.8, 2.1, n))
    )
    the_av = np.arange(n) == 0
    speed_factor = np.where(cyclist, rng.uniform(0.25, 0.35, n), rng.uniform(0.85, 1.1, n))
    headway_s = rng.uniform(1.0, 1.8, n)
    min_gap_m = rng.uniform(2.0, 3.0, n)
    max_accel = np.where(cyclist, 1.0, rng.uniform(1.2, 2.0, n))
    comfort_decel = rng.uniform(1.8, 2.5, n)

    def around(value: float) -> np.ndarray:
        if rules.driver_spread == 0:
            return np.full(n, value)
        return value * (1 + rules.driver_spread * traits_rng.uniform(-1, 1, n))

    gap_s, politeness = around(rules.gap_s), around(rules.politeness)
    anticipation_s = around(rules.cut_in_anticipation_s)
    closing = np.zeros(n, bool)
    if rules.closing_share > 0:
        closing = (traits_rng.random(n) < rules.closing_share) & ~cyclist & ~the_av
        # What gives them away in their history: they follow closer and drive faster.
        headway_s = np.where(closing, traits_rng.uniform(0.6, 1.0, n), headway_s)
        speed_factor = np.where(closing, speed_factor + 0.1, speed_factor)
    can_change = ~cyclist & ~the_av
    if slow is not None:
        length[slow], width[slow] = traits_rng.uniform(9, 12), 2.5
        speed_factor[slow] = traits_rng.uniform(0.3, 0.45)
        can_change[slow] = False
    return Drivers(
        length=length,
        width=width,
        speed_factor=speed_factor,
        headway_s=headway_s,
        min_gap_m=min_gap_m,
        max_accel=max_accel,
        comfort_decel=comfort_decel,
        can_change=can_change,
        gap_s=gap_s,
        politeness=np.where(closing, 0.0, politeness),
        anticipation_s=np.where(closing, 0.0, anticipation_s),
        lets_in=~closing,
    )


def _place_traffic(
    rng: np.random.Generator,
    road: Road,
    table: RouteTable,
    cfg: WorldConfig,
    av: tuple[int, float],
    cyclists: list[int],
    fixed: list[tuple[int, float]],
) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """(route, s) of vehicles spread along every route, 14 m clear of each other, the AV
    and the ``fixed`` vehicles along any lane they share."""
    placed: list[tuple[int, float]] = []

    def clear(route: int, s: float) -> bool:
        for other_route, other_s in [av, *fixed, *placed]:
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
        # ends: each pass moves on by at least half the spacing, which its range keeps >= 5 m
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


def _conflicts(
    road: Road, table: RouteTable
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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


class Scene:
    """The scenario being simulated; ``state`` and ``walking`` are the real world (a batch
    of one). ``rng`` draws the scene and its arrivals."""

    def __init__(
        self,
        rng: np.random.Generator,
        layout: str,
        cfg: WorldConfig,
    ) -> None:
        self.cfg, self.rng = cfg, rng
        self.road, self.table = _road(layout)
        road, table = self.road, self.table
        self.horizon = cfg.proposals.num_steps
        self.total_steps = cfg.num_steps + self.horizon + 1
        cycle = sum(d for d, _ in road.cycle) if road.cycle else 1.0
        self.signal_start = float(rng.uniform(0, cycle))
        self.signals_over_time = road.signal_states(
            np.arange(self.total_steps) * STEP_S, self.signal_start
        )
        self.signal_per_lane = np.ascontiguousarray(  # (T, S), as the compiled loop takes it
            self.signals_over_time[:, table.signal_phase]
            if table.signal_lane.size
            else np.zeros((self.total_steps, 0), np.int8)
        )
        av_route = int(rng.choice(road.av_routes))
        first_lane = float(table.lane_length[table.lanes[av_route, 0]])
        av_s = float(rng.uniform(15.0, min(90.0, first_lane + 60.0)))
        cyclist_routes = road.cyclist_routes[: cfg.cyclists]
        # rng.spawn leaves rng's own stream where it is: a world without slow leaders or
        # differing drivers draws the same scenes as before they existed
        scene_rng = rng.spawn(1)[0]
        slow_leader = []
        if scene_rng.random() < cfg.slow_leader_share:
            slow_leader = [(av_route, av_s + float(scene_rng.uniform(20.0, 40.0)))]
        placed, riders = _place_traffic(
            rng, road, table, cfg, (av_route, av_s), cyclist_routes, slow_leader
        )
        placed = slow_leader + placed
        starts = [(av_route, av_s), *placed, *riders]
        kinds = [ObjectType.VEHICLE] * (1 + len(placed)) + [ObjectType.CYCLIST] * len(riders)
        entries = sorted({int(table.lanes[r, 0]) for r in range(len(road.routes))})
        expected = cfg.spawn_rate_per_s * len(entries) * cfg.num_steps * STEP_S
        capacity = len(starts) + int(expected * 2 + 4)
        kinds += [ObjectType.VEHICLE] * (capacity - len(starts))
        self.kinds = kinds
        self.drivers = _drivers(rng, scene_rng, kinds, cfg.rules, 1 if slow_leader else None)
        self.entries = entries
        self.next_spawn = len(starts)
        self.state = _initial_state(rng, table, self.drivers, starts, capacity)
        self.walkers = pedestrians.draw_walkers(
            rng, road, cfg.pedestrian_rate_per_s, self.total_steps, STEP_S, self.signal_start
        )
        self.walking = pedestrians.initial_state(self.walkers)  # the real world's pedestrians
        self.crossings = Crossings.of(road, table)
        self.rule_values = RuleValues.of(cfg.rules)
        self.conflicts = _conflicts(road, table)
        self.decide_phase = rng.integers(0, 10, capacity)
        self.hidden = _occlusions(rng, capacity + len(self.walkers.speed), cfg)

    def run(
        self,
        state: State,
        walking: WalkerState,
        t: int,
        script: tuple[np.ndarray, ...],
        agents: np.ndarray | None = None,
    ) -> tuple[State, WalkerState, Rollouts]:
        """``K`` steps from step ``t`` of ``state`` (of all vehicles, or of the subset
        ``agents``, in that order) and of the pedestrians, who react to those vehicles, with
        the AV following ``script`` (``s, d, v, d'``, each ``(M, K)``)."""
        drivers = self.drivers if agents is None else take_drivers(self.drivers, agents)
        phase = self.decide_phase if agents is None else self.decide_phase[agents]
        final, walked, *tracks = kernels.run_steps(
            self.table, drivers, phase, State(*(np.ascontiguousarray(f) for f in state)),
            self.walkers, walking, self.rule_values, self.crossings, self.conflicts,
            self.signal_per_lane, t, tuple(np.ascontiguousarray(p, float) for p in script),
            STEP_S,
        )  # fmt: skip
        rolled = Rollouts(np.arange(state.s.shape[1]) if agents is None else agents, *tracks)
        return State(*final), WalkerState(*walked), rolled

    def pose(self, state: State) -> tuple[np.ndarray, np.ndarray]:
        """Positions and body headings (the path's turned by the lateral motion)."""
        route, arc, d, d_rate, v = (
            np.ascontiguousarray(f) for f in (state.route, state.s, state.d, state.d_rate, state.v)
        )
        xy, _, heading = kernels.poses(
            self.table.xy, self.table.heading, route, arc, d, d_rate, v, SPACING
        )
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

    def av_lane_switch(self) -> None:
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
        self.av_lane_switch()
        return int(self.state.route[0, 0])

    def along_av_route(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road-frame points ``(..., 2)`` as ``(s, d)`` along the AV's route now: each
        projected on the route's nearest waypoint from the AV's last 5 m on, then along and
        across the route's heading there (how a driver's plan becomes the AV's script)."""
        line = self.table.xy[self.av_route_now()]  # (P, 2) every SPACING metres
        first = max(int((float(self.state.s[0, 0]) - 5.0) / SPACING), 0)
        flat = np.ascontiguousarray(xy.reshape(-1, 2))
        nearest = kernels.nearest_waypoints(flat, line, first).reshape(xy.shape[:-1])
        point, heading = line[nearest], headings_along(line[None])[0][nearest]
        along, across = to_frame(xy[..., 0], xy[..., 1], point[..., 0], point[..., 1], heading)
        return nearest * SPACING + along, across

    def rollouts(self, script: tuple[np.ndarray, ...], t: int) -> Rollouts:
        """The traffic and the pedestrians under each of ``M`` AV scripts at once (``s, d,
        v, d'``, each ``(M, K)``) over the script's ``K`` steps."""
        st = self.state
        m = script[0].shape[0]
        # Only the agents that can matter within the horizon are rolled out.
        xy_now, _ = self.pose(st)
        near = st.active[0] & (np.linalg.norm(xy_now[0] - xy_now[0, 0], axis=-1) < ROLLOUT_RADIUS_M)
        near[0] = True
        agents = np.flatnonzero(near)
        return self.run(st.take(agents).tile(m), self.walking.tile(m), t, script, agents)[2]

    def tick(self, t: int, av_target: tuple[np.ndarray, ...]) -> None:
        """The real world one step on, the AV at ``av_target`` (its plan's ``s, d, v, d'``
        now), then the arrivals."""
        script = tuple(np.asarray(p, float).reshape(1, 1) for p in av_target)
        self.state, self.walking, _ = self.run(self.state, self.walking, t, script)
        self.spawn(t)
