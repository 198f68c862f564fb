"""Closed loop in the reactive synthetic world: a driver decides for the AV every
``replan_s``, the AV executes the first second of its choice, the traffic and pedestrians
react, and the world's state, not a log, feeds the next decision.

The world's loop (``womd_tools.synth.loop``, its driver seam ``womd_tools.synth.driver``)
runs every run; its own planted-cost AV brings the scene to the start step, and from there
a :class:`Driver` takes over (:class:`_Handover` is the synthetic-world driver that asks
it):

- :class:`PlantedDriver` - the world's own AV (the reference): its proposals, the traffic
  rolled out under each, the planted cost, a max-ent draw;
- any driver of :mod:`cpbp.closed_loop.drivers` (the planner, every ranker) on the window
  the cache would hold of the world's state at that step (:func:`window_now`: a
  ``Scenario`` of the last 2 s as a sensor saw them, built into the cache's arrays by
  :func:`womd_tools.cache.window.build_windows` with the settings of the cache the driver
  learned from). The oracle it may ask is :class:`WorldRollouts`, the world's own rollouts
  under each of its proposals.

The planner sees no future: the window's AV future, from which the maps stage picks the
reference route, is the AV's mission, its current route ahead at its current speed; the
other agents' futures are invalid. The randomness of the traffic (arrivals) is drawn apart
from the AV's choices, so two drivers from the same start and seed meet the same traffic
until their choices make it react differently.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from cpbp.closed_loop.drivers import Choice, WindowDriver
from cpbp.planning.predictors import Batch, Predicted
from womd_tools.behaviour.features import maxent_probabilities
from womd_tools.behaviour.frenet import Proposals
from womd_tools.cache.build import to_frame
from womd_tools.cache.window import WindowSettings, build_windows
from womd_tools.geometry import headings_along, wrap_angle
from womd_tools.scenario.decode import scenario_from_proto
from womd_tools.scenario.enums import ObjectType
from womd_tools.synth import pedestrians
from womd_tools.synth.config import WorldConfig
from womd_tools.synth.driver import Commitment
from womd_tools.synth.driver import Decision as PlanChoice
from womd_tools.synth.loop import drive
from womd_tools.synth.observe import stop_line
from womd_tools.synth.planted import PlantedDriver as PlantedAV
from womd_tools.synth.planted import Scored
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.recording import Recording
from womd_tools.synth.roads import SPACING
from womd_tools.synth.scene import Scene
from womd_tools.timing import STEP_S, steps


@dataclass(frozen=True)
class LoopConfig:
    # the first step the driver decides at (a window's current step); None: the first
    # with a whole history (T_h - 1 of the cache's settings)
    start_step: int | None = None
    duration_s: float = 10.0
    replan_s: float = 1.0

    @property
    def steps(self) -> int:
        return steps(self.duration_s)

    @property
    def replan_steps(self) -> int:
        return steps(self.replan_s)


@dataclass
class Decision:
    step: int
    script: tuple[np.ndarray, ...]  # the chosen (s, d, v, d') along the AV's route, (T,) each
    probabilities: np.ndarray  # (M,) over the driver's proposals
    choice: int
    target_speed: np.ndarray  # (M,)
    lateral: np.ndarray  # (M,)
    valid: np.ndarray  # (M,)
    # what the planted driver would weigh at the same state (``run`` fills them in):
    planted_probabilities: np.ndarray | None = None  # (M,) its choice distribution
    planted_cost: np.ndarray | None = None  # (M,) w.f with the planted weights
    planted_valid: np.ndarray | None = None  # (M,) the proposals the world offers


@runtime_checkable
class WorldDriver(Protocol):
    """A driver that sees the world itself (the planted driver and its variants)."""

    name: str

    def decide(self, loop: Loop, t: int) -> Decision: ...


Driver = WorldDriver | WindowDriver


@dataclass
class Loop:
    """One closed-loop run: the world, what happened at every step so far (in the road's
    frame: vehicles first, then pedestrians), and the decisions."""

    world: Scene
    planted: PlantedAV  # the world's own AV, drawing on its own generator
    layout: str
    cfg: LoopConfig  # its start_step resolved
    settings: WindowSettings  # what a driver's window is built with
    xy: np.ndarray  # (A, steps, 2)
    heading: np.ndarray  # (A, steps)
    speed: np.ndarray  # (A, steps)
    valid: np.ndarray  # (A, steps) in the scene
    route_offset: np.ndarray  # (steps,) the AV's lateral offset from its route's centre
    decisions: list[Decision] = field(default_factory=list)
    # at each step, the red or amber stop line ahead of the AV on its route (its centre)
    stop_lines: dict[int, np.ndarray] = field(default_factory=dict)
    scored_now: Scored | None = None  # the planted driver's weighing at the current decision

    av = 0  # the AV's row

    @property
    def vehicles(self) -> int:
        return int(self.world.state.s.shape[1])

    @property
    def pedestrian(self) -> np.ndarray:
        return np.arange(self.xy.shape[0]) >= self.vehicles

    def lines(self) -> list[np.ndarray]:
        """The road's lane centres, for pictures."""
        return list(self.world.table.xy)

    def record(self, t: int) -> None:
        world, n = self.world, self.vehicles
        xy, heading = world.pose(world.state)
        self.xy[:n, t], self.heading[:n, t] = xy[0], heading[0]
        self.speed[:n, t], self.valid[:n, t] = world.state.v[0], world.state.active[0]
        ped = pedestrians.positions(world.walkers, world.walking)[0]
        velocity = pedestrians.velocity(world.walkers, world.walking)[0]
        self.xy[n:, t] = ped
        self.heading[n:, t] = np.arctan2(velocity[:, 1], velocity[:, 0])
        self.speed[n:, t] = np.hypot(velocity[:, 0], velocity[:, 1])
        self.valid[n:, t] = pedestrians.shown(world.walkers, world.walking, t * STEP_S)[0]
        self.route_offset[t] = world.state.d[0, 0]
        line = stop_line(world, t, int(world.state.route[0, 0]))
        if line is not None:
            self.stop_lines[t] = line[0]

    @property
    def size(self) -> np.ndarray:
        """``(A, 3)`` length, width, height: the vehicles' own, pedestrians 0.6 x 0.6 x
        1.75 m (the world's)."""
        world, n = self.world, self.vehicles
        return np.vstack(
            [
                np.stack([world.drivers.length, world.drivers.width, np.full(n, 1.6)], axis=1),
                np.tile([[0.6, 0.6, 1.75]], (self.xy.shape[0] - n, 1)),
            ]
        )

    @property
    def start_step(self) -> int:
        if self.cfg.start_step is None:
            raise ValueError("LoopConfig.start_step is unresolved (run resolves it)")
        return self.cfg.start_step

    @property
    def end_step(self) -> int:
        return self.start_step + self.cfg.steps


