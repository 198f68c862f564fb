"""Pedestrians who cross by the traffic: they wait at the kerb for a gap and go when the
vehicles coming (the AV included) leave one, and vehicles yield to those on the crossing.

Each pedestrian wants to start crossing at a drawn time (on its green where signals rule),
shows up at the kerb a few seconds before it, and from then on starts as soon as no vehicle
would reach the crosswalk within ``Rules.pedestrian_gap_s`` (one already on it counts too).
After waiting ``Rules.pedestrian_max_wait_s`` it steps out whenever every vehicle coming can
still stop at ``Rules.yield_decel``. Once started it walks across at its own pace and stays a
few seconds on the far side. So a pedestrian crosses now or later depending on how the AV
approaches: braking early opens the gap, keeping speed closes it.

Vehicles stop for a crossing that a pedestrian who has started is on or will reach within
``Rules.crosswalk_anticipation_s``; not for one still waiting (who waits for them).
The state carries a leading batch axis ``M`` like the traffic's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from womd_tools.scenario.enums import SignalState
from womd_tools.synth import kernels
from womd_tools.synth.config import Rules
from womd_tools.synth.roads import Road
from womd_tools.synth.state import State, WalkerState
from womd_tools.synth.traffic import Drivers, RouteTable, RuleValues

SIZE_M = 0.6  # length and width of a pedestrian's box


class Walkers(NamedTuple):
    """Per pedestrian constants ``(P,)``."""

    start: np.ndarray  # (P, 2) the kerb it starts from (its own offset from the line included)
    end: np.ndarray  # (P, 2)
    speed: np.ndarray
    wants_at: np.ndarray  # time it would start crossing with no traffic
    arrives_at: np.ndarray  # time it shows up at the kerb
    linger_s: np.ndarray  # it stays this long on the far side
    walkway: np.ndarray  # index into the road's walkways

    @property
    def length(self) -> np.ndarray:
        """``(P,)``: each crossing's length, as the compiled step has it."""
        out: np.ndarray = kernels.walker_lengths(self)
        return out

    @property
    def direction(self) -> np.ndarray:
        out: np.ndarray = (self.end - self.start) / np.maximum(self.length, 1e-6)[:, None]
        return out


def draw_walkers(
    rng: np.random.Generator,
    road: Road,
    rate_per_s: float,
    total_steps: int,
    dt: float,
    signal_start: float,
) -> Walkers:
    """Pedestrians at every walkway: a Poisson count over the scenario, each wanting to start
    at a uniform time (the first moment of its green plus up to 2 s where signals rule)."""
    time = np.arange(total_steps) * dt
    rows: list[tuple[np.ndarray, np.ndarray, float, float, float, float, int]] = []
    for w, (_, start, end, phase) in enumerate(road.walkways):
        count = rng.poisson(rate_per_s * total_steps * dt) + 1
        states = road.signal_states(time, signal_start)
        for _ in range(count):
            t0 = rng.uniform(-5.0, total_steps * dt)
            if phase is not None:
                green = np.flatnonzero((states[:, phase] == SignalState.GO) & (time >= t0))
                if green.size == 0:
                    continue
                t0 = time[green[0]] + rng.uniform(0.0, 2.0)
            a, b = (start, end) if rng.random() < 0.5 else (end, start)
            speed = rng.uniform(1.1, 1.6)
            side = rng.normal(0, 0.4, 2)
            wait = rng.uniform(1.0, 5.0)
            linger = rng.uniform(1.0, 4.0)
            if t0 - wait <= time[-1]:
                rows.append((a + side, b + side, speed, t0, t0 - wait, linger, w))
    if not rows:
        empty = np.zeros(0)
        return Walkers(
            np.zeros((0, 2)), np.zeros((0, 2)), empty, empty, empty, empty, np.zeros(0, np.int64)
        )
    start, end, speed, wants, arrives, linger, walkway = zip(*rows, strict=True)
    return Walkers(
        start=np.array(start),
        end=np.array(end),
        speed=np.array(speed),
        wants_at=np.array(wants),
        arrives_at=np.array(arrives),
        linger_s=np.array(linger),
        walkway=np.array(walkway, np.int64),
    )


def initial_state(walkers: Walkers) -> WalkerState:
    n = len(walkers.speed)
    return WalkerState(np.zeros((1, n)), np.full((1, n), np.inf), np.full((1, n), np.inf))


def positions(walkers: Walkers, state: WalkerState) -> np.ndarray:
    """``(M, P, 2)``."""
    out: np.ndarray = walkers.start + state.progress[..., None] * (walkers.end - walkers.start)
    return out


def shown(walkers: Walkers, state: WalkerState, time_s: float) -> np.ndarray:
    """``(M, P)`` whether each pedestrian is in the scene at ``time_s``."""
    out: np.ndarray = (time_s >= walkers.arrives_at) & (
        time_s <= state.finished_at + walkers.linger_s
    )
    return out


def velocity(walkers: Walkers, state: WalkerState) -> np.ndarray:
    """``(M, P, 2)``: walking speed along the crossing while on it, else zero."""
    walking = np.isfinite(state.started_at) & ~np.isfinite(state.finished_at)
    out: np.ndarray = (walking * walkers.speed)[..., None] * walkers.direction
    return out


class Crossings(NamedTuple):
    """Where lanes cross walkways, in the route table's lane positions ``(E,)``."""

    lane: np.ndarray
    arc: np.ndarray  # along the lane
    walkway: np.ndarray  # index into the road's walkways
    point: np.ndarray  # (E, 2)

    @classmethod
    def of(cls, road: Road, table: RouteTable) -> Crossings:
        pos = {int(lane_id): i for i, lane_id in enumerate(table.lane_ids)}
        walkway = {crosswalk: w for w, (crosswalk, *_) in enumerate(road.walkways)}
        c = road.crossings
        return cls(
            lane=np.array([pos[x.lane] for x in c], np.int64),
            arc=np.array([x.s for x in c]),
            walkway=np.array([walkway[x.crosswalk] for x in c], np.int64),
            point=np.stack([x.point for x in c]) if c else np.zeros((0, 2)),
        )


def blocked(walkers: Walkers, state: WalkerState, crossings: Crossings, rules: Rules) -> np.ndarray:
    """``(M, E)``: a pedestrian who has started is within ``crosswalk_radius_m`` of the
    crossing now or will be within ``crosswalk_anticipation_s``."""
    return kernels.blocked_crossings(
        walkers, walkers.length, state, crossings, RuleValues.of(rules)
    )


def step(
    walkers: Walkers,
    state: WalkerState,
    traffic: State,
    drivers: Drivers,
    table: RouteTable,
    crossings: Crossings,
    rules: Rules,
    time_s: float,
    dt: float,
) -> WalkerState:
    """One step: who starts (the module docstring's gap rule) and how far everyone walks
    (compiled: ``kernels.walker_step``, which the world's loop runs)."""
    return WalkerState(
        *kernels.walker_step(
            walkers,
            walkers.length,
            state,
            traffic,
            drivers.length,
            table.offset,
            crossings,
            RuleValues.of(rules),
            time_s,
            dt,
        )
    )