def run(
    driver: Driver,
    *,
    layout: str,
    index: int,
    seed: int,
    settings: WindowSettings,
    world: WorldConfig | None = None,
    loop: LoopConfig | None = None,
) -> Loop:
    """Scenario ``index`` of the world ``seed`` (as ``womd-prep synth`` draws it), driven by
    ``driver`` from ``loop.start_step`` for ``loop.duration_s``; a driver's windows are
    built with ``settings`` (those of the cache it learned from)."""
    cfg = world or WorldConfig()
    loop = loop or LoopConfig()
    history = settings.windows.history_steps
    if loop.start_step is None:
        loop = dataclasses.replace(loop, start_step=history - 1)
    if loop.start_step is None or loop.start_step < history - 1:
        raise ValueError(
            f"start_step must be at least {history - 1} (the cache's {history} steps of history)"
        )
    if settings.windows.future_steps != cfg.proposals.num_steps:
        raise ValueError(
            f"the cache's windows look {settings.windows.future_steps} steps ahead, the "
            f"world's proposals {cfg.proposals.num_steps}"
        )
    if loop.start_step + loop.steps > cfg.num_steps:
        raise ValueError(
            f"start_step {loop.start_step} + {loop.duration_s} s passes the world's "
            f"{cfg.duration_s} s (duration_s=...)"
        )
    scene = Scene(np.random.default_rng([seed, index]), layout, cfg)
    planted = PlantedAV(cfg, np.random.default_rng(seed * 7919 + index))
    agents = scene.state.s.shape[1] + len(scene.walkers.start)
    steps = loop.start_step + loop.steps + 1
    state = Loop(
        scene,
        planted,
        layout,
        loop,
        settings,
        xy=np.zeros((agents, steps, 2)),
        heading=np.zeros((agents, steps)),
        speed=np.zeros((agents, steps)),
        valid=np.zeros((agents, steps), bool),
        route_offset=np.zeros(steps),
    )
    drive(scene, _Handover(state, driver), steps, on_step=state.record)
    return state


def decide_on_window(driver: WindowDriver, loop: Loop, t: int) -> Decision:
    """A window driver's decision at step ``t``: on the window of the world now, with the
    world's rollouts as the oracle, as a script along the AV's route."""
    window = window_now(loop, t)
    choice: Choice = driver.choose(window.batch, WorldRollouts(loop, window, t))
    script = scripts(loop, window, choice.proposals)
    return Decision(
        t,
        tuple(part[choice.choice] for part in script),
        choice.probabilities,
        choice.choice,
        choice.proposals.target_speed[0],
        choice.proposals.lateral,
        choice.proposals.valid[0],
    )


@dataclass
class _Handover:
    """The synthetic world's driver of a closed-loop run: the planted AV up to the start
    step, then ``driver`` every ``replan_s``, each decision stored with what the planted AV
    would weigh at the same state."""

    loop: Loop
    driver: Driver

    def decide(self, scene: Scene, t: int, plan: Commitment) -> PlanChoice | None:
        loop, cfg = self.loop, self.loop.cfg
        if t < loop.start_step:  # the world's AV brings every driver to the same start
            return loop.planted.decide(scene, t, plan)
        if (t - loop.start_step) % cfg.replan_steps:
            return None
        planted = loop.scored_now = loop.planted.scored(scene, t)  # the planted driver's view
        if isinstance(self.driver, WorldDriver):
            decision = self.driver.decide(loop, t)
        else:
            decision = decide_on_window(self.driver, loop, t)
        decision.planted_cost = planted.features @ scene.cfg.weight_vector
        decision.planted_valid = planted.valid
        decision.planted_probabilities = planted_probabilities(
            scene.cfg, planted.features, planted.valid
        )
        loop.decisions.append(decision)
        return PlanChoice(t, decision.script)


class PlantedDriver:
    """The world's own AV: planted cost, its rollouts, its choice noise (the reference)."""

    name = "planted driver"

    def decide(self, loop: Loop, t: int) -> Decision:
        world = loop.world
        scored = loop.scored_now if loop.scored_now is not None else loop.planted.scored(world, t)
        cost = scored.features @ world.cfg.weight_vector
        choice, _ = loop.planted.draw(cost, scored.valid)
        return Decision(
            t,
            tuple(part[choice] for part in scored.script),
            planted_probabilities(world.cfg, scored.features, scored.valid),
            choice,
            scored.proposals.target_speed[0],
            scored.proposals.lateral,
            scored.valid,
        )


def planted_probabilities(cfg: WorldConfig, features: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The planted driver's choice distribution over proposals with these features."""
    cost = features @ cfg.weight_vector / max(cfg.temperature, 1e-6)
    p: np.ndarray = maxent_probabilities(cost[None], valid[None])[0]
    return p


# --- a window driver's view: the window the cache would hold of the world now ---------


@dataclass
class Window:
    batch: Batch  # the cache's arrays of the one window, as tensors (a batch of one)
    slots: np.ndarray  # (S,) the loop's agent index in each slot, -1 for padding
    pose: tuple[np.ndarray, float]  # the AV's position and heading now, road frame


def window_now(loop: Loop, t: int) -> Window:
    """The window at step ``t`` as the cache would hold it: the last 2 s as a sensor saw
    them (within the view radius, not occluded), the AV's mission as its future."""
    world, cfg = loop.world, loop.world.cfg
    history, horizon = loop.settings.windows.history_steps, loop.settings.windows.future_steps
    past = slice(t - history + 1, t + 1)
    steps = history + horizon
    agents = loop.xy.shape[0]
    x = np.zeros((agents, steps))
    y, heading, vx, vy = (np.zeros((agents, steps)) for _ in range(4))
    valid = np.zeros((agents, steps), bool)
    x[:, :history], y[:, :history] = loop.xy[:, past, 0], loop.xy[:, past, 1]
    heading[:, :history] = loop.heading[:, past]
    vx[:, :history] = loop.speed[:, past] * np.cos(loop.heading[:, past])
    vy[:, :history] = loop.speed[:, past] * np.sin(loop.heading[:, past])
    seen = loop.valid[:, past] & ~world.hidden[:agents, past]
    distance = np.linalg.norm(loop.xy[:, past] - loop.xy[:1, past], axis=-1)
    valid[:, :history] = seen & (distance <= cfg.view_radius_m)
    valid[0, :history] = True
    # the AV's mission: its route ahead at its current speed, along the lane centre
    route = world.av_route_now()
    s_now, v_now = float(world.state.s[0, 0]), max(float(world.state.v[0, 0]), 1.0)
    ahead = s_now + v_now * STEP_S * np.arange(1, horizon + 1)
    mission, mission_heading = world.table.pose(np.full(horizon, route), ahead, np.zeros(horizon))
    x[0, history:], y[0, history:] = mission[:, 0], mission[:, 1]
    heading[0, history:] = mission_heading
    vx[0, history:] = v_now * np.cos(mission_heading)
    vy[0, history:] = v_now * np.sin(mission_heading)
    valid[0, history:] = True
    n = loop.vehicles
    types = np.array([*world.kinds, *[ObjectType.PEDESTRIAN] * (agents - n)], np.int8)
    recording = Recording(
        scenario_id=f"closed-loop-{t}",
        layout=loop.layout,
        road=world.road,
        x=x,
        y=y,
        heading=wrap_angle(heading),
        vx=vx,
        vy=vy,
        valid=valid,
        size=loop.size,
        types=types,
        signal_lanes=world.table.lane_ids[world.table.signal_lane],
        signal_states=world.signal_per_lane[t - history + 1 : t + 1 + horizon],
        tracks_to_predict=[],
        current_index=history - 1,
        decisions=[],
    )
    scenario = scenario_from_proto(scenario_message(recording, np.random.default_rng(0)))
    built = build_windows(scenario, loop.settings, at=[history - 1])
    av_xy, av_heading = loop.xy[0, t], float(loop.heading[0, t])
    return Window(
        {name: torch.from_numpy(a) for name, a in built.arrays.items()},
        built.windows.track_index[0].astype(np.int64),
        (av_xy, av_heading),
    )


def to_road(window: Window, xy: np.ndarray) -> np.ndarray:
    """AV-frame points (..., 2) in the road's frame."""
    (x0, y0), h = window.pose
    c, s = np.cos(h), np.sin(h)
    return np.stack(
        [x0 + c * xy[..., 0] - s * xy[..., 1], y0 + s * xy[..., 0] + c * xy[..., 1]], -1
    )


def to_av(window: Window, xy: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Road-frame points (..., 2) and headings in the AV's frame, as the cache builder
    puts them there."""
    (x0, y0), h = window.pose
    x, y = to_frame(xy[None, ..., 0], xy[None, ..., 1], np.array([[x0, y0, h]]))
    return np.stack([x[0], y[0]], -1), wrap_angle(heading - h)


def scripts(loop: Loop, window: Window, plans: Proposals) -> tuple[np.ndarray, ...]:
    """The proposals as the world's AV scripts ``(s, d, v, d')`` along its route now, each
    ``(M, T)``: every point projected on the route (nearest waypoint ahead of the AV's
    last metres, then along and across its heading)."""
    world = loop.world
    route = world.av_route_now()
    line = world.table.xy[route]  # (P, 2) every SPACING metres
    line_heading = headings_along(line[None])[0]
    road_xy = to_road(window, plans.xy[0])  # (M, T, 2)
    s_now = float(world.state.s[0, 0])
    first = max(int((s_now - 5.0) / SPACING), 0)
    segment = line[first:]
    distance = np.linalg.norm(road_xy[:, :, None] - segment[None, None], axis=-1)
    nearest = first + np.argmin(distance, axis=-1)  # (M, T)
    delta = road_xy - line[nearest]
    h = line_heading[nearest]
    along = delta[..., 0] * np.cos(h) + delta[..., 1] * np.sin(h)
    across = -delta[..., 0] * np.sin(h) + delta[..., 1] * np.cos(h)
    s = nearest * SPACING + along
    d_rate = np.gradient(across, STEP_S, axis=-1)
    return s, across, plans.speed[0], d_rate


@dataclass
class WorldRollouts:
    """The synthetic world's oracle: its own traffic and pedestrians rolled out under each
    of a driver's proposals, for the slots of the window at step ``t``."""

    loop: Loop
    window: Window
    t: int
    name = "oracle (world rollouts)"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        loop, window = self.loop, self.window
        rolled = loop.world.rollouts(scripts(loop, window, plans), self.t)
        m, steps = plans.xy.shape[1], plans.xy.shape[2]
        others = window.slots[1:]
        n = loop.vehicles
        xy = np.zeros((m, len(others), steps, 2))
        heading = np.zeros((m, len(others), steps))
        valid = np.zeros((len(others), steps), bool)
        for k, agent in enumerate(others.tolist()):
            if agent < 0:
                continue
            if agent < n:
                row = np.searchsorted(rolled.agents, agent)
                if row >= len(rolled.agents) or rolled.agents[row] != agent:
                    continue  # beyond the rollout radius: it cannot reach the AV in time
                xy[:, k], heading[:, k] = to_av(window, rolled.xy[:, row], rolled.heading[:, row])
                valid[k] = rolled.valid[0, row]
            else:
                p = agent - n
                xy[:, k], _ = to_av(window, rolled.ped_xy[:, p], np.zeros((m, steps)))
                valid[k] = rolled.ped_shown[0, p]
        return Predicted(
            xy=xy[None, :, None],
            heading=heading[None, :, None],
            valid=valid[None],
            probability=np.ones((1, m, 1)),
        )
